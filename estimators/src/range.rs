//! The two range models: from one [`BallDetection`] to a 3-D ball position in the base frame
//! with a measurement covariance that grows with range as the geometry dictates.
//!
//! Both models start from the pixel's ray, `camera.unproject` turned into the base frame by the
//! camera mount ([`CameraModel`], the one projection shared with the simulated cameras):
//!
//! - **apparent diameter**: the distance from the optical centre is `d = R / sin(alpha/2)`
//!   ([`CameraModel::distance_from_diameter_m`]); the ball centre is `c + d·ray`.
//! - **ground plane**: the ball rests on the ground, so its centre lies on the plane at
//!   ball-radius height. In the gravity-aligned ("level") frame at the base origin, built from
//!   the IMU's roll and pitch, that plane is `z = R − h` with `h` the base height above the
//!   ground; the ray from the optical centre meets it at `c + t·ray`.
//!
//! Noise: the detector's pixel-centre error (`pixel_sigma_px`, isotropic), its relative diameter
//! error (`diameter_sigma_rel`), and for the ground model the base-height error
//! (`base_height_sigma_m`) and roll/pitch error (`attitude_sigma_rad`) are propagated with
//! symmetric sigma points: each independent noise source is displaced by ±√3 σ (Julier's
//! `n + κ = 3`), the model is re-evaluated through the same functions, and the covariance is the
//! weighted spread about the nominal point (weights 1/6). This is exact for a linear model and
//! captures the curvature of both models (`d ∝ 1/alpha`, and the ground range's `1/tan` of the
//! depression angle), so the covariance grows like `d²` for both, as it should. The nominal
//! point, not the sigma-point mean, is returned, so noise-free detections give the exact ball
//! position.
//!
//! **Fusing both models of one detection** ([`fused_measurement`]): both models share the same
//! pixel, so their errors are correlated, and applying them as two independent filter updates
//! would count the pixel information twice. Linearised, the ground model adds exactly one thing
//! to the diameter model: the constraint that the ball centre is at height `R − h` along gravity.
//! The fused measurement therefore conditions the diameter measurement on that plane, with the
//! plane's own uncertainty `σ_c² = σ_h² + σ_att² |∂height/∂(roll, pitch)|²`. It tends to the
//! ground model when the diameter is uninformative (far away) and to the diameter model when
//! the plane is (ball in the air, rough ground).

use crate::frames::{level_height_m, rotation_from_roll_pitch_yaw};
use dribble_hal::camera::CameraModel;
use dribble_hal::types::BallDetection;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Noise of the detector and of the geometry the range models rest on. The defaults and the
/// reasoning behind them are in the crate documentation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionNoise {
    /// Standard deviation of the detected ball centre, pixels, each image axis.
    pub pixel_sigma_px: f64,
    /// Standard deviation of the detected diameter, as a fraction of the diameter.
    pub diameter_sigma_rel: f64,
    /// Standard deviation of the base height above the ground, m (ground model only).
    pub base_height_sigma_m: f64,
    /// Standard deviation of the IMU roll and pitch (and of the camera mount's tilt), rad
    /// (ground model only).
    pub attitude_sigma_rad: f64,
    /// Measurements farther than this from the optical centre are refused, m: beyond it the
    /// ground model's ray grazes the horizon and the diameter is a handful of pixels.
    pub max_range_m: f64,
}

impl Default for DetectionNoise {
    fn default() -> Self {
        Self {
            pixel_sigma_px: 2.0,
            diameter_sigma_rel: 0.08,
            base_height_sigma_m: 0.01,
            attitude_sigma_rad: 0.005,
            max_range_m: 6.0,
        }
    }
}

impl DetectionNoise {
    /// Check every field; the error names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("pixel_sigma_px", self.pixel_sigma_px),
            ("diameter_sigma_rel", self.diameter_sigma_rel),
            ("max_range_m", self.max_range_m),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("{name}: must be finite and > 0, got {value}"));
            }
        }
        let non_negative = [
            ("base_height_sigma_m", self.base_height_sigma_m),
            ("attitude_sigma_rad", self.attitude_sigma_rad),
        ];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("{name}: must be finite and >= 0, got {value}"));
            }
        }
        // A −√3 σ sigma point must keep the diameter positive.
        if self.diameter_sigma_rel >= 0.5 {
            return Err(format!(
                "diameter_sigma_rel: must be < 0.5, got {}",
                self.diameter_sigma_rel
            ));
        }
        Ok(())
    }
}

/// The scene geometry at the moment an image was captured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CaptureGeometry {
    /// Base roll from the IMU, rad.
    pub roll_rad: f64,
    /// Base pitch from the IMU, rad.
    pub pitch_rad: f64,
    /// Height of the base origin above the ground, m.
    pub base_height_m: f64,
    /// Radius of the ball, m.
    pub ball_radius_m: f64,
}

/// A ball position measurement and its covariance, in the frame the producer names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionMeasurement {
    /// Ball centre, m.
    pub position_m: Vector3<f64>,
    /// Covariance of `position_m`, m².
    pub covariance_m2: Matrix3<f64>,
}

/// Which range models turn a detection into a measurement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeModels {
    /// Both, fused per detection ([`fused_measurement`]); the ground model alone when the
    /// diameter is unusable.
    #[default]
    Both,
    /// Apparent diameter only.
    DiameterOnly,
    /// Ground plane only.
    GroundPlaneOnly,
}

/// Why a detection gave no measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RangeRejection {
    /// A pixel coordinate or the diameter is not a finite number.
    #[error("detection has a non-finite centre or diameter")]
    NotFinite,
    /// The diameter is not positive or implies a ball wider than the lens's half sphere.
    #[error("apparent diameter outside (0, pi·f) pixels")]
    DiameterOutOfRange,
    /// The ray does not descend to the ball-centre plane (at or above the horizon).
    #[error("the ray does not meet the ground plane")]
    RayMissesGround,
    /// The measurement lies beyond `max_range_m`.
    #[error("measurement beyond the configured maximum range")]
    BeyondMaxRange,
}

/// The pixel's unit ray in the base frame.
fn ray_base(camera: &CameraModel, pixel: [f64; 2]) -> Vector3<f64> {
    Vector3::from(camera.camera_direction_to_base(camera.unproject(pixel)))
}

/// Ball centre from the apparent-diameter model, base frame.
fn diameter_point(
    camera: &CameraModel,
    pixel: [f64; 2],
    diameter_px: f64,
    ball_radius_m: f64,
    max_range_m: f64,
) -> Result<Vector3<f64>, RangeRejection> {
    let half_angle = 0.5 * diameter_px / camera.intrinsics.focal_px;
    if !(half_angle > 0.0 && half_angle < core::f64::consts::FRAC_PI_2) {
        return Err(RangeRejection::DiameterOutOfRange);
    }
    let distance_m = camera.distance_from_diameter_m(ball_radius_m, diameter_px);
    if distance_m > max_range_m {
        return Err(RangeRejection::BeyondMaxRange);
    }
    Ok(Vector3::from(camera.mount.position_m) + distance_m * ray_base(camera, pixel))
}

/// Ball centre from the ground-plane model, base frame.
fn ground_point(
    camera: &CameraModel,
    pixel: [f64; 2],
    geometry: &CaptureGeometry,
    max_range_m: f64,
) -> Result<Vector3<f64>, RangeRejection> {
    let level_from_base = rotation_from_roll_pitch_yaw(geometry.roll_rad, geometry.pitch_rad, 0.0);
    let centre = Vector3::from(camera.mount.position_m);
    let ray = ray_base(camera, pixel);
    let centre_height = (level_from_base * centre).z;
    let ray_rise = (level_from_base * ray).z;
    let plane_height = geometry.ball_radius_m - geometry.base_height_m;
    let drop_m = plane_height - centre_height;
    // The camera must be above the plane and the ray descending towards it.
    if !(ray_rise < 0.0 && drop_m < 0.0) {
        return Err(RangeRejection::RayMissesGround);
    }
    let distance_m = drop_m / ray_rise;
    if distance_m > max_range_m {
        return Err(RangeRejection::BeyondMaxRange);
    }
    Ok(centre + distance_m * ray)
}

/// Covariance of `f` about `nominal` from symmetric sigma points: each of the `N` independent
/// noise sources is displaced by ±√3 σ_i (sources with σ_i = 0 are skipped).
fn sigma_point_covariance<const N: usize>(
    sigmas: [f64; N],
    nominal: &Vector3<f64>,
    f: impl Fn([f64; N]) -> Result<Vector3<f64>, RangeRejection>,
) -> Result<Matrix3<f64>, RangeRejection> {
    let spread = 3f64.sqrt();
    let mut covariance = Matrix3::zeros();
    for (i, sigma) in sigmas.iter().enumerate() {
        if *sigma == 0.0 {
            continue;
        }
        for sign in [-1.0, 1.0] {
            let mut offsets = [0.0; N];
            offsets[i] = sign * spread * sigma;
            let deviation = f(offsets)? - nominal;
            covariance += deviation * deviation.transpose() / 6.0;
        }
    }
    Ok(covariance)
}

fn check_finite(detection: &BallDetection) -> Result<(), RangeRejection> {
    let finite =
        detection.center_px.iter().all(|v| v.is_finite()) && detection.diameter_px.is_finite();
    if finite {
        Ok(())
    } else {
        Err(RangeRejection::NotFinite)
    }
}

/// The apparent-diameter model: ball position in the base frame, with the covariance from the
/// pixel-centre and relative diameter noise.
pub fn diameter_measurement(
    camera: &CameraModel,
    detection: &BallDetection,
    geometry: &CaptureGeometry,
    noise: &DetectionNoise,
) -> Result<PositionMeasurement, RangeRejection> {
    check_finite(detection)?;
    let [u, v] = detection.center_px;
    let diameter = detection.diameter_px;
    let point = |o: [f64; 3]| {
        diameter_point(
            camera,
            [u + o[0], v + o[1]],
            diameter + o[2],
            geometry.ball_radius_m,
            f64::INFINITY,
        )
    };
    let nominal = diameter_point(
        camera,
        [u, v],
        diameter,
        geometry.ball_radius_m,
        noise.max_range_m,
    )?;
    let sigmas = [
        noise.pixel_sigma_px,
        noise.pixel_sigma_px,
        noise.diameter_sigma_rel * diameter,
    ];
    let covariance_m2 = sigma_point_covariance(sigmas, &nominal, point)?;
    Ok(PositionMeasurement {
        position_m: nominal,
        covariance_m2,
    })
}

/// The ground-plane model: ball position in the base frame, with the covariance from the
/// pixel-centre, base-height and attitude noise.
pub fn ground_plane_measurement(
    camera: &CameraModel,
    detection: &BallDetection,
    geometry: &CaptureGeometry,
    noise: &DetectionNoise,
) -> Result<PositionMeasurement, RangeRejection> {
    check_finite(detection)?;
    let [u, v] = detection.center_px;
    let point = |o: [f64; 5]| {
        let perturbed = CaptureGeometry {
            base_height_m: geometry.base_height_m + o[2],
            roll_rad: geometry.roll_rad + o[3],
            pitch_rad: geometry.pitch_rad + o[4],
            ..*geometry
        };
        ground_point(camera, [u + o[0], v + o[1]], &perturbed, f64::INFINITY)
    };
    let nominal = ground_point(camera, [u, v], geometry, noise.max_range_m)?;
    let sigmas = [
        noise.pixel_sigma_px,
        noise.pixel_sigma_px,
        noise.base_height_sigma_m,
        noise.attitude_sigma_rad,
        noise.attitude_sigma_rad,
    ];
    let covariance_m2 = sigma_point_covariance(sigmas, &nominal, point)?;
    Ok(PositionMeasurement {
        position_m: nominal,
        covariance_m2,
    })
}

/// Both models of one detection fused: the diameter measurement conditioned on the
/// ball-centre plane (see the module docs). Falls back to the ground model alone when the
/// diameter is unusable.
pub fn fused_measurement(
    camera: &CameraModel,
    detection: &BallDetection,
    geometry: &CaptureGeometry,
    noise: &DetectionNoise,
) -> Result<PositionMeasurement, RangeRejection> {
    let diameter = match diameter_measurement(camera, detection, geometry, noise) {
        Ok(m) => m,
        Err(RangeRejection::NotFinite) => return Err(RangeRejection::NotFinite),
        Err(_) => return ground_plane_measurement(camera, detection, geometry, noise),
    };
    let (height, d_attitude) =
        level_height_m(&diameter.position_m, geometry.roll_rad, geometry.pitch_rad);
    let level_from_base = rotation_from_roll_pitch_yaw(geometry.roll_rad, geometry.pitch_rad, 0.0);
    // Gravity's "up" in base coordinates: the plane is up·p = R − h.
    let up = level_from_base.row(2).transpose();
    let plane_variance = noise.base_height_sigma_m.powi(2)
        + noise.attitude_sigma_rad.powi(2) * (d_attitude[0].powi(2) + d_attitude[1].powi(2));
    let sigma_up = diameter.covariance_m2 * up;
    let innovation_variance = up.dot(&sigma_up) + plane_variance;
    // NaN or zero (all noise sources zero along gravity): nothing to condition on.
    if innovation_variance.is_nan() || innovation_variance <= 0.0 {
        return Ok(diameter);
    }
    let residual = (geometry.ball_radius_m - geometry.base_height_m) - height;
    let gain = sigma_up / innovation_variance;
    let covariance = diameter.covariance_m2 - gain * sigma_up.transpose();
    Ok(PositionMeasurement {
        position_m: diameter.position_m + gain * residual,
        covariance_m2: 0.5 * (covariance + covariance.transpose()),
    })
}

/// The measurement `models` make of `detection`: the one entry point the estimator, the
/// hold-last-value baseline and the tests use.
pub fn measure(
    models: RangeModels,
    camera: &CameraModel,
    detection: &BallDetection,
    geometry: &CaptureGeometry,
    noise: &DetectionNoise,
) -> Result<PositionMeasurement, RangeRejection> {
    match models {
        RangeModels::Both => fused_measurement(camera, detection, geometry, noise),
        RangeModels::DiameterOnly => diameter_measurement(camera, detection, geometry, noise),
        RangeModels::GroundPlaneOnly => {
            ground_plane_measurement(camera, detection, geometry, noise)
        }
    }
}
