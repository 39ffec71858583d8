//! The ball-perception scenario of the issue against the MuJoCo bench: the Go2 stands on flat
//! ground (PD to the default pose, kp 20, kd 0.5, written every 2 ms), seeded balls are rolled
//! past it at 0.5–1.5 m/s from 3 m in to 0.3 m with `SimRobot::set_ball`, and the simulator's two
//! head cameras see them with their default noise (2 px centre, 8 % diameter, 30 % dropouts,
//! 40 ms = two skill periods of latency). The fused filter, each range model alone and the
//! hold-last-value baseline run side by side on the same detections through
//! `dribble_estimators::evaluation::run_scene`, the runner the synthetic scenario
//! (`estimators/tests/scenario.rs`) uses; truth is the simulator's ball state in the base frame,
//! the robot's motion for the estimator is the simulator's base state (attitude quaternion,
//! angular velocity, planar velocity, base height).
//!
//! `cargo test -p dribble-tests --test perception_hil -- --nocapture` prints the table.
//!
//! Differences from the synthetic scenario, and why:
//! - the floor's rolling resistance is lowered to the synthetic scene's 0.04 m/s² deceleration
//!   (the sim's default stops a 0.5 m/s ball after 0.42 m);
//! - a pass also ends when the ball touches the robot's front legs (see [`PassScene`]);
//! - the kp-20 stand sags to a base height of about 0.24 m (the estimator is given the
//!   simulator's base height per step), so the cameras are 8 cm lower than with the nominal
//!   0.32 m and every range is noisier: per detection, 3.4 cm (front) and 6.3 cm (bottom) RMS
//!   from 0.8 to 1.5 m, against 2.3 and 4.7 cm with a kp-60 stand at 0.30 m;
//! - the bottom fisheye sees the ball out to 3 m, so both cameras deliver about half the
//!   detections each.
//!
//! Measured (24 passes, 85 s simulated, about 3 s of CPU per run in the test profile; the
//! outlier test makes two runs, in parallel). Each tracker is scored over the periods it reports
//! the ball (a new track is reported once its velocity is known to 0.3 m/s: see the estimators
//! crate docs, "Track confirmation"):
//!
//! | tracker | pos < 1.5 m | pos 1.5–3 m | vel < 1.5 m | vel 1.5–3 m | vel all | vel settled | seen % |
//! |---|---|---|---|---|---|---|---|
//! | fused filter | 2.42 cm | 4.67 cm | 0.118 m/s | 0.151 m/s | 0.132 m/s | 0.125 m/s | 81.8 |
//! | diameter-only filter | 2.85 cm | 5.49 cm | 0.127 m/s | 0.161 m/s | 0.141 m/s | 0.133 m/s | 80.4 |
//! | ground-only filter | 2.50 cm | 4.17 cm | 0.114 m/s | 0.177 m/s | 0.132 m/s | 0.111 m/s | 66.8 |
//! | hold last value | 6.88 cm | 15.35 cm | 3.222 m/s | 10.432 m/s | 7.628 m/s | 5.920 m/s | 98.4 |
//!
//! The fused filter reports a ball 0.56 s (mean) and 0.74 s (worst) after its first detection
//! at 3 m, withholding 676 of 4082 periods; once reported, it reports 98.1 % of the periods.
//! Before track confirmation the fused filter, reporting from the first detection, measured
//! 2.42 / 7.49 cm and 0.118 / 0.443 / 0.320 / 0.134 m/s: 1.14 m/s velocity RMSE in the first
//! 0.1 s after acquisition, 0.45 m/s at 0.3–0.4 s (the breakdown the test prints).
//!
//! With 10 % of the detections displaced by 1 m, the fused position RMSE from 0.2 s after the
//! first report goes from 2.42 / 4.24 cm to 2.57 / 4.31 cm (near / far).

use dribble_estimators::evaluation::{
    BallScene, BallTracker, HoldLastValue, SceneTruth, TrackingErrors, format_breakdown,
    format_ratios, format_table, missed_targets, run_scene,
};
use dribble_estimators::{
    BallEstimate, BallEstimator, BallEstimatorConfig, RangeModels, RobotMotion,
};
use dribble_hal::camera::ideal_detection;
use dribble_hal::types::{BallDetection, CameraId, ImuSample, LowCommand};
use dribble_hal::{DetectionSource, RobotIo};
use dribble_hal_sim::ball::BallParams;
use dribble_hal_sim::noise::{NoiseSource, Stream};
use dribble_hal_sim::{BallPlacement, SimConfig, SimRobot, rotate_inverse};
use std::collections::VecDeque;

/// One skill period, ns.
const PERIOD_NS: u64 = 20_000_000;
/// The IO period at which the stand command is written, ns.
const IO_PERIOD_NS: u64 = 2_000_000;
/// Stand PD gains.
const KP_NM_RAD: f64 = 20.0;
const KD_NM_S_RAD: f64 = 0.5;
/// Balls rolled past the robot per run.
const PASSES: usize = 24;
/// Horizontal range each ball starts at, m.
const START_RANGE_M: f64 = 3.0;
/// Closest approach of each ball's track to the base origin, m; the scene ends there (or
/// earlier, on touching the robot: see [`PassScene`]).
const CLOSEST_APPROACH_M: f64 = 0.3;
/// Rolling resistance of the floor: 0.6 · c_rr · g = 0.04 m/s², the synthetic scenario's
/// deceleration, so that a 0.5 m/s ball still reaches the robot (the sim's default 0.05 stops
/// it after 0.42 m).
const ROLLING_RESISTANCE: f64 = 0.0068;
/// Where parked balls wait, behind the robot, m: too small to detect (under 4 px) from there.
const PARKED_BEHIND_M: f64 = 30.0;
/// Time the robot stands before the first ball and between balls (so the previous ball's
/// in-flight detections are delivered and discarded), ns.
const SETTLE_NS: u64 = 1_000_000_000;
const BETWEEN_PASSES_NS: u64 = 100_000_000;
/// No pass lasts longer than this, ns (a 0.5 m/s ball needs about 6 s).
const MAX_PASS_NS: u64 = 9_000_000_000;
/// Seed of the simulator (camera noise) and of the ball launches.
const SIM_SEED: u64 = 11;
const PASS_SEED: u64 = 2024;
/// Seed of the outlier draws.
const OUTLIER_SEED: u64 = 77;

/// One ball's launch, in the robot's heading frame.
#[derive(Clone, Copy, Debug)]
struct Pass {
    /// Start point, m.
    start_m: [f64; 2],
    /// Unit direction of travel.
    direction: [f64; 2],
    /// Launch speed, m/s.
    speed_m_s: f64,
}

impl Pass {
    /// A ball starting 3 m away within ±0.6 rad of the heading, rolling straight past the robot
    /// on either side with its closest approach 0.3 m from the base origin: the synthetic
    /// scenario's geometry.
    fn draw(draws: &mut NoiseSource) -> Self {
        let start_bearing = draws.uniform_in(-0.6, 0.6);
        let side = if draws.bernoulli(0.5) { 1.0 } else { -1.0 };
        let speed_m_s = draws.uniform_in(0.5, 1.5);
        let length = (START_RANGE_M.powi(2) - CLOSEST_APPROACH_M.powi(2)).sqrt();
        let bearing = start_bearing + side * (length / CLOSEST_APPROACH_M).atan();
        let closest = [
            CLOSEST_APPROACH_M * bearing.cos(),
            CLOSEST_APPROACH_M * bearing.sin(),
        ];
        let start_m = [
            START_RANGE_M * start_bearing.cos(),
            START_RANGE_M * start_bearing.sin(),
        ];
        let direction = [
            (closest[0] - start_m[0]) / length,
            (closest[1] - start_m[1]) / length,
        ];
        Self {
            start_m,
            direction,
            speed_m_s,
        }
    }
}

/// The truth at one physics step, for displacing detections captured then.
#[derive(Clone, Copy, Debug)]
struct CaptureTruth {
    time_ns: u64,
    ball_base_m: [f64; 3],
    base_quaternion_wxyz: [f64; 4],
}

/// 10 % (or any rate) of the simulator's detections moved by a fixed horizontal distance in a
/// random direction, as a detector's false positives on something else would be. The moved
/// detection keeps the simulator's noise: its pixel offset and relative diameter error from
/// the clean image of the true ball.
struct Outliers {
    probability: f64,
    displacement_m: f64,
    draws: NoiseSource,
    /// Detections seen, displaced, and displaced ones that left the camera's view (dropped).
    seen: u64,
    displaced: u64,
    dropped: u64,
}

/// The standing robot with a ball and the recent truth at every physics step.
struct StandingBench {
    robot: SimRobot,
    command: LowCommand,
    recent: VecDeque<CaptureTruth>,
    outliers: Option<Outliers>,
    /// Delivered detections per camera (after outliers).
    per_camera: [u64; 2],
}

impl StandingBench {
    fn new(outliers: Option<Outliers>) -> Self {
        let config = SimConfig {
            seed: SIM_SEED,
            ball: BallParams {
                rolling_resistance: ROLLING_RESISTANCE,
                ..BallParams::default()
            },
            // The robot starts at the flat tile's centre, the origin.
            ball_placement: BallPlacement::At([-PARKED_BEHIND_M, 0.0]),
            ..SimConfig::default()
        };
        let robot = SimRobot::new(config).expect("the generated Go2 scene loads");
        let command = LowCommand::hold(robot.spec().default_position_rad, KP_NM_RAD, KD_NM_S_RAD);
        let mut bench = Self {
            robot,
            command,
            recent: VecDeque::new(),
            outliers,
            per_camera: [0; 2],
        };
        bench.stand_for(SETTLE_NS);
        bench
    }

    /// Hold the stand (a command every 2 ms) up to `t_ns`, one physics step at a time, and
    /// collect the detections delivered meanwhile.
    fn step_to(&mut self, t_ns: u64, arrived: &mut Vec<BallDetection>) {
        let dt_ns = self.robot.physics_dt_ns();
        while self.robot.now_ns() + dt_ns <= t_ns {
            if self.robot.now_ns().is_multiple_of(IO_PERIOD_NS) {
                self.robot
                    .write_command(&self.command)
                    .expect("the simulator accepts commands");
            }
            self.robot.step_to(self.robot.now_ns() + dt_ns);
            self.record_truth();
        }
        while let Some(detection) = self.robot.poll_detection() {
            if let Some(detection) = self.perturb(detection) {
                self.per_camera[detection.camera as usize] += 1;
                arrived.push(detection);
            }
        }
    }

    fn stand_for(&mut self, duration_ns: u64) {
        let mut discarded = Vec::new();
        self.step_to(self.robot.now_ns() + duration_ns, &mut discarded);
    }

    fn record_truth(&mut self) {
        let Some(ball) = self.robot.ball_state() else {
            return;
        };
        // 200 ms of physics steps: the cameras' 40 ms latency with room to spare.
        if self.recent.len() >= 200 {
            self.recent.pop_front();
        }
        self.recent.push_back(CaptureTruth {
            time_ns: self.robot.now_ns(),
            ball_base_m: self.robot.world_to_base(ball.position_m),
            base_quaternion_wxyz: self.robot.base_state().quaternion_wxyz,
        });
    }

    /// The detection as delivered, or displaced, or `None` if no displacement kept it in view.
    fn perturb(&mut self, detection: BallDetection) -> Option<BallDetection> {
        let Some(outliers) = self.outliers.as_mut() else {
            return Some(detection);
        };
        outliers.seen += 1;
        if !outliers.draws.bernoulli(outliers.probability) {
            return Some(detection);
        }
        outliers.displaced += 1;
        let truth = self
            .recent
            .iter()
            .find(|t| t.time_ns == detection.capture_stamp_ns)
            .copied()
            .expect("captures happen at recorded physics steps");
        let radius_m = self.robot.config().ball.radius_m;
        let camera = &self.robot.config().cameras[detection.camera as usize];
        let clean = ideal_detection(
            camera,
            detection.capture_stamp_ns,
            truth.ball_base_m,
            radius_m,
        )
        .expect("the simulator detected the ball, so its clean image exists");
        // A direction that keeps the displaced ball in this camera's view; few draws needed.
        for _ in 0..16 {
            let angle = outliers.draws.uniform_in(0.0, std::f64::consts::TAU);
            let shift_world = [
                outliers.displacement_m * angle.cos(),
                outliers.displacement_m * angle.sin(),
                0.0,
            ];
            let shift_base = rotate_inverse(truth.base_quaternion_wxyz, shift_world);
            let moved: [f64; 3] = core::array::from_fn(|k| truth.ball_base_m[k] + shift_base[k]);
            if let Some(image) =
                ideal_detection(camera, detection.capture_stamp_ns, moved, radius_m)
            {
                return Some(BallDetection {
                    center_px: core::array::from_fn(|k| {
                        image.center_px[k] + detection.center_px[k] - clean.center_px[k]
                    }),
                    diameter_px: image.diameter_px * detection.diameter_px / clean.diameter_px,
                    ..detection
                });
            }
        }
        outliers.dropped += 1;
        None
    }

    /// Launch `pass` relative to the robot's current base pose.
    fn launch(&mut self, pass: &Pass) {
        let base = self.robot.base_state();
        let yaw = ImuSample {
            quaternion_wxyz: base.quaternion_wxyz,
            ..ImuSample::LEVEL
        }
        .roll_pitch_yaw()[2];
        let (s, c) = yaw.sin_cos();
        let to_world = |v: [f64; 2]| [c * v[0] - s * v[1], s * v[0] + c * v[1]];
        let start = to_world(pass.start_m);
        let direction = to_world(pass.direction);
        let [x, y] = [base.position_m[0] + start[0], base.position_m[1] + start[1]];
        let z = self.robot.terrain().height_at(x, y) + self.robot.config().ball.radius_m;
        self.robot.set_ball(
            [x, y, z],
            [
                pass.speed_m_s * direction[0],
                pass.speed_m_s * direction[1],
                0.0,
            ],
        );
    }

    /// Put the ball far behind the robot, at rest, and let in-flight detections drain.
    fn park_ball(&mut self) {
        let base = self.robot.base_state().position_m;
        let (x, y) = (base[0] - PARKED_BEHIND_M, base[1]);
        let z = self.robot.terrain().height_at(x, y) + self.robot.config().ball.radius_m;
        self.robot.set_ball([x, y, z], [0.0; 3]);
        self.stand_for(BETWEEN_PASSES_NS);
    }

    /// The robot's motion as the runtime would see it and the ball's truth in the base frame.
    fn truth(&self) -> SceneTruth {
        let base = self.robot.base_state();
        let ball = self
            .robot
            .ball_state()
            .expect("the generated scene has a ball");
        let imu = ImuSample {
            quaternion_wxyz: base.quaternion_wxyz,
            gyro_rad_s: base.angular_velocity_rad_s,
            accel_m_s2: rotate_inverse(base.quaternion_wxyz, [0.0, 0.0, 9.81]),
        };
        let yaw = imu.roll_pitch_yaw()[2];
        let (s, c) = yaw.sin_cos();
        let [vx, vy, _] = base.linear_velocity_m_s;
        let body_velocity_m_s = [c * vx + s * vy, -s * vx + c * vy];
        SceneTruth {
            motion: RobotMotion::from_imu(imu, body_velocity_m_s, Some(self.robot.base_height_m())),
            ball_position_base_m: self.robot.world_to_base(ball.position_m),
            ball_velocity_base_m_s: rotate_inverse(base.quaternion_wxyz, ball.linear_velocity_m_s),
        }
    }
}

/// One ball rolling past: ends at its closest approach (the horizontal range stops shrinking)
/// or at the last period before it first touches the robot. Tracks that pass the front corners
/// run into the front legs before their closest approach (15 of the 24 passes with this kp-20
/// stand, whose base sags to about 0.24 m, at 0.33–0.42 m range; 12 of 24 at 0.32–0.36 m with a
/// kp-60 stand at 0.30 m). A touch is a kick, not the rolling-past scenario (the synthetic
/// scene has no robot body to hit).
struct PassScene<'a> {
    bench: &'a mut StandingBench,
    end_ns: u64,
    closest_range_m: f64,
    previous: Option<(u64, [f64; 3])>,
    /// Set when the scene ended on a touch: the ball's range then, m.
    touched_at_range_m: Option<f64>,
    /// The ball's base-frame position at every period so far, m.
    positions_m: Vec<[f64; 3]>,
}

/// A rolling ball decelerates by under 0.1 m/s² (rolling resistance and drag); a change of
/// velocity faster than this between two periods is a contact with the robot, m/s².
const CONTACT_ACCELERATION_M_S2: f64 = 2.0;

impl BallScene for PassScene<'_> {
    fn advance(&mut self, now_ns: u64, arrived: &mut Vec<BallDetection>) -> Option<SceneTruth> {
        if now_ns > self.end_ns {
            return None;
        }
        self.bench.step_to(now_ns, arrived);
        let truth = self.bench.truth();
        let [x, y, _] = truth.ball_position_base_m;
        let range_m = x.hypot(y);
        if range_m > self.closest_range_m {
            return None;
        }
        let velocity = truth.ball_velocity_base_m_s;
        if let Some((then_ns, before)) = self.previous {
            let dt_s = (now_ns - then_ns) as f64 * 1e-9;
            let change: f64 = (0..3).map(|k| (velocity[k] - before[k]).powi(2)).sum();
            if change.sqrt() > CONTACT_ACCELERATION_M_S2 * dt_s {
                self.touched_at_range_m = Some(range_m);
                return None;
            }
        }
        self.previous = Some((now_ns, velocity));
        self.closest_range_m = range_m;
        self.positions_m.push(truth.ball_position_base_m);
        Some(truth)
    }
}

/// The four trackers of the scenario, fresh for one pass.
struct Trackers {
    fused: BallEstimator,
    diameter: BallEstimator,
    ground: BallEstimator,
    hold: HoldLastValue,
}

const TRACKER_NAMES: [&str; 4] = [
    "fused filter",
    "diameter-only filter",
    "ground-only filter",
    "hold last value",
];

impl Trackers {
    fn new() -> Self {
        let config = |range_models| BallEstimatorConfig {
            range_models,
            ..BallEstimatorConfig::default()
        };
        Self {
            fused: BallEstimator::new(config(RangeModels::Both)).expect("default config"),
            diameter: BallEstimator::new(config(RangeModels::DiameterOnly))
                .expect("default config"),
            ground: BallEstimator::new(config(RangeModels::GroundPlaneOnly))
                .expect("default config"),
            hold: HoldLastValue::new(BallEstimatorConfig::default()),
        }
    }

    fn all(&mut self) -> [&mut dyn BallTracker; 4] {
        [
            &mut self.fused,
            &mut self.diameter,
            &mut self.ground,
            &mut self.hold,
        ]
    }
}

/// Periods after a tracker first reports the ball from which the outlier comparison scores it:
/// 0.2 s, as the estimator's own gating test does. A track that happens to start on an outlier
/// is dropped by the candidate rule within a few periods; that is track initiation, not gating,
/// and is counted separately.
const SETTLE_PERIODS: usize = 10;

/// An error this large on a freshly started track means it started on an outlier, m.
const INITIATION_ERROR_M: f64 = 0.5;

/// The fused filter with its first [`SETTLE_PERIODS`] periods of each track hidden from the
/// scoring (reported unseen), and kept for counting initiation errors.
struct SettledFused {
    inner: BallEstimator,
    period: usize,
    first_seen: Option<usize>,
    hidden: Vec<(usize, BallEstimate)>,
}

impl BallTracker for SettledFused {
    fn push_detection(&mut self, detection: &BallDetection) {
        self.inner.push_detection(detection);
    }

    fn step(&mut self, now_ns: u64, motion: &RobotMotion) -> BallEstimate {
        let estimate = self.inner.step(now_ns, motion);
        let period = self.period;
        self.period += 1;
        if estimate.ball_seen && self.first_seen.is_none() {
            self.first_seen = Some(period);
        }
        match self.first_seen {
            Some(first) if period < first + SETTLE_PERIODS => {
                self.hidden.push((period, estimate));
                BallEstimate {
                    ball_seen: false,
                    ..estimate
                }
            }
            _ => estimate,
        }
    }
}

/// Which trackers a run scores.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scoring {
    /// The four trackers of the scenario, from acquisition.
    AllTrackers,
    /// The fused filter alone, from [`SETTLE_PERIODS`] after acquisition.
    SettledFused,
}

/// What one run of the scenario measured.
struct Run {
    /// Errors summed over passes, one per scored tracker.
    errors: Vec<TrackingErrors>,
    /// The ball's range when a pass ended on a touch of the robot, m, one per such pass.
    touch_ranges_m: Vec<f64>,
    /// With [`Scoring::SettledFused`]: hidden periods (before settling) with the ball reported
    /// more than [`INITIATION_ERROR_M`] from the truth.
    initiation_errors: usize,
    bench: StandingBench,
}

/// Roll every pass past the standing robot, with fresh trackers per pass.
fn run_passes(outliers: Option<Outliers>, scoring: Scoring) -> Run {
    let mut bench = StandingBench::new(outliers);
    let mut draws = NoiseSource::new(PASS_SEED, Stream::Placement);
    let count = match scoring {
        Scoring::AllTrackers => TRACKER_NAMES.len(),
        Scoring::SettledFused => 1,
    };
    let mut errors = vec![TrackingErrors::default(); count];
    let mut touch_ranges_m = Vec::new();
    let mut initiation_errors = 0;
    for _ in 0..PASSES {
        let pass = Pass::draw(&mut draws);
        bench.launch(&pass);
        let start_ns = bench.robot.now_ns();
        let mut scene = PassScene {
            bench: &mut bench,
            end_ns: start_ns + MAX_PASS_NS,
            closest_range_m: f64::INFINITY,
            previous: None,
            touched_at_range_m: None,
            positions_m: Vec::new(),
        };
        let pass_errors = match scoring {
            Scoring::AllTrackers => {
                let mut trackers = Trackers::new();
                run_scene(&mut scene, &mut trackers.all(), start_ns, PERIOD_NS)
            }
            Scoring::SettledFused => {
                let mut fused = SettledFused {
                    inner: Trackers::new().fused,
                    period: 0,
                    first_seen: None,
                    hidden: Vec::new(),
                };
                let errors = run_scene(&mut scene, &mut [&mut fused], start_ns, PERIOD_NS);
                initiation_errors += fused
                    .hidden
                    .iter()
                    .filter(|(period, estimate)| {
                        let truth = scene.positions_m[*period];
                        let error_m: f64 = (0..3)
                            .map(|k| (estimate.position_base_m[k] - truth[k]).powi(2))
                            .sum::<f64>()
                            .sqrt();
                        estimate.ball_seen && error_m > INITIATION_ERROR_M
                    })
                    .count();
                errors
            }
        };
        for (total, e) in errors.iter_mut().zip(&pass_errors) {
            total.merge(e);
        }
        touch_ranges_m.extend(scene.touched_at_range_m);
        bench.park_ball();
    }
    Run {
        errors,
        touch_ranges_m,
        initiation_errors,
        bench,
    }
}

fn range_summary(ranges_m: &[f64]) -> String {
    let lo = ranges_m.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = ranges_m.iter().copied().fold(0.0, f64::max);
    format!(
        "{} of {PASSES} passes ended on touching the robot at {lo:.2}-{hi:.2} m",
        ranges_m.len()
    )
}

#[test]
fn main_scenario_in_the_simulator_meets_the_targets() {
    let run = run_passes(None, Scoring::AllTrackers);
    let rows: Vec<(&str, TrackingErrors)> = TRACKER_NAMES
        .iter()
        .copied()
        .zip(run.errors.iter().copied())
        .collect();
    let stats = run.bench.robot.stats();
    println!(
        "{PASSES} passes, {:.1} s simulated; {}; detections delivered: front {}, bottom {} \
         ({} of {} visible frames kept)\n{}\n{}\n{}",
        stats.physics_steps as f64 * run.bench.robot.physics_dt_ns() as f64 * 1e-9,
        range_summary(&run.touch_ranges_m),
        run.bench.per_camera[CameraId::Front as usize],
        run.bench.per_camera[CameraId::Bottom as usize],
        stats.cameras.detections,
        stats.cameras.frames_visible,
        format_table(&rows),
        format_ratios(&rows),
        format_breakdown(TRACKER_NAMES[0], &run.errors[0])
    );
    // Both cameras contribute a real share of the detections.
    for count in run.bench.per_camera {
        assert!(count > 1000, "{:?}", run.bench.per_camera);
    }
    let missed = missed_targets(&run.errors[0], &run.errors[3]);
    assert!(
        missed.is_empty(),
        "fused tracker misses targets: {missed:#?}"
    );
}

#[test]
fn one_metre_outliers_barely_move_the_fused_position_error() {
    // The two runs are independent simulations: run them side by side.
    let (clean, dirty) = std::thread::scope(|scope| {
        let clean = scope.spawn(|| run_passes(None, Scoring::SettledFused));
        let dirty = run_passes(
            Some(Outliers {
                probability: 0.1,
                displacement_m: 1.0,
                draws: NoiseSource::new(OUTLIER_SEED, Stream::Faults),
                seen: 0,
                displaced: 0,
                dropped: 0,
            }),
            Scoring::SettledFused,
        );
        (clean.join().expect("the clean run completes"), dirty)
    });
    let outliers = dirty.bench.outliers.as_ref().expect("configured");
    let (c, d) = (&clean.errors[0], &dirty.errors[0]);
    println!(
        "{} of {} detections displaced by 1 m ({} out of view, dropped); fused position RMSE \
         clean {:.2} / {:.2} cm, with outliers {:.2} / {:.2} cm (< 1.5 m / 1.5-3 m, from \
         0.2 s after acquisition); periods on an outlier-started track: {} clean, {} with \
         outliers; {}",
        outliers.displaced,
        outliers.seen,
        outliers.dropped,
        100.0 * c.position_near.rmse(),
        100.0 * c.position_far.rmse(),
        100.0 * d.position_near.rmse(),
        100.0 * d.position_far.rmse(),
        clean.initiation_errors,
        dirty.initiation_errors,
        range_summary(&dirty.touch_ranges_m)
    );
    let rate = outliers.displaced as f64 / outliers.seen as f64;
    assert!((0.08..0.12).contains(&rate), "outlier rate {rate}");
    // The simulator is deterministic and the wrapper only edits delivered detections: both
    // runs roll the same balls past the same robot with the same camera noise.
    assert_eq!(clean.touch_ranges_m, dirty.touch_ranges_m);
    // A track started on an outlier is replaced by the candidate rule within a few periods
    // (about one pass in ten starts on one): on average under one period per pass.
    assert!(
        dirty.initiation_errors <= clean.initiation_errors + PASSES,
        "{} periods on outlier-started tracks",
        dirty.initiation_errors
    );
    assert!(
        d.position_near.rmse() <= c.position_near.rmse() + 0.01,
        "near: clean {}, outliers {}",
        c.position_near.rmse(),
        d.position_near.rmse()
    );
    assert!(
        d.position_far.rmse() <= c.position_far.rmse() + 0.01,
        "far: clean {}, outliers {}",
        c.position_far.rmse(),
        d.position_far.rmse()
    );
}
