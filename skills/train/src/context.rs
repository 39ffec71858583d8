//! The context estimator φ (the paper's §IV): an ELU MLP from the high level's own observation
//! history to an estimate z of what the robot cannot observe directly, trained supervised on
//! the simulator's ground truth and then frozen while the high level trains on `[history, z]`.
//!
//! The context ([`CONTEXT_LEN`] values, each scaled to order one) is the paper's list:
//! - terrain: the type, one-hot over flat, rough, ramp up, ramp down, stairs;
//! - local height: the base's height above the ground ((h − 0.27 m) × 10) and the ground's rise
//!   0.3 m ahead of the base along its heading (× 10);
//! - posture: roll and pitch (× 5);
//! - velocity: the base's linear velocity in its own frame, m/s;
//! - ball: its position (m) and velocity (m/s) in the base frame, exact, where the actor only
//!   sees the camera's held and noisy position.
//!
//! Samples come from the high-level worlds under an exploring behaviour: a uniformly random
//! skill and command held for `decision_hold_s` on average, over every bin of the box
//! curriculum (all terrain levels and ball commands), so φ has seen each terrain at each
//! level before the high level's curriculum reaches it. Each iteration's fresh samples are
//! first scored (the validation error and R² per group: they are unseen data), then learnt
//! for `epochs` epochs with [`Ppo::epochs`]' minibatches, gradient clip and Adam at a fixed
//! rate. The package is of kind `estimator` (its manifest is a template like the skills');
//! the high level's run names it in `[env.high_level] context_dir`.

use crate::body::Body;
use crate::config::{ContextConfig, PpoConfig, TrainConfig};
use crate::export::{ExportError, mlp_graph};
use crate::high_level::HighLevelEnv;
use crate::model::{Mlp, Result};
use crate::ppo::{Loss, Ppo, UpdateStats, scalar};
use crate::rollout::{Rollout, StepBatch};
use crate::trainer::{CurveRow, Learner, RunRecord, resumed_seed};
use candle_core::{Device, Tensor, Var};
use dribble_hal::roll_pitch_yaw_rad;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_hal_sim::{rotate, rotate_inverse};
use dribble_onnx::author::OnnxGraph;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

/// The context's groups and their sizes, in order.
pub const CONTEXT_GROUPS: [(&str, usize); 5] = [
    ("terrain", 5),
    ("height", 2),
    ("posture", 2),
    ("velocity", 3),
    ("ball", 6),
];

/// Values in the context.
pub const CONTEXT_LEN: usize = 18;

/// φ's model file (the estimator manifest template's).
pub const CONTEXT_MODEL_FILE: &str = "phi.onnx";

/// The terrain types, in the one-hot's order.
const TERRAINS: [TerrainKind; 5] = [
    TerrainKind::Flat,
    TerrainKind::Rough,
    TerrainKind::RampUp,
    TerrainKind::RampDown,
    TerrainKind::Stairs,
];

/// The ground truth of `body`'s context (see the module docs for the layout and scales).
pub(crate) fn truth(body: &Body, out: &mut [f32]) {
    let robot = &body.robot;
    let base = robot.base_state();
    let q = base.quaternion_wxyz;
    let p = base.position_m;
    let terrain = robot.terrain();
    let forward = rotate(q, [1.0, 0.0, 0.0]);
    let yaw = forward[1].atan2(forward[0]);
    let ahead = terrain.height_at(p[0] + 0.3 * yaw.cos(), p[1] + 0.3 * yaw.sin());
    let rise_m = ahead - terrain.height_at(p[0], p[1]);
    let [roll, pitch, _] = roll_pitch_yaw_rad(q);
    let v = rotate_inverse(q, base.linear_velocity_m_s);
    let (ball_p, ball_v) = robot.ball_state().map_or(([0.0; 3], [0.0; 3]), |b| {
        (
            robot.world_to_base(b.position_m),
            rotate_inverse(q, b.linear_velocity_m_s),
        )
    });
    let mut values = [0.0f64; CONTEXT_LEN];
    if let Some(k) = TERRAINS.iter().position(|&t| t == body.kind) {
        values[k] = 1.0;
    }
    values[5] = (robot.base_height_m() - 0.27) * 10.0;
    values[6] = rise_m * 10.0;
    values[7] = roll * 5.0;
    values[8] = pitch * 5.0;
    values[9..12].copy_from_slice(&v);
    values[12..15].copy_from_slice(&ball_p);
    values[15..18].copy_from_slice(&ball_v);
    for (o, x) in out.iter_mut().zip(values) {
        *o = x as f32;
    }
}

/// One iteration's samples: observation histories and their context.
struct Samples {
    obs: Vec<f32>,
    truth: Vec<f32>,
    rows: usize,
}

/// φ's supervised run over the high-level worlds.
pub struct ContextTrainer {
    env: HighLevelEnv,
    /// The estimator.
    pub phi: Mlp,
    ppo: Ppo,
    behaviour: ChaCha8Rng,
    decisions: Vec<[f32; 6]>,
    redraw_probability: f64,
    steps: usize,
    batch: StepBatch,
    seed: u64,
    record: RunRecord,
}

impl ContextTrainer {
    /// A fresh run of `config` over `env` (worlds without a context estimator of their own).
    pub fn new(mut env: HighLevelEnv, config: &TrainConfig) -> Result<Self> {
        let settings: &ContextConfig = config
            .context
            .as_ref()
            .ok_or_else(|| candle_core::Error::Msg("a context run needs [context]".into()))?;
        if env.context_len() > 0 {
            return Err(candle_core::Error::Msg(
                "φ learns from the history alone: drop [env.high_level] context_dir".into(),
            ));
        }
        env.open_whole_curriculum();
        let seed = config.run.seed;
        let mut init = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1));
        let phi = Mlp::new(
            env.actor_obs_len(),
            &settings.hidden,
            CONTEXT_LEN,
            1.0,
            &mut init,
        )?;
        // The supervised update through PPO's loop: no KL rule (a fixed rate), no clipping
        // terms; the loss is the mean squared error.
        let optimiser = PpoConfig {
            learning_rate: settings.learning_rate,
            desired_kl: 0.0,
            learning_epochs: settings.epochs,
            mini_batches: settings.mini_batches,
            max_grad_norm: settings.max_grad_norm,
            ..PpoConfig::default()
        };
        let decision_s = env.decision_s();
        let worlds = env.worlds();
        Ok(Self {
            ppo: Ppo::over(named(&phi), &optimiser, seed.wrapping_add(2))?,
            phi,
            behaviour: ChaCha8Rng::seed_from_u64(seed.wrapping_add(3)),
            decisions: vec![[0.0; 6]; worlds],
            redraw_probability: (decision_s / settings.decision_hold_s).min(1.0),
            steps: config.run.steps_per_iteration,
            batch: StepBatch::new(worlds),
            env,
            seed,
            record: RunRecord::default(),
        })
    }

    /// φ's estimate of each observation history in `obs` (rows of the actor's input length).
    pub fn estimate(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let a = self.env.actor_obs_len();
        let x = Tensor::from_slice(obs, (obs.len() / a, a), &Device::Cpu)?;
        self.phi.forward_detached(&x)?.flatten_all()?.to_vec1()
    }

    /// A uniformly random skill and command (tanh units).
    fn draw_decision(rng: &mut ChaCha8Rng) -> [f32; 6] {
        let mut d = [0.0f32; 6];
        d[0] = rng.random_range(0..4) as f32;
        for c in &mut d[1..] {
            *c = rng.random_range(-1.0f32..1.0);
        }
        d
    }

    /// Step the worlds `steps` decisions under the exploring behaviour, keeping each
    /// observation with its ground truth.
    fn collect(&mut self) -> Samples {
        let (w, a, c) = (
            self.env.worlds(),
            self.env.actor_obs_len(),
            self.env.critic_obs_len(),
        );
        let rows = w * self.steps;
        let mut samples = Samples {
            obs: vec![0.0; rows * a],
            truth: vec![0.0; rows * CONTEXT_LEN],
            rows,
        };
        let mut critic = vec![0.0; w * c];
        let mut actions = vec![0.0f32; w * 6];
        for t in 0..self.steps {
            let at = t * w;
            self.env
                .observe(&mut samples.obs[at * a..(at + w) * a], &mut critic);
            self.env
                .context_truth(&mut samples.truth[at * CONTEXT_LEN..(at + w) * CONTEXT_LEN]);
            for i in 0..w {
                if self.batch.dones[i] || self.behaviour.random_bool(self.redraw_probability) {
                    self.decisions[i] = Self::draw_decision(&mut self.behaviour);
                }
                actions[i * 6..(i + 1) * 6].copy_from_slice(&self.decisions[i]);
            }
            self.env.step(&actions, &mut self.batch);
        }
        self.record.env_steps += rows as u64;
        samples
    }

    /// The mean squared error over `s`, then R² (one minus the error over the targets'
    /// variance) per group.
    fn score(&self, s: &Samples) -> Result<Vec<(String, f64)>> {
        let x = Tensor::from_slice(&s.obs, (s.rows, s.obs.len() / s.rows), &Device::Cpu)?;
        let y = Tensor::from_slice(&s.truth, (s.rows, CONTEXT_LEN), &Device::Cpu)?;
        let err = self.phi.forward_detached(&x)?.sub(&y)?.sqr()?;
        let total = scalar(&err.mean_all()?)?;
        let mut terms = vec![("validation_mse".to_string(), total)];
        let mut at = 0;
        for (name, len) in CONTEXT_GROUPS {
            let mse = scalar(&err.narrow(1, at, len)?.mean_all()?)?;
            let part = y.narrow(1, at, len)?;
            let mean = part.mean_keepdim(0)?;
            let var = scalar(&part.broadcast_sub(&mean)?.sqr()?.mean_all()?)?;
            terms.push((format!("r2_{name}"), 1.0 - mse / var.max(1e-12)));
            at += len;
        }
        Ok(terms)
    }

    /// `epochs` epochs of minibatches over `s`.
    fn learn(&mut self, s: &Samples) -> Result<UpdateStats> {
        let a = s.obs.len() / s.rows;
        let vars: Vec<Var> = named(&self.phi).into_iter().map(|(_, v)| v).collect();
        let phi = &self.phi;
        self.ppo.epochs(&vars, s.rows, |chunk| {
            let obs: Vec<f32> = chunk
                .iter()
                .flat_map(|&r| s.obs[r * a..(r + 1) * a].iter().copied())
                .collect();
            let truth: Vec<f32> = chunk
                .iter()
                .flat_map(|&r| {
                    s.truth[r * CONTEXT_LEN..(r + 1) * CONTEXT_LEN]
                        .iter()
                        .copied()
                })
                .collect();
            let x = Tensor::from_vec(obs, (chunk.len(), a), &Device::Cpu)?;
            let y = Tensor::from_vec(truth, (chunk.len(), CONTEXT_LEN), &Device::Cpu)?;
            let total = phi.forward(&x)?.sub(&y)?.sqr()?.mean_all()?;
            Ok(Loss {
                value: scalar(&total)?,
                total,
                surrogate: 0.0,
                entropy: 0.0,
                kl: 0.0,
            })
        })
    }
}

/// φ's variables with stable names (checkpoints, the optimiser).
fn named(phi: &Mlp) -> Vec<(String, Var)> {
    let mut out = Vec::new();
    for (k, (w, b)) in phi.layers.iter().enumerate() {
        out.push((format!("phi.{k}.weight"), w.clone()));
        out.push((format!("phi.{k}.bias"), b.clone()));
    }
    out
}

impl Learner for ContextTrainer {
    fn iterate(&mut self) -> Result<&CurveRow> {
        let t0 = Instant::now();
        let samples = self.collect();
        let collect_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let scores = self.score(&samples)?;
        let update = self.learn(&samples)?;
        let learn_s = t1.elapsed().as_secs_f64();
        self.record.iteration += 1;
        let mut row = CurveRow {
            iteration: self.record.iteration,
            env_steps: self.record.env_steps,
            wall_s: self.record.wall_s(),
            steps_per_s: samples.rows as f64 / collect_s.max(1e-9),
            mean_step_reward: f64::NAN,
            update,
            mean_std: f64::NAN,
            collect_s,
            learn_s,
            ..CurveRow::default()
        }
        .with_episodes(self.env.take_episode_stats());
        row.terms.extend(scores);
        Ok(self.record.push(row))
    }

    fn record(&self) -> &RunRecord {
        &self.record
    }

    fn save_checkpoint(&self, dir: &Path) -> std::io::Result<()> {
        self.record.save(dir, named(&self.phi), &self.ppo.adam)
    }

    fn resume(&mut self, dir: &Path) -> std::io::Result<()> {
        let iteration = self
            .record
            .resume(dir, named(&self.phi), &mut self.ppo.adam)?;
        self.ppo.reseed(resumed_seed(self.seed, 2, iteration));
        self.behaviour = ChaCha8Rng::seed_from_u64(resumed_seed(self.seed, 3, iteration));
        Ok(())
    }

    fn policy_graph(
        &self,
        name: &str,
    ) -> std::result::Result<(OnnxGraph, &'static str), ExportError> {
        Ok((mlp_graph(&self.phi, name, "z")?, CONTEXT_MODEL_FILE))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_groups_fill_the_context() {
        assert_eq!(
            CONTEXT_GROUPS.iter().map(|g| g.1).sum::<usize>(),
            CONTEXT_LEN
        );
    }
}
