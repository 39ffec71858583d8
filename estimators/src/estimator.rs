//! The facade the runtime calls: [`BallEstimator::push_detection`] whenever a detection arrives,
//! [`BallEstimator::step`] once per skill period.
//!
//! Per step: the robot's planar pose in the odometry frame is integrated from the caller's yaw
//! (taken from the IMU quaternion) and body planar velocity, and recorded with the attitude and
//! base height; each queued detection is turned into a base-frame measurement by the configured
//! range models using the attitude and base height interpolated at its capture time, moved into
//! the odometry frame with the pose at that time, and handed to the [`BallFilter`], which applies
//! it at the capture time. The output is the filter's belief at `now_ns`, expressed in the base
//! frame at `now_ns`.
//!
//! **Base height** (needed by the ground-plane model and to put the odometry origin on the
//! ground): [`RobotMotion::base_height_m`] when the caller has a per-step value (leg kinematics
//! with foot contacts, or the simulator's truth); otherwise the configured
//! `nominal_base_height_m`, the Go2's standing height with the legged_gym default pose.

use crate::ball_filter::{BallFilter, BallFilterConfig, FilterCounters, HISTORY_STEPS};
use crate::frames::{PlanarPose, rotation_from_roll_pitch_yaw, wrap_angle_rad};
use crate::range::{
    CaptureGeometry, DetectionNoise, PositionMeasurement, RangeModels, RangeRejection, measure,
};
use dribble_hal::camera::CameraModel;
use dribble_hal::types::{BallDetection, CameraId, ImuSample};
use heapless::Deque;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Detections that can wait between two steps: two cameras at 60 Hz with up to ~250 ms of
/// scheduling hiccup.
pub const PENDING_CAPACITY: usize = 32;

/// Radius of the DribbleBot ball, m.
pub const DEFAULT_BALL_RADIUS_M: f64 = 0.0889;

/// Everything the ball estimator is configured with (the `[ball_estimator]` table of the
/// runtime configuration). Every field has a default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BallEstimatorConfig {
    /// The two head cameras, in [`CameraId`] order (front, bottom).
    pub cameras: [CameraModel; 2],
    /// Ball radius, m.
    pub ball_radius_m: f64,
    /// Base height above the ground used when the caller supplies none, m.
    pub nominal_base_height_m: f64,
    /// Detections below this confidence are ignored.
    pub min_confidence: f64,
    /// Which range models make measurements.
    pub range_models: RangeModels,
    /// Detector and geometry noise.
    pub noise: DetectionNoise,
    /// Filter tuning.
    pub filter: BallFilterConfig,
}

impl Default for BallEstimatorConfig {
    fn default() -> Self {
        Self {
            cameras: CameraModel::head_cameras(),
            ball_radius_m: DEFAULT_BALL_RADIUS_M,
            nominal_base_height_m: 0.32,
            min_confidence: 0.3,
            range_models: RangeModels::Both,
            noise: DetectionNoise::default(),
            filter: BallFilterConfig::default(),
        }
    }
}

/// A configuration the estimator cannot run with; the message names the field.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("ball_estimator.{0}")]
pub struct ConfigError(pub String);

impl BallEstimatorConfig {
    /// Check every field; the error names the offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (index, (camera, expected)) in self.cameras.iter().zip(CameraId::ALL).enumerate() {
            if camera.id != expected {
                return Err(ConfigError(format!(
                    "cameras[{index}].id: must be {expected:?} (cameras are listed in id order), got {:?}",
                    camera.id
                )));
            }
            let i = &camera.intrinsics;
            if !(i.focal_px.is_finite() && i.focal_px > 0.0) {
                return Err(ConfigError(format!(
                    "cameras[{index}].intrinsics.focal_px: must be finite and > 0, got {}",
                    i.focal_px
                )));
            }
            let finite_mount = camera.mount.position_m.iter().all(|v| v.is_finite())
                && camera.mount.pitch_down_rad.is_finite();
            if !finite_mount {
                return Err(ConfigError(format!(
                    "cameras[{index}].mount: must be finite"
                )));
            }
        }
        let positive = [
            ("ball_radius_m", self.ball_radius_m),
            ("nominal_base_height_m", self.nominal_base_height_m),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError(format!(
                    "{name}: must be finite and > 0, got {value}"
                )));
            }
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(ConfigError(format!(
                "min_confidence: must be in [0, 1], got {}",
                self.min_confidence
            )));
        }
        self.noise
            .validate()
            .map_err(|e| ConfigError(format!("noise.{e}")))?;
        self.filter
            .validate()
            .map_err(|e| ConfigError(format!("filter.{e}")))?;
        Ok(())
    }

    /// The camera that took `id`'s images.
    pub fn camera(&self, id: CameraId) -> &CameraModel {
        &self.cameras[id as usize]
    }

    /// The base-frame measurement the configured range models make of `detection`, given the
    /// geometry at its capture time: the single path from a detection to a measurement, shared
    /// by the estimator and the hold-last-value baseline.
    pub fn measure_detection(
        &self,
        detection: &BallDetection,
        roll_rad: f64,
        pitch_rad: f64,
        base_height_m: f64,
    ) -> Result<PositionMeasurement, RangeRejection> {
        let geometry = CaptureGeometry {
            roll_rad,
            pitch_rad,
            base_height_m,
            ball_radius_m: self.ball_radius_m,
        };
        measure(
            self.range_models,
            self.camera(detection.camera),
            detection,
            &geometry,
            &self.noise,
        )
    }
}

/// The robot's motion at one step, as the runtime knows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotMotion {
    /// Body attitude from the IMU quaternion: roll and pitch feed the ground model, yaw the
    /// odometry heading.
    pub imu: ImuSample,
    /// Planar velocity of the base over the ground in its own heading frame (x forward, y left),
    /// m/s: from the robot's state estimator or leg odometry (the sim supplies its truth).
    pub body_velocity_m_s: [f64; 2],
    /// Yaw rate, rad/s: extrapolates the heading to detections captured after the last step.
    pub yaw_rate_rad_s: f64,
    /// Base height above the ground if the caller measures it, m; `None` uses the configured
    /// nominal height.
    pub base_height_m: Option<f64>,
}

impl RobotMotion {
    /// The motion from an IMU sample and the body's planar velocity, with the yaw rate from the
    /// gyro through the ZYX Euler-rate relation `ψ̇ = (sin φ·ω_y + cos φ·ω_z) / cos θ`: what the
    /// runtime builds from each [`dribble_hal::LowState`].
    pub fn from_imu(
        imu: ImuSample,
        body_velocity_m_s: [f64; 2],
        base_height_m: Option<f64>,
    ) -> Self {
        let [roll, pitch, _] = imu.roll_pitch_yaw();
        let [_, wy, wz] = imu.gyro_rad_s;
        let cos_pitch = pitch.cos();
        let yaw_rate_rad_s = if cos_pitch.abs() > 1e-6 {
            (roll.sin() * wy + roll.cos() * wz) / cos_pitch
        } else {
            wz
        };
        Self {
            imu,
            body_velocity_m_s,
            yaw_rate_rad_s,
            base_height_m,
        }
    }

    /// A robot standing still and level at the nominal height.
    pub const STANDING: Self = Self {
        imu: ImuSample::LEVEL,
        body_velocity_m_s: [0.0; 2],
        yaw_rate_rad_s: 0.0,
        base_height_m: None,
    };
}

/// What the skills observe about the ball at one skill period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallEstimate {
    /// The step time, ns.
    pub stamp_ns: u64,
    /// Ball centre in the base frame, m (zeros until the ball is first seen).
    pub position_base_m: [f64; 3],
    /// The ball's velocity over the ground, expressed in base-frame axes, m/s (not the
    /// relative velocity: a ball at rest reads zero while the robot turns).
    pub velocity_base_m_s: [f64; 3],
    /// Covariance of `position_base_m`, m².
    pub position_covariance_base_m2: [[f64; 3]; 3],
    /// A confirmed track (its horizontal velocity known to `confirm_velocity_sigma_m_s`) with
    /// an accepted detection within the last `lost_timeout_s`. While a new track is tentative
    /// this is false but the position and velocity above are its current belief.
    pub ball_seen: bool,
}

/// Counters for telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EstimatorCounters {
    /// Detections pushed.
    pub detections: u64,
    /// Detections ignored for low confidence.
    pub low_confidence: u64,
    /// Detections no range model could use (non-finite, out of range, above the horizon).
    pub unusable: u64,
    /// Detections captured before the recorded pose history (too late to place).
    pub before_history: u64,
    /// Detections dropped because the pending queue was full.
    pub pending_overflow: u64,
    /// The filter's final decisions.
    pub filter: FilterCounters,
}

/// The robot's pose and attitude at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
struct PoseSample {
    time_ns: u64,
    pose: PlanarPose,
    roll_rad: f64,
    pitch_rad: f64,
    base_height_m: f64,
    velocity_odom_m_s: [f64; 2],
    yaw_rate_rad_s: f64,
}

impl PoseSample {
    /// Odometry-from-base rotation and the base origin in the odometry frame.
    fn odometry_from_base(&self) -> (Matrix3<f64>, Vector3<f64>) {
        (
            rotation_from_roll_pitch_yaw(self.roll_rad, self.pitch_rad, self.pose.yaw_rad),
            Vector3::new(self.pose.x_m, self.pose.y_m, self.base_height_m),
        )
    }
}

/// Linear interpolation of two samples (heading along the shorter arc).
fn interpolate(a: &PoseSample, b: &PoseSample, time_ns: u64) -> PoseSample {
    let span = b.time_ns.saturating_sub(a.time_ns) as f64;
    let s = if span > 0.0 {
        time_ns.saturating_sub(a.time_ns) as f64 / span
    } else {
        1.0
    };
    let lerp = |x: f64, y: f64| x + s * (y - x);
    PoseSample {
        time_ns,
        pose: PlanarPose {
            x_m: lerp(a.pose.x_m, b.pose.x_m),
            y_m: lerp(a.pose.y_m, b.pose.y_m),
            yaw_rad: wrap_angle_rad(
                a.pose.yaw_rad + s * wrap_angle_rad(b.pose.yaw_rad - a.pose.yaw_rad),
            ),
        },
        roll_rad: lerp(a.roll_rad, b.roll_rad),
        pitch_rad: lerp(a.pitch_rad, b.pitch_rad),
        base_height_m: lerp(a.base_height_m, b.base_height_m),
        velocity_odom_m_s: b.velocity_odom_m_s,
        yaw_rate_rad_s: b.yaw_rate_rad_s,
    }
}

/// The ball estimator: range models, odometry and the filter behind one small API.
#[derive(Clone, Debug)]
pub struct BallEstimator {
    config: BallEstimatorConfig,
    filter: BallFilter,
    poses: Deque<PoseSample, HISTORY_STEPS>,
    pending: Deque<BallDetection, PENDING_CAPACITY>,
    counters: EstimatorCounters,
}

impl BallEstimator {
    /// An estimator with the given configuration, checked first.
    pub fn new(config: BallEstimatorConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let filter =
            BallFilter::new(config.filter).map_err(|e| ConfigError(format!("filter.{e}")))?;
        Ok(Self {
            config,
            filter,
            poses: Deque::new(),
            pending: Deque::new(),
            counters: EstimatorCounters::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &BallEstimatorConfig {
        &self.config
    }

    /// Counters for telemetry.
    pub fn counters(&self) -> EstimatorCounters {
        EstimatorCounters {
            filter: self.filter.counters(),
            ..self.counters
        }
    }

    /// The filter (odometry-frame belief, history), for telemetry and consistency checks.
    pub fn filter(&self) -> &BallFilter {
        &self.filter
    }

    /// The robot's pose in the odometry frame at the latest step.
    pub fn robot_pose(&self) -> Option<PlanarPose> {
        self.poses.back().map(|p| p.pose)
    }

    /// Queue a detection; it is applied at its capture time by the next [`Self::step`]. When the
    /// queue is full the oldest detection is dropped and counted.
    pub fn push_detection(&mut self, detection: &BallDetection) {
        self.counters.detections += 1;
        if detection.confidence < self.config.min_confidence {
            self.counters.low_confidence += 1;
            return;
        }
        if self.pending.is_full() {
            self.pending.pop_front();
            self.counters.pending_overflow += 1;
        }
        let _ = self.pending.push_back(*detection);
    }

    /// The robot's pose and attitude at `time_ns`: interpolated inside the recorded steps,
    /// extrapolated with the latest velocities after them, `None` before them.
    fn pose_at(&self, time_ns: u64) -> Option<PoseSample> {
        let last = self.poses.back()?;
        if time_ns >= last.time_ns {
            let dt = (time_ns - last.time_ns) as f64 * 1e-9;
            let mut p = *last;
            p.time_ns = time_ns;
            p.pose.x_m += dt * last.velocity_odom_m_s[0];
            p.pose.y_m += dt * last.velocity_odom_m_s[1];
            p.pose.yaw_rad = wrap_angle_rad(p.pose.yaw_rad + dt * last.yaw_rate_rad_s);
            return Some(p);
        }
        let (front, back) = self.poses.as_slices();
        let mut previous: Option<&PoseSample> = None;
        for sample in front.iter().chain(back.iter()) {
            if sample.time_ns >= time_ns {
                return previous
                    .map(|a| interpolate(a, sample, time_ns))
                    .or_else(|| (sample.time_ns == time_ns).then_some(*sample));
            }
            previous = Some(sample);
        }
        None
    }

    /// Record the robot's pose at `now_ns` from `motion`.
    fn record_pose(&mut self, now_ns: u64, motion: &RobotMotion) {
        let [roll, pitch, yaw] = motion.imu.roll_pitch_yaw();
        let base_height_m = motion
            .base_height_m
            .filter(|h| h.is_finite() && *h > 0.0)
            .unwrap_or(self.config.nominal_base_height_m);
        let (sy, cy) = yaw.sin_cos();
        let [vx, vy] = motion.body_velocity_m_s;
        let velocity_odom_m_s = [cy * vx - sy * vy, sy * vx + cy * vy];
        let previous = self.poses.back().copied();
        let mut sample = PoseSample {
            time_ns: now_ns,
            pose: PlanarPose {
                yaw_rad: yaw,
                ..PlanarPose::default()
            },
            roll_rad: roll,
            pitch_rad: pitch,
            base_height_m,
            velocity_odom_m_s,
            yaw_rate_rad_s: motion.yaw_rate_rad_s,
        };
        let finite = [roll, pitch, yaw, vx, vy, motion.yaw_rate_rad_s]
            .iter()
            .all(|v| v.is_finite());
        if let Some(prev) = previous {
            if !finite || now_ns <= prev.time_ns {
                // Hold the last pose through a bad sample or a repeated clock reading.
                sample = PoseSample {
                    time_ns: now_ns.max(prev.time_ns),
                    ..prev
                };
            } else {
                // Trapezoidal integration of the odometry-frame velocity.
                let dt = (now_ns - prev.time_ns) as f64 * 1e-9;
                sample.pose.x_m =
                    prev.pose.x_m + 0.5 * dt * (prev.velocity_odom_m_s[0] + velocity_odom_m_s[0]);
                sample.pose.y_m =
                    prev.pose.y_m + 0.5 * dt * (prev.velocity_odom_m_s[1] + velocity_odom_m_s[1]);
            }
            if now_ns <= prev.time_ns {
                self.poses.pop_back();
            }
        } else if !finite {
            sample.roll_rad = 0.0;
            sample.pitch_rad = 0.0;
            sample.pose.yaw_rad = 0.0;
            sample.velocity_odom_m_s = [0.0; 2];
            sample.yaw_rate_rad_s = 0.0;
        }
        if self.poses.is_full() {
            self.poses.pop_front();
        }
        let _ = self.poses.push_back(sample);
    }

    /// Advance to `now_ns`: record the robot's motion, apply every queued detection at its
    /// capture time, and return the belief at `now_ns` in the base frame.
    pub fn step(&mut self, now_ns: u64, motion: &RobotMotion) -> BallEstimate {
        self.record_pose(now_ns, motion);
        while let Some(detection) = self.pending.pop_front() {
            let capture_ns = detection.capture_stamp_ns.min(now_ns);
            let Some(pose) = self.pose_at(capture_ns) else {
                self.counters.before_history += 1;
                continue;
            };
            let measurement = match self.config.measure_detection(
                &detection,
                pose.roll_rad,
                pose.pitch_rad,
                pose.base_height_m,
            ) {
                Ok(m) => m,
                Err(_) => {
                    self.counters.unusable += 1;
                    continue;
                }
            };
            let (rotation, origin) = pose.odometry_from_base();
            let in_odometry = PositionMeasurement {
                position_m: origin + rotation * measurement.position_m,
                covariance_m2: rotation * measurement.covariance_m2 * rotation.transpose(),
            };
            // A refusal is counted by the filter.
            let _ = self.filter.insert(capture_ns, in_odometry);
        }
        let track = *self.filter.advance_to(now_ns);
        let seen = self.filter.seen();
        let current = self
            .poses
            .back()
            .copied()
            .expect("a pose was just recorded");
        let (rotation, origin) = current.odometry_from_base();
        let (position, velocity, covariance) = if track.initialised {
            let p = rotation.transpose() * (track.state.fixed_rows::<3>(0) - origin);
            let v = rotation.transpose() * track.state.fixed_rows::<3>(3);
            let c = rotation.transpose() * track.covariance.fixed_view::<3, 3>(0, 0) * rotation;
            (p, v, c)
        } else {
            (Vector3::zeros(), Vector3::zeros(), Matrix3::zeros())
        };
        BallEstimate {
            stamp_ns: now_ns,
            position_base_m: position.into(),
            velocity_base_m_s: velocity.into(),
            position_covariance_base_m2: core::array::from_fn(|r| {
                core::array::from_fn(|c| covariance[(r, c)])
            }),
            ball_seen: seen,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_rate_from_the_gyro() {
        let level = ImuSample {
            gyro_rad_s: [0.1, 0.2, 0.7],
            ..ImuSample::LEVEL
        };
        assert_eq!(
            RobotMotion::from_imu(level, [0.3, 0.0], None).yaw_rate_rad_s,
            0.7
        );
        // Rolled by 90°: the body's y axis points up, so ω_y is the yaw rate.
        let s = core::f64::consts::FRAC_1_SQRT_2;
        let rolled = ImuSample {
            quaternion_wxyz: [s, s, 0.0, 0.0],
            gyro_rad_s: [0.0, 0.5, 0.0],
            ..ImuSample::LEVEL
        };
        assert!((RobotMotion::from_imu(rolled, [0.0; 2], None).yaw_rate_rad_s - 0.5).abs() < 1e-12);
    }

    #[test]
    fn walking_forward_past_a_resting_ball_moves_it_back_in_the_base_frame() {
        // Odometry: 1 m/s forward for 1 s, heading 0; a ball 2 m ahead at rest, seen only at
        // the start, is predicted 1 m ahead at the end.
        let config = BallEstimatorConfig::default();
        let camera = config.cameras[0];
        let mut estimator = BallEstimator::new(config).unwrap();
        let motion = RobotMotion {
            body_velocity_m_s: [1.0, 0.0],
            ..RobotMotion::STANDING
        };
        let ball_z = config.ball_radius_m - config.nominal_base_height_m;
        let mut last = None;
        for k in 0..=50u64 {
            let now = k * 20_000_000;
            if k <= 10 {
                // The robot has moved k·0.02 m; the ball is at 2 m in the odometry frame.
                let x = 2.0 - 0.02 * k as f64;
                let p = camera.base_to_camera([x, 0.0, ball_z]);
                let projection = camera.project_camera_point(p).unwrap();
                let distance = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                estimator.push_detection(&BallDetection {
                    capture_stamp_ns: now,
                    camera: CameraId::Front,
                    center_px: projection.pixel,
                    diameter_px: camera.apparent_diameter_px(config.ball_radius_m, distance),
                    confidence: 1.0,
                });
            }
            last = Some(estimator.step(now, &motion));
        }
        let estimate = last.unwrap();
        assert!(
            (estimate.position_base_m[0] - 1.0).abs() < 1e-6,
            "{:?}",
            estimate.position_base_m
        );
        assert!(estimate.velocity_base_m_s[0].abs() < 1e-6);
        assert!(!estimate.ball_seen);
        let pose = estimator.robot_pose().unwrap();
        assert!((pose.x_m - 1.0).abs() < 1e-12 && pose.y_m == 0.0);
    }

    #[test]
    fn tilted_robot_sees_the_ball_exactly_where_it_is() {
        // Roll −0.05, pitch 0.08, yaw 0.7, base 0.30 m up (supplied per step); ball resting on
        // the ground. Noise-free detections from both cameras must come back exactly.
        let config = BallEstimatorConfig::default();
        let (roll, pitch, yaw, height) = (-0.05_f64, 0.08_f64, 0.7_f64, 0.30);
        let half = |a: f64| ((0.5 * a).cos(), (0.5 * a).sin());
        let ((cr, sr), (cp, sp), (cy, sy)) = (half(roll), half(pitch), half(yaw));
        let imu = ImuSample {
            quaternion_wxyz: [
                cy * cp * cr + sy * sp * sr,
                cy * cp * sr - sy * sp * cr,
                cy * sp * cr + sy * cp * sr,
                sy * cp * cr - cy * sp * sr,
            ],
            ..ImuSample::LEVEL
        };
        let motion = RobotMotion::from_imu(imu, [0.0; 2], Some(height));
        let world_from_base = rotation_from_roll_pitch_yaw(roll, pitch, yaw);
        let ball_world = Vector3::new(
            1.4 * yaw.cos() - 0.2 * yaw.sin(),
            1.4 * yaw.sin() + 0.2 * yaw.cos(),
            0.0889,
        );
        let ball_base = world_from_base.transpose() * (ball_world - Vector3::new(0.0, 0.0, height));
        let mut estimator = BallEstimator::new(config).unwrap();
        let mut estimate = None;
        for k in 0..20u64 {
            let now = k * 20_000_000;
            for camera in &config.cameras {
                let p = camera.base_to_camera(ball_base.into());
                if let Some(projection) = camera.project_camera_point(p) {
                    let distance = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    estimator.push_detection(&BallDetection {
                        capture_stamp_ns: now.saturating_sub(10_000_000),
                        camera: camera.id,
                        center_px: projection.pixel,
                        diameter_px: camera.apparent_diameter_px(config.ball_radius_m, distance),
                        confidence: 1.0,
                    });
                }
            }
            estimate = Some(estimator.step(now, &motion));
        }
        let estimate = estimate.unwrap();
        assert!(estimate.ball_seen);
        let error = (Vector3::from(estimate.position_base_m) - ball_base).norm();
        assert!(error < 1e-9, "error {error}");
        assert_eq!(estimator.counters().filter.gated_out, 0);
    }
}
