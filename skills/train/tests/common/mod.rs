//! Configurations shared by the training tests (each test binary uses some of them).
#![allow(dead_code)]

use dribble_hal::JOINT_COUNT;
use dribble_skills::{JointAction, Signals, Skill, SkillOutput};
use dribble_train::config::TrainConfig;
use dribble_train::context::ContextTrainer;
use dribble_train::env::RobotEnv;
use dribble_train::export;
use dribble_train::run::{build_high_level_env, build_robot_env};
use dribble_train::trainer::{Learner, Trainer};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// The values of `trainer`'s variables whose names start with `prefix` ("" for all), flattened.
pub fn weights<R: dribble_train::rollout::Rollout>(trainer: &Trainer<R>, prefix: &str) -> Vec<f32> {
    trainer
        .model
        .named_vars()
        .iter()
        .filter(|(name, _)| name.starts_with(prefix))
        .flat_map(|(_, v)| {
            v.as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect()
}

/// The crate's folder.
pub fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The loco_fast configuration, shrunk to `worlds` worlds × `steps` steps.
pub fn loco_fast(worlds: usize, steps: usize, iterations: usize) -> TrainConfig {
    let mut c = shrunk("loco_fast", worlds, steps, iterations);
    c.network.actor_hidden = vec![32, 32];
    c
}

/// The dribble_1 configuration, shrunk like [`loco_fast`], with the trained flat skill's
/// actor layers (its warm start).
pub fn dribble_1(worlds: usize, steps: usize, iterations: usize) -> TrainConfig {
    shrunk("dribble_1", worlds, steps, iterations)
}

/// `configs/<name>.toml` with `worlds` worlds × `steps` steps, 2 threads, 2 epochs of 2
/// minibatches and a small critic.
fn shrunk(name: &str, worlds: usize, steps: usize, iterations: usize) -> TrainConfig {
    let path = crate_dir().join(format!("configs/{name}.toml"));
    let mut c = TrainConfig::load(&path).expect("config");
    c.run.worlds = worlds;
    c.run.steps_per_iteration = steps;
    c.run.iterations = iterations;
    c.run.threads = 2;
    c.ppo.mini_batches = 2;
    c.ppo.learning_epochs = 2;
    c.network.critic_hidden = vec![32, 32];
    c
}

/// The point-mass task: the loco_fast file's PPO section with a small network.
pub fn point_mass(seed: u64) -> TrainConfig {
    let text = std::fs::read_to_string(crate_dir().join("configs/point_mass.toml")).expect("read");
    let mut c = TrainConfig::parse(Path::new("point_mass.toml"), &text).expect("parse");
    c.run.seed = seed;
    c
}

/// One training iteration of `config`, exported to `dir/<skill>`, then stepped through the
/// runtime's `Skill` (manifest, sha256, tract) beside the training side's mean action on 20
/// random signal sets. Returns the trainer, the package and the largest action difference.
pub fn export_and_compare(config: &TrainConfig, dir: &Path) -> (Trainer<RobotEnv>, PathBuf, f32) {
    let env = build_robot_env(config).unwrap();
    let contract = env.contract().clone();
    let skill_name = contract.manifest.skill.name.clone();
    let mut trainer = Trainer::new(env, config).unwrap();
    trainer.iterate().unwrap();
    let package = export_package(&trainer, config, &skill_name, &[], dir);
    let mut skill = Skill::load(&package).unwrap();
    let mut plan = contract.plan.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut signals = Signals::ZERO;
    let mut worst = 0.0f32;
    for _ in 0..20 {
        for v in signals
            .joint_position_rad
            .iter_mut()
            .chain(&mut signals.joint_velocity_rad_s)
        {
            *v = rng.random_range(-2.0..2.0);
        }
        signals.base_angular_velocity_rad_s = [rng.random_range(-1.0..1.0); 3];
        signals.high_level_command = core::array::from_fn(|_| rng.random_range(-1.0..1.0));
        signals.ball_position_m = [rng.random_range(0.2..1.0), rng.random_range(-0.5..0.5), 0.1];
        signals.yaw_rad = [rng.random_range(-3.0..3.0)];
        plan.step(&signals);
        let mean = trainer.act_mean(plan.history()).unwrap();
        let mut expected = JointAction::ZERO;
        contract.decoder.decode(&mean, &mut expected).unwrap();
        let SkillOutput::Action(got) = skill.step(&signals).unwrap() else {
            panic!("{skill_name} returns an action");
        };
        for i in 0..JOINT_COUNT {
            worst = worst.max((got.raw_sdk[i] - expected.raw_sdk[i]).abs());
            worst = worst.max((got.position_rad[i] - expected.position_rad[i]).abs() as f32);
        }
        signals.push_action(&expected.raw_sdk);
    }
    (trainer, package, worst)
}

/// configs/context.toml on `worlds` worlds × `steps` decisions per iteration, 2 threads,
/// 2 minibatches.
pub fn context(worlds: usize, steps: usize, iterations: usize) -> TrainConfig {
    let path = crate_dir().join("configs/context.toml");
    let mut c = TrainConfig::load(&path).expect("config");
    c.run.worlds = worlds;
    c.run.steps_per_iteration = steps;
    c.run.iterations = iterations;
    c.run.threads = 2;
    c.context.as_mut().expect("[context]").mini_batches = 2;
    c
}

/// φ trained for `config`'s iterations and exported to `dir/context`: the trainer and the
/// package.
pub fn context_package(config: &TrainConfig, dir: &Path) -> (ContextTrainer, PathBuf) {
    let env = build_high_level_env(config).unwrap();
    let mut trainer = ContextTrainer::new(env, config).unwrap();
    for _ in 0..config.run.iterations {
        trainer.iterate().unwrap();
    }
    let package = export_package(&trainer, config, "context", &[], dir);
    (trainer, package)
}

/// `learner`'s package exported to `dir/<skill>`, carrying the `frozen` models it chains to.
pub fn export_package<L: Learner>(
    learner: &L,
    config: &TrainConfig,
    skill: &str,
    frozen: &[PathBuf],
    dir: &Path,
) -> PathBuf {
    let template = export::RunInputs::read_template(config).unwrap();
    let inputs = export::RunInputs {
        config,
        config_text: "# test\n",
        config_file: "test",
        template: &template,
    };
    export::write_learner_package(learner, (skill, frozen), &inputs, &dir.join(skill)).unwrap()
}
