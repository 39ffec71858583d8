//! One low-level skill with a fixed command, in place of the high-level actor
//! (`dribble-rt run --skill dribblebot --command 1.0,0.0`, `fixed_skill` in the config): a
//! policy from another project runs without anyone writing a one-skill high-level model. The
//! high-level task then publishes the same decision every period, so the schedule, the LET
//! hand-over and the arbitration are the ones the full controller uses.

use dribble_skills::{COMMAND_DIMS, HighLevelDecision, MAX_SKILLS, Skill};
use serde::{Deserialize, Serialize};

/// The skill to run and its command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedSkill {
    /// The low-level skill's name (`[skill] name` of its manifest).
    pub skill: String,
    /// One value per dim of the skill's `[command] dims`, in physical units (a dribbling
    /// skill: ball vx, vy in m/s; a locomotion skill: body vx, vy in m/s, yaw rate in rad/s).
    pub command: Vec<f32>,
}

impl FixedSkill {
    /// Parse `--command 1.0,0.0`.
    pub fn parse_command(text: &str) -> Result<Vec<f32>, String> {
        text.split(',')
            .map(|v| {
                let value: f32 = v
                    .trim()
                    .parse()
                    .map_err(|e| format!("'{}' in --command: {e}", v.trim()))?;
                if value.is_finite() {
                    Ok(value)
                } else {
                    Err(format!("'{}' in --command is not finite", v.trim()))
                }
            })
            .collect()
    }

    /// The decision the high-level task publishes: `skill`, index 0, with the command written
    /// into the skill's command dims; an error names what does not fit.
    pub fn decision(&self, skill: &Skill) -> Result<HighLevelDecision, String> {
        let dims = skill.command_dims();
        if !skill.kind().is_low_level() {
            return Err(format!(
                "fixed_skill.skill: '{}' is a {} package, not a low-level skill",
                self.skill,
                skill.kind().name()
            ));
        }
        if self.command.len() != dims.len() {
            return Err(format!(
                "fixed_skill.command: '{}' takes {} command values (dims {dims:?}), got {}",
                self.skill,
                dims.len(),
                self.command.len()
            ));
        }
        if let Some(v) = self.command.iter().find(|v| !v.is_finite()) {
            return Err(format!("fixed_skill.command: {v} is not finite"));
        }
        let mut command = [0.0f32; COMMAND_DIMS];
        for (&dim, &value) in dims.iter().zip(&self.command) {
            command[dim] = value;
        }
        let mut probabilities = [0.0f32; MAX_SKILLS];
        probabilities[0] = 1.0;
        Ok(HighLevelDecision {
            skill_index: 0,
            probabilities,
            skill_count: 1,
            command,
        })
    }
}
