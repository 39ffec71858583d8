//! Configurations shared by the training tests (each test binary uses some of them).
#![allow(dead_code)]

use dribble_train::config::TrainConfig;
use std::path::{Path, PathBuf};

/// The crate's folder.
pub fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The loco_fast configuration, shrunk to `worlds` worlds × `steps` steps.
pub fn loco_fast(worlds: usize, steps: usize, iterations: usize) -> TrainConfig {
    let mut c = TrainConfig::load(&crate_dir().join("configs/loco_fast.toml")).expect("config");
    c.run.worlds = worlds;
    c.run.steps_per_iteration = steps;
    c.run.iterations = iterations;
    c.run.threads = 2;
    c.ppo.mini_batches = 2;
    c.ppo.learning_epochs = 2;
    c.network.actor_hidden = vec![32, 32];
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

/// The dribble_1 configuration, shrunk like [`loco_fast`], with the trained flat skill's
/// actor layers (its warm start).
pub fn dribble_1(worlds: usize, steps: usize, iterations: usize) -> TrainConfig {
    let mut c = TrainConfig::load(&crate_dir().join("configs/dribble_1.toml")).expect("config");
    c.run.worlds = worlds;
    c.run.steps_per_iteration = steps;
    c.run.iterations = iterations;
    c.run.threads = 2;
    c.ppo.mini_batches = 2;
    c.ppo.learning_epochs = 2;
    c.network.critic_hidden = vec![32, 32];
    c
}
