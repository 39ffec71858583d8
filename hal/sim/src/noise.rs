//! Seeded noise for the simulator: one ChaCha8 stream per purpose, so adding draws to one
//! channel (say, camera noise) never changes another (say, IMU noise) for the same seed.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

/// The independent random streams of one simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Joint and IMU sensor noise.
    Sensors = 1,
    /// Camera detections: noise, dropouts, confidences.
    Cameras = 2,
    /// Fault injection: command and state loss draws.
    Faults = 3,
    /// Initial conditions: ball placement.
    Placement = 4,
}

/// A seeded source of uniform and Gaussian draws.
#[derive(Clone, Debug)]
pub struct NoiseSource {
    rng: ChaCha8Rng,
}

impl NoiseSource {
    /// The stream `stream` of seed `seed`.
    pub fn new(seed: u64, stream: Stream) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream as u64);
        Self { rng }
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn uniform_in(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Normal with mean 0 and standard deviation `sigma` (Box–Muller, one draw per call).
    pub fn gaussian(&mut self, sigma: f64) -> f64 {
        if sigma == 0.0 {
            return 0.0;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// True with probability `p`.
    pub fn bernoulli(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
}
