//! The PPO loss's autodiff gradients against central finite differences (in f64).

use candle_core::{DType, Var};
use dribble_train::config::PpoConfig;
use dribble_train::model::ActorCritic;
use dribble_train::ppo::{Storage, ppo_loss};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn ppo_config() -> PpoConfig {
    PpoConfig {
        learning_epochs: 1,
        mini_batches: 1,
        ..PpoConfig::default()
    }
}

fn to_f64(model: &ActorCritic) -> ActorCritic {
    let conv = |v: &Var| Var::from_tensor(&v.as_tensor().to_dtype(DType::F64).unwrap()).unwrap();
    let mut m = model.clone();
    for mlp in [&mut m.actor, &mut m.critic] {
        for (w, b) in &mut mlp.layers {
            *w = conv(w);
            *b = conv(b);
        }
    }
    m.log_std = conv(&m.log_std);
    m
}

#[test]
fn loss_gradients_match_finite_differences() {
    let (obs, cobs, act, n) = (5, 7, 3, 16);
    let model = to_f64(&ActorCritic::new(obs, cobs, act, &[8, 8], &[8], 0.7, 3).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut s = Storage::new(n, 1, obs, cobs, act);
    let mut fill = |v: &mut Vec<f32>, scale: f32| {
        for x in v.iter_mut() {
            *x = scale * rng.random_range(-1.0f32..1.0);
        }
    };
    fill(&mut s.actor_obs, 1.0);
    fill(&mut s.critic_obs, 1.0);
    fill(&mut s.actions, 1.0);
    fill(&mut s.means, 0.3);
    fill(&mut s.advantages, 1.0);
    fill(&mut s.returns, 1.0);
    fill(&mut s.values, 1.0);
    fill(&mut s.log_probs, 1.0);
    s.log_probs.iter_mut().for_each(|l| *l -= 3.0);
    s.std = vec![0.6, 0.8, 0.7];
    let indices: Vec<usize> = (0..n).collect();
    let mb = s.minibatch(&indices).unwrap().to_dtype(DType::F64).unwrap();
    let cfg = ppo_config();
    let loss = ppo_loss(&model, &mb, &cfg).unwrap();
    let grads = loss.total.backward().unwrap();
    let mut checked = 0;
    for (name, var) in model.named_vars() {
        let analytic: Vec<f64> = grads
            .get(var.as_tensor())
            .expect("every variable has a gradient")
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let base: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let shape = var.as_tensor().shape().clone();
        for k in (0..base.len()).step_by((base.len() / 4).max(1)) {
            let eps = 1e-6;
            let at = |delta: f64| {
                let mut p = base.clone();
                p[k] += delta;
                var.set(
                    &candle_core::Tensor::from_vec(p, shape.clone(), &candle_core::Device::Cpu)
                        .unwrap(),
                )
                .unwrap();
                let l = ppo_loss(&model, &mb, &cfg).unwrap().total;
                l.to_scalar::<f64>().unwrap()
            };
            let numeric = (at(eps) - at(-eps)) / (2.0 * eps);
            var.set(
                &candle_core::Tensor::from_vec(
                    base.clone(),
                    shape.clone(),
                    &candle_core::Device::Cpu,
                )
                .unwrap(),
            )
            .unwrap();
            let err = (numeric - analytic[k]).abs();
            assert!(
                err <= 1e-6 + 1e-4 * numeric.abs(),
                "{name}[{k}]: autodiff {} vs finite difference {numeric}",
                analytic[k]
            );
            checked += 1;
        }
    }
    assert!(checked >= 20, "checked {checked} coordinates");
}
