//! Ball perception for dribble-rt (DESIGN §3, §8): from camera detections of the ball to the
//! `ball_pos` / `ball_vel` / `ball_seen` signals the skills observe, at the skill rate.
//!
//! # Pipeline
//!
//! 1. [`range`]: each [`dribble_hal::BallDetection`] becomes a 3-D ball position in the base
//!    frame with a covariance, through the equidistant fisheye model of
//!    [`dribble_hal::camera::CameraModel`] (the one projection the simulated cameras use too):
//!    the **apparent-diameter** model `d = R / sin(alpha/2)` along the pixel's ray, the
//!    **ground-plane** model (the ray meets the plane at ball-radius height in the
//!    gravity-aligned frame built from the IMU's roll and pitch and the base height), and their
//!    per-detection **fusion** (the diameter measurement conditioned on the ball-centre plane;
//!    both share the pixel, so two independent updates would count it twice).
//! 2. [`estimator::BallEstimator`]: integrates the robot's planar pose in an odometry frame
//!    from the IMU yaw and the body planar velocity, records attitude and base height per
//!    step, and moves each measurement into the odometry frame with the pose at its capture
//!    time.
//! 3. [`ball_filter::BallFilter`]: constant velocity with rolling decay in the odometry frame,
//!    exact discretisation, chi-square gating (3 dof), track restart after a timeout or a run
//!    of rejections, and exact out-of-sequence updates: a ring of the last 16 step snapshots and
//!    a buffer of the measurements in that window; a late measurement rolls the filter back to
//!    the snapshot before its capture time and re-runs everything after it.
//! 4. The output [`BallEstimate`]: the belief at the step time in the base frame — position,
//!    ground velocity in base axes, position covariance, `ball_seen`.
//!
//! Everything on the real-time path is fixed-size (nalgebra static matrices, `heapless`
//! queues) and allocation-free; `tests/allocation.rs` proves it with a counting allocator.
//!
//! # Frames
//!
//! Base frame: x forward, y left, z up at the base origin (`hal::camera`). Level frame: the
//! base frame rotated by roll and pitch so z is against gravity. Odometry frame: gravity-aligned,
//! origin on the ground under where the estimator started, heading = IMU yaw; a ball resting on
//! flat ground has z = its radius there.
//!
//! # Base height
//!
//! The ground-plane model and the odometry origin need the base height above the ground. The
//! caller supplies it per step in [`RobotMotion::base_height_m`] when it has one (leg
//! kinematics with foot contacts, or the simulator's truth); otherwise the configured
//! `nominal_base_height_m` is used: 0.32 m, the Go2 standing with the legged_gym default pose
//! (thigh 0.8 / 1.0 rad, calf −1.5 rad, 0.213 m links and a 0.022 m foot give hips 0.32–0.33 m
//! up). While trotting the base dips by a centimetre or two, which `base_height_sigma_m`
//! covers.
//!
//! # Noise defaults and why
//!
//! | parameter | default | reasoning |
//! |---|---|---|
//! | `pixel_sigma_px` | 2 px | box-centre jitter of a YOLO-class detector on a 15–80 px ball, motion blur at 1–2 m/s included |
//! | `diameter_sigma_rel` | 8 % | box size is noisier than its centre (partial occlusion by the legs, blur, fisheye stretch at the image edge) |
//! | `base_height_sigma_m` | 0.01 m | gait bounce and the nominal-height approximation |
//! | `attitude_sigma_rad` | 0.005 rad | IMU roll/pitch error plus camera-mount calibration |
//! | `max_range_m` | 6 m | beyond it the ground ray grazes the horizon and the ball is a few pixels wide |
//!
//! The covariances follow from these by sigma points through the models themselves, so they
//! grow with range as the geometry says: for the front camera, one detection's position
//! standard deviation is about 1 cm at 1 m, 5 cm at 2 m and 11 cm at 3 m for the fused model
//! (pixel and diameter noise only; the diameter model alone: 6, 14 and 22 cm; the ground model
//! alone: 1, 5 and 13 cm) — `tests/range_models.rs` checks these against Monte-Carlo spreads.
//! The ground model wins near the robot (its error grows like `d²·σ/h`), the diameter model
//! matters far away and whenever the ball leaves the ground.
//!
//! # Filter defaults and why
//!
//! | parameter | default | reasoning |
//! |---|---|---|
//! | `decay_rate_per_s` | 0.3 /s | a rolling ball on a hard floor or short turf loses a fraction of its speed per second; larger values (1 /s) cut drift through long occlusions but lag a freely rolling ball (velocity RMSE within 1.5 m rises from 0.10 to 0.15 m/s in the scenario below) |
//! | `horizontal_acceleration_psd_m2_s3` | 0.3 m²/s³ | trade-off measured on the scenario: 0.1 → 1.2 / 6.0 cm, 0.3 → 1.5 / 6.1 cm, 1.0 → 1.8 / 6.3 cm position RMSE (near / far) with settled velocity RMSE 0.11, 0.12, 0.17 m/s; kicks larger than the gate allows are caught by the restart rule |
//! | `vertical_acceleration_psd_m2_s3` | 0.01 m²/s³ | the ball mostly stays on the ground |
//! | `initial_velocity_sigma_m_s` | 1.5 m/s | a new track's velocity is unknown up to a brisk roll |
//! | `gate_probability` | 0.995 | chi-square 3 dof threshold 12.84: one good detection in 200 is lost, a 1 m outlier is rejected out to beyond 3 m |
//! | `lost_timeout_s` | 0.5 s | 15 frames of 30 Hz cameras; long enough for leg occlusions during a kick |
//! | `reacquire_after_rejections` | 5 | five consecutive outliers at a 10 % outlier rate happen once in 10⁵ detections; a kicked ball is picked up again within ~0.1 s |
//!
//! # Measured (synthetic, `cargo test -p dribble-estimators -- --nocapture`)
//!
//! Main scenario (`tests/scenario.rs`): robot standing, 30 balls rolling past at 0.5–1.5 m/s
//! from 3 m in to 0.3 m, 2 px / 8 % noise, 30 % dropouts, 40 ms latency, 30 Hz cameras.
//!
//! | tracker | pos < 1.5 m | pos 1.5–3 m | vel < 1.5 m | vel 1.5–3 m | vel all | vel settled |
//! |---|---|---|---|---|---|---|
//! | fused filter | 1.46 cm | 6.07 cm | 0.098 m/s | 0.453 m/s | 0.320 m/s | 0.123 m/s |
//! | diameter-only filter | 2.38 cm | 8.77 cm | 0.111 m/s | 0.518 m/s | 0.365 m/s | 0.142 m/s |
//! | ground-only filter | 1.40 cm | 5.91 cm | 0.098 m/s | 0.462 m/s | 0.325 m/s | 0.129 m/s |
//! | hold last value | 6.39 cm | 11.95 cm | 1.906 m/s | 8.065 m/s | 5.713 m/s | 4.325 m/s |
//!
//! "Settled" counts periods from 0.5 s after acquisition. The velocity of a ball first seen
//! 3 m away is not observable in its first half second (one detection's position is ±11 cm
//! there, and velocity needs several of them over time: the Cramér–Rao bound is about
//! `σ_p·√(12/(f·T³))`, 0.7 m/s after 0.2 s), so the 1.5–3 m velocity bin is dominated by that
//! start-up, for any estimator. In this synthetic world the ground plane is exact, so the
//! ground-only filter is as good as the fused one; the fused one is the robust choice when the
//! ball bounces or the ground is not flat.
//!
//! Other measured properties (same command):
//! - consistency (`tests/filter.rs`): Monte-Carlo NEES of the horizontal state over 40 tracks
//!   drawn from the filter's own model, 2 px / 8 % noise, 40 ms latency: mean 4.15 for 4 dof,
//!   93 % of periods inside the two-sided 95 % band;
//! - gating: 10 % of detections displaced by 1 m change the position RMSE by at most +0.4 cm
//!   (five seeds; scored from 0.2 s after acquisition — a track that happens to start on an
//!   outlier is moved by the candidate rule within 2–4 periods);
//! - turning in place at 1 rad/s for 5 s with the ball at rest 1.24 m away: exact (< 1 µm) with
//!   noise-free detections; with default noise the mean error (drift) is 0.3 cm, the worst while
//!   tracked 5.2 cm, and 19.8 cm after 2.7 s hidden behind the body (prediction integrating the
//!   residual velocity noise);
//! - late measurements (40 ms) applied at capture time: 3.6–7.7 cm RMSE against 6.4–8.0 cm when
//!   applied on arrival, on a ball rolling at 1.2 m/s;
//! - 10 s of perception with replays, gating and restarts: zero heap allocations.
//!
//! # Running a scenario against another detection source
//!
//! [`evaluation::run_scene`] runs any [`evaluation::BallTracker`]s (the estimator in any
//! configuration, [`evaluation::HoldLastValue`]) side by side on a [`evaluation::BallScene`],
//! the trait a detection source implements: advance to a time, return the detections that
//! arrived and the truth. The tests implement it with hal's projection and seeded noise; the
//! MuJoCo bench implements it with its simulated cameras.
//!
//! # Benchmark
//!
//! `cargo bench -p dribble-estimators` (a plain timing loop, medians printed). On the
//! development machine (x86-64, shared): one filter update 0.83 µs median; one perception cycle
//! (a detection from each camera, fused models, 40 ms latency replay, step) 3.5 µs median,
//! 4.8 µs p99.

pub mod ball_filter;
pub mod chi_square;
pub mod estimator;
pub mod evaluation;
pub mod frames;
pub mod range;

pub use ball_filter::{BallFilter, BallFilterConfig, FilterCounters, Track};
pub use estimator::{
    BallEstimate, BallEstimator, BallEstimatorConfig, ConfigError, EstimatorCounters, RobotMotion,
};
pub use range::{DetectionNoise, PositionMeasurement, RangeModels, RangeRejection};
