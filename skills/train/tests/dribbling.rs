//! The dribbling task: the warm start from the trained flat skill keeps what it learned, the
//! worlds hold the bench's ball and the skill sees it as DribbleBot's policy did, and the
//! exported package is a skill the runtime loads and runs as training does.

mod common;

use dribble_skills::Skill;
use dribble_train::config::TrainConfig;
use dribble_train::env::{BALL_PRIVILEGED_LEN, PRIVILEGED_LEN};
use dribble_train::rollout::{Rollout, StepBatch};
use dribble_train::run::build_robot_env;
use dribble_train::trainer::Trainer;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn loco_fast_package() -> std::path::PathBuf {
    common::crate_dir().join("../go2/loco_fast")
}

#[test]
fn a_dribbling_skill_warm_started_from_loco_fast_first_acts_as_it_did() {
    let mut loco_config = common::loco_fast(2, 4, 1);
    loco_config.network.actor_hidden = vec![128, 64];
    let loco_env = build_robot_env(&loco_config).unwrap();
    let loco_plan = loco_env.contract().plan.clone();
    let loco_manifest = loco_env.contract().manifest.clone();
    let mut loco = Trainer::new(loco_env, &loco_config).unwrap();
    loco.warm_start(&loco_fast_package(), &loco_manifest)
        .unwrap();

    let config = common::dribble_1(2, 4, 1);
    let env = build_robot_env(&config).unwrap();
    let plan = env.contract().plan.clone();
    let manifest = env.contract().manifest.clone();
    let mut dribble = Trainer::new(env, &config).unwrap();
    dribble.warm_start(&loco_fast_package(), &manifest).unwrap();

    let columns = plan.correspondence(&loco_plan).unwrap();
    let carried = columns.iter().filter(|c| c.is_some()).count();
    // 46 of loco_fast's 49 per frame carry over (all but its 3 commands), in 3 frames.
    assert_eq!(carried, 46 * 3, "{columns:?}");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut worst = 0.0f32;
    for _ in 0..10 {
        let source: Vec<f32> = (0..loco_plan.frame_len() * 3)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        // Commands zero on the flat skill's side; anything on the new inputs.
        let mut source = source;
        for frame in 0..3 {
            for k in 6..9 {
                source[frame * loco_plan.frame_len() + k] = 0.0;
            }
        }
        let target: Vec<f32> = columns
            .iter()
            .map(|c| match c {
                Some((j, ratio)) => source[*j] / ratio,
                None => rng.random_range(-1.0..1.0),
            })
            .collect();
        let a = loco.act_mean(&source).unwrap();
        let b = dribble.act_mean(&target).unwrap();
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst < 1e-5, "largest action difference {worst}");
}

#[test]
fn a_warm_started_critic_warms_up_alone_and_then_the_actor_learns() {
    let mut config = common::dribble_1(4, 8, 3);
    config.package.critic_warmup_iterations = 2;
    let env = build_robot_env(&config).unwrap();
    let manifest = env.contract().manifest.clone();
    let mut trainer = Trainer::new(env, &config).unwrap();
    let dir = config.package.warm_start.clone().unwrap();
    trainer.warm_start(&dir, &manifest).unwrap();
    let (actor, sigma, critic) = (
        common::weights(&trainer, "actor."),
        common::weights(&trainer, "log_std"),
        common::weights(&trainer, "critic."),
    );
    for _ in 0..2 {
        let row = trainer.iterate().unwrap();
        assert_eq!(row.update.kl, 0.0);
    }
    assert_eq!(
        common::weights(&trainer, "actor."),
        actor,
        "the actor moved while the critic warmed up"
    );
    assert_eq!(common::weights(&trainer, "log_std"), sigma);
    assert_ne!(
        common::weights(&trainer, "critic."),
        critic,
        "the critic did not learn"
    );
    trainer.iterate().unwrap();
    assert_ne!(
        common::weights(&trainer, "actor."),
        actor,
        "the actor did not learn after the warm-up"
    );
}

/// Columns of the ball in dribble_1's frame: angular velocity 3 and gravity 3 come first.
const BALL_COLUMNS: std::ops::Range<usize> = 6..9;

#[test]
fn the_worlds_hold_the_ball_where_configured_and_the_skill_sees_it_seven_steps_in_ten() {
    let config = common::dribble_1(4, 4, 1);
    let mut env = build_robot_env(&config).unwrap();
    let frame = env.contract().plan.frame_len();
    assert_eq!(frame, 52);
    assert_eq!(
        env.critic_obs_len(),
        frame + PRIVILEGED_LEN + BALL_PRIVILEGED_LEN
    );
    let (a, c) = (env.actor_obs_len(), env.critic_obs_len());
    let (mut actor, mut critic) = (vec![0.0; a * 4], vec![0.0; c * 4]);
    let newest = |actor: &[f32], w: usize| -> [f32; 3] {
        let start = w * a + 2 * frame + BALL_COLUMNS.start;
        [actor[start], actor[start + 1], actor[start + 2]]
    };
    env.observe(&mut actor, &mut critic);
    let d = config.env.dribbling.as_ref().unwrap();
    for w in 0..4 {
        let seen = newest(&actor, w);
        let truth = &critic[w * c + frame + PRIVILEGED_LEN..(w + 1) * c];
        let distance = truth[0].hypot(truth[1]) as f64;
        // The ball rests on the ground 0.4-1.0 m from the base's start, ahead within ±90°
        // (the base stands a few cm from its spawn point by now).
        assert!(
            distance > d.ball_distance_m[0] - 0.1 && distance < d.ball_distance_m[1] + 0.1,
            "world {w}: ball at {truth:?}"
        );
        assert!(truth[0] > -0.1, "world {w}: the ball is behind: {truth:?}");
        assert!(
            (truth[2] + 0.2).abs() < 0.15,
            "world {w}: ball height {}",
            truth[2]
        );
        // What the skill sees: within DribbleBot's ±5 cm of the truth in x, y; z zeroed.
        assert!((seen[0] - truth[0]).abs() <= 0.051 && (seen[1] - truth[1]).abs() <= 0.051);
        assert_eq!(seen[2], 0.0);
    }
    let mut out = StepBatch::new(4);
    let zero = vec![0.0; 4 * env.action_len()];
    let (mut fresh, mut steps) = (0, 0);
    let mut last: Vec<[f32; 3]> = (0..4).map(|w| newest(&actor, w)).collect();
    for _ in 0..150 {
        env.step(&zero, &mut out);
        env.observe(&mut actor, &mut critic);
        for (w, previous) in last.iter_mut().enumerate() {
            let seen = newest(&actor, w);
            if !out.dones[w] {
                steps += 1;
                fresh += usize::from(seen != *previous);
            }
            *previous = seen;
        }
    }
    let rate = fresh as f64 / steps as f64;
    assert!(
        (rate - 0.7).abs() < 0.07,
        "fresh readings in {rate} of {steps} steps"
    );
}

#[test]
fn a_dribbling_run_needs_its_ball_and_a_two_dim_command() {
    let path = common::crate_dir().join("configs/dribble_1.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text.find("[env.dribbling]").unwrap();
    let end = text.find("[env.terrain]").unwrap();
    let without = format!("{}{}", &text[..start], &text[end..]);
    let err = TrainConfig::parse(Path::new("dribble_1.toml"), &without)
        .unwrap_err()
        .to_string();
    assert!(err.contains("env.dribbling"), "{err}");

    let mut config = common::dribble_1(2, 4, 1);
    config.package.manifest = common::crate_dir().join("configs/loco_fast.skill.toml");
    let err = build_robot_env(&config).err().unwrap().to_string();
    assert!(err.contains("needs 2 command dims"), "{err}");
}

#[test]
fn the_exported_dribbling_package_runs_in_the_runtime_as_in_training() {
    let config = common::dribble_1(2, 4, 1);
    let dir = dribble_test_support::scratch("train-dribble-export");
    let (_, package, worst) = common::export_and_compare(&config, &dir);
    let skill = Skill::load(&package).unwrap();
    assert_eq!(skill.manifest().command.as_ref().unwrap().dims, vec![0, 1]);
    assert!(worst <= 1e-5, "largest difference {worst}");
}
