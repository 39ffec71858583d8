//! A point mass on a line driven to the origin: a task PPO learns in seconds, for the tests
//! of the training loop (the locomotion environment needs far longer to show learning).

use crate::rollout::{EpisodeStats, Rollout, StepBatch};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Policy period, s.
const DT_S: f32 = 0.05;

/// Steps per episode.
pub const EPISODE_STEPS: usize = 50;

/// Point masses: state (position m, velocity m/s), action a force per unit mass clipped to ±1.
pub struct PointMassEnv {
    rng: ChaCha8Rng,
    position_m: Vec<f32>,
    velocity_m_s: Vec<f32>,
    steps: Vec<usize>,
    returns: Vec<f64>,
    finished: Vec<(f64, usize)>,
}

impl PointMassEnv {
    /// `worlds` masses, started at seeded random positions.
    pub fn new(worlds: usize, seed: u64) -> Self {
        let mut env = Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            position_m: vec![0.0; worlds],
            velocity_m_s: vec![0.0; worlds],
            steps: vec![0; worlds],
            returns: vec![0.0; worlds],
            finished: Vec::new(),
        };
        for w in 0..worlds {
            env.reset(w);
        }
        env
    }

    fn reset(&mut self, w: usize) {
        self.position_m[w] = self.rng.random_range(-1.0..1.0);
        self.velocity_m_s[w] = 0.0;
        self.steps[w] = 0;
        self.returns[w] = 0.0;
    }
}

impl Rollout for PointMassEnv {
    fn worlds(&self) -> usize {
        self.position_m.len()
    }

    fn actor_obs_len(&self) -> usize {
        2
    }

    fn critic_obs_len(&self) -> usize {
        3
    }

    fn action_len(&self) -> usize {
        1
    }

    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        for w in 0..self.worlds() {
            actor[2 * w] = self.position_m[w];
            actor[2 * w + 1] = self.velocity_m_s[w];
            critic[3 * w] = self.position_m[w];
            critic[3 * w + 1] = self.velocity_m_s[w];
            critic[3 * w + 2] = self.steps[w] as f32 / EPISODE_STEPS as f32;
        }
    }

    // One index walks the actions, the state arrays and the outputs together.
    #[allow(clippy::needless_range_loop)]
    fn step(&mut self, actions: &[f32], out: &mut StepBatch) {
        for w in 0..self.worlds() {
            let force = actions[w].clamp(-1.0, 1.0);
            self.velocity_m_s[w] += force * DT_S;
            self.position_m[w] += self.velocity_m_s[w] * DT_S;
            let reward =
                (-4.0 * self.position_m[w] * self.position_m[w]).exp() - 0.1 * force * force;
            out.rewards[w] = reward;
            self.returns[w] += f64::from(reward);
            self.steps[w] += 1;
            let timeout = self.steps[w] >= EPISODE_STEPS;
            out.dones[w] = timeout;
            out.timeouts[w] = timeout;
            if timeout {
                self.finished.push((self.returns[w], self.steps[w]));
                self.reset(w);
            }
        }
    }

    fn take_episode_stats(&mut self) -> EpisodeStats {
        let n = self.finished.len();
        let stats = EpisodeStats {
            count: n,
            mean_return: self.finished.iter().map(|f| f.0).sum::<f64>() / n.max(1) as f64,
            mean_length: self.finished.iter().map(|f| f.1 as f64).sum::<f64>() / n.max(1) as f64,
            terms: Vec::new(),
            extras: Vec::new(),
        };
        self.finished.clear();
        stats
    }
}
