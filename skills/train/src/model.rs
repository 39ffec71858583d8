//! The actor-critic (ELU MLPs, a Gaussian policy with a learned log-std per action) and Adam,
//! on candle's CPU tensors and reverse-mode autodiff.
//!
//! Weights are drawn from the run's seeded ChaCha8 stream (PyTorch's `nn.Linear` bounds,
//! ±1/√fan_in), not from candle's generator, so a seed fixes the initial network.

use candle_core::{D, Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// candle's error type.
pub type Result<T> = candle_core::Result<T>;

/// A fully connected ELU network; no activation after the last layer.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// Per layer: weight `[in, out]` and bias `[out]`.
    pub layers: Vec<(Var, Var)>,
}

impl Mlp {
    /// `input → hidden… → output`, the last layer's weights scaled by `output_gain`.
    pub fn new(
        input: usize,
        hidden: &[usize],
        output: usize,
        output_gain: f32,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let mut widths = vec![input];
        widths.extend_from_slice(hidden);
        widths.push(output);
        let mut layers = Vec::new();
        for (k, pair) in widths.windows(2).enumerate() {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let gain = if k + 2 == widths.len() {
                output_gain
            } else {
                1.0
            };
            let bound = 1.0 / (fan_in as f32).sqrt();
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| gain * rng.random_range(-bound..=bound))
                .collect();
            let b: Vec<f32> = (0..fan_out)
                .map(|_| gain * rng.random_range(-bound..=bound))
                .collect();
            layers.push((
                Var::from_tensor(&Tensor::from_vec(w, (fan_in, fan_out), &Device::Cpu)?)?,
                Var::from_tensor(&Tensor::from_vec(b, fan_out, &Device::Cpu)?)?,
            ));
        }
        Ok(Self { layers })
    }

    /// Forward pass recording the graph (for training).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false)
    }

    /// Forward pass without autodiff bookkeeping (rollouts).
    pub fn forward_detached(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true)
    }

    fn run(&self, x: &Tensor, detached: bool) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (k, (w, b)) in self.layers.iter().enumerate() {
            let (w, b) = if detached {
                (w.as_tensor().detach(), b.as_tensor().detach())
            } else {
                (w.as_tensor().clone(), b.as_tensor().clone())
            };
            h = h.matmul(&w)?.broadcast_add(&b)?;
            if k != last {
                h = h.elu(1.0)?;
            }
        }
        Ok(h)
    }

    /// Per layer: weight row-major `[out][in]` (nn.Linear's layout) and bias.
    pub fn export_layers(&self) -> Result<Vec<(Vec<f32>, Vec<f32>)>> {
        self.layers
            .iter()
            .map(|(w, b)| {
                Ok((
                    w.as_tensor().t()?.contiguous()?.flatten_all()?.to_vec1()?,
                    b.as_tensor().to_vec1()?,
                ))
            })
            .collect()
    }
}

/// Actor, critic and the policy's log standard deviation.
#[derive(Clone, Debug)]
pub struct ActorCritic {
    /// Mean action from the actor observation.
    pub actor: Mlp,
    /// Value from the critic observation.
    pub critic: Mlp,
    /// log σ per action.
    pub log_std: Var,
}

impl ActorCritic {
    /// A seeded network.
    pub fn new(
        actor_obs: usize,
        critic_obs: usize,
        actions: usize,
        actor_hidden: &[usize],
        critic_hidden: &[usize],
        init_std: f64,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ok(Self {
            actor: Mlp::new(actor_obs, actor_hidden, actions, 0.1, &mut rng)?,
            critic: Mlp::new(critic_obs, critic_hidden, 1, 1.0, &mut rng)?,
            log_std: Var::from_tensor(&Tensor::full(init_std.ln() as f32, actions, &Device::Cpu)?)?,
        })
    }

    /// Every trained variable with a stable name (checkpoints, the optimiser).
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut out = Vec::new();
        for (net, mlp) in [("actor", &self.actor), ("critic", &self.critic)] {
            for (k, (w, b)) in mlp.layers.iter().enumerate() {
                out.push((format!("{net}.{k}.weight"), w.clone()));
                out.push((format!("{net}.{k}.bias"), b.clone()));
            }
        }
        out.push(("log_std".to_string(), self.log_std.clone()));
        out
    }

    /// Current σ per action.
    pub fn std(&self) -> Result<Vec<f32>> {
        self.log_std.as_tensor().exp()?.to_vec1()
    }
}

/// Sum over the last axis of a Gaussian's log density of `actions`.
pub fn gaussian_log_prob(actions: &Tensor, mean: &Tensor, log_std: &Tensor) -> Result<Tensor> {
    let std = log_std.exp()?;
    let z = actions.sub(mean)?.broadcast_div(&std)?;
    let per = z
        .sqr()?
        .affine(-0.5, -0.5 * (2.0 * std::f64::consts::PI).ln())?
        .broadcast_sub(log_std)?;
    per.sum(D::Minus1)
}

/// Adam (PyTorch's: bias-corrected moments, ε outside the square root).
pub struct Adam {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    /// Learning rate.
    pub learning_rate: f64,
}

impl Adam {
    /// Optimise `vars`.
    pub fn new(vars: Vec<(String, Var)>, learning_rate: f64) -> Result<Self> {
        let m = vars
            .iter()
            .map(|(_, v)| v.as_tensor().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            v: m.clone(),
            m,
            vars,
            step: 0,
            learning_rate,
        })
    }

    /// One step with `grads` (same order as the variables) already clipped.
    pub fn step(&mut self, grads: &[Tensor]) -> Result<()> {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        const EPS: f64 = 1e-8;
        self.step += 1;
        let c1 = 1.0 - B1.powi(self.step as i32);
        let c2 = 1.0 - B2.powi(self.step as i32);
        for (k, g) in grads.iter().enumerate() {
            let g = g.detach();
            self.m[k] = ((&self.m[k] * B1)? + (&g * (1.0 - B1))?)?.detach();
            self.v[k] = ((&self.v[k] * B2)? + (g.sqr()? * (1.0 - B2))?)?.detach();
            let denom = ((&self.v[k] / c2)?.sqrt()? + EPS)?;
            let update = ((&self.m[k] / c1)? / denom)?;
            let var = &self.vars[k].1;
            var.set(&(var.as_tensor() - (update * self.learning_rate)?)?)?;
        }
        Ok(())
    }

    /// Moments and step count by name (checkpoints).
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (k, (name, _)) in self.vars.iter().enumerate() {
            out.insert(format!("adam.m.{name}"), self.m[k].clone());
            out.insert(format!("adam.v.{name}"), self.v[k].clone());
        }
        out
    }

    /// Restore moments (a checkpoint's [`Adam::state`]) and the step count.
    pub fn restore(&mut self, tensors: &HashMap<String, Tensor>, step: u64) {
        for (k, (name, _)) in self.vars.iter().enumerate() {
            if let Some(m) = tensors.get(&format!("adam.m.{name}")) {
                self.m[k] = m.clone();
            }
            if let Some(v) = tensors.get(&format!("adam.v.{name}")) {
                self.v[k] = v.clone();
            }
        }
        self.step = step;
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }
}
