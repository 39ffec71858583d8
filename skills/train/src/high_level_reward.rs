//! The high level's reward (the paper's §V): nine terms with the paper's weights, each positive
//! term an exponential (or bounded) kernel in [0, 1], so the weighted sum per step is bounded.
//!
//! | term | value | weight |
//! |---|---|---|
//! | `projected_gravity` | ‖g_xy‖² (body tilt) | −5.0 |
//! | `robot_ball_distance` | exp(−4 d²), d the base–ball distance in the ground plane | 4.0 |
//! | `yaw_alignment` | DribbleBot's `dribbling_robot_ball_yaw` (ball ahead, command behind it) | 4.0 |
//! | `consistent_skill` | 1 when the skill is the previous decision's | 0.1 |
//! | `skill_change` | 1 when it is not | −0.005 |
//! | `ball_velocity_norm` | exp(−2 (‖v_cmd‖ − ‖v_ball‖)²) | 8.0 |
//! | `ball_velocity_angle` | 1 − (angle between v_cmd and v_ball)² / π² | 8.0 |
//! | `ball_velocity_error` | exp(−‖v_cmd − v_ball‖² / (2σ)) | 8.0 |
//! | `dribbling_near_ball` | 1 when a dribbling skill runs with the ball within [`NEAR_BALL_M`] | 1.0 |
//!
//! The paper names the terms and weights but not their formulas; these are DribbleBot's where it
//! has the term (the three ball-velocity terms and the yaw alignment are [`crate::dribbling`]'s,
//! so the high level and the dribbling skills are scored alike), the distance kernel is
//! DribbleBot's robot–ball kernel measured from the base, and the near-ball radius is the
//! bench's control radius.

use crate::dribbling::{BallTruth, ball_terms};

/// The term names, in [`HighLevelTerms::values`]' order.
pub const HIGH_LEVEL_TERMS: [&str; 9] = [
    "projected_gravity",
    "robot_ball_distance",
    "yaw_alignment",
    "consistent_skill",
    "skill_change",
    "ball_velocity_norm",
    "ball_velocity_angle",
    "ball_velocity_error",
    "dribbling_near_ball",
];

/// The paper's weights, in [`HIGH_LEVEL_TERMS`]' order.
pub const PAPER_WEIGHTS: [f64; 9] = [-5.0, 4.0, 4.0, 0.1, -0.005, 8.0, 8.0, 8.0, 1.0];

/// A dribbling skill "near the ball": within this planar distance of the base, m (the bench's
/// control radius).
pub const NEAR_BALL_M: f64 = 1.0;

/// One high-level step's inputs to the reward.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HighLevelTruth {
    /// The ball, the base and the user's ball-velocity command.
    pub ball: BallTruth,
    /// Gravity in the body frame (unit).
    pub projected_gravity: [f64; 3],
    /// The skill chosen at this decision.
    pub skill: usize,
    /// The previous decision's skill (`None` at an episode's start).
    pub previous_skill: Option<usize>,
    /// Whether the chosen skill dribbles (the paper's skills 1–2).
    pub dribbling_skill: bool,
}

/// The weighted terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HighLevelTerms {
    weights: [f64; 9],
    tracking_sigma: f64,
}

impl HighLevelTerms {
    /// The paper's weights with the ball-velocity kernel width `tracking_sigma`.
    pub fn paper(tracking_sigma: f64) -> Self {
        Self {
            weights: PAPER_WEIGHTS,
            tracking_sigma,
        }
    }

    /// The unweighted terms of one step.
    pub fn values(&self, t: &HighLevelTruth) -> [f64; 9] {
        let b = &t.ball;
        // dribbling::BALL_TERMS order: ball_vel, ball_vel_norm, ball_vel_angle, robot_ball_pos,
        // robot_ball_vel, robot_ball_yaw.
        let ball = ball_terms(b, self.tracking_sigma);
        let d = (b.ball_position_m[0] - b.base_position_m[0])
            .hypot(b.ball_position_m[1] - b.base_position_m[1]);
        let changed = t.previous_skill.is_some_and(|p| p != t.skill);
        let g = t.projected_gravity;
        [
            g[0] * g[0] + g[1] * g[1],
            (-4.0 * d * d).exp(),
            ball[5],
            f64::from(u8::from(t.previous_skill == Some(t.skill))),
            f64::from(u8::from(changed)),
            ball[1],
            ball[2],
            ball[0],
            f64::from(u8::from(t.dribbling_skill && d < NEAR_BALL_M)),
        ]
    }

    /// The step's reward, `Σ weight · term · dt_s`, and the contributions in `out`.
    pub fn evaluate(&self, t: &HighLevelTruth, dt_s: f64, out: &mut [f64; 9]) -> f64 {
        for ((o, v), w) in out.iter_mut().zip(self.values(t)).zip(self.weights) {
            *o = w * v * dt_s;
        }
        out.iter().sum()
    }

    /// The largest reward a step of `dt_s` can earn (every positive kernel at 1).
    pub fn bound(&self, dt_s: f64) -> f64 {
        self.weights.iter().filter(|w| **w > 0.0).sum::<f64>() * dt_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dribbling_well() -> HighLevelTruth {
        HighLevelTruth {
            ball: BallTruth {
                command_m_s: [1.0, 0.0],
                ball_position_m: [0.4, 0.0, 0.09],
                ball_velocity_m_s: [1.0, 0.0, 0.0],
                base_position_m: [0.0, 0.0, 0.28],
                base_yaw_rad: 0.0,
                shoulder_position_m: [0.19, -0.14, 0.28],
                shoulder_velocity_m_s: [1.0, 0.0, 0.0],
            },
            projected_gravity: [0.0, 0.0, -1.0],
            skill: 0,
            previous_skill: Some(0),
            dribbling_skill: true,
        }
    }

    #[test]
    fn a_robot_dribbling_as_commanded_earns_all_but_the_distance_kernel() {
        let terms = HighLevelTerms::paper(0.25);
        let mut out = [0.0; 9];
        let r = terms.evaluate(&dribbling_well(), 0.1, &mut out);
        // Everything positive at 1 except exp(−4 · 0.4²) = 0.527; no tilt, no change.
        let expected = 0.1 * (4.0 * (-0.64f64).exp() + 4.0 + 0.1 + 8.0 * 3.0 + 1.0);
        assert!((r - expected).abs() < 1e-12, "{r} against {expected}");
        assert!(r < terms.bound(0.1));
        assert!((terms.bound(0.1) - 0.1 * 33.1).abs() < 1e-12);
    }

    #[test]
    fn switching_skills_tilting_and_losing_the_ball_each_cost() {
        let terms = HighLevelTerms::paper(0.25);
        let base = terms.values(&dribbling_well());
        let mut t = dribbling_well();
        t.skill = 2;
        t.dribbling_skill = false;
        let v = terms.values(&t);
        assert_eq!((v[3], v[4], v[8]), (0.0, 1.0, 0.0));
        let mut t = dribbling_well();
        t.projected_gravity = [0.3, 0.0, -0.954];
        assert!((terms.values(&t)[0] - 0.09).abs() < 1e-12);
        let mut t = dribbling_well();
        t.ball.ball_position_m = [3.0, 0.0, 0.09];
        let v = terms.values(&t);
        assert!(v[1] < 1e-10 && base[1] > 0.5);
        assert_eq!(v[8], 0.0, "3 m away is not near the ball");
        // The first decision of an episode is neither consistent nor a change.
        let mut t = dribbling_well();
        t.previous_skill = None;
        let v = terms.values(&t);
        assert_eq!((v[3], v[4]), (0.0, 0.0));
    }
}
