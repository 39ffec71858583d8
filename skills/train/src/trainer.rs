//! The training loop: collect a rollout from any [`Rollout`], update with PPO, log a curve row,
//! checkpoint. Seeded: the network, the action noise and the minibatch order come from the run
//! seed, and each world's streams from the seed and the world's index, so the same seed and
//! thread count give the same run.

use crate::config::TrainConfig;
use crate::env::Contract;
use crate::export::{ExportError, POLICY_FILE, actor_graph};
use crate::model::{ActorCritic, Adam, Result};
use crate::ppo::{Ppo, Storage, UpdateStats, critic_vars};
use crate::rollout::{Rollout, StepBatch};
use candle_core::{Device, Tensor, Var};
use dribble_onnx::author::OnnxGraph;
use dribble_skills::Manifest;
use dribble_skills::skill::MANIFEST_FILE;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

/// JSON writes NaN (no episode finished) as null; read it back as NaN.
pub(crate) fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

pub(crate) fn terms_or_nan<'de, D: Deserializer<'de>>(
    d: D,
) -> std::result::Result<Vec<(String, f64)>, D::Error> {
    let terms: Vec<(String, Option<f64>)> = Deserialize::deserialize(d)?;
    Ok(terms
        .into_iter()
        .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
        .collect())
}

/// One row of the training curves.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// Iteration (1-based).
    pub iteration: usize,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Wall time so far, s.
    pub wall_s: f64,
    /// Environment steps per second in this iteration's collection.
    pub steps_per_s: f64,
    /// Mean reward per step in the rollout.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_step_reward: f64,
    /// Mean return of the episodes finished in this iteration (NaN when none).
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_return: f64,
    /// Mean length of those episodes, steps.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_episode_length: f64,
    /// Episodes finished.
    pub episodes: usize,
    /// Losses and the learning rate.
    pub update: UpdateStats,
    /// Mean policy σ.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_std: f64,
    /// Per-term episode sums per second, then the extras (tracking errors, falls, level).
    #[serde(deserialize_with = "terms_or_nan")]
    pub terms: Vec<(String, f64)>,
    /// Seconds collecting and learning.
    pub collect_s: f64,
    /// Seconds in the PPO update.
    pub learn_s: f64,
}

impl CurveRow {
    /// The row with the iteration's finished episodes: their count, mean return and length
    /// (NaN when none finished), then the per-term sums and the extras.
    pub fn with_episodes(mut self, episodes: crate::rollout::EpisodeStats) -> Self {
        let some = episodes.count > 0;
        self.episodes = episodes.count;
        self.mean_return = if some { episodes.mean_return } else { f64::NAN };
        self.mean_episode_length = if some { episodes.mean_length } else { f64::NAN };
        self.terms = episodes.terms;
        self.terms.extend(episodes.extras);
        self
    }
}

/// State saved beside the weights.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Iterations done.
    pub iteration: usize,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Wall time so far, s.
    pub wall_s: f64,
    /// Learning rate.
    pub learning_rate: f64,
    /// Adam steps.
    pub adam_steps: u64,
    /// Curves so far.
    pub curves: Vec<CurveRow>,
}

impl CheckpointMeta {
    /// A run's counters and curves with `adam`'s rate and step count.
    pub(crate) fn of(
        iteration: usize,
        env_steps: u64,
        wall_s: f64,
        adam: &Adam,
        curves: &[CurveRow],
    ) -> Self {
        Self {
            iteration,
            env_steps,
            wall_s,
            learning_rate: adam.learning_rate,
            adam_steps: adam.steps(),
            curves: curves.to_vec(),
        }
    }
}

/// A run's iteration count, environment steps, curves and clock: what every learner records
/// and checkpoints beside its weights and optimiser.
#[derive(Debug)]
pub struct RunRecord {
    /// Iterations done.
    pub iteration: usize,
    /// Environment steps so far.
    pub env_steps: u64,
    /// The curves.
    pub curves: Vec<CurveRow>,
    /// Wall time of earlier sessions of this run (resume), s.
    wall_offset_s: f64,
    started: Instant,
}

impl Default for RunRecord {
    fn default() -> Self {
        Self {
            iteration: 0,
            env_steps: 0,
            curves: Vec::new(),
            wall_offset_s: 0.0,
            started: Instant::now(),
        }
    }
}

impl RunRecord {
    /// Wall time of the run so far (earlier sessions included), s.
    pub fn wall_s(&self) -> f64 {
        self.wall_offset_s + self.started.elapsed().as_secs_f64()
    }

    /// Keep the row of the iteration just done.
    pub(crate) fn push(&mut self, row: CurveRow) -> &CurveRow {
        self.curves.push(row);
        self.curves.last().expect("just pushed")
    }

    /// Write `vars`, `adam` and this record to `dir`'s checkpoint.
    pub(crate) fn save(
        &self,
        dir: &Path,
        vars: Vec<(String, Var)>,
        adam: &Adam,
    ) -> std::io::Result<()> {
        let meta = CheckpointMeta::of(
            self.iteration,
            self.env_steps,
            self.wall_s(),
            adam,
            &self.curves,
        );
        write_checkpoint(dir, vars, adam, &meta)
    }

    /// Read `dir`'s checkpoint into `vars`, `adam` and this record; returns the iteration the
    /// learner's random streams continue from ([`resumed_seed`]).
    pub(crate) fn resume(
        &mut self,
        dir: &Path,
        vars: Vec<(String, Var)>,
        adam: &mut Adam,
    ) -> std::io::Result<usize> {
        let meta = read_checkpoint(dir, vars, adam)?;
        self.iteration = meta.iteration;
        self.env_steps = meta.env_steps;
        self.wall_offset_s = meta.wall_s;
        self.started = Instant::now();
        self.curves = meta.curves;
        Ok(self.iteration)
    }
}

/// A training run over a rollout.
pub struct Trainer<R: Rollout> {
    /// The worlds.
    pub env: R,
    /// The network.
    pub model: ActorCritic,
    /// The optimiser.
    pub ppo: Ppo,
    /// The critic's own optimiser while a warm start's critic warms up
    /// (`package.critic_warmup_iterations`); `ppo` then starts fresh on the whole network.
    critic_warmup: Option<Ppo>,
    config: TrainConfig,
    storage: Storage,
    noise: ChaCha8Rng,
    batch: StepBatch,
    actor_obs: Vec<f32>,
    critic_obs: Vec<f32>,
    /// Iterations, steps, curves and clock.
    pub record: RunRecord,
}

pub(crate) fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    // Box–Muller; u1 in (0, 1] so the log is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

impl<R: Rollout> Trainer<R> {
    /// A fresh run over `env`.
    pub fn new(env: R, config: &TrainConfig) -> Result<Self> {
        let seed = config.run.seed;
        let n = &config.network;
        let model = ActorCritic::new(
            env.actor_obs_len(),
            env.critic_obs_len(),
            env.action_len(),
            &n.actor_hidden,
            &n.critic_hidden,
            n.init_std,
            seed.wrapping_add(1),
        )?;
        let ppo = Ppo::new(&model, &config.ppo, seed.wrapping_add(2))?;
        let critic_warmup = match (
            &config.package.warm_start,
            config.package.critic_warmup_iterations,
        ) {
            (Some(_), n) if n > 0 => {
                // A fixed rate: the KL rule measures the actor, which does not move. A run
                // resumed within the warm-up starts this optimiser's moments afresh.
                let fixed = crate::config::PpoConfig {
                    desired_kl: 0.0,
                    ..config.ppo.clone()
                };
                Some(Ppo::over(
                    critic_vars(&model),
                    &fixed,
                    seed.wrapping_add(4),
                )?)
            }
            _ => None,
        };
        let storage = Storage::new(
            config.run.steps_per_iteration,
            env.worlds(),
            env.actor_obs_len(),
            env.critic_obs_len(),
            env.action_len(),
        );
        Ok(Self {
            batch: StepBatch::new(env.worlds()),
            actor_obs: vec![0.0; env.worlds() * env.actor_obs_len()],
            critic_obs: vec![0.0; env.worlds() * env.critic_obs_len()],
            env,
            model,
            ppo,
            critic_warmup,
            config: config.clone(),
            storage,
            noise: ChaCha8Rng::seed_from_u64(seed.wrapping_add(3)),
            record: RunRecord::default(),
        })
    }

    /// Mean actions of the actor for `obs` (rows of actor observations).
    pub fn act_mean(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let rows = obs.len() / self.env.actor_obs_len();
        let x = Tensor::from_vec(obs.to_vec(), (rows, self.env.actor_obs_len()), &Device::Cpu)?;
        self.model
            .actor
            .forward_detached(&x)?
            .flatten_all()?
            .to_vec1()
    }

    /// Collect one rollout into the storage; returns the mean step reward.
    // One index walks the batch's outputs, the values and the storage together.
    #[allow(clippy::needless_range_loop)]
    fn collect(&mut self) -> Result<f64> {
        let (w, a, c, m) = (
            self.env.worlds(),
            self.env.actor_obs_len(),
            self.env.critic_obs_len(),
            self.env.action_len(),
        );
        let std = self.model.std()?;
        let log_std_sum: f32 = std.iter().map(|s| s.ln()).sum();
        let half_log_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        self.storage.std.copy_from_slice(&std);
        let mut reward_sum = 0.0f64;
        let gamma = self.config.ppo.gamma as f32;
        for t in 0..self.storage.steps {
            self.env.observe(&mut self.actor_obs, &mut self.critic_obs);
            let mean = self.act_mean(&self.actor_obs)?;
            let cx = Tensor::from_vec(self.critic_obs.clone(), (w, c), &Device::Cpu)?;
            let values: Vec<f32> = self
                .model
                .critic
                .forward_detached(&cx)?
                .flatten_all()?
                .to_vec1()?;
            let base = t * w;
            let mut actions = vec![0.0f32; w * m];
            for i in 0..w {
                let mut log_prob = -log_std_sum - m as f32 * half_log_2pi;
                for j in 0..m {
                    let z = gaussian(&mut self.noise);
                    actions[i * m + j] = mean[i * m + j] + std[j] * z;
                    log_prob -= 0.5 * z * z;
                }
                self.storage.log_probs[base + i] = log_prob;
            }
            let s = &mut self.storage;
            s.actor_obs[base * a..(base + w) * a].copy_from_slice(&self.actor_obs);
            s.critic_obs[base * c..(base + w) * c].copy_from_slice(&self.critic_obs);
            s.actions[base * m..(base + w) * m].copy_from_slice(&actions);
            s.means[base * m..(base + w) * m].copy_from_slice(&mean);
            s.values[base..base + w].copy_from_slice(&values);
            self.env.step(&actions, &mut self.batch);
            for i in 0..w {
                let timeout_bonus = if self.batch.timeouts[i] {
                    gamma * values[i]
                } else {
                    0.0
                };
                self.storage.rewards[base + i] = self.batch.rewards[i] + timeout_bonus;
                self.storage.dones[base + i] = f32::from(u8::from(self.batch.dones[i]));
                reward_sum += f64::from(self.batch.rewards[i]);
            }
        }
        self.env.observe(&mut self.actor_obs, &mut self.critic_obs);
        let cx = Tensor::from_vec(self.critic_obs.clone(), (w, c), &Device::Cpu)?;
        let last: Vec<f32> = self
            .model
            .critic
            .forward_detached(&cx)?
            .flatten_all()?
            .to_vec1()?;
        self.storage
            .compute_returns(&last, gamma, self.config.ppo.lam as f32);
        self.record.env_steps += (w * self.storage.steps) as u64;
        Ok(reward_sum / (w * self.storage.steps) as f64)
    }

    /// One PPO iteration: collect, update, record a curve row.
    pub fn iterate(&mut self) -> Result<&CurveRow> {
        let t0 = Instant::now();
        let mean_step_reward = self.collect()?;
        let collect_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let warming_up = self.record.iteration < self.config.package.critic_warmup_iterations;
        let stats = match self.critic_warmup.as_mut() {
            Some(critic) if warming_up => critic.update_critic(&self.model, &self.storage)?,
            _ => {
                self.critic_warmup = None;
                self.ppo.update(&self.model, &self.storage)?
            }
        };
        let learn_s = t1.elapsed().as_secs_f64();
        self.record.iteration += 1;
        let std = self.model.std()?;
        let row = CurveRow {
            iteration: self.record.iteration,
            env_steps: self.record.env_steps,
            wall_s: self.record.wall_s(),
            steps_per_s: (self.env.worlds() * self.storage.steps) as f64 / collect_s.max(1e-9),
            mean_step_reward,
            update: stats,
            mean_std: std.iter().map(|&s| f64::from(s)).sum::<f64>() / std.len() as f64,
            collect_s,
            learn_s,
            ..CurveRow::default()
        }
        .with_episodes(self.env.take_episode_stats());
        Ok(self.record.push(row))
    }

    /// Initialise the actor from the trained package `dir` (`policy.onnx` and its manifest)
    /// for a skill observing per `manifest`. The hidden and output layers must have the
    /// actor's shapes. The first layer's weights are carried over input by input through
    /// [`dribble_skills::ObservationPlan::correspondence`]: an input the package also observes
    /// keeps its weights (rescaled to this manifest's scale), a new one (the ball, another
    /// command) starts at zero, so the warm-started skill first acts as the package did. The
    /// critic, σ and the optimiser stay as they are.
    pub fn warm_start(&mut self, dir: &Path, manifest: &Manifest) -> std::io::Result<()> {
        let path = dir.join(crate::export::POLICY_FILE);
        let at = |p: &Path, m: String| std::io::Error::other(format!("{}: {m}", p.display()));
        let source_path = dir.join(MANIFEST_FILE);
        let source = Manifest::load(&source_path)
            .map_err(|e| at(&source_path, e.to_string()))
            .and_then(|m| Contract::compile(&m).map_err(|e| at(&source_path, e.to_string())))?;
        let target = Contract::compile(manifest).map_err(std::io::Error::other)?;
        let columns = target
            .plan
            .correspondence(&source.plan)
            .map_err(|m| at(&source_path, m))?;
        let layers = dribble_onnx::gemm_layers(&path).map_err(std::io::Error::other)?;
        if layers.len() != self.model.actor.layers.len() {
            return Err(at(
                &path,
                format!(
                    "{} Gemm layers, the actor has {}",
                    layers.len(),
                    self.model.actor.layers.len()
                ),
            ));
        }
        for (k, (layer, (w, b))) in layers.iter().zip(&self.model.actor.layers).enumerate() {
            let (fan_in, fan_out) = w.as_tensor().dims2().map_err(std::io::Error::other)?;
            let expected_in = if k == 0 { source.actor_len() } else { fan_in };
            if (layer.in_features, layer.out_features) != (expected_in, fan_out) {
                return Err(at(
                    &path,
                    format!(
                        "layer {k} is {} -> {}, the actor's is {expected_in} -> {fan_out}",
                        layer.in_features, layer.out_features
                    ),
                ));
            }
            let weight = if k == 0 {
                carry_columns(&layer.weight, layer.in_features, fan_out, &columns)
            } else {
                layer.weight.clone()
            };
            let weight = Tensor::from_vec(weight, (fan_out, fan_in), &Device::Cpu)
                .and_then(|t| t.t()?.contiguous())
                .map_err(std::io::Error::other)?;
            let bias = Tensor::from_vec(layer.bias.clone(), fan_out, &Device::Cpu)
                .map_err(std::io::Error::other)?;
            w.set(&weight).map_err(std::io::Error::other)?;
            b.set(&bias).map_err(std::io::Error::other)?;
        }
        Ok(())
    }
}

/// What `dribble-train`'s loop drives: a run that iterates, checkpoints, resumes and exports
/// (the skills' [`Trainer`] and the high level's
/// [`crate::high_level_ppo::HighLevelTrainer`]).
pub trait Learner {
    /// One iteration: collect, update, record a curve row.
    fn iterate(&mut self) -> Result<&CurveRow>;
    /// The run's counters, curves and clock.
    fn record(&self) -> &RunRecord;
    /// Iterations done.
    fn iteration(&self) -> usize {
        self.record().iteration
    }
    /// Environment steps so far.
    fn env_steps(&self) -> u64 {
        self.record().env_steps
    }
    /// Wall time of the run so far (earlier sessions included), s.
    fn wall_s(&self) -> f64 {
        self.record().wall_s()
    }
    /// The curves so far.
    fn curves(&self) -> &[CurveRow] {
        &self.record().curves
    }
    /// Write the weights, optimiser state and curves to `dir/checkpoint.*`.
    fn save_checkpoint(&self, dir: &Path) -> std::io::Result<()>;
    /// Continue from `dir`'s checkpoint.
    fn resume(&mut self, dir: &Path) -> std::io::Result<()>;
    /// The trained policy as its package's ONNX graph and the model file its manifest names.
    fn policy_graph(
        &self,
        name: &str,
    ) -> std::result::Result<(OnnxGraph, &'static str), ExportError>;
}

/// Write `vars` and `adam`'s state to `dir/checkpoint.safetensors` and `meta` to
/// `dir/checkpoint.json`, each through a temporary file and a rename.
pub(crate) fn write_checkpoint(
    dir: &Path,
    vars: Vec<(String, Var)>,
    adam: &Adam,
    meta: &CheckpointMeta,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut tensors: HashMap<String, Tensor> = vars
        .into_iter()
        .map(|(n, v)| (n, v.as_tensor().clone()))
        .collect();
    tensors.extend(adam.state());
    let weights = dir.join("checkpoint.safetensors");
    let tmp = dir.join("checkpoint.safetensors.tmp");
    candle_core::safetensors::save(&tensors, &tmp).map_err(std::io::Error::other)?;
    std::fs::rename(&tmp, &weights)?;
    let text = serde_json::to_string(meta).map_err(std::io::Error::other)?;
    std::fs::write(dir.join("checkpoint.json.tmp"), text)?;
    std::fs::rename(dir.join("checkpoint.json.tmp"), dir.join("checkpoint.json"))
}

/// Read `dir`'s checkpoint into `vars` and `adam` (its moments, step count and rate); returns
/// the saved counters and curves.
pub(crate) fn read_checkpoint(
    dir: &Path,
    vars: Vec<(String, Var)>,
    adam: &mut Adam,
) -> std::io::Result<CheckpointMeta> {
    let meta_text = std::fs::read_to_string(dir.join("checkpoint.json"))?;
    let meta: CheckpointMeta = serde_json::from_str(&meta_text).map_err(|e| {
        std::io::Error::other(format!("{}: {e}", dir.join("checkpoint.json").display()))
    })?;
    let path = dir.join("checkpoint.safetensors");
    let tensors = candle_core::safetensors::load(&path, &Device::Cpu)
        .map_err(|e| std::io::Error::other(format!("{}: {e}", path.display())))?;
    for (name, var) in vars {
        let t = tensors.get(&name).ok_or_else(|| {
            std::io::Error::other(format!("{}: no tensor '{name}'", path.display()))
        })?;
        var.set(t).map_err(|e| {
            std::io::Error::other(format!("{}: tensor '{name}': {e}", path.display()))
        })?;
    }
    adam.restore(&tensors, meta.adam_steps);
    adam.learning_rate = meta.learning_rate;
    Ok(meta)
}

/// The stream a resumed run continues from: `offset` past the seed, moved on by the iteration
/// (so a resumed run is itself reproducible, not bit-identical to an uninterrupted one).
pub(crate) fn resumed_seed(seed: u64, offset: u64, iteration: usize) -> u64 {
    seed.wrapping_add(offset)
        .wrapping_add(iteration as u64 * 7919)
}

impl<R: Rollout> Learner for Trainer<R> {
    fn iterate(&mut self) -> Result<&CurveRow> {
        Trainer::iterate(self)
    }

    fn record(&self) -> &RunRecord {
        &self.record
    }

    fn save_checkpoint(&self, dir: &Path) -> std::io::Result<()> {
        self.record
            .save(dir, self.model.named_vars(), &self.ppo.adam)
    }

    /// Weights, optimiser, counters and curves; the worlds start new episodes and the
    /// minibatch shuffle and the action noise continue from the seed moved on by the iteration.
    fn resume(&mut self, dir: &Path) -> std::io::Result<()> {
        let vars = self.model.named_vars();
        let iteration = self.record.resume(dir, vars, &mut self.ppo.adam)?;
        let seed = self.config.run.seed;
        self.ppo.reseed(resumed_seed(seed, 2, iteration));
        self.noise = ChaCha8Rng::seed_from_u64(resumed_seed(seed, 3, iteration));
        Ok(())
    }

    fn policy_graph(
        &self,
        name: &str,
    ) -> std::result::Result<(OnnxGraph, &'static str), ExportError> {
        Ok((actor_graph(&self.model.actor, name)?, POLICY_FILE))
    }
}

/// A first layer's weights (`fan_out` rows of `source_in`) laid out for new inputs: column `i`
/// is source column `j` times `ratio` where `columns[i]` is `Some((j, ratio))`, else zero.
fn carry_columns(
    weight: &[f32],
    source_in: usize,
    fan_out: usize,
    columns: &[Option<(usize, f32)>],
) -> Vec<f32> {
    let mut out = Vec::with_capacity(fan_out * columns.len());
    for row in weight.chunks_exact(source_in).take(fan_out) {
        out.extend(columns.iter().map(|c| c.map_or(0.0, |(j, r)| row[j] * r)));
    }
    out
}
