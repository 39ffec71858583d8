//! Simulated head cameras: the ball's true position, seen through the shared equidistant
//! camera model, becomes detections as a YOLO detector would report them — noisy, sometimes
//! missing, and late.
//!
//! Default noise (stated in the README): pixel centre σ = 2 px per axis, apparent diameter
//! σ = 8 % (relative), each detection kept with probability 0.7, 40 ms (two skill periods)
//! from capture to delivery, 30 frames/s per camera with the bottom camera half a frame after
//! the front one, no detection when the ball's image is under 4 px across or leaves the image.
//! Occlusion by the robot's own legs is not modelled.

use super::noise::{NoiseSource, Stream};
use dribble_hal::camera::{CameraModel, ideal_detection};
use dribble_hal::types::BallDetection;
use serde::{Deserialize, Serialize};

/// Detection pipeline parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSimParams {
    /// Frames per second of each camera.
    pub frame_rate_hz: f64,
    /// Probability that a visible ball is detected in a frame.
    pub keep_probability: f64,
    /// Standard deviation of the detected centre, pixels per axis.
    pub center_sigma_px: f64,
    /// Standard deviation of the detected diameter, relative.
    pub diameter_sigma_rel: f64,
    /// Capture-to-delivery latency, s.
    pub latency_s: f64,
    /// Smallest image diameter the detector finds, pixels.
    pub min_diameter_px: f64,
}

impl Default for CameraSimParams {
    fn default() -> Self {
        Self {
            frame_rate_hz: 30.0,
            keep_probability: 0.7,
            center_sigma_px: 2.0,
            diameter_sigma_rel: 0.08,
            latency_s: 0.04,
            min_diameter_px: 4.0,
        }
    }
}

/// Detections in flight between capture and delivery. 64 covers 1 s of latency at 30 Hz × 2
/// cameras; older ones are dropped and counted if the consumer stops polling.
const IN_FLIGHT: usize = 64;

/// Counters a test or a report can read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CameraStats {
    /// Frames in which the ball was inside a camera's view and large enough.
    pub frames_visible: u64,
    /// Detections produced (after dropouts).
    pub detections: u64,
    /// Detections lost because nobody polled them before the queue filled.
    pub overflowed: u64,
}

/// The two simulated cameras.
#[derive(Clone, Debug)]
pub struct SimCameras {
    models: [CameraModel; 2],
    params: CameraSimParams,
    noise: NoiseSource,
    next_frame_ns: [u64; 2],
    in_flight: heapless::Deque<(u64, BallDetection), IN_FLIGHT>,
    stats: CameraStats,
}

impl SimCameras {
    /// Cameras with `models`, detection `params`, noise seeded by `seed`.
    pub fn new(models: [CameraModel; 2], params: CameraSimParams, seed: u64) -> Self {
        let period_ns = Self::period_ns(&params);
        Self {
            models,
            params,
            noise: NoiseSource::new(seed, Stream::Cameras),
            next_frame_ns: [0, period_ns / 2],
            in_flight: heapless::Deque::new(),
            stats: CameraStats::default(),
        }
    }

    fn period_ns(params: &CameraSimParams) -> u64 {
        (1e9 / params.frame_rate_hz).round() as u64
    }

    /// The camera models.
    pub fn models(&self) -> &[CameraModel; 2] {
        &self.models
    }

    /// Counters so far.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// Capture frames due at `now_ns`, given the ball centre in the base frame.
    pub fn capture(&mut self, now_ns: u64, ball_in_base_m: [f64; 3], ball_radius_m: f64) {
        let period_ns = Self::period_ns(&self.params);
        for (k, camera) in self.models.iter().enumerate() {
            if now_ns < self.next_frame_ns[k] {
                continue;
            }
            self.next_frame_ns[k] += period_ns * ((now_ns - self.next_frame_ns[k]) / period_ns + 1);
            let Some(clean) = ideal_detection(camera, now_ns, ball_in_base_m, ball_radius_m) else {
                continue;
            };
            if clean.diameter_px < self.params.min_diameter_px {
                continue;
            }
            self.stats.frames_visible += 1;
            if !self.noise.bernoulli(self.params.keep_probability) {
                continue;
            }
            let mut detection = clean;
            detection.center_px[0] += self.noise.gaussian(self.params.center_sigma_px);
            detection.center_px[1] += self.noise.gaussian(self.params.center_sigma_px);
            detection.diameter_px *=
                (1.0 + self.noise.gaussian(self.params.diameter_sigma_rel)).max(0.1);
            detection.confidence = self.noise.uniform_in(0.55, 0.98);
            let deliver_ns = now_ns + (self.params.latency_s * 1e9).round() as u64;
            if self.in_flight.is_full() {
                self.in_flight.pop_front();
                self.stats.overflowed += 1;
            }
            // Cannot fail: a slot was freed above.
            let _ = self.in_flight.push_back((deliver_ns, detection));
            self.stats.detections += 1;
        }
    }

    /// The oldest detection delivered by `now_ns`.
    pub fn poll(&mut self, now_ns: u64) -> Option<BallDetection> {
        match self.in_flight.front() {
            Some((deliver_ns, _)) if *deliver_ns <= now_ns => {
                self.in_flight.pop_front().map(|(_, d)| d)
            }
            _ => None,
        }
    }
}
