//! Ball perception for dribble-rt (ARCHITECTURE.md §7): from camera detections of the ball to the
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
//!    the snapshot before its capture time and re-runs everything after it. A new track is
//!    **tentative** until the filter's own covariance says its horizontal velocity is known to
//!    `confirm_velocity_sigma_m_s` (0.3 m/s) along its worst direction; then it is
//!    **confirmed** until it is lost or restarted (see "Track confirmation" below).
//! 4. The output [`BallEstimate`]: the belief at the step time in the base frame — position,
//!    ground velocity in base axes, position covariance, `ball_seen` (a confirmed track with an
//!    accepted detection within `lost_timeout_s`). Position and velocity are filled in while
//!    the track is tentative too, with `ball_seen` false.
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
//! | `confirm_velocity_sigma_m_s` | 0.3 m/s | a third of a typical 1 m/s roll: direction known to about ±17°. Measured on the scenario below: 0.5 → 0.143 m/s velocity RMSE over all reported periods and 0.27 s mean time to the first report, 0.4 → 0.136 / 0.33 s, 0.3 → 0.126 / 0.46 s, 0.25 → 0.115 / 0.77 s, 0.2 → 0.095 / 1.56 s (tracks confirmed only inside 1.5 m: with the process noise the velocity variance of a track 1.5–3 m away stays above 0.2²) |
//!
//! # Track confirmation, and where the velocity error came from
//!
//! Measured with the per-range and per-time-since-acquisition breakdown
//! ([`evaluation::format_breakdown`], printed by both scenario tests) before confirmation
//! existed, in the MuJoCo scenario (`tests/tests/perception_hil.rs`): velocity RMSE 1.14, 0.96,
//! 0.64, 0.45, 0.27 m/s in the first five 0.1 s after acquisition, 0.15–0.20 m/s from 0.5 to
//! 1 s, 0.126 m/s after; by range 0.08–0.19 m/s out to 2.5 m and 0.77 m/s from 2.5 to 3 m; the
//! mean radial velocity error there +0.48 m/s, i.e. the ball's approach speed missed. The cause
//! is observability, not the models:
//! - the range models are unbiased enough: Monte-Carlo with the default noise gives a radial
//!   bias of the fused model of +0.7 cm (front) / +1.0 cm (bottom) at 3 m with the nominal
//!   0.32 m base height, +0.9 / +0.9 cm at the bench's 0.24 m (the diameter model alone +1.9
//!   cm, from `E[1/(1+ε)] ≈ 1 + σ²`; the bottom camera's ground model alone +13 cm, with 11 %
//!   of its rays above the horizon): a bias growing like r² that small gives under 0.01 m/s
//!   of false radial velocity. The filter's own mean radial position error is within ±2.5 cm
//!   at every range;
//! - the measurement covariances match the spread of the pixel and diameter noise (NEES 2.4 of
//!   3 for the fused model, 3.0 for the diameter model; the remainder is the 1 cm / 0.005 rad
//!   geometry noise the models carry for the real robot and the bench does not have), so the
//!   filter does not over- or under-weight the far detections by much;
//! - one fused detection at 3 m is ±13 cm along the ray (±16 cm from the bench's lower front
//!   camera, ±21 cm from its bottom camera), the ray is within 6° of the direction of travel,
//!   and about 42 detections arrive per second: the radial velocity's information after `t`
//!   seconds is about `n·t³/(12 σ²)`, so with the zero-mean 1.5 m/s prior the Bayes error of
//!   *any* estimator is 1.0, 0.74, 0.48, 0.33 m/s at 0.1–0.4 s — what the filter achieved.
//!   Initiating from the first two or three fixes instead of the prior is worse (two fixes
//!   33 ms apart at ±13 cm give ±5 m/s), and a tighter prior (0.75 m/s) changed the
//!   all-period velocity RMSE by under 0.01 m/s.
//!
//! So the filter does not claim a velocity it cannot know: a track is reported (`ball_seen`)
//! once its own velocity covariance is below `confirm_velocity_sigma_m_s`. That is the
//! standard tentative/confirmed track logic with a covariance-based confirmation test, which
//! adapts to range: 0.2 s for a ball reacquired at 1.5 m (10 periods, `tests/filter.rs`), about
//! 0.5 s for one first seen at 3 m. It also keeps tracks started on an outlier from being
//! reported (none in either scenario, against up to 11 periods before). While tentative, the
//! estimate's position and velocity are still filled in (the runtime copies them into the
//! signals regardless of `ball_seen`).
//!
//! What remains after confirmation is a lag: the mean radial velocity error is +0.03 to +0.09
//! m/s from 0.5 to 2.5 m (the estimate under-reads the approach speed), because the filter's
//! exponential decay (0.3 /s, 0.3 m/s² at 1 m/s) decelerates faster than these test balls do
//! (0.04 m/s²). It is left as is: the simulator's default floor (rolling resistance 0.05)
//! slows a ball by 0.29 m/s², what 0.3 /s gives at 1 m/s, and only the scenarios lower it so
//! that slow balls reach the robot; a real ball on turf slows more; and a smaller decay lets
//! the velocity noise integrate into drift through occlusions (see `decay_rate_per_s`).
//!
//! # Measured (synthetic, `cargo test -p dribble-estimators -- --nocapture`)
//!
//! Main scenario (`tests/scenario.rs`): robot standing, 30 balls rolling past at 0.5–1.5 m/s
//! from 3 m in to 0.3 m, 2 px / 8 % noise, 30 % dropouts, 40 ms latency, 30 Hz cameras. Each
//! tracker is scored over the periods it reports the ball ("seen %" of the periods with the
//! ball within 3 m).
//!
//! | tracker | pos < 1.5 m | pos 1.5–3 m | vel < 1.5 m | vel 1.5–3 m | vel all | vel settled | seen % |
//! |---|---|---|---|---|---|---|---|
//! | fused filter | 1.46 cm | 3.84 cm | 0.098 m/s | 0.162 m/s | 0.126 m/s | 0.111 m/s | 82.4 |
//! | diameter-only filter | 2.38 cm | 5.30 cm | 0.111 m/s | 0.172 m/s | 0.135 m/s | 0.122 m/s | 78.4 |
//! | ground-only filter | 1.40 cm | 3.17 cm | 0.098 m/s | 0.157 m/s | 0.121 m/s | 0.105 m/s | 77.9 |
//! | hold last value | 6.39 cm | 11.95 cm | 1.906 m/s | 8.065 m/s | 5.713 m/s | 4.325 m/s | 97.2 |
//!
//! Before track confirmation (every track reported from its first detection, seen 97.2 %):
//! fused 1.46 cm / 6.07 cm / 0.098 / 0.453 / 0.320 / 0.123 m/s; diameter-only 2.38 / 8.77 /
//! 0.111 / 0.518 / 0.365 / 0.142; ground-only 1.40 / 5.91 / 0.098 / 0.462 / 0.325 / 0.129.
//!
//! Fused filter: 0.46 s mean, 0.54 s worst from the first detection to the first report, 694 of
//! 4671 periods withheld before confirmation (14.9 %); once reported, the ball stays reported
//! in 96.8 % of the periods. Velocity RMSE by time since the first report: 0.23, 0.19, 0.15,
//! 0.15, 0.15 m/s in the first five 0.1 s, 0.10 m/s after 1 s.
//!
//! RMSE ratios to the fused filter (pos < 1.5 m, pos 1.5–3 m, vel all, vel settled):
//! diameter-only 1.63, 1.38, 1.07, 1.10; ground-only 0.96, 0.82, 0.96, 0.95 (it confirms later
//! and so is scored over fewer far periods: seen 77.9 %); hold last value 4.37, 3.11, 45, 39.
//! In this synthetic world the ground plane and the robot's height and attitude are exact, so
//! the ground-only filter is as good as the fused one; the fused one is the robust choice when
//! the ball bounces or the ground is not flat.
//!
//! # Measured in the MuJoCo bench
//!
//! `cargo test -p dribble-tests --test perception_hil -- --nocapture`: the same scenario
//! against the simulator's cameras (default noise: 2 px, 8 %, 30 % dropouts, 40 ms), 24 passes,
//! the Go2 standing (kp 20, base sagging to about 0.24 m, so every range is noisier than in the
//! synthetic scene). Each tracker is scored over the periods it reports the ball.
//!
//! | tracker | pos < 1.5 m | pos 1.5–3 m | vel < 1.5 m | vel 1.5–3 m | vel all | vel settled | seen % |
//! |---|---|---|---|---|---|---|---|
//! | fused filter | 2.42 cm | 4.67 cm | 0.118 m/s | 0.151 m/s | 0.132 m/s | 0.125 m/s | 81.8 |
//! | diameter-only filter | 2.85 cm | 5.49 cm | 0.127 m/s | 0.161 m/s | 0.141 m/s | 0.133 m/s | 80.4 |
//! | ground-only filter | 2.50 cm | 4.17 cm | 0.114 m/s | 0.177 m/s | 0.132 m/s | 0.111 m/s | 66.8 |
//! | hold last value | 6.88 cm | 15.35 cm | 3.222 m/s | 10.432 m/s | 7.628 m/s | 5.920 m/s | 98.4 |
//!
//! Before track confirmation (seen 98.4 % for all): fused 2.42 / 7.49 cm, 0.118 / 0.443 /
//! 0.320 / 0.134 m/s; diameter-only 2.85 / 8.51 cm, 0.127 / 0.472 / 0.341 / 0.146 m/s;
//! ground-only 2.50 / 12.33 cm, 0.114 / 0.515 / 0.368 / 0.170 m/s.
//!
//! Fused filter: 0.56 s mean, 0.74 s worst from the first detection to the first report, 676
//! of 4082 periods withheld (16.6 %), 98.1 % of the periods reported once the ball was. RMSE
//! ratios to the fused filter (pos < 1.5 m, pos 1.5–3 m, vel < 1.5 m, vel 1.5–3 m, vel all,
//! vel settled): diameter-only 1.18, 1.18, 1.08, 1.06, 1.07, 1.07; ground-only 1.03, 0.89,
//! 0.97, 1.17, 1.00, 0.89 (scored over fewer periods: its far covariance carries the geometry
//! noise, so it confirms later, seen 66.8 %); hold last value 2.85, 3.29, 27, 69, 58, 47. With
//! 10 % of the detections displaced by 1 m, the position RMSE from 0.2 s after the first report
//! goes from 2.42 / 4.24 cm to 2.57 / 4.31 cm (near / far), with no period reported on an
//! outlier-started track (1 clean and 11 with outliers before confirmation).
//!
//! Other measured properties (same command):
//! - consistency (`tests/filter.rs`): Monte-Carlo NEES of the horizontal state over 40 tracks
//!   drawn from the filter's own model, 2 px / 8 % noise, 40 ms latency: mean 4.15 for 4 dof,
//!   93 % of periods inside the two-sided 95 % band;
//! - gating: 10 % of detections displaced by 1 m change the position RMSE by −0.4 to +0.4 cm
//!   (five seeds, clean 1.90–2.44 cm; scored from 0.2 s after the first report; no period
//!   reported on an outlier-started track, against 0–4 per seed before confirmation);
//! - turning in place at 1 rad/s for 5 s with the ball at rest 1.24 m away: exact (< 1 µm) with
//!   noise-free detections; with default noise the mean error (drift) is 0.24 cm (0.32 cm
//!   before confirmation), the worst while tracked 5.2 cm, and 19.8 cm after 2.7 s hidden
//!   behind the body (prediction integrating the residual velocity noise);
//! - `ball_seen` times out exactly 0.5 s after the last accepted detection and returns 0.2 s
//!   after the ball reappears 1.5 m away (the new track's confirmation);
//! - late measurements (40 ms) applied at capture time: 3.2–8.0 cm RMSE against 6.4–8.2 cm when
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
//! development machine (x86-64, shared with other builds): one filter update 0.84 µs median,
//! 0.85 µs p99; one perception cycle (a detection from each camera, fused models, 40 ms latency
//! replay, step) 3.36 µs median, 3.97 µs p99 (before track confirmation, same load: 0.85 / 0.86
//! and 3.46 / 3.56 µs; the confirmation test is one 2 × 2 eigenvalue per accepted update).

pub mod ball_filter;
pub mod body;
pub mod chi_square;
pub mod estimator;
pub mod evaluation;
pub mod frames;
pub mod range;

pub use ball_filter::{BallFilter, BallFilterConfig, FilterCounters, Track};
pub use body::{BodyEstimate, BodyEstimator, BodyEstimatorConfig};
pub use estimator::{
    BallEstimate, BallEstimator, BallEstimatorConfig, ConfigError, EstimatorCounters, RobotMotion,
};
pub use range::{DetectionNoise, PositionMeasurement, RangeModels, RangeRejection};
