//! PPO as rsl_rl implements it: rollout storage, GAE with timeout bootstrapping, advantage
//! normalisation over the batch, minibatch epochs of the clipped surrogate plus the clipped
//! value loss minus the entropy bonus, the KL-adaptive learning rate, and gradient-norm
//! clipping before each Adam step. Two departures, for minibatches 16 times smaller than
//! rsl_rl's: the rate adapts once per update, not per minibatch, and the update stops early
//! once the KL passes twice its target (see [`Ppo::update`]).

use crate::config::PpoConfig;
use crate::model::{ActorCritic, Adam, Mlp, Result, gaussian_log_prob};
use candle_core::{D, DType, Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One iteration's transitions, time-major (`t * worlds + w`).
#[derive(Clone, Debug)]
pub struct Storage {
    /// Steps per world.
    pub steps: usize,
    /// Worlds.
    pub worlds: usize,
    /// Actor observation length.
    pub actor_len: usize,
    /// Critic observation length.
    pub critic_len: usize,
    /// Action length.
    pub action_len: usize,
    /// Actor observations.
    pub actor_obs: Vec<f32>,
    /// Critic observations.
    pub critic_obs: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<f32>,
    /// Their log probabilities under the acting policy.
    pub log_probs: Vec<f32>,
    /// The acting policy's means.
    pub means: Vec<f32>,
    /// The acting policy's σ (state-independent: one per action).
    pub std: Vec<f32>,
    /// Rewards (timeouts bootstrapped in).
    pub rewards: Vec<f32>,
    /// Episode ends.
    pub dones: Vec<f32>,
    /// Critic values at the time.
    pub values: Vec<f32>,
    /// GAE returns.
    pub returns: Vec<f32>,
    /// Normalised advantages.
    pub advantages: Vec<f32>,
}

impl Storage {
    /// Buffers for `steps × worlds` transitions.
    pub fn new(
        steps: usize,
        worlds: usize,
        actor_len: usize,
        critic_len: usize,
        action_len: usize,
    ) -> Self {
        let n = steps * worlds;
        Self {
            steps,
            worlds,
            actor_len,
            critic_len,
            action_len,
            actor_obs: vec![0.0; n * actor_len],
            critic_obs: vec![0.0; n * critic_len],
            actions: vec![0.0; n * action_len],
            log_probs: vec![0.0; n],
            means: vec![0.0; n * action_len],
            std: vec![0.0; action_len],
            rewards: vec![0.0; n],
            dones: vec![0.0; n],
            values: vec![0.0; n],
            returns: vec![0.0; n],
            advantages: vec![0.0; n],
        }
    }

    /// GAE(γ, λ) from the stored values and `last_values` (the critic at the state after the
    /// last step), then advantages normalised over the whole batch.
    pub fn compute_returns(&mut self, last_values: &[f32], gamma: f32, lam: f32) {
        let w = self.worlds;
        let mut next_advantage = vec![0.0f32; w];
        for t in (0..self.steps).rev() {
            for i in 0..w {
                let k = t * w + i;
                let next_value = if t + 1 == self.steps {
                    last_values[i]
                } else {
                    self.values[k + w]
                };
                let live = 1.0 - self.dones[k];
                let delta = self.rewards[k] + gamma * next_value * live - self.values[k];
                next_advantage[i] = delta + gamma * lam * live * next_advantage[i];
                self.returns[k] = next_advantage[i] + self.values[k];
            }
        }
        let n = self.returns.len() as f64;
        for k in 0..self.returns.len() {
            self.advantages[k] = self.returns[k] - self.values[k];
        }
        let mean = self.advantages.iter().map(|&a| f64::from(a)).sum::<f64>() / n;
        let var = self
            .advantages
            .iter()
            .map(|&a| (f64::from(a) - mean).powi(2))
            .sum::<f64>()
            / (n - 1.0).max(1.0);
        let std = var.sqrt() + 1e-8;
        for a in &mut self.advantages {
            *a = ((f64::from(*a) - mean) / std) as f32;
        }
    }

    /// The transitions at `indices` as tensors.
    pub fn minibatch(&self, indices: &[usize]) -> Result<Minibatch> {
        let gather = |src: &[f32], width: usize| -> Result<Tensor> {
            let mut out = Vec::with_capacity(indices.len() * width);
            for &k in indices {
                out.extend_from_slice(&src[k * width..(k + 1) * width]);
            }
            Tensor::from_vec(out, (indices.len(), width), &Device::Cpu)
        };
        let column = |src: &[f32]| -> Result<Tensor> {
            let out: Vec<f32> = indices.iter().map(|&k| src[k]).collect();
            Tensor::from_vec(out, indices.len(), &Device::Cpu)
        };
        Ok(Minibatch {
            actor_obs: gather(&self.actor_obs, self.actor_len)?,
            critic_obs: gather(&self.critic_obs, self.critic_len)?,
            actions: gather(&self.actions, self.action_len)?,
            old_log_prob: column(&self.log_probs)?,
            old_mean: gather(&self.means, self.action_len)?,
            old_std: Tensor::from_vec(self.std.clone(), self.action_len, &Device::Cpu)?,
            advantages: column(&self.advantages)?,
            returns: column(&self.returns)?,
            old_values: column(&self.values)?,
        })
    }
}

/// A minibatch as tensors.
#[derive(Clone, Debug)]
pub struct Minibatch {
    /// `[B, actor_len]`.
    pub actor_obs: Tensor,
    /// `[B, critic_len]`.
    pub critic_obs: Tensor,
    /// `[B, actions]`.
    pub actions: Tensor,
    /// `[B]`.
    pub old_log_prob: Tensor,
    /// `[B, actions]`.
    pub old_mean: Tensor,
    /// `[actions]`.
    pub old_std: Tensor,
    /// `[B]`.
    pub advantages: Tensor,
    /// `[B]`.
    pub returns: Tensor,
    /// `[B]`.
    pub old_values: Tensor,
}

impl Minibatch {
    /// The same batch in `dtype` (the finite-difference test runs in f64).
    pub fn to_dtype(&self, dtype: DType) -> Result<Self> {
        Ok(Self {
            actor_obs: self.actor_obs.to_dtype(dtype)?,
            critic_obs: self.critic_obs.to_dtype(dtype)?,
            actions: self.actions.to_dtype(dtype)?,
            old_log_prob: self.old_log_prob.to_dtype(dtype)?,
            old_mean: self.old_mean.to_dtype(dtype)?,
            old_std: self.old_std.to_dtype(dtype)?,
            advantages: self.advantages.to_dtype(dtype)?,
            returns: self.returns.to_dtype(dtype)?,
            old_values: self.old_values.to_dtype(dtype)?,
        })
    }
}

/// The loss of one minibatch and its parts.
pub struct Loss {
    /// surrogate + value_coef · value − entropy_coef · entropy (differentiable).
    pub total: Tensor,
    /// Clipped surrogate loss.
    pub surrogate: f64,
    /// (Clipped) value loss.
    pub value: f64,
    /// Mean entropy of the policy.
    pub entropy: f64,
    /// KL(old ‖ new), mean over the batch (not differentiated).
    pub kl: f64,
}

/// rsl_rl's PPO loss.
pub fn ppo_loss(model: &ActorCritic, mb: &Minibatch, cfg: &PpoConfig) -> Result<Loss> {
    let mean = model.actor.forward(&mb.actor_obs)?;
    let log_std = model.log_std.as_tensor();
    let log_prob = gaussian_log_prob(&mb.actions, &mean, log_std)?;
    let ratio = (log_prob - &mb.old_log_prob)?.exp()?;
    let clip = cfg.clip_param;
    let surrogate = ratio.mul(&mb.advantages)?.neg()?;
    let clipped = ratio
        .clamp(1.0 - clip, 1.0 + clip)?
        .mul(&mb.advantages)?
        .neg()?;
    let surrogate_loss = surrogate.maximum(&clipped)?.mean_all()?;
    let value_loss = value_loss(&model.critic, mb, cfg)?;
    let entropy = gaussian_entropy(log_std)?;
    let total = ((&surrogate_loss + (&value_loss * cfg.value_loss_coef)?)?
        - (&entropy * cfg.entropy_coef)?)?;
    let kl = kl_divergence(&mb.old_mean, &mb.old_std, &mean.detach(), &log_std.detach())?;
    Ok(Loss {
        total,
        surrogate: scalar(&surrogate_loss)?,
        value: scalar(&value_loss)?,
        entropy: scalar(&entropy)?,
        kl,
    })
}

/// The entropy of the diagonal Gaussian with log standard deviations `log_std`, nats.
fn gaussian_entropy(log_std: &Tensor) -> Result<Tensor> {
    log_std
        .affine(1.0, 0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln())?
        .sum_all()
}

/// The critic's variables of `model`, in [`ActorCritic::named_vars`]' order.
pub fn critic_vars(model: &ActorCritic) -> Vec<(String, Var)> {
    model
        .named_vars()
        .into_iter()
        .filter(|(name, _)| name.starts_with("critic."))
        .collect()
}

/// rsl_rl's value loss: squared error to the returns, optionally clipped like the surrogate
/// around the values the rollout stored.
pub fn value_loss(critic: &Mlp, mb: &Minibatch, cfg: &PpoConfig) -> Result<Tensor> {
    let clip = cfg.clip_param;
    let value = critic.forward(&mb.critic_obs)?.squeeze(D::Minus1)?;
    if cfg.use_clipped_value_loss {
        let v_clipped = (&mb.old_values + (value.sub(&mb.old_values)?.clamp(-clip, clip))?)?;
        let a = value.sub(&mb.returns)?.sqr()?;
        let b = v_clipped.sub(&mb.returns)?.sqr()?;
        a.maximum(&b)?.mean_all()
    } else {
        value.sub(&mb.returns)?.sqr()?.mean_all()
    }
}

/// A tensor's single value.
pub fn scalar(t: &Tensor) -> Result<f64> {
    t.to_dtype(DType::F64)?.to_scalar::<f64>()
}

/// KL(old ‖ new) of diagonal Gaussians, summed over actions, mean over the batch.
fn kl_divergence(
    old_mean: &Tensor,
    old_std: &Tensor,
    mean: &Tensor,
    log_std: &Tensor,
) -> Result<f64> {
    let std = log_std.exp()?;
    let log_ratio = log_std.sub(&old_std.log()?)?;
    let num = mean.sub(old_mean)?.sqr()?.broadcast_add(&old_std.sqr()?)?;
    let per = num
        .broadcast_div(&(std.sqr()? * 2.0)?)?
        .broadcast_add(&log_ratio)?
        .affine(1.0, -0.5)?;
    scalar(&per.sum(D::Minus1)?.mean_all()?)
}

/// Means of one update's losses.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UpdateStats {
    /// Surrogate loss.
    pub surrogate: f64,
    /// Value loss.
    pub value: f64,
    /// Entropy.
    pub entropy: f64,
    /// KL.
    pub kl: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean gradient norm before clipping.
    pub grad_norm: f64,
}

/// The optimiser side of PPO: epochs of shuffled minibatches.
pub struct Ppo {
    /// Hyperparameters.
    pub config: PpoConfig,
    /// The optimiser.
    pub adam: Adam,
    rng: ChaCha8Rng,
}

impl Ppo {
    /// PPO over `model`'s variables, minibatches shuffled from `seed`.
    pub fn new(model: &ActorCritic, config: &PpoConfig, seed: u64) -> Result<Self> {
        Self::over(model.named_vars(), config, seed)
    }

    /// PPO's optimiser over any named variables (the high level's two-headed network).
    pub fn over(vars: Vec<(String, Var)>, config: &PpoConfig, seed: u64) -> Result<Self> {
        Ok(Self {
            adam: Adam::new(vars, config.learning_rate)?,
            config: config.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// Reseed the minibatch shuffle (resume).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// One update over `storage`: up to `learning_epochs` passes of `mini_batches` steps,
    /// ending early once the KL passes twice its target.
    pub fn update(&mut self, model: &ActorCritic, storage: &Storage) -> Result<UpdateStats> {
        let vars: Vec<Var> = model.named_vars().into_iter().map(|(_, v)| v).collect();
        let config = self.config.clone();
        self.epochs(&vars, storage.steps * storage.worlds, |chunk| {
            ppo_loss(model, &storage.minibatch(chunk)?, &config)
        })
    }

    /// One update of the critic alone, for a `Ppo` built by [`Ppo::over`] on [`critic_vars`]:
    /// the value loss over the same epochs and minibatches; the actor and σ are not touched.
    pub fn update_critic(&mut self, model: &ActorCritic, storage: &Storage) -> Result<UpdateStats> {
        let vars: Vec<Var> = critic_vars(model).into_iter().map(|(_, v)| v).collect();
        let config = self.config.clone();
        let entropy = scalar(&gaussian_entropy(model.log_std.as_tensor())?)?;
        self.epochs(&vars, storage.steps * storage.worlds, |chunk| {
            let value = value_loss(&model.critic, &storage.minibatch(chunk)?, &config)?;
            Ok(Loss {
                total: (&value * config.value_loss_coef)?,
                surrogate: 0.0,
                value: scalar(&value)?,
                entropy,
                kl: 0.0,
            })
        })
    }

    /// The update loop over `n` stored transitions for any loss of a minibatch's indices:
    /// shuffled minibatches, gradient-norm clipping, Adam on `vars`, the early stop and the
    /// once-per-update rate rule.
    pub fn epochs(
        &mut self,
        vars: &[Var],
        n: usize,
        mut loss_of: impl FnMut(&[usize]) -> Result<Loss>,
    ) -> Result<UpdateStats> {
        let size = n / self.config.mini_batches;
        let mut stats = UpdateStats::default();
        let mut count = 0.0;
        let mut moved_kl = 0.0;
        'epochs: for _ in 0..self.config.learning_epochs {
            let mut order: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                let j = self.rng.random_range(0..=i);
                order.swap(i, j);
            }
            for chunk in order.chunks(size).take(self.config.mini_batches) {
                let loss = loss_of(chunk)?;
                moved_kl = loss.kl;
                if self.kl_too_far(loss.kl) && count > 0.0 {
                    break 'epochs;
                }
                let grads = loss.total.backward()?;
                let mut list = Vec::with_capacity(vars.len());
                let mut square = 0.0f64;
                for v in vars {
                    // A variable's gradient still records the ops that built it (candle detaches
                    // only intermediate gradients); detached, the optimiser state does not chain
                    // every earlier minibatch's graph.
                    let g = match grads.get(v.as_tensor()) {
                        Some(g) => g.detach(),
                        None => v.as_tensor().zeros_like()?,
                    };
                    square += scalar(&g.sqr()?.sum_all()?)?;
                    list.push(g);
                }
                let norm = square.sqrt();
                if norm > self.config.max_grad_norm {
                    let factor = self.config.max_grad_norm / (norm + 1e-6);
                    for g in &mut list {
                        *g = (&*g * factor)?;
                    }
                }
                self.adam.step(&list)?;
                stats.surrogate += loss.surrogate;
                stats.value += loss.value;
                stats.entropy += loss.entropy;
                stats.kl += loss.kl;
                stats.grad_norm += norm;
                count += 1.0;
            }
        }
        self.adapt_learning_rate(moved_kl);
        stats.surrogate /= count;
        stats.value /= count;
        stats.entropy /= count;
        stats.kl /= count;
        stats.grad_norm /= count;
        stats.learning_rate = self.adam.learning_rate;
        Ok(stats)
    }

    /// The policy has moved past the trust region: the update ends here (target-KL early
    /// stopping, as Spinning Up and Stable-Baselines3 do).
    fn kl_too_far(&self, kl: f64) -> bool {
        self.config.desired_kl > 0.0 && kl > 2.0 * self.config.desired_kl
    }

    /// rsl_rl's adaptive rule (÷1.5 above 2× the target KL, ×1.5 below half of it), applied
    /// once per update to how far the update moved the policy. rsl_rl applies it before every
    /// minibatch; with its 24k-sample minibatches the estimate is smooth, with ours (1–2k) it
    /// is not. Measured on loco_fast: per minibatch without a stop, one noisy step past 2× the
    /// target made every later minibatch of the iteration divide the rate again (at the 1e-5
    /// floor after 12 % of 661 iterations, tracking flat after 4 M steps); per minibatch with
    /// the stop, the rate rose on every update's first minibatch (whose KL is 0 by
    /// construction) until most updates stopped after two steps, so the critic trained two
    /// steps per iteration (tracking flat from 0.6 to 2.6 M steps). Once per update, the rate
    /// settles where the whole update moves the policy by about the target.
    fn adapt_learning_rate(&mut self, kl: f64) {
        let target = self.config.desired_kl;
        if target <= 0.0 {
            return;
        }
        let lr = &mut self.adam.learning_rate;
        if kl > 2.0 * target {
            *lr = (*lr / 1.5).max(1e-5);
        } else if kl < 0.5 * target && kl > 0.0 {
            *lr = (*lr * 1.5).min(1e-2);
        }
    }
}
