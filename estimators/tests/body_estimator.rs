//! The body state estimator against the simulator's ground truth on the MuJoCo Go2 (with the
//! simulator's sensor noise), fed exactly what a hardware backend gives it: the HAL state at
//! 500 Hz and foot contacts. Three scripted motions: standing, standing while pushed (lateral
//! and forward shoves), and an open-loop trot that steps and drifts (the trained Go2 skill
//! walking is measured through the daemon in `cli/tests/go2_walking.rs`). RMSE of the base velocity (world frame, 3-D) and of the base height are
//! printed and checked against 0.1 m/s and 2 cm.

use dribble_estimators::{BodyEstimator, BodyEstimatorConfig};
use dribble_hal::robot::GO2;
use dribble_hal::{LowCommand, RobotIo};
use dribble_hal_sim::faults::Push;
use dribble_hal_sim::{BallPlacement, SimConfig, SimRobot};

const DT_NS: u64 = 2_000_000;

struct Errors {
    velocity_sq: f64,
    height_sq: f64,
    speed_sum: f64,
    n: f64,
}

impl Errors {
    fn rmse(&self) -> (f64, f64, f64) {
        (
            (self.velocity_sq / self.n).sqrt(),
            (self.height_sq / self.n).sqrt(),
            self.speed_sum / self.n,
        )
    }
}

/// Run `duration_s` with `target(t_s)` joint targets; errors accumulated after `from_s`.
fn run(
    pushes: Vec<Push>,
    duration_s: f64,
    from_s: f64,
    target: impl Fn(f64) -> [f64; 12],
) -> Errors {
    let mut config = SimConfig {
        ball_placement: BallPlacement::At([8.0, 8.0]),
        ..SimConfig::default()
    };
    config.faults.pushes = pushes;
    let mut robot = SimRobot::new(config).unwrap();
    let mut est = BodyEstimator::new(&GO2, BodyEstimatorConfig::default());
    let start = robot.read_state().unwrap().joint_position_rad;
    let mut e = Errors {
        velocity_sq: 0.0,
        height_sq: 0.0,
        speed_sum: 0.0,
        n: 0.0,
    };
    let steps = (duration_s * 1e9 / DT_NS as f64) as u64;
    for k in 0..steps {
        let t_s = (k * DT_NS) as f64 * 1e-9;
        let ramp = (t_s / 1.0).min(1.0);
        let goal = target(t_s);
        let q = core::array::from_fn(|j| start[j] + ramp * (goal[j] - start[j]));
        robot
            .write_command(&LowCommand::hold(q, 40.0, 1.0))
            .unwrap();
        robot.step_to((k + 1) * DT_NS);
        let state = robot.read_state().unwrap();
        let contacts = state.foot_contact.unwrap_or([true; 4]);
        let estimate = est.update(&state, contacts);
        if t_s >= from_s {
            let truth = robot.base_state().linear_velocity_m_s;
            let dv: f64 = (0..3)
                .map(|i| (estimate.velocity_world_m_s[i] - truth[i]).powi(2))
                .sum();
            e.velocity_sq += dv;
            e.height_sq += (estimate.base_height_m - robot.base_height_m()).powi(2);
            e.speed_sum += truth[0].hypot(truth[1]);
            e.n += 1.0;
        }
    }
    e
}

fn report(name: &str, e: &Errors) -> (f64, f64) {
    let (v, h, speed) = e.rmse();
    eprintln!(
        "body estimator, {name}: velocity RMSE {v:.3} m/s, height RMSE {:.1} mm (mean planar speed {speed:.2} m/s)",
        h * 1e3
    );
    (v, h)
}

#[test]
fn standing_still() {
    let e = run(Vec::new(), 4.0, 1.5, |_| GO2.default_position_rad);
    let (v, h) = report("standing", &e);
    assert!(v < 0.05, "{v}");
    assert!(h < 0.02, "{h}");
}

#[test]
fn standing_and_pushed() {
    let pushes = vec![
        Push {
            at_s: 2.0,
            duration_s: 0.2,
            force_n: [0.0, 60.0, 0.0],
        },
        Push {
            at_s: 3.0,
            duration_s: 0.2,
            force_n: [80.0, 0.0, 0.0],
        },
    ];
    let e = run(pushes, 4.5, 1.5, |_| GO2.default_position_rad);
    let (v, h) = report("pushed", &e);
    assert!(v < 0.1, "{v}");
    assert!(h < 0.02, "{h}");
}

/// Diagonal pairs (FR+RL, then FL+RR) lift their feet in turn at 2 Hz and sweep them forward
/// in swing and back in stance.
fn trot(t_s: f64) -> [f64; 12] {
    let mut q = GO2.default_position_rad;
    if t_s < 1.5 {
        return q;
    }
    let phase = 2.0 * std::f64::consts::PI * 2.0 * (t_s - 1.5);
    for leg in 0..4 {
        let pair_phase = if leg == 0 || leg == 3 {
            phase
        } else {
            phase + std::f64::consts::PI
        };
        let lift = pair_phase.sin().max(0.0);
        let sweep = pair_phase.cos();
        q[3 * leg + 1] += 0.12 * sweep - 0.2 * lift;
        q[3 * leg + 2] += 0.4 * lift;
    }
    q
}

#[test]
fn stepping_under_a_scripted_trot() {
    let e = run(Vec::new(), 6.0, 2.0, trot);
    let (v, h) = report("scripted trot", &e);
    assert!(v < 0.1, "{v}");
    assert!(h < 0.02, "{h}");
}
