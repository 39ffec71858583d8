//! Training the high level: a two-headed actor (the paper's shared ELU MLP, a softmax head over
//! the skills and a tanh command head with a learned, state-independent σ) and a critic, updated
//! by DSF-PO ([`crate::dsfpo`]) or, as its baseline, standard PPO on the same joint action (the
//! skill's ratio times the whole command's Gaussian ratio: DSF-PO with every command dim weighted
//! 1). Both use [`Ppo::epochs`]: the same minibatches, clipping, value loss, Adam, early stop and
//! learning-rate rule as the low-level skills.
//!
//! The action a world receives is `[skill, c0 … c4]` ([`crate::high_level`]): the sampled
//! skill's index and the sampled command in tanh units (the environment clips it to ±1). The
//! entropy bonus is the skill distribution's entropy plus the command Gaussian's.
//!
//! [`HighLevelTrainer`] is a [`Learner`]: `dribble-train` runs it with the same loop, curves,
//! checkpoints, resume and package export as the skills; its package's `actor.onnx` gives the
//! runtime `skill_probs` (softmax) and `command` (tanh).

use crate::config::{PpoConfig, TrainConfig};
use crate::dsfpo::{HighLevelBatch, clipped_surrogate, group_mask, log_ratio, skill_log_probs};
use crate::export::{ExportError, high_level_graph};
use crate::model::{Mlp, Result};
use crate::ppo::{Loss, Minibatch, Ppo, Storage, UpdateStats, scalar, value_loss};
use crate::rollout::{Rollout, StepBatch};
use crate::trainer::{CurveRow, Learner, RunRecord, resumed_seed};
use candle_core::{D, DType, Device, Tensor, Var};
use dribble_onnx::author::OnnxGraph;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

/// Which policy update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    /// DSF-PO: each command group's ratio weighted by its skills' probability (detached or
    /// not, see [`crate::dsfpo`]).
    DsfPo {
        /// Detach the skill probabilities that weight the command ratios.
        detach_weights: bool,
    },
    /// Standard PPO on the joint action.
    Ppo,
}

/// The high level's network.
#[derive(Clone, Debug)]
pub struct HighLevelActorCritic {
    /// The shared MLP (its output is the last hidden layer, ELU applied).
    pub trunk: Mlp,
    /// Skill logits from the trunk.
    pub skill_head: Mlp,
    /// Command pre-activations from the trunk (the mean is their tanh).
    pub command_head: Mlp,
    /// log σ per command dim.
    pub log_std: Var,
    /// Value from the critic observation.
    pub critic: Mlp,
}

impl HighLevelActorCritic {
    /// A seeded network: `hidden` is the shared MLP (the paper's 512-256-128).
    pub fn new(
        actor_obs: usize,
        critic_obs: usize,
        skills: usize,
        commands: usize,
        hidden: &[usize],
        init_std: f64,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (last, inner) = hidden.split_last().expect("at least one hidden layer");
        Ok(Self {
            trunk: Mlp::new(actor_obs, inner, *last, 1.0, &mut rng)?,
            skill_head: Mlp::new(*last, &[], skills, 0.1, &mut rng)?,
            command_head: Mlp::new(*last, &[], commands, 0.1, &mut rng)?,
            log_std: Var::from_tensor(&Tensor::full(
                init_std.ln() as f32,
                commands,
                &Device::Cpu,
            )?)?,
            critic: Mlp::new(critic_obs, hidden, 1, 1.0, &mut rng)?,
        })
    }

    /// Skill logits `[B, skills]` and command means `[B, commands]` (recording the graph).
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.trunk.forward(x)?.elu(1.0)?;
        Ok((
            self.skill_head.forward(&h)?,
            self.command_head.forward(&h)?.tanh()?,
        ))
    }

    /// The same without autodiff bookkeeping (rollouts).
    pub fn forward_detached(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.trunk.forward_detached(x)?.elu(1.0)?;
        Ok((
            self.skill_head.forward_detached(&h)?,
            self.command_head.forward_detached(&h)?.tanh()?,
        ))
    }

    /// Every trained variable with a stable name.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut out = Vec::new();
        for (net, mlp) in [
            ("trunk", &self.trunk),
            ("skill_head", &self.skill_head),
            ("command_head", &self.command_head),
            ("critic", &self.critic),
        ] {
            for (k, (w, b)) in mlp.layers.iter().enumerate() {
                out.push((format!("{net}.{k}.weight"), w.clone()));
                out.push((format!("{net}.{k}.bias"), b.clone()));
            }
        }
        out.push(("log_std".to_string(), self.log_std.clone()));
        out
    }
}

/// One minibatch's high-level loss: the clipped surrogate on DSF-PO's (or PPO's) ratio, the
/// value loss, the two entropies, and KL(old ‖ new) estimated from the ratio.
pub fn high_level_loss(
    model: &HighLevelActorCritic,
    mb: &Minibatch,
    batch: &HighLevelBatch,
    mask: &Tensor,
    update: Update,
    cfg: &PpoConfig,
) -> Result<Loss> {
    let (logits, mean) = model.forward(&mb.actor_obs)?;
    let log_std = model.log_std.as_tensor();
    let (weights_mask, detach) = match update {
        Update::DsfPo { detach_weights } => (mask.clone(), detach_weights),
        Update::Ppo => (mask.ones_like()?, true),
    };
    let lr = log_ratio(&logits, &mean, log_std, batch, &weights_mask, detach)?;
    let surrogate = clipped_surrogate(&lr, &batch.advantages, cfg.clip_param)?;
    let value = value_loss(&model.critic, mb, cfg)?;
    let log_p = skill_log_probs(&logits)?;
    let skill_entropy = log_p
        .exp()?
        .mul(&log_p)?
        .sum(D::Minus1)?
        .neg()?
        .mean_all()?;
    let command_entropy = log_std
        .affine(1.0, 0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln())?
        .sum_all()?;
    let entropy = (skill_entropy + command_entropy)?;
    let total = ((&surrogate + (&value * cfg.value_loss_coef)?)? - (&entropy * cfg.entropy_coef)?)?;
    // k3: E[(r − 1) − log r] ≥ 0, an unbiased estimate of KL(old ‖ new) from samples of old.
    let lr = lr.detach();
    let kl = scalar(&lr.exp()?.affine(1.0, -1.0)?.sub(&lr)?.mean_all()?)?;
    Ok(Loss {
        total,
        surrogate: scalar(&surrogate)?,
        value: scalar(&value)?,
        entropy: scalar(&entropy)?,
        kl,
    })
}

/// The high level's rollout storage: PPO's (observations, values, rewards, returns,
/// advantages, the action `[skill, command]`, the chosen skill's log π in `log_probs`) plus the
/// command's log density per dim.
pub struct HighLevelStorage {
    /// The shared part.
    pub storage: Storage,
    /// log N_old(c_d) per transition and command dim.
    pub command_log_probs: Vec<f32>,
    commands: usize,
}

impl HighLevelStorage {
    /// The transitions at `indices` as DSF-PO's batch.
    pub fn batch(&self, indices: &[usize], advantages: &Tensor) -> Result<HighLevelBatch> {
        let m = self.storage.action_len;
        let skill: Vec<u32> = indices
            .iter()
            .map(|&k| self.storage.actions[k * m] as u32)
            .collect();
        let mut command = Vec::with_capacity(indices.len() * self.commands);
        let mut old_command = Vec::with_capacity(indices.len() * self.commands);
        for &k in indices {
            command.extend_from_slice(&self.storage.actions[k * m + 1..(k + 1) * m]);
            old_command.extend_from_slice(
                &self.command_log_probs[k * self.commands..(k + 1) * self.commands],
            );
        }
        let n = indices.len();
        let old_skill: Vec<f32> = indices.iter().map(|&k| self.storage.log_probs[k]).collect();
        Ok(HighLevelBatch {
            skill: Tensor::from_vec(skill, n, &Device::Cpu)?,
            command: Tensor::from_vec(command, (n, self.commands), &Device::Cpu)?,
            old_skill_log_prob: Tensor::from_vec(old_skill, n, &Device::Cpu)?,
            old_command_log_prob: Tensor::from_vec(old_command, (n, self.commands), &Device::Cpu)?,
            advantages: advantages.clone(),
        })
    }
}

/// A high-level training run over a rollout (collect and update; see the module docs for what
/// is not here yet).
pub struct HighLevelTrainer<R: Rollout> {
    /// The worlds.
    pub env: R,
    /// The network.
    pub model: HighLevelActorCritic,
    /// The optimiser and its loop.
    pub ppo: Ppo,
    /// Which update.
    pub update: Update,
    mask: Tensor,
    storage: HighLevelStorage,
    noise: ChaCha8Rng,
    batch: StepBatch,
    gamma: f32,
    lam: f32,
    seed: u64,
    /// Iterations, decisions, curves and clock.
    pub record: RunRecord,
}

impl<R: Rollout> HighLevelTrainer<R> {
    /// A fresh run of `config` (its network, PPO, steps per iteration and seed):
    /// `groups[j]` are the command dims skill `j` reads.
    pub fn new(env: R, groups: &[&[usize]], config: &TrainConfig, update: Update) -> Result<Self> {
        let (hidden, init_std) = (&config.network.actor_hidden, config.network.init_std);
        let (ppo, steps, seed) = (&config.ppo, config.run.steps_per_iteration, config.run.seed);
        let commands = env.action_len() - 1;
        let model = HighLevelActorCritic::new(
            env.actor_obs_len(),
            env.critic_obs_len(),
            groups.len(),
            commands,
            hidden,
            init_std,
            seed.wrapping_add(1),
        )?;
        let storage = Storage::new(
            steps,
            env.worlds(),
            env.actor_obs_len(),
            env.critic_obs_len(),
            env.action_len(),
        );
        let like = Tensor::zeros(1, DType::F32, &Device::Cpu)?;
        Ok(Self {
            batch: StepBatch::new(env.worlds()),
            mask: group_mask(groups, commands, &like)?,
            ppo: Ppo::over(model.named_vars(), ppo, seed.wrapping_add(2))?,
            storage: HighLevelStorage {
                command_log_probs: vec![0.0; steps * env.worlds() * commands],
                storage,
                commands,
            },
            model,
            update,
            noise: ChaCha8Rng::seed_from_u64(seed.wrapping_add(3)),
            gamma: ppo.gamma as f32,
            lam: ppo.lam as f32,
            env,
            seed,
            record: RunRecord::default(),
        })
    }

    /// Skill probabilities `[worlds × skills]` and command means of the actor for `obs`.
    pub fn act(&self, obs: &[f32]) -> Result<(Vec<f32>, Vec<f32>)> {
        let rows = obs.len() / self.env.actor_obs_len();
        let x = Tensor::from_vec(obs.to_vec(), (rows, self.env.actor_obs_len()), &Device::Cpu)?;
        let (logits, mean) = self.model.forward_detached(&x)?;
        let p = skill_log_probs(&logits)?.exp()?;
        Ok((p.flatten_all()?.to_vec1()?, mean.flatten_all()?.to_vec1()?))
    }

    fn values(&self, critic_obs: &[f32]) -> Result<Vec<f32>> {
        let w = self.env.worlds();
        let cx = Tensor::from_vec(critic_obs.to_vec(), (w, critic_obs.len() / w), &Device::Cpu)?;
        self.model
            .critic
            .forward_detached(&cx)?
            .flatten_all()?
            .to_vec1()
    }

    /// Sample every world's action from the acting policy into step `t` of the storage.
    fn sample(&mut self, t: usize, probs: &[f32], mean: &[f32], std: &[f32]) -> Vec<f32> {
        let (w, m, c) = (
            self.env.worlds(),
            self.env.action_len(),
            self.storage.commands,
        );
        let skills = probs.len() / w;
        let half_log_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        let mut actions = vec![0.0f32; w * m];
        for i in 0..w {
            let p = &probs[i * skills..(i + 1) * skills];
            let mut pick = self.noise.random::<f32>();
            let k = p
                .iter()
                .position(|&q| {
                    pick -= q;
                    pick < 0.0
                })
                .unwrap_or(skills - 1);
            let k_step = t * w + i;
            actions[i * m] = k as f32;
            self.storage.storage.log_probs[k_step] = p[k].max(1e-12).ln();
            for d in 0..c {
                let z = crate::trainer::gaussian(&mut self.noise);
                actions[i * m + 1 + d] = mean[i * c + d] + std[d] * z;
                self.storage.command_log_probs[k_step * c + d] =
                    -0.5 * z * z - std[d].ln() - half_log_2pi;
            }
        }
        actions
    }

    /// Collect one rollout; returns the mean reward per decision.
    // One index walks the batch's outputs, the values and the storage together.
    #[allow(clippy::needless_range_loop)]
    fn collect(&mut self) -> Result<f64> {
        let (w, a, cl, m) = (
            self.env.worlds(),
            self.env.actor_obs_len(),
            self.env.critic_obs_len(),
            self.env.action_len(),
        );
        let std: Vec<f32> = self.model.log_std.as_tensor().exp()?.to_vec1()?;
        let (mut actor, mut critic) = (vec![0.0; w * a], vec![0.0; w * cl]);
        let mut reward_sum = 0.0f64;
        for t in 0..self.storage.storage.steps {
            self.env.observe(&mut actor, &mut critic);
            let (probs, mean) = self.act(&actor)?;
            let values = self.values(&critic)?;
            let actions = self.sample(t, &probs, &mean, &std);
            let base = t * w;
            let s = &mut self.storage.storage;
            s.actor_obs[base * a..(base + w) * a].copy_from_slice(&actor);
            s.critic_obs[base * cl..(base + w) * cl].copy_from_slice(&critic);
            s.actions[base * m..(base + w) * m].copy_from_slice(&actions);
            s.values[base..base + w].copy_from_slice(&values);
            self.env.step(&actions, &mut self.batch);
            for i in 0..w {
                let bootstrap = if self.batch.timeouts[i] {
                    self.gamma * values[i]
                } else {
                    0.0
                };
                s.rewards[base + i] = self.batch.rewards[i] + bootstrap;
                s.dones[base + i] = f32::from(u8::from(self.batch.dones[i]));
                reward_sum += f64::from(self.batch.rewards[i]);
            }
        }
        self.env.observe(&mut actor, &mut critic);
        let last = self.values(&critic)?;
        self.storage
            .storage
            .compute_returns(&last, self.gamma, self.lam);
        let n = w * self.storage.storage.steps;
        self.record.env_steps += n as u64;
        Ok(reward_sum / n as f64)
    }

    /// One update over the stored rollout.
    fn learn(&mut self) -> Result<UpdateStats> {
        let vars: Vec<Var> = self
            .model
            .named_vars()
            .into_iter()
            .map(|(_, v)| v)
            .collect();
        let s = &self.storage;
        let (model, mask, update) = (&self.model, &self.mask, self.update);
        let cfg = self.ppo.config.clone();
        let n = s.storage.steps * s.storage.worlds;
        self.ppo.epochs(&vars, n, |chunk| {
            let mb = s.storage.minibatch(chunk)?;
            let batch = s.batch(chunk, &mb.advantages)?;
            high_level_loss(model, &mb, &batch, mask, update, &cfg)
        })
    }
}

impl<R: Rollout> Learner for HighLevelTrainer<R> {
    fn iterate(&mut self) -> Result<&CurveRow> {
        let t0 = Instant::now();
        let mean_step_reward = self.collect()?;
        let collect_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let update = self.learn()?;
        let learn_s = t1.elapsed().as_secs_f64();
        self.record.iteration += 1;
        let std: Vec<f32> = self.model.log_std.as_tensor().exp()?.to_vec1()?;
        let transitions = self.env.worlds() * self.storage.storage.steps;
        let row = CurveRow {
            iteration: self.record.iteration,
            env_steps: self.record.env_steps,
            wall_s: self.record.wall_s(),
            steps_per_s: transitions as f64 / collect_s.max(1e-9),
            mean_step_reward,
            update,
            mean_std: std.iter().map(|&s| f64::from(s)).sum::<f64>() / std.len() as f64,
            collect_s,
            learn_s,
            ..CurveRow::default()
        }
        .with_episodes(self.env.take_episode_stats());
        Ok(self.record.push(row))
    }

    fn record(&self) -> &RunRecord {
        &self.record
    }

    fn save_checkpoint(&self, dir: &Path) -> std::io::Result<()> {
        self.record
            .save(dir, self.model.named_vars(), &self.ppo.adam)
    }

    fn resume(&mut self, dir: &Path) -> std::io::Result<()> {
        let vars = self.model.named_vars();
        let iteration = self.record.resume(dir, vars, &mut self.ppo.adam)?;
        self.ppo.reseed(resumed_seed(self.seed, 2, iteration));
        self.noise = ChaCha8Rng::seed_from_u64(resumed_seed(self.seed, 3, iteration));
        Ok(())
    }

    fn policy_graph(
        &self,
        name: &str,
    ) -> std::result::Result<(OnnxGraph, &'static str), ExportError> {
        Ok((high_level_graph(&self.model, name)?, HIGH_LEVEL_POLICY_FILE))
    }
}

/// The high level's model file (the manifest template's `actor.onnx`).
pub const HIGH_LEVEL_POLICY_FILE: &str = "actor.onnx";
