//! DSF-PO's loss (the high level's): with one skill it is PPO's clipped surrogate; its
//! gradients match central finite differences; a command dim outside the chosen skill's group
//! gets no gradient from a sample whose skill probability is 1.

use candle_core::{DType, Device, Tensor, Var};
use dribble_train::dsfpo::{
    HighLevelBatch, clipped_surrogate, group_mask, log_ratio, per_dim_log_prob, skill_log_probs,
};
use dribble_train::model::gaussian_log_prob;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const B: usize = 12;
const DIMS: usize = 5;
/// The paper's four skills: two dribbling (ball vx, vy: dims 0–1), two locomotion (body vx, vy,
/// yaw rate: dims 2–4).
const GROUPS: [&[usize]; 4] = [&[0, 1], &[0, 1], &[2, 3, 4], &[2, 3, 4]];

fn random(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n)
        .map(|_| scale * rng.random_range(-1.0..1.0))
        .collect()
}

fn tensor(v: Vec<f64>, shape: &[usize]) -> Tensor {
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// A batch whose old policy is the current one perturbed a little (ratios near 1).
fn batch(
    rng: &mut ChaCha8Rng,
    logits: &Tensor,
    mean: &Tensor,
    log_std: &Tensor,
    skills: usize,
) -> HighLevelBatch {
    let skill: Vec<u32> = (0..B).map(|_| rng.random_range(0..skills as u32)).collect();
    let skill = Tensor::from_vec(skill, B, &Device::Cpu).unwrap();
    let command = mean
        .add(&tensor(random(rng, B * DIMS, 0.8), &[B, DIMS]))
        .unwrap();
    let lp = skill_log_probs(logits).unwrap();
    let chosen = lp
        .gather(&skill.unsqueeze(1).unwrap(), 1)
        .unwrap()
        .squeeze(1)
        .unwrap();
    let old_skill_log_prob = chosen.add(&tensor(random(rng, B, 0.05), &[B])).unwrap();
    let old_command_log_prob = per_dim_log_prob(&command, mean, log_std)
        .unwrap()
        .add(&tensor(random(rng, B * DIMS, 0.02), &[B, DIMS]))
        .unwrap();
    // Data, not functions of the policy's parameters: detached.
    HighLevelBatch {
        skill,
        command: command.detach(),
        old_skill_log_prob: old_skill_log_prob.detach(),
        old_command_log_prob: old_command_log_prob.detach(),
        advantages: tensor(random(rng, B, 1.0), &[B]),
    }
}

fn values(t: &Tensor) -> Vec<f64> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn with_one_skill_reading_every_dim_it_is_ppos_clipped_surrogate() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let logits = tensor(vec![0.3; B], &[B, 1]);
    let mean = tensor(random(&mut rng, B * DIMS, 1.0), &[B, DIMS]);
    let log_std = tensor(random(&mut rng, DIMS, 0.5), &[DIMS]);
    let b = batch(&mut rng, &logits, &mean, &log_std, 1);
    let all: &[usize] = &[0, 1, 2, 3, 4];
    let mask = group_mask(&[all], DIMS, &mean).unwrap();
    let dsf = log_ratio(&logits, &mean, &log_std, &b, &mask, false).unwrap();
    // PPO's ratio: the whole Gaussian's log probability against the old one (the single
    // skill's probability is 1 before and after).
    let old_total = b.old_command_log_prob.sum(1).unwrap();
    let old_skill = values(&b.old_skill_log_prob);
    let ppo = gaussian_log_prob(&b.command, &mean, &log_std)
        .unwrap()
        .sub(&old_total)
        .unwrap();
    for (k, (a, p)) in values(&dsf).iter().zip(values(&ppo)).enumerate() {
        // DSF-PO also carries the (perturbed) skill term; with one skill log π(k) = 0.
        assert!(
            (a - (p - old_skill[k])).abs() < 1e-12,
            "sample {k}: {a} vs {p}"
        );
    }
    // The loss: PPO's clipped surrogate, computed here independently.
    let no_skill = HighLevelBatch {
        old_skill_log_prob: Tensor::zeros(B, DType::F64, &Device::Cpu).unwrap(),
        ..b.clone()
    };
    let dsf = log_ratio(&logits, &mean, &log_std, &no_skill, &mask, false).unwrap();
    let loss = clipped_surrogate(&dsf, &b.advantages, 0.2)
        .unwrap()
        .to_scalar::<f64>()
        .unwrap();
    let adv = values(&b.advantages);
    let expected = values(&ppo)
        .iter()
        .zip(&adv)
        .map(|(l, a)| {
            let r = l.exp();
            (-r * a).max(-r.clamp(0.8, 1.2) * a)
        })
        .sum::<f64>()
        / B as f64;
    assert!((loss - expected).abs() < 1e-12, "{loss} vs {expected}");
}

#[test]
fn dsfpo_gradients_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let logits = Var::from_tensor(&tensor(random(&mut rng, B * 4, 1.0), &[B, 4])).unwrap();
    let mean = Var::from_tensor(&tensor(random(&mut rng, B * DIMS, 1.0), &[B, DIMS])).unwrap();
    let log_std = Var::from_tensor(&tensor(random(&mut rng, DIMS, 0.4), &[DIMS])).unwrap();
    let b = batch(
        &mut rng,
        logits.as_tensor(),
        mean.as_tensor(),
        log_std.as_tensor(),
        4,
    );
    let mask = group_mask(&GROUPS, DIMS, mean.as_tensor()).unwrap();
    // Clip ε large enough that no sample sits on a kink of the clipped surrogate.
    let loss_of = |l: &Tensor, m: &Tensor, s: &Tensor| -> f64 {
        let r = log_ratio(l, m, s, &b, &mask, false).unwrap();
        clipped_surrogate(&r, &b.advantages, 10.0)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    };
    let loss = {
        let r = log_ratio(
            logits.as_tensor(),
            mean.as_tensor(),
            log_std.as_tensor(),
            &b,
            &mask,
            false,
        )
        .unwrap();
        clipped_surrogate(&r, &b.advantages, 10.0).unwrap()
    };
    let grads = loss.backward().unwrap();
    let eps = 1e-6;
    let mut worst = 0.0f64;
    for (which, var) in [(0, &logits), (1, &mean), (2, &log_std)] {
        let g = values(grads.get(var.as_tensor()).unwrap());
        let base = values(var.as_tensor());
        let shape = var.as_tensor().dims().to_vec();
        for i in 0..base.len() {
            let at = |delta: f64| {
                let mut v = base.clone();
                v[i] += delta;
                let t = tensor(v, &shape);
                match which {
                    0 => loss_of(&t, mean.as_tensor(), log_std.as_tensor()),
                    1 => loss_of(logits.as_tensor(), &t, log_std.as_tensor()),
                    _ => loss_of(logits.as_tensor(), mean.as_tensor(), &t),
                }
            };
            let fd = (at(eps) - at(-eps)) / (2.0 * eps);
            let err = (fd - g[i]).abs() / fd.abs().max(1e-3);
            worst = worst.max(err);
            assert!(
                err < 1e-5,
                "tensor {which} element {i}: autodiff {} vs {fd}",
                g[i]
            );
        }
    }
    eprintln!("DSF-PO gradients: worst relative difference to finite differences {worst:.2e}");
}

#[test]
fn a_dim_outside_the_chosen_skills_group_gets_no_gradient_when_the_skill_is_certain() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    // Skill 0 (dribbling: dims 0–1) with probability 1 − 3e-26 in every sample.
    let mut l = vec![0.0; B * 4];
    for s in 0..B {
        l[s * 4] = 60.0;
    }
    let logits = Var::from_tensor(&tensor(l, &[B, 4])).unwrap();
    let mean = Var::from_tensor(&tensor(random(&mut rng, B * DIMS, 1.0), &[B, DIMS])).unwrap();
    let log_std = Var::from_tensor(&tensor(random(&mut rng, DIMS, 0.4), &[DIMS])).unwrap();
    let mut b = batch(
        &mut rng,
        logits.as_tensor(),
        mean.as_tensor(),
        log_std.as_tensor(),
        1,
    );
    b.skill = Tensor::zeros(B, DType::U32, &Device::Cpu).unwrap();
    let mask = group_mask(&GROUPS, DIMS, mean.as_tensor()).unwrap();
    for detach in [true, false] {
        let r = log_ratio(
            logits.as_tensor(),
            mean.as_tensor(),
            log_std.as_tensor(),
            &b,
            &mask,
            detach,
        )
        .unwrap();
        let grads = clipped_surrogate(&r, &b.advantages, 10.0)
            .unwrap()
            .backward()
            .unwrap();
        let g = values(grads.get(mean.as_tensor()).unwrap());
        for s in 0..B {
            for d in 2..DIMS {
                assert!(
                    g[s * DIMS + d].abs() < 1e-20,
                    "sample {s} dim {d}: {}",
                    g[s * DIMS + d]
                );
            }
            let inside = g[s * DIMS].abs() + g[s * DIMS + 1].abs();
            assert!(
                inside > 1e-6,
                "sample {s}: the group's dims learn ({inside})"
            );
        }
    }
}
