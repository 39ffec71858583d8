//! The context estimator φ: it learns the context from the high level's history, its package
//! runs in the runtime as in training, and the high level reads its estimate after the history
//! (and refuses a manifest that chains to φ when none is named).

mod common;

use dribble_skills::{Signals, Skill, SkillOutput};
use dribble_train::context::CONTEXT_LEN;
use dribble_train::rollout::{Rollout, StepBatch};
use dribble_train::run::build_high_level_env;
use dribble_train::trainer::Learner;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn term(row: &dribble_train::trainer::CurveRow, name: &str) -> f64 {
    row.terms
        .iter()
        .find(|t| t.0 == name)
        .map_or(f64::NAN, |t| t.1)
}

#[test]
fn phi_learns_the_context_and_its_package_estimates_as_in_training() {
    let dir = dribble_test_support::scratch("train-context");
    let config = common::context(16, 20, 16);
    let (trainer, package) = common::context_package(&config, &dir);
    let curves = trainer.curves();
    // Each iteration is scored on its fresh samples before learning them (unseen data); 320
    // correlated samples make one score noisy, so the last four are averaged.
    let late = |name: &str| curves[12..].iter().map(|r| term(r, name)).sum::<f64>() / 4.0;
    let first = term(&curves[0], "validation_mse");
    println!(
        "validation MSE {first:.4} -> {:.4}; R² velocity {:.2}, posture {:.2}, height {:.2}, ball {:.2}, terrain {:.2}",
        late("validation_mse"),
        late("r2_velocity"),
        late("r2_posture"),
        late("r2_height"),
        late("r2_ball"),
        late("r2_terrain"),
    );
    assert!(late("validation_mse") < 0.7 * first);
    assert!(late("r2_ball") > 0.8, "the ball is nearly observed");
    assert!(
        late("r2_posture") > 0.5,
        "posture from gravity and the joints"
    );
    // The package through tract gives the candle network's estimate.
    let mut skill = Skill::load(&package).unwrap();
    assert!(!skill.manifest().skill.placeholder);
    assert_eq!(skill.estimate_len(), CONTEXT_LEN);
    let env = build_high_level_env(&config).unwrap();
    let mut plan = env.contract().plan.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut signals = Signals::ZERO;
    let mut worst = 0.0f32;
    for _ in 0..10 {
        for v in signals.joint_position_rad.iter_mut() {
            *v = rng.random_range(-1.0..1.0);
        }
        signals.ball_position_m = [rng.random_range(0.2..1.0), rng.random_range(-0.5..0.5), 0.1];
        signals.yaw_rad = [rng.random_range(-3.0..3.0)];
        plan.step(&signals);
        let expected = trainer.estimate(plan.history()).unwrap();
        let SkillOutput::Estimate(z) = skill.step(&signals).unwrap() else {
            panic!("an estimator estimates");
        };
        for (a, b) in z.iter().zip(&expected) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst <= 1e-5, "largest difference {worst}");
}

#[test]
fn the_high_level_reads_phis_estimate_of_its_own_history() {
    let dir = dribble_test_support::scratch("train-context-high-level");
    let (phi, package) = common::context_package(&common::context(2, 4, 1), &dir);
    // The context run's worlds as a high-level run over them: the high level's manifest.
    let mut config = common::context(3, 4, 1);
    config.package.manifest = config.context.take().unwrap().high_level_manifest;
    config.env.high_level.as_mut().unwrap().context_dir = Some(package.clone());
    let mut env = build_high_level_env(&config).unwrap();
    env.check_actor_input().unwrap();
    let frame = env.contract().plan.frame_len();
    let history = frame * env.contract().plan.history_len();
    assert_eq!(env.actor_obs_len(), history + CONTEXT_LEN);
    assert_eq!(env.context_model(), Some(package.join("phi.onnx")));
    let mut out = StepBatch::new(env.worlds());
    let actions: Vec<f32> = (0..env.worlds())
        .flat_map(|i| [(i % 4) as f32, 0.5, -0.5, 0.3, 0.0, 0.2])
        .collect();
    let (a, c) = (env.actor_obs_len(), env.critic_obs_len());
    let (mut actor, mut critic) = (vec![0.0; env.worlds() * a], vec![0.0; env.worlds() * c]);
    let mut worst = 0.0f32;
    for _ in 0..6 {
        env.step(&actions, &mut out);
        env.observe(&mut actor, &mut critic);
        for row in actor.chunks(a) {
            let (h, z) = row.split_at(history);
            let expected = phi.estimate(h).unwrap();
            assert!(z.iter().any(|v| *v != 0.0), "an estimate was written");
            for (x, y) in z.iter().zip(&expected) {
                worst = worst.max((x - y).abs());
            }
        }
    }
    assert!(
        worst <= 1e-5,
        "z is φ of the same history: largest difference {worst}"
    );
    // The template's actor chains to φ: without it the worlds are refused by name.
    config.env.high_level.as_mut().unwrap().context_dir = None;
    let env = build_high_level_env(&config).unwrap();
    let message = env.check_actor_input().unwrap_err().to_string();
    assert!(
        message.contains("context_dir") && message.contains("high_level"),
        "{message}"
    );
}
