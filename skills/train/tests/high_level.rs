//! The high level's environment: a decision runs the chosen frozen skill through the runtime's
//! `Skill` for five skill periods (0.1 s); the trained flat skill walks when the high level
//! commands it; the episode statistics count the skills used and the switches; successful
//! episodes grow the curriculum; the same seed gives the same worlds.

mod common;

use dribble_skills::{Signals, Skill, SkillOutput};
use dribble_train::config::TrainConfig;
use dribble_train::context::CONTEXT_LEN;
use dribble_train::high_level::HighLevelEnv;
use dribble_train::high_level_ppo::{HighLevelTrainer, Update};
use dribble_train::rollout::{Rollout, StepBatch};
use dribble_train::run::build_high_level_env;
use dribble_train::trainer::Learner;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// The trained locomotion skills with the bundled (placeholder) dribbling skills, in `dir`.
fn skill_set(dir: &Path) {
    let skills = common::crate_dir().join("..");
    for (name, from) in [
        ("dribble_1", "placeholders"),
        ("dribble_2", "placeholders"),
        ("loco_fast", "go2"),
        ("loco_rough", "go2"),
    ] {
        std::os::unix::fs::symlink(skills.join(from).join(name), dir.join(name)).unwrap();
    }
}

/// configs/high_level.toml on flat ground without pushes, `worlds` worlds on one thread.
fn config(dir: &Path, worlds: usize, episode_s: f64) -> TrainConfig {
    let mut c = TrainConfig::load(&common::crate_dir().join("configs/high_level.toml")).unwrap();
    c.run.worlds = worlds;
    c.run.threads = 1;
    c.env.episode_s = episode_s;
    c.env.terrain.kinds = vec!["flat".into()];
    c.env.randomisation.push_interval_s = 0.0;
    let h = c.env.high_level.as_mut().unwrap();
    h.skills_dirs = vec![dir.to_path_buf()];
    c
}

/// `decisions` decisions of `action` in every world.
fn run(env: &mut HighLevelEnv, action: [f32; 6], decisions: usize) -> StepBatch {
    let mut out = StepBatch::new(env.worlds());
    let actions: Vec<f32> = (0..env.worlds()).flat_map(|_| action).collect();
    for _ in 0..decisions {
        env.step(&actions, &mut out);
    }
    out
}

#[test]
fn a_decision_is_five_skill_periods_and_loco_fast_walks_when_commanded() {
    let dir = dribble_test_support::scratch("train-high-level-walk");
    skill_set(&dir);
    let mut env = build_high_level_env(&config(&dir, 2, 20.0)).unwrap();
    // Five frames of history, then phi's estimate z.
    assert_eq!(
        env.actor_obs_len(),
        env.contract().plan.frame_len() * 5 + CONTEXT_LEN
    );
    let (start, _, t0) = env.world_state(0);
    // loco_fast (skill 2) at body vx = 0.667 × 1.5 = 1.0 m/s for 3 s.
    run(&mut env, [2.0, 0.0, 0.0, 0.667, 0.0, 0.0], 30);
    let (end, _, t1) = env.world_state(0);
    assert!(
        (t1 - t0 - 3.0).abs() < 1e-6,
        "30 decisions took {} s",
        t1 - t0
    );
    let walked = (end[0] - start[0]).hypot(end[1] - start[1]);
    println!("walked {walked:.3} m in 3 s at 1 m/s");
    assert!(walked > 1.5, "walked {walked} m in 3 s at 1 m/s");
    // Standing (a zero command) for 2 s: it stays within a few decimetres.
    let mut stand = [0.0f32; 6];
    stand[0] = 2.0;
    run(&mut env, stand, 10);
    let (before, _, _) = env.world_state(0);
    run(&mut env, stand, 20);
    let (after, _, _) = env.world_state(0);
    let drift = (after[0] - before[0]).hypot(after[1] - before[1]);
    println!("drifted {drift:.3} m standing for 2 s");
    assert!(drift < 0.3, "drifted {drift} m standing");
}

#[test]
fn the_statistics_count_skill_use_and_switches_and_successes_grow_the_curriculum() {
    let dir = dribble_test_support::scratch("train-high-level-stats");
    skill_set(&dir);
    let mut c = config(&dir, 2, 1.0);
    c.env.high_level.as_mut().unwrap().success_ball_velocity = 0.0;
    let mut env = build_high_level_env(&c).unwrap();
    let open = env.curriculum().open_bins();
    // One skill throughout: 10 decisions per 1 s episode, all loco_fast, never a switch.
    let out = run(&mut env, [2.0, 0.0, 0.0, 0.0, 0.0, 0.0], 10);
    assert!(out.dones.iter().all(|&d| d));
    let stats = env.take_episode_stats();
    assert_eq!(stats.count, 2);
    assert_eq!(stats.mean_length, 10.0);
    let extra = |s: &dribble_train::rollout::EpisodeStats, name: &str| {
        s.extras
            .iter()
            .chain(&s.terms)
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
            .unwrap_or_else(|| panic!("no {name}"))
    };
    assert_eq!(extra(&stats, "skill_share_loco_fast"), 1.0);
    assert_eq!(extra(&stats, "skill_change"), 0.0);
    // 9 consistent decisions of 10 (the first has no predecessor), weight 0.1, per second.
    assert!((extra(&stats, "consistent_skill") - 0.9 * 0.1).abs() < 1e-9);
    assert_eq!(extra(&stats, "fall_fraction"), 0.0);
    assert!(
        env.curriculum().open_bins() > open,
        "two successes open bins"
    );
    // Alternating loco_fast and loco_rough: half each, 9 switches.
    let mut out = StepBatch::new(2);
    for k in 0..10 {
        let skill = if k % 2 == 0 { 2.0 } else { 3.0 };
        let a = [skill, 0.0, 0.0, 0.0, 0.0, 0.0];
        env.step(&[a, a].concat(), &mut out);
    }
    let stats = env.take_episode_stats();
    assert_eq!(extra(&stats, "skill_share_loco_rough"), 0.5);
    assert!((extra(&stats, "skill_change") - 0.9 * -0.005).abs() < 1e-9);
}

#[test]
fn the_same_seed_gives_the_same_worlds() {
    let dir = dribble_test_support::scratch("train-high-level-seed");
    skill_set(&dir);
    let observe = || {
        let mut env = build_high_level_env(&config(&dir, 2, 20.0)).unwrap();
        run(&mut env, [0.0, 0.5, 0.0, 0.0, 0.0, 0.0], 5);
        let (a, c) = (env.actor_obs_len(), env.critic_obs_len());
        let (mut actor, mut critic) = (vec![0.0; 2 * a], vec![0.0; 2 * c]);
        env.observe(&mut actor, &mut critic);
        (actor, critic)
    };
    assert_eq!(observe(), observe());
}

#[test]
fn a_dsf_po_iteration_runs_on_the_worlds() {
    let dir = dribble_test_support::scratch("train-high-level-iterate");
    skill_set(&dir);
    let mut c = config(&dir, 2, 20.0);
    c.run.steps_per_iteration = 4;
    c.ppo.mini_batches = 2;
    c.network.actor_hidden = vec![32, 32];
    c.network.critic_hidden = vec![32, 32];
    let env = build_high_level_env(&c).unwrap();
    let groups = env.command_groups();
    assert_eq!(
        groups,
        vec![vec![0, 1], vec![0, 1], vec![2, 3, 4], vec![2, 3, 4]]
    );
    let groups: Vec<&[usize]> = groups.iter().map(Vec::as_slice).collect();
    let update = Update::DsfPo {
        detach_weights: true,
    };
    let mut t = HighLevelTrainer::new(env, &groups, &c, update).unwrap();
    let row = t.iterate().unwrap().clone();
    assert!(row.mean_step_reward.is_finite() && row.update.value.is_finite());
    assert!(row.update.kl >= 0.0);
    assert_eq!(t.env_steps(), 8);
    let (_, _, seconds) = t.env.world_state(0);
    assert!(
        (seconds - 0.4).abs() < 1e-6,
        "4 decisions are 0.4 s: {seconds}"
    );
}

#[test]
fn the_exported_high_level_package_decides_in_the_runtime_as_in_training() {
    let dir = dribble_test_support::scratch("train-high-level-export");
    skill_set(&dir);
    let (_, context) = common::context_package(&common::context(2, 4, 1), &dir);
    let mut c = config(&dir, 2, 20.0);
    c.run.steps_per_iteration = 4;
    c.ppo.mini_batches = 2;
    c.env.high_level.as_mut().unwrap().context_dir = Some(context.clone());
    let env = build_high_level_env(&c).unwrap();
    env.check_actor_input().unwrap();
    let plan = env.contract().plan.clone();
    let scale = env.contract().command_scale;
    let frozen: Vec<_> = env.context_model().into_iter().collect();
    let groups = env.command_groups();
    let groups: Vec<&[usize]> = groups.iter().map(Vec::as_slice).collect();
    let update = Update::Ppo;
    let mut t = HighLevelTrainer::new(env, &groups, &c, update).unwrap();
    t.iterate().unwrap();
    let package = common::export_package(&t, &c, "high_level", &frozen, &dir.join("package"));
    // The package chains φ (copied in, its sha256 filled) to the actor.
    let mut skill = Skill::load(&package).unwrap();
    assert!(!skill.manifest().skill.placeholder);
    let models: Vec<&str> = skill
        .manifest()
        .model
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(models, ["phi", "actor"]);
    let mut phi = Skill::load(&context).unwrap();
    let mut plan = plan;
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut signals = Signals::ZERO;
    let mut worst = 0.0f32;
    for _ in 0..10 {
        for v in signals.joint_position_rad.iter_mut() {
            *v = rng.random_range(-1.0..1.0);
        }
        signals.ball_position_m = [rng.random_range(0.2..1.0), rng.random_range(-0.5..0.5), 0.1];
        signals.user_command = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            0.0,
        ];
        plan.step(&signals);
        let SkillOutput::Estimate(z) = phi.step(&signals).unwrap() else {
            panic!("φ estimates");
        };
        let obs: Vec<f32> = plan.history().iter().chain(z).copied().collect();
        let (probs, mean) = t.act(&obs).unwrap();
        let SkillOutput::HighLevel(decision) = skill.step(&signals).unwrap() else {
            panic!("the high level decides");
        };
        for (p, q) in decision.probabilities.iter().zip(&probs) {
            worst = worst.max((p - q).abs());
        }
        for ((c, m), k) in decision.command.iter().zip(&mean).zip(scale) {
            worst = worst.max((c - m * k as f32).abs());
        }
    }
    assert!(worst <= 1e-5, "largest difference {worst}");
}
