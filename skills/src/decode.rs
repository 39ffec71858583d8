//! Turning model outputs into what the runtime acts on: joint targets and gains for a
//! low-level skill, a skill choice and a command for the high-level actor. Both decoders are
//! compiled at load and run without allocation.

use crate::joints::JointMap;
use crate::manifest::{Action, DistributionKind, HighLevel, Selection};
use crate::signals::COMMAND_DIMS;
use dribble_hal::{JOINT_COUNT, JointArray};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Most skills a high-level actor can choose among.
pub const MAX_SKILLS: usize = 8;

/// A decoded low-level action, SDK order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointAction {
    /// The clipped raw action in policy units, SDK order: what [`crate::Signals::push_action`]
    /// records for the next observation.
    pub raw_sdk: [f32; JOINT_COUNT],
    /// Position targets `default + scale · action`, rad.
    pub position_rad: JointArray,
    /// Position gains, N·m/rad.
    pub kp_nm_rad: JointArray,
    /// Velocity gains, N·m·s/rad.
    pub kd_nm_s_rad: JointArray,
}

impl JointAction {
    /// All zero.
    pub const ZERO: Self = Self {
        raw_sdk: [0.0; JOINT_COUNT],
        position_rad: [0.0; JOINT_COUNT],
        kp_nm_rad: [0.0; JOINT_COUNT],
        kd_nm_s_rad: [0.0; JOINT_COUNT],
    };
}

/// `q_des = default + scale · clip(action)`, reordered from the policy's joints to SDK order.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionDecoder {
    map: JointMap,
    scale_policy: [f32; JOINT_COUNT],
    default_sdk: JointArray,
    clip: f32,
    kp_nm_rad: f64,
    kd_nm_s_rad: f64,
}

impl ActionDecoder {
    /// Compile `action` for `policy_order` (names) and its default pose (policy order).
    pub fn new(
        action: &Action,
        map: JointMap,
        policy_order: &[String],
        default_policy_rad: &[f64; JOINT_COUNT],
    ) -> Self {
        let scale_policy = core::array::from_fn(|i| {
            let is_hip = policy_order[i].contains("_hip");
            match (is_hip, action.hip_scale) {
                (true, Some(hip)) => hip as f32,
                _ => action.scale.at(i) as f32,
            }
        });
        Self {
            map,
            scale_policy,
            default_sdk: map.to_sdk(default_policy_rad),
            clip: action.clip as f32,
            kp_nm_rad: action.kp,
            kd_nm_s_rad: action.kd,
        }
    }

    /// Scale per joint in policy order (hips included).
    pub fn scale_policy(&self) -> &[f32; JOINT_COUNT] {
        &self.scale_policy
    }

    /// The default pose, SDK order.
    pub fn default_sdk(&self) -> &JointArray {
        &self.default_sdk
    }

    /// Decode `policy_action` (policy order) into `out`. Returns the policy index of the first
    /// non-finite element, leaving `out` untouched, if there is one.
    pub fn decode(&self, policy_action: &[f32], out: &mut JointAction) -> Result<(), usize> {
        if let Some(bad) = policy_action.iter().position(|v| !v.is_finite()) {
            return Err(bad);
        }
        for (i, &a) in policy_action.iter().enumerate().take(JOINT_COUNT) {
            let sdk = self.map.policy_to_sdk[i];
            let raw = a.clamp(-self.clip, self.clip);
            out.raw_sdk[sdk] = raw;
            out.position_rad[sdk] = self.default_sdk[sdk] + f64::from(self.scale_policy[i] * raw);
            out.kp_nm_rad[sdk] = self.kp_nm_rad;
            out.kd_nm_s_rad[sdk] = self.kd_nm_s_rad;
        }
        Ok(())
    }
}

/// What the high-level actor decided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HighLevelDecision {
    /// Index of the chosen skill (see [`crate::Skill::skill_name`]).
    pub skill_index: usize,
    /// Skill probabilities (first `skill_count` entries).
    pub probabilities: [f32; MAX_SKILLS],
    /// Number of skills.
    pub skill_count: usize,
    /// Command in physical units (dims 0–1 ball velocity m/s; 2–4 body vx, vy m/s, yaw rate
    /// rad/s), to write into [`crate::Signals::high_level_command`].
    pub command: [f32; COMMAND_DIMS],
}

impl HighLevelDecision {
    /// Nothing decided yet.
    pub const NONE: Self = Self {
        skill_index: 0,
        probabilities: [0.0; MAX_SKILLS],
        skill_count: 0,
        command: [0.0; COMMAND_DIMS],
    };
}

/// Reads the skill distribution and the command.
#[derive(Clone, Debug)]
pub struct HighLevelDecoder {
    kind: DistributionKind,
    selection: Selection,
    command_scale: [f32; COMMAND_DIMS],
    rng: ChaCha8Rng,
}

impl HighLevelDecoder {
    /// Compile `config`.
    pub fn new(config: &HighLevel) -> Self {
        Self {
            kind: config.distribution_kind,
            selection: config.selection,
            command_scale: config.command_scale.map(|v| v as f32),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
        }
    }

    /// Restart the sampling sequence from `seed`.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Decode `distribution` and `command` into `out`. Returns the first non-finite output's
    /// index (distribution first, then command at `distribution.len() + i`).
    pub fn decode(
        &mut self,
        distribution: &[f32],
        command: &[f32],
        out: &mut HighLevelDecision,
    ) -> Result<(), usize> {
        if let Some(bad) = distribution.iter().position(|v| !v.is_finite()) {
            return Err(bad);
        }
        if let Some(bad) = command.iter().position(|v| !v.is_finite()) {
            return Err(distribution.len() + bad);
        }
        let n = distribution.len().min(MAX_SKILLS);
        out.skill_count = n;
        out.probabilities = [0.0; MAX_SKILLS];
        match self.kind {
            DistributionKind::Probabilities => {
                let sum: f32 = distribution[..n].iter().map(|p| p.max(0.0)).sum();
                for (p, d) in out.probabilities.iter_mut().zip(&distribution[..n]) {
                    *p = if sum > 0.0 {
                        d.max(0.0) / sum
                    } else {
                        1.0 / n as f32
                    };
                }
            }
            DistributionKind::Logits => {
                let max = distribution[..n]
                    .iter()
                    .copied()
                    .fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0.0;
                for (p, d) in out.probabilities.iter_mut().zip(&distribution[..n]) {
                    *p = (d - max).exp();
                    sum += *p;
                }
                for p in &mut out.probabilities[..n] {
                    *p /= sum;
                }
            }
        }
        out.skill_index = match self.selection {
            Selection::Argmax => {
                let mut best = 0;
                for i in 1..n {
                    if out.probabilities[i] > out.probabilities[best] {
                        best = i;
                    }
                }
                best
            }
            Selection::Sample => {
                let u: f32 = self.rng.random();
                let mut cumulative = 0.0;
                let mut chosen = n - 1;
                for i in 0..n {
                    cumulative += out.probabilities[i];
                    if u < cumulative {
                        chosen = i;
                        break;
                    }
                }
                chosen
            }
        };
        for ((c, v), s) in out.command.iter_mut().zip(command).zip(&self.command_scale) {
            *c = v * s;
        }
        Ok(())
    }
}
