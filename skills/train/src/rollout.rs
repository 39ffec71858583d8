//! The one interface rollouts sit behind: a batch of worlds that take actions and return
//! observations, rewards and episode ends. The PPO loop sees nothing else, so a batch can be
//! the MuJoCo robot ([`crate::env::RobotEnv`]), a toy task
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
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    /// Episodes finished.
    pub count: usize,
    /// Mean undiscounted return (NaN without episodes: JSON null).
    #[serde(deserialize_with = "crate::trainer::f64_or_nan")]
    pub mean_return: f64,
    /// Mean length, steps.
    #[serde(deserialize_with = "crate::trainer::f64_or_nan")]
    pub mean_length: f64,
    /// Mean episode sum per reward term, per second of episode (legged_gym's logging).
    #[serde(deserialize_with = "crate::trainer::terms_or_nan")]
    pub terms: Vec<(String, f64)>,
    /// Other per-episode means (tracking errors, terrain level, falls).
    #[serde(deserialize_with = "crate::trainer::terms_or_nan")]
    pub extras: Vec<(String, f64)>,
}

impl EpisodeStats {
    /// The statistics of several batches' episodes together: every mean weighted by its
    /// batch's episode count (a batch with none adds nothing).
    pub fn merge(parts: &[EpisodeStats]) -> EpisodeStats {
        let count: usize = parts.iter().map(|p| p.count).sum();
        let Some(first) = parts.iter().find(|p| p.count > 0) else {
            return parts.first().cloned().unwrap_or_default();
        };
        let mean = |f: &dyn Fn(&EpisodeStats) -> f64| {
            parts
                .iter()
                .filter(|p| p.count > 0)
                .map(|p| f(p) * p.count as f64)
                .sum::<f64>()
                / count as f64
        };
        let named = |of: &dyn Fn(&EpisodeStats) -> &Vec<(String, f64)>| {
            of(first)
                .iter()
                .enumerate()
                .map(|(k, (name, _))| (name.clone(), mean(&|p| of(p)[k].1)))
                .collect()
        };
        EpisodeStats {
            count,
            mean_return: mean(&|p| p.mean_return),
            mean_length: mean(&|p| p.mean_length),
            terms: named(&|p| &p.terms),
            extras: named(&|p| &p.extras),
        }
    }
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
