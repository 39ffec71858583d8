//! Locomotion reward terms as legged_gym and walk-these-ways define them, and the dribbling
//! task's ball terms ([`crate::dribbling`]). Each term is a function of one policy step's ground
//! truth; the configuration weights them, and the total is `Σ weight · term · dt` (optionally
//! clipped at zero).

use crate::config::RewardConfig;
use crate::dribbling::{BALL_TERMS, BallTruth, ball_terms};
use dribble_hal::JOINT_COUNT;

/// Every term name a configuration may weight, in the order [`Terms::values`] returns them.
pub const TERMS: [&str; 21] = [
    "tracking_lin_vel",
    "tracking_ang_vel",
    "lin_vel_z",
    "ang_vel_xy",
    "orientation",
    "torques",
    "dof_acc",
    "action_rate",
    "feet_air_time",
    "base_height",
    "dof_pos_limits",
    "stand_still",
    "gait_contact",
    "dribbling_ball_vel",
    "dribbling_ball_vel_norm",
    "dribbling_ball_vel_angle",
    "dribbling_robot_ball_pos",
    "dribbling_robot_ball_vel",
    "dribbling_robot_ball_yaw",
    "dribbling_ball_vel_angle_moving",
    "termination",
];

/// Ground truth of one policy step, the reward's input.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepTruth {
    /// Commanded vx, vy (m/s), yaw rate (rad/s).
    pub command: [f64; 3],
    /// Base linear velocity, body frame, m/s.
    pub linear_velocity_m_s: [f64; 3],
    /// Base angular velocity, body frame, rad/s.
    pub angular_velocity_rad_s: [f64; 3],
    /// Gravity in the body frame (unit).
    pub projected_gravity: [f64; 3],
    /// Base height above the terrain, m.
    pub base_height_m: f64,
    /// Applied joint torques, N·m.
    pub torque_nm: [f64; JOINT_COUNT],
    /// Joint accelerations over the step, rad/s².
    pub joint_acceleration_rad_s2: [f64; JOINT_COUNT],
    /// Joint positions relative to the default pose, rad.
    pub joint_offset_rad: [f64; JOINT_COUNT],
    /// How far each joint is outside its soft limits, rad.
    pub joint_limit_excess_rad: [f64; JOINT_COUNT],
    /// Action minus the previous action (policy units).
    pub action_change: [f64; JOINT_COUNT],
    /// Per foot: air time at touch-down, s (0 when the foot did not touch down this step).
    pub touchdown_air_time_s: [f64; 4],
    /// Per foot (FR, FL, RR, RL): in contact with the ground.
    pub foot_contact: [bool; 4],
    /// Per foot (FR, FL, RR, RL): how much the skill's gait clock wants it in stance, 0..1
    /// (`None` without a clock).
    pub desired_stance: Option<[f64; 4]>,
    /// The ball and its command (`None` without a ball task: the ball terms are 0).
    pub ball: Option<BallTruth>,
    /// The episode ended by a fall (not a timeout).
    pub terminated: bool,
}

/// walk-these-ways' smoothed stance indicator for a foot at clock phase `phase` (stance in
/// [0, duty), swing after): products of normal CDFs of width `kappa`, so the reward's gradient
/// does not vanish at the switch.
pub fn desired_stance(phase: f64, duty: f64, kappa: f64) -> f64 {
    let cdf = |x: f64| 0.5 * (1.0 + erf(x / (kappa * std::f64::consts::SQRT_2)));
    let p = phase.rem_euclid(1.0);
    cdf(p) * (1.0 - cdf(p - duty)) + cdf(p - 1.0) * (1.0 - cdf(p - 1.0 - duty))
}

/// The error function (Abramowitz and Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let y = 1.0 - poly * (-x * x).exp();
    if x >= 0.0 { y } else { -y }
}

fn square_sum(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

/// The weighted terms, compiled from a configuration.
#[derive(Clone, Debug)]
pub struct Terms {
    weights: [f64; TERMS.len()],
    config: RewardConfig,
}

impl Terms {
    /// Compile `config`.
    pub fn new(config: &RewardConfig) -> Self {
        Self {
            weights: TERMS.map(|t| config.weights.get(t).copied().unwrap_or(0.0)),
            config: config.clone(),
        }
    }

    /// The unweighted term values of one step.
    pub fn values(&self, s: &StepTruth) -> [f64; TERMS.len()] {
        let c = &self.config;
        let v = &s.linear_velocity_m_s;
        let w = &s.angular_velocity_rad_s;
        let lin_error = (s.command[0] - v[0]).powi(2) + (s.command[1] - v[1]).powi(2);
        let yaw_error = (s.command[2] - w[2]).powi(2);
        let moving = s.command[0].hypot(s.command[1]) > 0.1;
        let air: f64 = s
            .touchdown_air_time_s
            .iter()
            .filter(|&&t| t > 0.0)
            .map(|t| t - c.feet_air_time_target_s)
            .sum();
        let still = s.command[0].hypot(s.command[1]) < 0.1 && s.command[2].abs() < 0.1;
        let ball = s.ball.map_or([0.0; BALL_TERMS.len()], |b| {
            ball_terms(&b, c.tracking_sigma)
        });
        [
            (-lin_error / c.tracking_sigma).exp(),
            (-yaw_error / c.tracking_sigma).exp(),
            v[2] * v[2],
            w[0] * w[0] + w[1] * w[1],
            s.projected_gravity[0].powi(2) + s.projected_gravity[1].powi(2),
            square_sum(&s.torque_nm),
            square_sum(&s.joint_acceleration_rad_s2),
            square_sum(&s.action_change),
            if moving { air } else { 0.0 },
            (s.base_height_m - c.base_height_target_m).powi(2),
            s.joint_limit_excess_rad.iter().sum(),
            if still {
                s.joint_offset_rad.iter().map(|x| x.abs()).sum()
            } else {
                0.0
            },
            s.desired_stance.map_or(0.0, |want| {
                let agree = |(&w, &c): (&f64, &bool)| if c { w } else { 1.0 - w };
                want.iter().zip(&s.foot_contact).map(agree).sum::<f64>() / 4.0
            }),
            ball[0],
            ball[1],
            ball[2],
            ball[3],
            ball[4],
            ball[5],
            ball[6],
            if s.terminated { 1.0 } else { 0.0 },
        ]
    }

    /// Weighted, dt-scaled contributions of one step and their total.
    pub fn evaluate(&self, s: &StepTruth, dt_s: f64, out: &mut [f64; TERMS.len()]) -> f64 {
        let values = self.values(s);
        for ((o, v), w) in out.iter_mut().zip(values).zip(self.weights) {
            *o = w * v * dt_s;
        }
        // legged_gym clips the sum of the other terms, then adds the termination penalty.
        let last = TERMS.len() - 1;
        let rest: f64 = out[..last].iter().sum();
        let rest = if self.config.only_positive {
            rest.max(0.0)
        } else {
            rest
        };
        rest + out[last]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ball_terms_sit_where_the_table_names_them() {
        // `Terms::values` lists the ball terms in this order just before the termination.
        let at = TERMS.len() - 1 - BALL_TERMS.len();
        assert_eq!(&TERMS[at..TERMS.len() - 1], &BALL_TERMS);
        assert_eq!(TERMS[TERMS.len() - 1], "termination");
    }

    #[test]
    fn stance_is_wanted_in_the_first_half_of_the_cycle_only() {
        assert!(desired_stance(0.25, 0.5, 0.07) > 0.999);
        assert!(desired_stance(0.75, 0.5, 0.07) < 0.001);
        // Halfway through the switch on either side, and periodic.
        assert!((desired_stance(0.0, 0.5, 0.07) - 0.5).abs() < 1e-3);
        assert!((desired_stance(0.5, 0.5, 0.07) - 0.5).abs() < 1e-3);
        assert!((desired_stance(1.25, 0.5, 0.07) - desired_stance(0.25, 0.5, 0.07)).abs() < 1e-12);
        assert!((erf(1.0) - 0.842_700_79).abs() < 2e-7);
    }

    #[test]
    fn gait_contact_rewards_feet_that_follow_the_clock() {
        let mut config: RewardConfig = toml::from_str(
            "tracking_sigma = 0.25\nfeet_air_time_target_s = 0.5\nbase_height_target_m = 0.25\n\
             only_positive = false\n[weights]\ngait_contact = 1.0\n",
        )
        .unwrap();
        config.only_positive = false;
        let terms = Terms::new(&config);
        let index = TERMS.iter().position(|&t| t == "gait_contact").unwrap();
        let mut s = StepTruth {
            desired_stance: Some([1.0, 0.0, 0.0, 1.0]),
            foot_contact: [true, false, false, true],
            ..StepTruth::default()
        };
        assert_eq!(terms.values(&s)[index], 1.0);
        s.foot_contact = [true; 4];
        assert_eq!(terms.values(&s)[index], 0.5);
        s.desired_stance = None;
        assert_eq!(terms.values(&s)[index], 0.0);
    }
}
