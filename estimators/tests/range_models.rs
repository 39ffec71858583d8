//! The range models against noise-free synthetic detections made with hal's projection, and
//! their covariances against Monte-Carlo spreads.

mod common;

use common::{Draws, ideal_detection};
use dribble_estimators::frames::rotation_from_roll_pitch_yaw;
use dribble_estimators::range::{
    CaptureGeometry, DetectionNoise, diameter_measurement, fused_measurement,
    ground_plane_measurement,
};
use dribble_hal::camera::CameraModel;
use nalgebra::{Matrix3, Vector3};

const RADIUS: f64 = 0.0889;

fn level(base_height_m: f64) -> CaptureGeometry {
    CaptureGeometry {
        roll_rad: 0.0,
        pitch_rad: 0.0,
        base_height_m,
        ball_radius_m: RADIUS,
    }
}

/// Ball on the ground at (x, y) in the level frame, seen from a base at `geometry`, expressed in
/// the base frame.
fn ground_ball_in_base(x: f64, y: f64, geometry: &CaptureGeometry) -> [f64; 3] {
    let level_from_base = rotation_from_roll_pitch_yaw(geometry.roll_rad, geometry.pitch_rad, 0.0);
    let p_level = Vector3::new(x, y, RADIUS - geometry.base_height_m);
    (level_from_base.transpose() * p_level).into()
}

#[test]
fn both_models_are_exact_across_the_field_of_view() {
    let noise = DetectionNoise::default();
    let attitudes = [(0.0, 0.0, 0.32), (0.06, -0.04, 0.29), (-0.03, 0.08, 0.35)];
    let mut checked = [0usize; 2];
    for (roll, pitch, height) in attitudes {
        let geometry = CaptureGeometry {
            roll_rad: roll,
            pitch_rad: pitch,
            base_height_m: height,
            ball_radius_m: RADIUS,
        };
        for (index, camera) in CameraModel::head_cameras().iter().enumerate() {
            for i in 0..=40 {
                for j in 0..=40 {
                    let x = -0.6 + 4.6 * f64::from(i) / 40.0;
                    let y = -2.5 + 5.0 * f64::from(j) / 40.0;
                    let truth = ground_ball_in_base(x, y, &geometry);
                    let Some(detection) = ideal_detection(camera, truth, RADIUS, 0) else {
                        continue;
                    };
                    let d = diameter_measurement(camera, &detection, &geometry, &noise);
                    let g = ground_plane_measurement(camera, &detection, &geometry, &noise);
                    let f = fused_measurement(camera, &detection, &geometry, &noise);
                    let (Ok(d), Ok(g), Ok(f)) = (d, g, f) else {
                        // Only the horizon-grazing corner of the grid beyond max range may fail.
                        assert!(
                            x.hypot(y) > 3.0,
                            "no measurement at ({x}, {y}) camera {index}"
                        );
                        continue;
                    };
                    let truth = Vector3::from(truth);
                    for (name, m) in [("diameter", d), ("ground", g), ("fused", f)] {
                        let error = (m.position_m - truth).norm();
                        assert!(
                            error < 1e-9,
                            "{name} camera {index} at ({x}, {y}): error {error}"
                        );
                    }
                    checked[index] += 1;
                }
            }
        }
    }
    // Both cameras cover a large part of the grid (41 × 41 points × 3 attitudes).
    assert!(checked[0] > 1000 && checked[1] > 2000, "{checked:?}");
}

/// Sample covariance of `model` over noisy copies of a detection, against its own covariance.
fn monte_carlo_check(
    model: fn(
        &CameraModel,
        &dribble_hal::types::BallDetection,
        &CaptureGeometry,
        &DetectionNoise,
    ) -> Result<
        dribble_estimators::PositionMeasurement,
        dribble_estimators::RangeRejection,
    >,
    camera: &CameraModel,
    truth: [f64; 3],
    noise: &DetectionNoise,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let geometry = level(0.32);
    let ideal = ideal_detection(camera, truth, RADIUS, 0).expect("visible");
    let predicted = model(camera, &ideal, &geometry, noise)
        .unwrap()
        .covariance_m2;
    let mut draws = Draws::new(7);
    let n = 4000;
    let mut sample = Matrix3::zeros();
    for _ in 0..n {
        let mut d = ideal;
        d.center_px[0] += draws.gaussian(noise.pixel_sigma_px);
        d.center_px[1] += draws.gaussian(noise.pixel_sigma_px);
        d.diameter_px *= 1.0 + draws.gaussian(noise.diameter_sigma_rel);
        let e = model(camera, &d, &geometry, noise).unwrap().position_m - Vector3::from(truth);
        sample += e * e.transpose() / f64::from(n);
    }
    (predicted, sample)
}

#[test]
fn covariances_match_monte_carlo_and_grow_with_range() {
    let noise = DetectionNoise {
        base_height_sigma_m: 0.0,
        attitude_sigma_rad: 0.0,
        ..DetectionNoise::default()
    };
    let camera = CameraModel::head_cameras()[0];
    let mut previous_trace = [f64::MIN_POSITIVE; 3];
    let mut previous_range = 1.0;
    for range in [1.0, 2.0, 3.0] {
        let truth = [range, 0.2, RADIUS - 0.32];
        for (k, model) in [
            diameter_measurement,
            ground_plane_measurement,
            fused_measurement,
        ]
        .into_iter()
        .enumerate()
        {
            let (predicted, sample) = monte_carlo_check(model, &camera, truth, &noise);
            // The traces agree within 12 % (4000 samples; curvature at 3 m adds a little).
            let ratio = sample.trace() / predicted.trace();
            assert!(
                (0.88..1.12).contains(&ratio),
                "model {k} at {range} m: ratio {ratio}"
            );
            // Position variance grows at least like range squared (the ground model's faster).
            let growth = predicted.trace() / previous_trace[k];
            let range_ratio: f64 = range / previous_range;
            assert!(
                growth > 0.95 * range_ratio.powi(2),
                "model {k} at {range} m grew {growth}"
            );
            println!(
                "model {k} at {range} m: sigma {:.4} m, Monte-Carlo {:.4} m",
                predicted.trace().sqrt(),
                sample.trace().sqrt()
            );
            previous_trace[k] = predicted.trace();
        }
        previous_range = range;
    }
}

#[test]
fn fusion_tends_to_each_model_when_the_other_is_uninformative() {
    let camera = CameraModel::head_cameras()[0];
    let geometry = level(0.32);
    let truth = [2.0, -0.3, RADIUS - 0.32];
    let mut detection = ideal_detection(&camera, truth, RADIUS, 0).unwrap();
    // Corrupt both cues: the pixel by 3 px, the diameter by 20 %.
    detection.center_px[1] += 3.0;
    detection.diameter_px *= 1.2;
    let exact_plane = DetectionNoise {
        base_height_sigma_m: 0.0,
        attitude_sigma_rad: 0.0,
        diameter_sigma_rel: 0.45,
        pixel_sigma_px: 0.01,
        ..DetectionNoise::default()
    };
    let g = ground_plane_measurement(&camera, &detection, &geometry, &exact_plane).unwrap();
    let f = fused_measurement(&camera, &detection, &geometry, &exact_plane).unwrap();
    assert!(
        (f.position_m - g.position_m).norm() < 2e-3,
        "{} vs {}",
        f.position_m,
        g.position_m
    );
    let loose_plane = DetectionNoise {
        base_height_sigma_m: 100.0,
        ..DetectionNoise::default()
    };
    let d = diameter_measurement(&camera, &detection, &geometry, &loose_plane).unwrap();
    let f = fused_measurement(&camera, &detection, &geometry, &loose_plane).unwrap();
    assert!((f.position_m - d.position_m).norm() < 1e-4);
    assert!((f.covariance_m2 - d.covariance_m2).norm() < 1e-6);
}

#[test]
fn unusable_detections_are_refused_with_a_reason() {
    use dribble_estimators::RangeRejection;
    let camera = CameraModel::head_cameras()[0];
    let geometry = level(0.32);
    let noise = DetectionNoise::default();
    let mut detection = ideal_detection(&camera, [1.5, 0.0, RADIUS - 0.32], RADIUS, 0).unwrap();
    let principal = camera.intrinsics.principal_point_px;
    detection.diameter_px = f64::NAN;
    assert_eq!(
        fused_measurement(&camera, &detection, &geometry, &noise),
        Err(RangeRejection::NotFinite)
    );
    detection.diameter_px = 0.0;
    assert_eq!(
        diameter_measurement(&camera, &detection, &geometry, &noise),
        Err(RangeRejection::DiameterOutOfRange)
    );
    // Zero diameter: the fused path falls back to the ground model alone.
    let g = ground_plane_measurement(&camera, &detection, &geometry, &noise).unwrap();
    assert_eq!(
        fused_measurement(&camera, &detection, &geometry, &noise),
        Ok(g)
    );
    // A pixel above the horizon (top of the front image) never meets the ground.
    detection.center_px = [principal[0], 0.0];
    assert_eq!(
        ground_plane_measurement(&camera, &detection, &geometry, &noise),
        Err(RangeRejection::RayMissesGround)
    );
    // A tiny diameter means a ball farther than max_range_m.
    detection.diameter_px = 2.0;
    assert_eq!(
        diameter_measurement(&camera, &detection, &geometry, &noise),
        Err(RangeRejection::BeyondMaxRange)
    );
}
