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
    /// Later commands, each from its time on (the evaluation bench's locomotion protocol: a
    /// new command every 5 s); times after the start of the run, increasing.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub schedule: Vec<TimedCommand>,
}

/// A command of a [`FixedSkill`] from `at_s` on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedCommand {
    /// From this time on, s after the start of the run.
    pub at_s: f64,
    /// The command, as [`FixedSkill::command`].
    pub command: Vec<f32>,
}

/// The decisions of a fixed skill over the run, made at start-up: the real-time loop only
/// looks one up by time.
#[derive(Clone, Debug)]
pub struct FixedDecisions {
    from_ns: Vec<u64>,
    decisions: Vec<HighLevelDecision>,
}

impl FixedDecisions {
    /// The decision in force at `now_ns` (run time).
    pub fn at(&self, now_ns: u64) -> &HighLevelDecision {
        let k = self.from_ns.partition_point(|&t| t <= now_ns);
        &self.decisions[k.saturating_sub(1)]
    }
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

    /// The decisions the high-level task publishes over the run (the first from the start);
    /// an error names what does not fit.
    pub fn decisions(&self, skill: &Skill) -> Result<FixedDecisions, String> {
        let mut from_ns = vec![0];
        let mut decisions = vec![self.decision(skill, &self.command, "fixed_skill.command")?];
        for (k, timed) in self.schedule.iter().enumerate() {
            let field = format!("fixed_skill.schedule[{k}]");
            let at_ns = timed.at_s * 1e9;
            if !(at_ns.is_finite() && at_ns > from_ns[k] as f64) {
                return Err(format!(
                    "{field}.at_s: {} is not after the previous command",
                    timed.at_s
                ));
            }
            from_ns.push(at_ns.round() as u64);
            decisions.push(self.decision(skill, &timed.command, &format!("{field}.command"))?);
        }
        Ok(FixedDecisions { from_ns, decisions })
    }

    /// The decision for `command`: `skill`, index 0, the command written into the skill's
    /// command dims.
    fn decision(
        &self,
        skill: &Skill,
        command: &[f32],
        field: &str,
    ) -> Result<HighLevelDecision, String> {
        let dims = skill.command_dims();
        if !skill.kind().is_low_level() {
            return Err(format!(
                "fixed_skill.skill: '{}' is a {} package, not a low-level skill",
                self.skill,
                skill.kind().name()
            ));
        }
        if command.len() != dims.len() {
            return Err(format!(
                "{field}: '{}' takes {} command values (dims {dims:?}), got {}",
                self.skill,
                dims.len(),
                command.len()
            ));
        }
        if let Some(v) = command.iter().find(|v| !v.is_finite()) {
            return Err(format!("{field}: {v} is not finite"));
        }
        let command = {
            let mut all = [0.0f32; COMMAND_DIMS];
            for (&dim, &value) in dims.iter().zip(command) {
                all[dim] = value;
            }
            all
        };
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

#[cfg(test)]
mod tests {
    use super::*;

    fn decision(vx: f32) -> HighLevelDecision {
        let mut command = [0.0; COMMAND_DIMS];
        command[2] = vx;
        HighLevelDecision {
            skill_index: 0,
            probabilities: [0.0; MAX_SKILLS],
            skill_count: 1,
            command,
        }
    }

    #[test]
    fn the_scheduled_command_holds_from_its_time_until_the_next() {
        let d = FixedDecisions {
            from_ns: vec![0, 5_000_000_000, 10_000_000_000],
            decisions: vec![decision(0.5), decision(1.0), decision(-0.5)],
        };
        let vx = |t_ns: u64| d.at(t_ns).command[2];
        assert_eq!(vx(0), 0.5);
        assert_eq!(vx(4_999_999_999), 0.5);
        assert_eq!(vx(5_000_000_000), 1.0);
        assert_eq!(vx(9_999_999_999), 1.0);
        assert_eq!(vx(10_000_000_000), -0.5);
        assert_eq!(vx(u64::MAX), -0.5);
        let (allocations, _) = dribble_test_support::allocations_during(|| {
            std::hint::black_box(d.at(std::hint::black_box(7_000_000_000)).command[2])
        });
        assert_eq!(allocations, 0, "the lookup is on the real-time path");
    }

    #[test]
    fn a_schedule_parses_from_the_config_and_names_its_fields() {
        let fixed: FixedSkill = toml::from_str(
            "skill = \"loco_fast\"\ncommand = [0.5, 0.0, 0.0]\n\
             schedule = [{ at_s = 5.0, command = [1.0, 0.0, 0.2] }]\n",
        )
        .unwrap();
        assert_eq!(fixed.schedule[0].at_s, 5.0);
        let wrong = toml::from_str::<FixedSkill>(
            "skill = \"x\"\ncommand = [0.0]\nschedule = [{ at = 5.0, command = [1.0] }]\n",
        )
        .unwrap_err();
        assert!(wrong.to_string().contains("unknown field `at`"), "{wrong}");
    }
}
