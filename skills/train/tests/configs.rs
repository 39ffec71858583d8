//! Every shipped training configuration loads, and its manifest template compiles into the
//! environment it names (so a config nobody has run yet is at least a runnable one).

mod common;

use dribble_train::config::{EnvKind, TrainConfig};
use dribble_train::rollout::Rollout;
use dribble_train::run::{build_high_level_env, build_robot_env};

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
        config.run.worlds = 2;
        match config.env.kind {
            EnvKind::PointMass => continue,
            EnvKind::HighLevel => {
                let env = build_high_level_env(&config).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!((env.worlds(), env.action_len()), (2, 6), "{name}");
                if config.context.is_none() {
                    env.check_actor_input()
                        .unwrap_or_else(|e| panic!("{name}: {e}"));
                }
            }
            EnvKind::Locomotion | EnvKind::Dribbling => {
                let env = build_robot_env(&config).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!((env.worlds(), env.action_len()), (2, 12), "{name}");
            }
        }
        built.push(name);
    }
    built.sort();
    assert_eq!(
        built,
        [
            "context.toml",
            "dribble_1.toml",
            "dribble_1_control.toml",
            "dribble_1_heading.toml",
            "dribble_1_terrains.toml",
            "dribble_2.toml",
            "high_level.toml",
            "loco_fast.toml",
            "loco_rough.toml"
        ]
    );
}

#[test]
fn a_config_that_cannot_run_is_rejected_by_the_field_at_fault() {
    // (file, text, its replacement, the field the error names, what it says)
    let cases = [
        (
            "loco_fast.toml",
            "push_force_n = [20.0, 70.0]",
            "push_force_n = [70.0, 20.0]",
            "env.randomisation.push_force_n",
            "low ≤ high",
        ),
        (
            "loco_fast.toml",
            "friction = [0.5, 1.25]",
            "friction = [-0.5, 1.25]",
            "env.randomisation.friction",
            "below 0",
        ),
        (
            "dribble_1_heading.toml",
            "command_bearing_rad = [-1.05, 1.05]",
            "command_bearing_rad = [1.05, -1.05]",
            "env.dribbling.command_bearing_rad",
            "low ≤ high",
        ),
        (
            "loco_fast.toml",
            "version = \"1.0.0\"",
            "version = \"1.0.0\"\ncritic_warmup_iterations = 10",
            "package.critic_warmup_iterations",
            "warm start",
        ),
        (
            "high_level.toml",
            "promote_distance_m = 4.0",
            "promote_distance_m = 4.0\nlevel_rule = \"fixed\"",
            "env.terrain.level_rule",
            "box curriculum",
        ),
    ];
    for (file, from, to, field, says) in cases {
        let text = std::fs::read_to_string(common::crate_dir().join("configs").join(file)).unwrap();
        assert!(text.contains(from), "{file} has no {from}");
        let err = TrainConfig::parse(std::path::Path::new(file), &text.replace(from, to))
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with(&format!("{file}: {field}: ")) && err.contains(says),
            "{err}"
        );
    }
}
