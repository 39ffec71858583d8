//! The one interface rollouts sit behind: a batch of worlds that take actions and return
//! observations, rewards and episode ends. The PPO loop sees nothing else, so a batch can be
//! the MuJoCo robot ([`crate::env::LocomotionEnv`]), a toy task
//! ([`crate::point_mass::PointMassEnv`]), or worlds stepped by other processes or machines.

/// What one step of every world returned.
#[derive(Clone, Debug, Default)]
pub struct StepBatch {
    /// Reward per world.
    pub rewards: Vec<f32>,
    /// Whether the world's episode ended on this step (termination or timeout); the world has
    /// been reset and its observation is the new episode's first.
    pub dones: Vec<bool>,
    /// Whether that end was a timeout (the value is bootstrapped, as rsl_rl does).
    pub timeouts: Vec<bool>,
}

impl StepBatch {
    /// Buffers for `worlds` worlds.
    pub fn new(worlds: usize) -> Self {
        Self {
            rewards: vec![0.0; worlds],
            dones: vec![false; worlds],
            timeouts: vec![false; worlds],
        }
    }
}

/// Statistics of the episodes that finished since the last call.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeStats {
    /// Episodes finished.
    pub count: usize,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Mean length, steps.
    pub mean_length: f64,
    /// Mean episode sum per reward term, per second of episode (legged_gym's logging).
    pub terms: Vec<(String, f64)>,
    /// Other per-episode means (tracking errors, terrain level, falls).
    pub extras: Vec<(String, f64)>,
}

/// A batch of worlds.
pub trait Rollout {
    /// Number of worlds.
    fn worlds(&self) -> usize;
    /// Actor observation length.
    fn actor_obs_len(&self) -> usize;
    /// Critic observation length (may include privileged state).
    fn critic_obs_len(&self) -> usize;
    /// Action length.
    fn action_len(&self) -> usize;
    /// The current observations, world-major.
    fn observe(&self, actor: &mut [f32], critic: &mut [f32]);
    /// Apply `actions` (world-major) and advance every world by one policy step.
    fn step(&mut self, actions: &[f32], out: &mut StepBatch);
    /// Statistics of the episodes finished since the last call.
    fn take_episode_stats(&mut self) -> EpisodeStats;
}
