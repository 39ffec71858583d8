//! Fixed controllers on the simulated robot: the first check that the physics, the PD path and
//! the sensors behave, before any policy runs.

use dribble_hal::{DetectionSource, HalError, LowCommand, RobotIo};
use dribble_hal_sim::{SimConfig, SimRobot};
use serde::Serialize;
use std::time::Instant;

/// The IO period the runtime runs at, ns (500 Hz).
pub const IO_PERIOD_NS: u64 = 2_000_000;

/// A built-in controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum BuiltinController {
    /// Zero torque (kp = kd = 0).
    Passive,
    /// PD to the default pose.
    Stand {
        /// Position gain, N·m/rad.
        kp_nm_rad: f64,
        /// Velocity gain, N·m·s/rad.
        kd_nm_s_rad: f64,
    },
}

/// What a run of a built-in controller measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchSummary {
    /// Robot name.
    pub robot: String,
    /// Terrain name.
    pub terrain: String,
    /// Controller used.
    pub controller: BuiltinController,
    /// Seed.
    pub seed: u64,
    /// Lowest base height above the terrain after the first 0.5 s, m.
    pub min_base_height_m: f64,
    /// Highest base height above the terrain after the first 0.5 s, m.
    pub max_base_height_m: f64,
    /// Base height at the end, m.
    pub final_base_height_m: f64,
    /// Largest |roll| after the first 0.5 s, rad.
    pub max_abs_roll_rad: f64,
    /// Largest |pitch| after the first 0.5 s, rad.
    pub max_abs_pitch_rad: f64,
    /// Final ball position (world), m.
    pub final_ball_position_m: Option<[f64; 3]>,
    /// Detections delivered.
    pub detections: u64,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
}

/// Transients of the drop onto the ground are excluded from the extremes.
const SETTLE_NS: u64 = 500_000_000;

/// Run `controller` for `duration_s` on a simulator built from `config`.
pub fn run_builtin(
    config: SimConfig,
    controller: BuiltinController,
    duration_s: f64,
) -> Result<BenchSummary, HalError> {
    let seed = config.seed;
    let mut robot = SimRobot::new(config)?;
    let command = match controller {
        BuiltinController::Passive => LowCommand::PASSIVE,
        BuiltinController::Stand {
            kp_nm_rad,
            kd_nm_s_rad,
        } => LowCommand::hold(robot.spec().default_position_rad, kp_nm_rad, kd_nm_s_rad),
    };
    let end_ns = (duration_s * 1e9).round() as u64;
    let started = Instant::now();
    let (mut min_h, mut max_h, mut max_roll, mut max_pitch) = (f64::MAX, f64::MIN, 0.0f64, 0.0f64);
    let mut detections = 0u64;
    let mut t_ns = 0;
    while t_ns < end_ns {
        let _state = robot.read_state()?;
        while robot.poll_detection().is_some() {
            detections += 1;
        }
        robot.write_command(&command)?;
        t_ns += IO_PERIOD_NS;
        robot.step_to(t_ns);
        if t_ns >= SETTLE_NS.min(end_ns) {
            let h = robot.base_height_m();
            min_h = min_h.min(h);
            max_h = max_h.max(h);
            let [roll, pitch, _] = dribble_hal::ImuSample {
                quaternion_wxyz: robot.base_state().quaternion_wxyz,
                ..dribble_hal::ImuSample::LEVEL
            }
            .roll_pitch_yaw();
            max_roll = max_roll.max(roll.abs());
            max_pitch = max_pitch.max(pitch.abs());
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    let simulated_s = t_ns as f64 * 1e-9;
    Ok(BenchSummary {
        robot: robot.spec().kind.name().to_string(),
        terrain: robot.terrain().kind.name().to_string(),
        controller,
        seed,
        min_base_height_m: min_h,
        max_base_height_m: max_h,
        final_base_height_m: robot.base_height_m(),
        max_abs_roll_rad: max_roll,
        max_abs_pitch_rad: max_pitch,
        final_ball_position_m: robot.ball_state().map(|b| b.position_m),
        detections,
        simulated_s,
        wall_s,
        real_time_factor: simulated_s / wall_s.max(1e-9),
    })
}
