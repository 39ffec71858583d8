//! Simulated cameras: projection against the equidistant formula written out by hand, field of
//! view, and the dropout rate.

use dribble_hal::camera::CameraModel;
use dribble_hal::camera::ideal_detection;
use dribble_hal::{CameraId, DetectionSource};
use dribble_hal_sim::cameras::{CameraSimParams, SimCameras};
use dribble_hal_sim::terrain::TerrainKind;
use dribble_hal_sim::{BallPlacement, SimConfig, SimRobot};

const R: f64 = 0.0889;

/// The equidistant projection written out independently of `CameraModel`.
fn expected_pixel(camera: &CameraModel, ball_base: [f64; 3]) -> [f64; 2] {
    let t = camera.mount.position_m;
    let d = [
        ball_base[0] - t[0],
        ball_base[1] - t[1],
        ball_base[2] - t[2],
    ];
    let (s, c) = camera.mount.pitch_down_rad.sin_cos();
    // Optical axes in the base frame.
    let z_axis = [c, 0.0, -s];
    let x_axis = [0.0, -1.0, 0.0];
    let y_axis = [-s, 0.0, -c];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (xc, yc, zc) = (dot(d, x_axis), dot(d, y_axis), dot(d, z_axis));
    let theta = ((xc * xc + yc * yc).sqrt()).atan2(zc);
    let phi = yc.atan2(xc);
    let f = camera.intrinsics.focal_px;
    let [cu, cv] = camera.intrinsics.principal_point_px;
    [cu + f * theta * phi.cos(), cv + f * theta * phi.sin()]
}

fn noiseless() -> CameraSimParams {
    CameraSimParams {
        keep_probability: 1.0,
        center_sigma_px: 0.0,
        diameter_sigma_rel: 0.0,
        latency_s: 0.0,
        ..CameraSimParams::default()
    }
}

#[test]
fn ball_in_the_real_scene_projects_to_the_formulas_pixel() {
    let mut robot = SimRobot::new(SimConfig {
        terrain: TerrainKind::Flat,
        ball_placement: BallPlacement::At([0.7, 0.1]),
        detections: noiseless(),
        ..SimConfig::default()
    })
    .unwrap();
    let cameras = robot.config().cameras;
    let mut seen = [0; 2];
    // Step 1 ms at a time: a detection (zero latency) is compared with the ball's true
    // position at its capture time, while the passive robot settles.
    for k in 1..=300u64 {
        robot.step_to(k * 1_000_000);
        while let Some(detection) = robot.poll_detection() {
            assert_eq!(detection.capture_stamp_ns, robot.now_ns());
            let ball_base = robot.world_to_base(robot.ball_state().unwrap().position_m);
            let camera = cameras[detection.camera as usize];
            let expected = expected_pixel(&camera, ball_base);
            let error = ((detection.center_px[0] - expected[0]).powi(2)
                + (detection.center_px[1] - expected[1]).powi(2))
            .sqrt();
            assert!(
                error < 0.5,
                "{:?}: {:?} vs {expected:?} ({error} px)",
                detection.camera,
                detection.center_px
            );
            seen[detection.camera as usize] += 1;
        }
    }
    assert!(
        seen[CameraId::Bottom as usize] >= 8,
        "the bottom fisheye sees a ball 0.7 m ahead: {seen:?}"
    );
}

#[test]
fn projection_matches_the_formula_across_the_field_of_view() {
    for camera in CameraModel::head_cameras() {
        let mut checked = 0;
        for i in 0..60 {
            for j in 0..60 {
                let ball = [0.3 + 0.05 * f64::from(i), -1.5 + 0.05 * f64::from(j), -0.3];
                if let Some(d) = ideal_detection(&camera, 0, ball, R) {
                    let e = expected_pixel(&camera, ball);
                    assert!(
                        (d.center_px[0] - e[0]).abs() < 0.5 && (d.center_px[1] - e[1]).abs() < 0.5
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 100, "{:?} saw {checked} positions", camera.id);
    }
}

#[test]
fn outside_the_field_of_view_there_is_no_detection() {
    let [front, bottom] = CameraModel::head_cameras();
    // Behind the robot for the front camera; straight above the head for the 240° fisheye.
    assert!(ideal_detection(&front, 0, [-2.0, 0.0, -0.3], R).is_none());
    assert!(ideal_detection(&bottom, 0, [0.3, 0.0, 3.0], R).is_none());
    // Far to the side: inside the 240° lens but off the cropped sensor of the bottom camera.
    assert!(ideal_detection(&front, 0, [0.4, 3.0, -0.3], R).is_none());
}

#[test]
fn keep_rate_over_ten_thousand_frames_is_seventy_percent() {
    let models = CameraModel::head_cameras();
    let mut cameras = SimCameras::new(models, CameraSimParams::default(), 5);
    let ball = [0.8, 0.0, -0.25]; // seen by both cameras
    assert!(
        models
            .iter()
            .all(|m| ideal_detection(m, 0, ball, R).is_some())
    );
    let period_ns = 1_000_000_000 / 30;
    let mut t = 0;
    while cameras.stats().frames_visible < 10_000 {
        t += period_ns / 2 + 1;
        cameras.capture(t, ball, R);
        while cameras.poll(t + 1_000_000_000).is_some() {}
    }
    let stats = cameras.stats();
    let rate = stats.detections as f64 / stats.frames_visible as f64;
    assert!(
        (rate - 0.7).abs() <= 0.02,
        "keep rate {rate} over {} frames",
        stats.frames_visible
    );
    assert_eq!(stats.overflowed, 0);
}

#[test]
fn detections_arrive_after_their_latency() {
    let models = CameraModel::head_cameras();
    let params = CameraSimParams {
        keep_probability: 1.0,
        ..CameraSimParams::default()
    };
    let mut cameras = SimCameras::new(models, params, 1);
    cameras.capture(0, [0.8, 0.0, -0.25], R);
    assert!(cameras.poll(39_999_999).is_none(), "not before 40 ms");
    let d = cameras.poll(40_000_000).expect("delivered at 40 ms");
    assert_eq!(d.capture_stamp_ns, 0);
    assert_eq!(d.camera, CameraId::Front);
}
