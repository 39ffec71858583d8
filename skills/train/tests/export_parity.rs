//! The exported package, loaded by the skills crate (manifest, sha256, tract) and stepped on
//! the same signals, gives the training side's actions within 1e-5; the manifest says
//! `placeholder = false` and the provenance file is complete; a run warm-started from it has
//! the same actor.

mod common;

use dribble_skills::Skill;
use dribble_train::export::{POLICY_FILE, PROVENANCE_FILE, RunInputs, write_learner_package};
use dribble_train::run::build_robot_env;
use dribble_train::trainer::Trainer;

#[test]
fn exported_package_reproduces_training_actions() {
    let config = common::loco_fast(2, 4, 1);
    let dir = dribble_test_support::scratch("train-export");
    let (trainer, package, worst) = common::export_and_compare(&config, &dir);
    let skill = Skill::load(&package).unwrap();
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
    // The commit the binary was built from: a full hash, `-dirty` if its sources differed.
    let commit = dribble_train::export::git_commit();
    let sha = commit.strip_suffix("-dirty").unwrap_or(commit);
    assert!(
        commit == "unknown" || (sha.len() == 40 && sha.bytes().all(|b| b.is_ascii_hexdigit())),
        "commit {commit:?}"
    );
    assert!(prov.contains(&format!("commit = \"{commit}\"")), "{prov}");
    println!("largest action difference tract vs training: {worst:e}");
    assert!(worst <= 1e-5, "largest difference {worst}");

    // A new run warm-started from the package has the same actor, bit for bit (the weights go
    // through ONNX as f32); its critic is its own.
    let manifest = skill.manifest().clone();
    let obs: Vec<f32> = (0..skill.plan().frame_len() * skill.plan().history_len())
        .map(|i| (i as f32 * 0.37).sin())
        .collect();
    let mut other = config.clone();
    other.run.seed = 99;
    let mut warm = Trainer::new(build_robot_env(&other).unwrap(), &other).unwrap();
    let before = warm.act_mean(&obs).unwrap();
    warm.warm_start(&package, &manifest).unwrap();
    let after = warm.act_mean(&obs).unwrap();
    assert_eq!(after, trainer.act_mean(&obs).unwrap());
    assert_ne!(before, after);
    // A package of another shape is refused, naming the layer.
    other.network.actor_hidden = vec![16, 16];
    let mut narrow = Trainer::new(build_robot_env(&other).unwrap(), &other).unwrap();
    let err = narrow
        .warm_start(&package, &manifest)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("layer 0 is 147 -> 32, the actor's is 147 -> 16"),
        "{err}"
    );
    assert!(err.contains(POLICY_FILE), "{err}");
}

/// A package is filled from the template the run read at its start: the template file edited
/// on disk mid-run (as a dribbling template was during a 115-minute run) changes nothing.
#[test]
fn the_package_is_filled_from_the_template_read_at_the_start() {
    let mut config = common::loco_fast(2, 4, 1);
    let dir = dribble_test_support::scratch("train-export-template");
    let copy = dir.join("template.skill.toml");
    std::fs::copy(&config.package.manifest, &copy).unwrap();
    config.package.manifest = copy.clone();
    let template = RunInputs::read_template(&config).unwrap();
    let mut trainer = Trainer::new(build_robot_env(&config).unwrap(), &config).unwrap();
    trainer.iterate().unwrap();
    std::fs::write(&copy, "# edited during the run\n").unwrap();
    let inputs = RunInputs {
        config: &config,
        config_text: "# test\n",
        config_file: "test",
        template: &template,
    };
    let package = write_learner_package(
        &trainer,
        ("loco_fast", &[]),
        &inputs,
        &dir.join("loco_fast"),
    )
    .unwrap();
    let skill = Skill::load(&package).unwrap();
    assert_eq!(skill.manifest().skill.name, "loco_fast");
    assert!(!skill.manifest().skill.placeholder);
}
