//! Synthetic ball scenes for the estimator tests: a robot at the odometry origin (standing or
//! turning in place), a ball following a scripted or pre-generated trajectory, and the two head
//! cameras seeing it through hal's projection with seeded noise, dropouts, outliers and latency.

#![allow(dead_code)]

use dribble_estimators::RobotMotion;
use dribble_estimators::evaluation::{BallScene, SceneTruth};
use dribble_hal::camera::CameraModel;
use dribble_hal::types::{BallDetection, CameraId, ImuSample};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use std::collections::VecDeque;

/// Balls farther back than this (base x, m) are hidden by the robot's own body.
pub const OCCLUDED_BEHIND_X_M: f64 = -0.1;

/// One skill period, ns.
pub const PERIOD_NS: u64 = 20_000_000;

/// A seeded source of uniform and Gaussian draws.
pub struct Draws(ChaCha8Rng);

impl Draws {
    pub fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }
    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn uniform_in(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn gaussian(&mut self, sigma: f64) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The noise-free detection of a ball centred at `ball_base_m` (base frame), if the camera sees
/// its centre.
pub fn ideal_detection(
    camera: &CameraModel,
    ball_base_m: [f64; 3],
    radius_m: f64,
    capture_ns: u64,
) -> Option<BallDetection> {
    let p = camera.base_to_camera(ball_base_m);
    let projection = camera.project_camera_point(p)?;
    let distance = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    Some(BallDetection {
        capture_stamp_ns: capture_ns,
        camera: camera.id,
        center_px: projection.pixel,
        diameter_px: camera.apparent_diameter_px(radius_m, distance),
        confidence: 0.9,
    })
}

/// How the synthetic cameras see.
#[derive(Clone, Copy, Debug)]
pub struct CameraSim {
    pub frame_rate_hz: f64,
    pub pixel_sigma_px: f64,
    pub diameter_sigma_rel: f64,
    pub dropout_probability: f64,
    pub outlier_probability: f64,
    pub outlier_displacement_m: f64,
    pub latency_ns: u64,
}

impl Default for CameraSim {
    fn default() -> Self {
        Self {
            frame_rate_hz: 30.0,
            pixel_sigma_px: 2.0,
            diameter_sigma_rel: 0.08,
            dropout_probability: 0.0,
            outlier_probability: 0.0,
            outlier_displacement_m: 1.0,
            latency_ns: 0,
        }
    }
}

/// World-frame ball position and velocity at a time (s); `None` ends the scene.
pub type BallPath = Box<dyn FnMut(f64) -> Option<([f64; 3], [f64; 3])>>;
/// Robot heading and yaw rate at a time (s); the robot stays at the origin, level.
pub type Heading = Box<dyn Fn(f64) -> (f64, f64)>;

pub struct SyntheticScene {
    pub cameras: [CameraModel; 2],
    pub radius_m: f64,
    pub base_height_m: f64,
    pub sim: CameraSim,
    pub draws: Draws,
    pub ball: BallPath,
    pub heading: Heading,
    pub end_s: f64,
    next_frame_ns: [u64; 2],
    in_flight: VecDeque<(u64, BallDetection)>,
    pub outliers_emitted: u64,
    pub detections_emitted: u64,
}

pub fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    [(0.5 * yaw).cos(), 0.0, 0.0, (0.5 * yaw).sin()]
}

impl SyntheticScene {
    pub fn new(sim: CameraSim, seed: u64, end_s: f64, ball: BallPath, heading: Heading) -> Self {
        let frame_ns = (1e9 / sim.frame_rate_hz) as u64;
        Self {
            cameras: CameraModel::head_cameras(),
            radius_m: 0.0889,
            base_height_m: 0.32,
            sim,
            draws: Draws::new(seed),
            ball,
            heading,
            end_s,
            // The two cameras are not synchronised: the bottom one runs half a frame later.
            next_frame_ns: [frame_ns, frame_ns + frame_ns / 2],
            in_flight: VecDeque::new(),
            outliers_emitted: 0,
            detections_emitted: 0,
        }
    }

    /// World point to base frame for the level robot at the origin with heading `yaw`.
    pub fn world_to_base(&self, p: [f64; 3], yaw: f64) -> [f64; 3] {
        let (s, c) = yaw.sin_cos();
        let z = p[2] - self.base_height_m;
        [c * p[0] + s * p[1], -s * p[0] + c * p[1], z]
    }

    pub fn world_vector_to_base(v: [f64; 3], yaw: f64) -> [f64; 3] {
        let (s, c) = yaw.sin_cos();
        [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
    }

    fn frame(&mut self, camera_index: usize, capture_ns: u64) {
        let t = capture_ns as f64 * 1e-9;
        let Some((mut ball_world, _)) = (self.ball)(t) else {
            return;
        };
        if self.draws.uniform() < self.sim.dropout_probability {
            return;
        }
        // Both draws are made for every frame, so runs differing only in the outlier rate share
        // every other noise sample.
        let outlier = self.draws.uniform() < self.sim.outlier_probability;
        let direction = self.draws.uniform_in(0.0, std::f64::consts::TAU);
        if outlier {
            ball_world[0] += self.sim.outlier_displacement_m * direction.cos();
            ball_world[1] += self.sim.outlier_displacement_m * direction.sin();
        }
        let (yaw, _) = (self.heading)(t);
        let ball_base = self.world_to_base(ball_world, yaw);
        // The body hides from both head cameras what is behind the base's middle.
        if ball_base[0] < OCCLUDED_BEHIND_X_M {
            return;
        }
        let camera = self.cameras[camera_index];
        let Some(mut detection) = ideal_detection(&camera, ball_base, self.radius_m, capture_ns)
        else {
            return;
        };
        detection.center_px[0] += self.draws.gaussian(self.sim.pixel_sigma_px);
        detection.center_px[1] += self.draws.gaussian(self.sim.pixel_sigma_px);
        detection.diameter_px *= 1.0 + self.draws.gaussian(self.sim.diameter_sigma_rel);
        self.detections_emitted += 1;
        self.outliers_emitted += u64::from(outlier);
        self.in_flight
            .push_back((capture_ns + self.sim.latency_ns, detection));
    }

    pub fn truth(&mut self, now_ns: u64) -> Option<SceneTruth> {
        let t = now_ns as f64 * 1e-9;
        if t > self.end_s {
            return None;
        }
        let (ball_world, velocity_world) = (self.ball)(t)?;
        let (yaw, yaw_rate) = (self.heading)(t);
        Some(SceneTruth {
            motion: RobotMotion {
                imu: ImuSample {
                    quaternion_wxyz: yaw_quaternion(yaw),
                    ..ImuSample::LEVEL
                },
                body_velocity_m_s: [0.0; 2],
                yaw_rate_rad_s: yaw_rate,
                base_height_m: None,
            },
            ball_position_base_m: self.world_to_base(ball_world, yaw),
            ball_velocity_base_m_s: Self::world_vector_to_base(velocity_world, yaw),
        })
    }
}

impl BallScene for SyntheticScene {
    fn advance(&mut self, now_ns: u64, arrived: &mut Vec<BallDetection>) -> Option<SceneTruth> {
        let frame_ns = (1e9 / self.sim.frame_rate_hz) as u64;
        loop {
            let (index, capture_ns) = if self.next_frame_ns[0] <= self.next_frame_ns[1] {
                (0, self.next_frame_ns[0])
            } else {
                (1, self.next_frame_ns[1])
            };
            if capture_ns > now_ns {
                break;
            }
            self.frame(index, capture_ns);
            self.next_frame_ns[index] += frame_ns;
        }
        while self
            .in_flight
            .front()
            .is_some_and(|(arrival, _)| *arrival <= now_ns)
        {
            let (_, detection) = self.in_flight.pop_front().expect("checked");
            arrived.push(detection);
        }
        self.truth(now_ns)
    }
}

/// Which camera a detection names, for assertions.
pub fn camera_index(id: CameraId) -> usize {
    id as usize
}
