//! Every shipped training configuration loads, and its manifest template compiles into the
//! environment it names (so a config nobody has run yet is at least a runnable one).

mod common;

use dribble_train::config::{EnvKind, TrainConfig};
use dribble_train::rollout::Rollout;
use dribble_train::run::build_robot_env;

#[test]
fn every_configuration_builds_its_worlds() {
    let dir = common::crate_dir().join("configs");
    let mut built = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if !name.ends_with(".toml") || name.ends_with(".skill.toml") {
            continue;
        }
        let mut config = TrainConfig::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        if config.env.kind == EnvKind::PointMass {
            continue;
        }
        config.run.worlds = 2;
        let env = build_robot_env(&config).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(env.worlds(), 2);
        assert_eq!(env.action_len(), 12, "{name}");
        built.push(name);
    }
    built.sort();
    assert_eq!(
        built,
        [
            "dribble_1.toml",
            "dribble_2.toml",
            "loco_fast.toml",
            "loco_rough.toml"
        ]
    );
}
