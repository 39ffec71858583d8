//! The exported package, loaded by the skills crate (manifest, sha256, tract) and stepped on
//! the same signals, gives the training side's actions within 1e-5; the manifest says
//! `placeholder = false` and the provenance file is complete; a run warm-started from it has
//! the same actor.

mod common;

use dribble_hal::JOINT_COUNT;
use dribble_skills::{ObservationPlan, Signals, Skill, SkillOutput};
use dribble_train::export::{self, POLICY_FILE, PROVENANCE_FILE};
use dribble_train::run::build_robot_env;
use dribble_train::trainer::Trainer;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn exported_package_reproduces_training_actions() {
    let config = common::loco_fast(2, 4, 1);
    let env = build_robot_env(&config).unwrap();
    let contract = env.contract().clone();
    let mut trainer = Trainer::new(env, &config).unwrap();
    trainer.iterate().unwrap();
    let dir = dribble_test_support::scratch("train-export");
    let provenance = export::provenance(
        &config,
        "loco_fast",
        trainer.curves.last(),
        1.0,
        trainer.env_steps,
        "test",
    );
    let package = export::write_package(
        &dir.join("loco_fast"),
        &trainer.model.actor,
        &config,
        "# test\n",
        &provenance,
    )
    .unwrap();
    let mut skill = Skill::load(&package).unwrap();
    assert!(!skill.manifest().skill.placeholder);
    assert!(package.join(POLICY_FILE).is_file());
    let prov = std::fs::read_to_string(package.join(PROVENANCE_FILE)).unwrap();
    for key in [
        "seed",
        "commit",
        "iterations",
        "env_steps",
        "wall_time_s",
        "final_terms",
    ] {
        assert!(prov.contains(key), "provenance lacks {key}:\n{prov}");
    }
    let mut plan: ObservationPlan = contract.plan.clone();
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
        plan.step(&signals);
        let mean = trainer.act_mean(plan.history()).unwrap();
        let mut expected = dribble_skills::JointAction::ZERO;
        contract.decoder.decode(&mean, &mut expected).unwrap();
        let SkillOutput::Action(got) = skill.step(&signals).unwrap() else {
            panic!("a locomotion skill returns an action");
        };
        for i in 0..JOINT_COUNT {
            worst = worst.max((got.raw_sdk[i] - expected.raw_sdk[i]).abs());
            worst = worst.max((got.position_rad[i] - expected.position_rad[i]).abs() as f32);
        }
        signals.push_action(&expected.raw_sdk);
    }
    println!("largest action difference tract vs training: {worst:e}");
    assert!(worst <= 1e-5, "largest difference {worst}");

    // A new run warm-started from the package has the same actor, bit for bit (the weights go
    // through ONNX as f32); its critic is its own.
    let mut other = config.clone();
    other.run.seed = 99;
    let mut warm = Trainer::new(build_robot_env(&other).unwrap(), &other).unwrap();
    let before = warm.act_mean(plan.history()).unwrap();
    warm.warm_start(&package, &contract.manifest).unwrap();
    let after = warm.act_mean(plan.history()).unwrap();
    assert_eq!(after, trainer.act_mean(plan.history()).unwrap());
    assert_ne!(before, after);
    // A package of another shape is refused, naming the layer.
    other.network.actor_hidden = vec![16, 16];
    let mut narrow = Trainer::new(build_robot_env(&other).unwrap(), &other).unwrap();
    let err = narrow
        .warm_start(&package, &contract.manifest)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("layer 0 is 147 -> 32, the actor's is 147 -> 16"),
        "{err}"
    );
    assert!(err.contains(POLICY_FILE), "{err}");
}
