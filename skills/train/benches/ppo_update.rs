//! One PPO update (5 epochs × 4 minibatches, loco_fast's network and batch: 256 worlds × 24
//! steps) in candle — the crate's own [`Ppo::update`] — and the same network, loss and Adam
//! written in burn (ndarray backend with autodiff), side by side on this machine: rounds
//! alternate the two, and the medians and their ratio are printed.
//!
//! `cargo bench -p dribble-train --features burn-bench --bench ppo_update [-- SAMPLES]`

use burn::backend::{Autodiff, NdArray};
use burn::tensor::{Tensor, TensorData};
use dribble_train::config::PpoConfig;
use dribble_train::model::ActorCritic;
use dribble_train::ppo::{Ppo, Storage};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

type Ad = Autodiff<NdArray<f32>>;
type Inner = NdArray<f32>;

/// loco_fast's actor input: 3 frames of 49 (configs/loco_fast.skill.toml).
const ACTOR_IN: usize = 147;
/// The newest frame and the 23 privileged values.
const CRITIC_IN: usize = 72;
const ACTIONS: usize = 12;
const HIDDEN: [usize; 2] = [128, 64];
const ROUNDS: usize = 5;
/// Linear layers per network (the hidden ones and the output).
const LAYERS: usize = HIDDEN.len() + 1;

fn config() -> PpoConfig {
    // rsl_rl's defaults at a fixed rate: both libraries run the same number of steps.
    PpoConfig {
        desired_kl: 0.0,
        ..PpoConfig::default()
    }
}

fn random_storage(samples: usize) -> Storage {
    let mut s = Storage::new(samples, 1, ACTOR_IN, CRITIC_IN, ACTIONS);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for v in [
        &mut s.actor_obs,
        &mut s.critic_obs,
        &mut s.actions,
        &mut s.means,
        &mut s.advantages,
        &mut s.returns,
        &mut s.values,
    ] {
        v.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
    }
    s.log_probs.iter_mut().for_each(|x| *x = -12.0);
    s.std = vec![1.0; ACTIONS];
    s
}

fn candle_update(storage: &Storage) -> f64 {
    let model = ActorCritic::new(ACTOR_IN, CRITIC_IN, ACTIONS, &HIDDEN, &HIDDEN, 1.0, 1).unwrap();
    let mut ppo = Ppo::new(&model, &config(), 2).unwrap();
    ppo.update(&model, storage).unwrap();
    let started = Instant::now();
    ppo.update(&model, storage).unwrap();
    started.elapsed().as_secs_f64()
}

/// The burn side: parameters as autodiff leaves, rebuilt after each Adam step.
struct BurnNet {
    params: Vec<Tensor<Ad, 2>>,
    m: Vec<Tensor<Inner, 2>>,
    v: Vec<Tensor<Inner, 2>>,
    step: i32,
}

fn leaf(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Tensor<Ad, 2> {
    let bound = 1.0 / (rows as f32).sqrt();
    let data: Vec<f32> = (0..rows * cols)
        .map(|_| rng.random_range(-bound..bound))
        .collect();
    Tensor::<Ad, 2>::from_data(TensorData::new(data, [rows, cols]), &Default::default())
        .require_grad()
}

impl BurnNet {
    fn new() -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut params = Vec::new();
        for (input, output) in [(ACTOR_IN, ACTIONS), (CRITIC_IN, 1)] {
            let mut widths = vec![input];
            widths.extend_from_slice(&HIDDEN);
            widths.push(output);
            for w in widths.windows(2) {
                params.push(leaf(w[0], w[1], &mut rng));
                params.push(leaf(1, w[1], &mut rng));
            }
        }
        params.push(Tensor::<Ad, 2>::zeros([1, ACTIONS], &Default::default()).require_grad());
        let m = params
            .iter()
            .map(|p| p.clone().inner().zeros_like())
            .collect::<Vec<_>>();
        Self {
            v: m.clone(),
            m,
            params,
            step: 0,
        }
    }

    fn mlp(&self, x: Tensor<Ad, 2>, first: usize) -> Tensor<Ad, 2> {
        let mut h = x;
        for k in 0..LAYERS {
            let w = self.params[first + 2 * k].clone();
            let b = self.params[first + 2 * k + 1].clone();
            h = h.matmul(w) + b;
            if k != LAYERS - 1 {
                let negative = h.clone().clamp_max(0.0).exp() - 1.0;
                h = h.clamp_min(0.0) + negative;
            }
        }
        h
    }

    fn step(&mut self, mb: &[Tensor<Ad, 2>; 6]) {
        let [obs, cobs, actions, old_logp, adv, ret] = mb.clone();
        let log_std = self.params[4 * LAYERS].clone();
        let mean = self.mlp(obs, 0);
        let z = (actions - mean) / log_std.clone().exp();
        let logp =
            (z.powf_scalar(2.0) * -0.5 - log_std.clone()).sum_dim(1) - 0.919 * ACTIONS as f32;
        let ratio = (logp - old_logp).exp();
        let surrogate = (ratio.clone() * adv.clone()).neg();
        let clipped = (ratio.clamp(0.8, 1.2) * adv).neg();
        let surrogate_loss = surrogate.max_pair(clipped).mean();
        let value = self.mlp(cobs, 2 * LAYERS);
        let value_loss = (value - ret).powf_scalar(2.0).mean();
        let entropy = (log_std + 1.419).sum();
        let loss = surrogate_loss + value_loss - entropy * 0.01;
        let grads = loss.backward();
        let g: Vec<Tensor<Inner, 2>> = self
            .params
            .iter()
            .map(|p| p.grad(&grads).expect("grad"))
            .collect();
        let norm: f32 = g
            .iter()
            .map(|t| t.clone().powf_scalar(2.0).sum().into_scalar())
            .sum::<f32>()
            .sqrt();
        let clip = if norm > 1.0 { 1.0 / norm } else { 1.0 };
        self.step += 1;
        let (c1, c2) = (1.0 - 0.9f32.powi(self.step), 1.0 - 0.999f32.powi(self.step));
        for k in 0..self.params.len() {
            let gk = g[k].clone() * clip;
            self.m[k] = self.m[k].clone() * 0.9 + gk.clone() * 0.1;
            self.v[k] = self.v[k].clone() * 0.999 + gk.powf_scalar(2.0) * 0.001;
            let update = (self.m[k].clone() / c1) / ((self.v[k].clone() / c2).sqrt() + 1e-8);
            let new = self.params[k].clone().inner() - update * 1e-3;
            self.params[k] = Tensor::from_inner(new).require_grad();
        }
    }
}

fn burn_minibatch(s: &Storage, idx: &[usize]) -> [Tensor<Ad, 2>; 6] {
    let gather = |src: &[f32], width: usize| {
        let data: Vec<f32> = idx
            .iter()
            .flat_map(|&k| src[k * width..(k + 1) * width].to_vec())
            .collect();
        Tensor::<Ad, 2>::from_data(
            TensorData::new(data, [idx.len(), width]),
            &Default::default(),
        )
    };
    [
        gather(&s.actor_obs, ACTOR_IN),
        gather(&s.critic_obs, CRITIC_IN),
        gather(&s.actions, ACTIONS),
        gather(&s.log_probs, 1),
        gather(&s.advantages, 1),
        gather(&s.returns, 1),
    ]
}

fn burn_update(storage: &Storage) -> f64 {
    let mut net = BurnNet::new();
    let n = storage.steps;
    let size = n / 4;
    let run = |net: &mut BurnNet| {
        for _ in 0..5 {
            for b in 0..4 {
                let idx: Vec<usize> = (b * size..(b + 1) * size).collect();
                net.step(&burn_minibatch(storage, &idx));
            }
        }
    };
    run(&mut net);
    let started = Instant::now();
    run(&mut net);
    started.elapsed().as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let samples = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(6_144);
    let storage = random_storage(samples);
    let (mut candle, mut burn) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        candle.push(candle_update(&storage));
        burn.push(burn_update(&storage));
    }
    let (candle_s, burn_s) = (median(candle), median(burn));
    let widths = HIDDEN.map(|w| w.to_string()).join("-");
    println!(
        "one PPO update, {samples} samples, 5 epochs x 4 minibatches, actor {ACTOR_IN}-{widths}-{ACTIONS}, critic {CRITIC_IN}-{widths}-1, median of {ROUNDS} alternating rounds"
    );
    println!("candle 0.9 (CPU)             {candle_s:>7.3} s");
    println!(
        "burn 0.19 (ndarray+autodiff) {burn_s:>7.3} s   ratio burn/candle {:.2}",
        burn_s / candle_s
    );
}
