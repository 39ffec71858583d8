//! The dribbling task's pieces that locomotion lacks: how the skill sees the ball, and the
//! ball rewards (DribbleBot's `SoccerRewards`, Ji et al. 2023).
//!
//! **The ball observation follows DribbleBot's convention, not the bench's cameras and ball
//! filter.** Each policy step the skill receives the true ball position in the body frame with
//! probability 0.7 (`vision_receive_prob`) plus ±5 cm uniform noise per axis, and otherwise the
//! value it last received; z is zeroed by the manifest's scale, as DribbleBot does. This is the
//! convention DribbleBot's public policy was trained with, and it runs the policy in this
//! project's bench, where the runtime feeds it the ball filter's estimate: a filtered estimate
//! is smoother and 40 ms late, and the trained skill meets that only in the bench. Running the
//! cameras and the filter in every training world would close that gap at the cost of a camera
//! projection and a Kalman step per world and step; it is the next step if the bench shows the
//! gap matters.
//!
//! The command is the ball's velocity in the world frame (the high level's dims 0–1, the
//! paper's "target ball velocity, global frame"). The rewards:
//! - `dribbling_ball_vel`: exp(−‖v_cmd − v_ball‖² / (2σ)), σ the tracking width;
//! - `dribbling_ball_vel_norm`: exp(−2 (‖v_cmd‖ − ‖v_ball‖)²);
//! - `dribbling_ball_vel_angle`: 1 − (wrapped angle between v_cmd and v_ball)² / π²;
//! - `dribbling_robot_ball_pos`: exp(−4 ‖p_ball − p_shoulder‖²) with the front-right shoulder
//!   (the thigh joint's origin) as the kicking point, in the body frame;
//! - `dribbling_robot_ball_vel`: exp(−max(0, ‖v_cmd‖ − v_shoulder · d)²), d the horizontal unit
//!   vector from the shoulder to the ball (approach at the commanded speed);
//! - `dribbling_robot_ball_yaw`: exp(−2 [(1 − d̂ · ĉ) + (1 − d̂ · ĥ)]), d̂ from the base to the
//!   ball, ĉ the command's direction, ĥ the body's heading (ball ahead, command behind it);
//! - `dribbling_ball_vel_angle_moving` (not DribbleBot's): the angle term times
//!   min(1, ‖v_ball‖ / ‖v_cmd‖). DribbleBot's angle term pays 2/3 of its maximum on average for
//!   a ball at rest whose velocity jitters in any direction; this one pays for direction only
//!   as far as the ball moves (1 under a zero command, where direction means nothing).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Ball-related ground truth of one policy step (world frame unless named otherwise).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BallTruth {
    /// Commanded ball velocity, world frame, m/s.
    pub command_m_s: [f64; 2],
    /// Ball position, m.
    pub ball_position_m: [f64; 3],
    /// Ball velocity, m/s.
    pub ball_velocity_m_s: [f64; 3],
    /// Base position, m.
    pub base_position_m: [f64; 3],
    /// Base heading (yaw), rad.
    pub base_yaw_rad: f64,
    /// The kicking point (front-right shoulder) position, m.
    pub shoulder_position_m: [f64; 3],
    /// The kicking point's velocity, m/s.
    pub shoulder_velocity_m_s: [f64; 3],
}

/// The ball term names, in [`ball_terms`]' order.
pub const BALL_TERMS: [&str; 7] = [
    "dribbling_ball_vel",
    "dribbling_ball_vel_norm",
    "dribbling_ball_vel_angle",
    "dribbling_robot_ball_pos",
    "dribbling_robot_ball_vel",
    "dribbling_robot_ball_yaw",
    "dribbling_ball_vel_angle_moving",
];

fn unit(v: [f64; 2]) -> Option<[f64; 2]> {
    let n = v[0].hypot(v[1]);
    (n > 1e-6).then(|| [v[0] / n, v[1] / n])
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// `a` wrapped into [−π, π), rad.
pub(crate) fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The unweighted ball terms of one step; `sigma` is the tracking kernel width.
pub fn ball_terms(t: &BallTruth, sigma: f64) -> [f64; BALL_TERMS.len()] {
    let cmd = t.command_m_s;
    let ball_v = [t.ball_velocity_m_s[0], t.ball_velocity_m_s[1]];
    let cmd_speed = cmd[0].hypot(cmd[1]);
    let velocity_error = (cmd[0] - ball_v[0]).powi(2) + (cmd[1] - ball_v[1]).powi(2);
    let angle = wrap_pi(cmd[1].atan2(cmd[0]) - ball_v[1].atan2(ball_v[0]));
    let angle_term = 1.0 - angle * angle / (std::f64::consts::PI * std::f64::consts::PI);
    let ball_speed = ball_v[0].hypot(ball_v[1]);
    let moving = if cmd_speed > 1e-6 {
        (ball_speed / cmd_speed).min(1.0)
    } else {
        1.0
    };
    let to_ball = |from: [f64; 3]| {
        [
            t.ball_position_m[0] - from[0],
            t.ball_position_m[1] - from[1],
        ]
    };
    let shoulder_gap: f64 = (0..3)
        .map(|i| (t.ball_position_m[i] - t.shoulder_position_m[i]).powi(2))
        .sum();
    let approach = unit(to_ball(t.shoulder_position_m)).map_or(0.0, |d| {
        dot(d, [t.shoulder_velocity_m_s[0], t.shoulder_velocity_m_s[1]])
    });
    let heading = [t.base_yaw_rad.cos(), t.base_yaw_rad.sin()];
    let yaw = unit(to_ball(t.base_position_m)).map_or(0.0, |d| {
        let command_error = unit(cmd).map_or(0.0, |c| 1.0 - dot(d, c));
        (-2.0 * (command_error + 1.0 - dot(d, heading))).exp()
    });
    [
        (-velocity_error / (2.0 * sigma)).exp(),
        (-2.0 * (cmd_speed - ball_speed).powi(2)).exp(),
        angle_term,
        (-4.0 * shoulder_gap).exp(),
        (-(cmd_speed - approach).max(0.0).powi(2)).exp(),
        yaw,
        angle_term * moving,
    ]
}

/// DribbleBot's ball observation: a fresh, noisy reading with a receive probability, else the
/// last one held.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallView {
    receive_probability: f64,
    noise_m: f64,
    held_body_m: [f64; 3],
}

impl BallView {
    /// A view that receives with `receive_probability` and adds uniform ±`noise_m` per axis.
    pub fn new(receive_probability: f64, noise_m: f64) -> Self {
        Self {
            receive_probability: receive_probability.clamp(0.0, 1.0),
            noise_m: noise_m.max(0.0),
            held_body_m: [0.0; 3],
        }
    }

    /// A new episode: the first reading is always received (DribbleBot observes the ball at
    /// reset).
    pub fn reset(&mut self, rng: &mut ChaCha8Rng, truth_body_m: [f64; 3]) -> [f64; 3] {
        self.held_body_m = self.noisy(rng, truth_body_m);
        self.held_body_m
    }

    /// One policy step: what the skill sees of the ball at `truth_body_m` (body frame).
    pub fn observe(&mut self, rng: &mut ChaCha8Rng, truth_body_m: [f64; 3]) -> [f64; 3] {
        if rng.random_bool(self.receive_probability) {
            self.held_body_m = self.noisy(rng, truth_body_m);
        }
        self.held_body_m
    }

    fn noisy(&self, rng: &mut ChaCha8Rng, truth: [f64; 3]) -> [f64; 3] {
        if self.noise_m == 0.0 {
            return truth;
        }
        truth.map(|x| x + rng.random_range(-self.noise_m..self.noise_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn at_rest() -> BallTruth {
        BallTruth {
            command_m_s: [1.0, 0.0],
            ball_position_m: [0.5, 0.0, 0.09],
            ball_velocity_m_s: [1.0, 0.0, 0.0],
            base_position_m: [0.0, 0.0, 0.3],
            base_yaw_rad: 0.0,
            shoulder_position_m: [0.19, 0.0, 0.3],
            shoulder_velocity_m_s: [1.0, 0.0, 0.0],
        }
    }

    fn term(values: &[f64; BALL_TERMS.len()], name: &str) -> f64 {
        values[BALL_TERMS.iter().position(|&t| t == name).unwrap()]
    }

    #[test]
    fn a_ball_rolling_as_commanded_ahead_of_a_robot_facing_it_scores_the_maximum() {
        let v = ball_terms(&at_rest(), 0.25);
        for name in [
            "dribbling_ball_vel",
            "dribbling_ball_vel_norm",
            "dribbling_ball_vel_angle",
            "dribbling_robot_ball_vel",
            "dribbling_robot_ball_yaw",
        ] {
            assert!(
                (term(&v, name) - 1.0).abs() < 1e-12,
                "{name}: {}",
                term(&v, name)
            );
        }
        // 0.31² + 0.21² = 0.1402 m² from the shoulder: exp(−4 · 0.1402).
        let gap: f64 = 0.31f64.powi(2) + 0.21f64.powi(2);
        assert!((term(&v, "dribbling_robot_ball_pos") - (-4.0 * gap).exp()).abs() < 1e-12);
    }

    #[test]
    fn each_ball_term_falls_with_its_own_error() {
        let sigma = 0.25;
        // The ball rolls sideways at the commanded speed: norm still 1, angle π/2 off.
        let mut t = at_rest();
        t.ball_velocity_m_s = [0.0, 1.0, 0.0];
        let v = ball_terms(&t, sigma);
        assert!((term(&v, "dribbling_ball_vel") - (-2.0f64 / 0.5).exp()).abs() < 1e-12);
        assert!((term(&v, "dribbling_ball_vel_norm") - 1.0).abs() < 1e-12);
        assert!((term(&v, "dribbling_ball_vel_angle") - 0.75).abs() < 1e-12);
        // The ball behind the robot: the yaw term sees both errors at their worst (2 + 2).
        let mut t = at_rest();
        t.ball_position_m = [-0.5, 0.0, 0.09];
        let v = ball_terms(&t, sigma);
        assert!((term(&v, "dribbling_robot_ball_yaw") - (-8.0f64).exp()).abs() < 1e-12);
        // Standing still 1 m/s short of the commanded approach speed.
        let mut t = at_rest();
        t.shoulder_velocity_m_s = [0.0; 3];
        let v = ball_terms(&t, sigma);
        assert!((term(&v, "dribbling_robot_ball_vel") - (-1.0f64).exp()).abs() < 1e-12);
    }

    #[test]
    fn the_moving_angle_term_pays_for_direction_only_as_far_as_the_ball_moves() {
        let sigma = 0.25;
        // Rolling as commanded: the full term, as DribbleBot's.
        let v = ball_terms(&at_rest(), sigma);
        assert!((term(&v, "dribbling_ball_vel_angle_moving") - 1.0).abs() < 1e-12);
        // A ball creeping at a tenth of the command, in its direction: DribbleBot's term pays
        // all of it, this one a tenth.
        let mut t = at_rest();
        t.ball_velocity_m_s = [0.1, 0.0, 0.0];
        let v = ball_terms(&t, sigma);
        assert!((term(&v, "dribbling_ball_vel_angle") - 1.0).abs() < 1e-12);
        assert!((term(&v, "dribbling_ball_vel_angle_moving") - 0.1).abs() < 1e-12);
        // Half the speed, 90° off: 0.75 × 0.5. Faster than commanded: capped at the angle term.
        t.ball_velocity_m_s = [0.0, 0.5, 0.0];
        let v = ball_terms(&t, sigma);
        assert!((term(&v, "dribbling_ball_vel_angle_moving") - 0.375).abs() < 1e-12);
        t.ball_velocity_m_s = [0.0, 3.0, 0.0];
        let v = ball_terms(&t, sigma);
        assert!((term(&v, "dribbling_ball_vel_angle_moving") - 0.75).abs() < 1e-12);
        // A zero command: direction means nothing, the term is DribbleBot's.
        t.command_m_s = [0.0, 0.0];
        let v = ball_terms(&t, sigma);
        let dribblebot = term(&v, "dribbling_ball_vel_angle");
        assert!((term(&v, "dribbling_ball_vel_angle_moving") - dribblebot).abs() < 1e-12);
    }

    #[test]
    fn the_view_receives_seven_in_ten_and_holds_the_rest() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut view = BallView::new(0.7, 0.05);
        let first = view.reset(&mut rng, [1.0, 0.0, 0.0]);
        assert!((first[0] - 1.0).abs() <= 0.05 && first[1].abs() <= 0.05);
        let (mut fresh, n) = (0, 20_000);
        let mut last = first;
        for k in 0..n {
            let truth = [1.0 + k as f64, 0.0, 0.0];
            let seen = view.observe(&mut rng, truth);
            if seen != last {
                fresh += 1;
                assert!(
                    (seen[0] - truth[0]).abs() <= 0.05,
                    "{seen:?} against {truth:?}"
                );
            }
            last = seen;
        }
        let rate = fresh as f64 / n as f64;
        assert!((rate - 0.7).abs() < 0.015, "received {rate}");
    }
}
