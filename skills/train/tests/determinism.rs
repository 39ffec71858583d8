//! Same seed and thread count → identical training: curves and weights, for the point-mass
//! task and for a few iterations of the MuJoCo locomotion environment.

mod common;

use dribble_train::point_mass::PointMassEnv;
use dribble_train::rollout::Rollout;
use dribble_train::run::build_robot_env;
use dribble_train::trainer::{Learner, Trainer};
use dribble_train::worker::ProcessRollout;

fn returns<R: Rollout>(t: &mut Trainer<R>, iterations: usize) -> Vec<(f64, f64)> {
    (0..iterations)
        .map(|_| {
            let r = t.iterate().unwrap();
            (r.mean_step_reward, r.update.value)
        })
        .collect()
}

#[test]
fn point_mass_runs_repeat_exactly() {
    let config = common::point_mass(5);
    let run = || {
        let env = PointMassEnv::new(config.run.worlds, config.run.seed);
        let mut t = Trainer::new(env, &config).unwrap();
        let r = returns(&mut t, 3);
        (r, common::weights(&t, ""))
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    let other = common::point_mass(6);
    let env = PointMassEnv::new(other.run.worlds, other.run.seed);
    let mut t = Trainer::new(env, &other).unwrap();
    assert_ne!(returns(&mut t, 3), a.0, "another seed gives another run");
}

#[test]
fn locomotion_runs_repeat_exactly() {
    let config = common::loco_fast(6, 8, 2);
    let run = || {
        let env = build_robot_env(&config).unwrap();
        let mut t = Trainer::new(env, &config).unwrap();
        let r = returns(&mut t, 2);
        let steps = t.env.physics_steps();
        (r, common::weights(&t, ""), steps)
    };
    let (a, b) = (run(), run());
    assert!(a.2 >= 6 * 8 * 2 * 10, "physics steps {}", a.2);
    assert_eq!(a, b);
}

#[test]
fn locomotion_on_two_rollout_processes_equals_one_process() {
    let mut config = common::loco_fast(6, 8, 2);
    // Episodes of 5 steps, so that some finish and the two processes' statistics are merged.
    config.env.episode_s = 0.1;
    let dir = dribble_test_support::scratch("train-processes");
    let path = dir.join("loco_fast.toml");
    std::fs::write(&path, toml::to_string(&config).unwrap()).unwrap();
    let env = build_robot_env(&config).unwrap();
    let mut one = Trainer::new(env, &config).unwrap();
    let a = (returns(&mut one, 2), common::weights(&one, ""));
    let exe = std::path::Path::new(env!("CARGO_BIN_EXE_dribble-train"));
    let env = ProcessRollout::spawn(exe, &path, 6, 2, &[]).unwrap();
    let mut two = Trainer::new(env, &config).unwrap();
    let b = (returns(&mut two, 2), common::weights(&two, ""));
    assert_eq!(
        a, b,
        "worlds 0..3 and 3..6 in two processes are the same six worlds"
    );
    // The episode statistics: merged from the two processes' weighted means, equal to the
    // one process's means but for rounding.
    let (x, y) = (one.curves().last().unwrap(), two.curves().last().unwrap());
    assert!(
        x.episodes > 0 && x.episodes == y.episodes,
        "{} vs {}",
        x.episodes,
        y.episodes
    );
    assert!((x.mean_return - y.mean_return).abs() <= 1e-9 * x.mean_return.abs().max(1.0));
    for ((name, a), (other, b)) in x.terms.iter().zip(&y.terms) {
        assert_eq!(name, other);
        assert!(
            (a - b).abs() <= 1e-9 * a.abs().max(1.0),
            "{name}: {a} vs {b}"
        );
    }
}
