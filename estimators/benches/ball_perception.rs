//! Timing of the ball perception on this machine: `cargo bench -p dribble-estimators`.
//! Prints the median and 99th percentile of
//! - one filter update (insert one measurement, advance one period: predict + gate + update),
//! - one perception cycle per skill period: one detection from each camera, both models fused,
//!   two periods of latency (so every step replays from the history), and the step.

use dribble_estimators::ball_filter::BallFilter;
use dribble_estimators::{
    BallEstimator, BallEstimatorConfig, BallFilterConfig, PositionMeasurement, RobotMotion,
};
use dribble_hal::camera::CameraModel;
use dribble_hal::types::BallDetection;
use nalgebra::{Matrix3, Vector3};
use std::hint::black_box;
use std::time::Instant;

const PERIOD_NS: u64 = 20_000_000;
const ITERATIONS: usize = 20_000;

fn report(name: &str, mut samples_ns: Vec<u64>) {
    samples_ns.sort_unstable();
    let median = samples_ns[samples_ns.len() / 2];
    let p99 = samples_ns[samples_ns.len() * 99 / 100];
    println!(
        "{name:<48} median {:>7.2} µs   p99 {:>7.2} µs",
        median as f64 * 1e-3,
        p99 as f64 * 1e-3
    );
}

fn detection(camera: &CameraModel, ball_base: [f64; 3], capture_ns: u64) -> BallDetection {
    let p = camera.base_to_camera(ball_base);
    let projection = camera.project_camera_point(p).expect("ball in view");
    let distance = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    BallDetection {
        capture_stamp_ns: capture_ns,
        camera: camera.id,
        center_px: projection.pixel,
        diameter_px: camera.apparent_diameter_px(0.0889, distance),
        confidence: 0.9,
    }
}

fn main() {
    let mut filter = BallFilter::new(BallFilterConfig::default()).expect("default config");
    let covariance = Matrix3::from_diagonal_element(0.02f64.powi(2));
    let mut samples = Vec::with_capacity(ITERATIONS);
    filter.advance_to(0);
    for k in 1..=ITERATIONS as u64 {
        let now = k * PERIOD_NS;
        let t = now as f64 * 1e-9;
        let m = PositionMeasurement {
            position_m: Vector3::new(1.5 + 0.3 * t.sin(), 0.2 * t.cos(), 0.0889),
            covariance_m2: covariance,
        };
        let start = Instant::now();
        let _ = filter.insert(now - PERIOD_NS / 2, m);
        black_box(filter.advance_to(now));
        samples.push(start.elapsed().as_nanos() as u64);
    }
    report("filter update (1 measurement, in order)", samples);

    let config = BallEstimatorConfig::default();
    let cameras = config.cameras;
    let mut estimator = BallEstimator::new(config).expect("default config");
    let mut samples = Vec::with_capacity(ITERATIONS);
    for k in 0..ITERATIONS as u64 {
        let now = k * PERIOD_NS;
        let capture = now.saturating_sub(2 * PERIOD_NS);
        let t = capture as f64 * 1e-9;
        let ball = [
            1.2 + 0.5 * (0.5 * t).sin(),
            0.3 * (0.7 * t).cos(),
            0.0889 - 0.32,
        ];
        let front = detection(&cameras[0], ball, capture);
        let bottom = detection(&cameras[1], ball, capture + 5_000_000);
        let start = Instant::now();
        estimator.push_detection(&front);
        estimator.push_detection(&bottom);
        black_box(estimator.step(now, &RobotMotion::STANDING));
        samples.push(start.elapsed().as_nanos() as u64);
    }
    report(
        "perception cycle (2 cameras, 2 periods late + step)",
        samples,
    );
}
