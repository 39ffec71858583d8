//! `dribble-rt check DIR`: the bundled packages pass with a table and JSON; every kind of bad
//! package makes it exit non-zero with the problem named.

use dribble_test_support::{Scratch, scratch};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn packages() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders")
}

fn check(dir: &Path, json: bool) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dribble-rt"));
    cmd.arg("check").arg(dir);
    if json {
        cmd.arg("--json");
    }
    cmd.output().unwrap()
}

/// A copy of the bundled set in a fresh folder, with `edit` applied.
fn broken_copy(case: &str, edit: impl FnOnce(&Path)) -> Scratch {
    let root = scratch(&format!("rt-check-{case}"));
    for package in std::fs::read_dir(packages()).unwrap() {
        let package = package.unwrap().path();
        if !package.is_dir() {
            continue;
        }
        let target = root.join(package.file_name().unwrap());
        std::fs::create_dir_all(&target).unwrap();
        for file in std::fs::read_dir(&package).unwrap() {
            let file = file.unwrap().path();
            std::fs::copy(&file, target.join(file.file_name().unwrap())).unwrap();
        }
    }
    edit(&root);
    root
}

fn replace(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{from:?}");
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

#[test]
fn bundled_packages_pass_with_table_and_json() {
    let out = check(&packages(), false);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in [
        "high_level",
        "dribble_1",
        "dribble_2",
        "loco_fast",
        "loco_rough",
    ] {
        assert!(text.contains(name), "{text}");
    }
    assert!(text.contains("ok: 5 skills, no problems"), "{text}");
    assert!(
        text.contains("obs_history[1,1125] -> latent[1,6]"),
        "{text}"
    );

    let out = check(&packages(), true);
    assert!(out.status.success());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["ok"], true);
    let skills = report["skills"].as_array().unwrap();
    assert_eq!(skills.len(), 5);
    let dribble = skills.iter().find(|s| s["name"] == "dribble_1").unwrap();
    assert_eq!(dribble["frame_len"], 75);
    assert_eq!(dribble["history"], 15);
    assert_eq!(dribble["observation_len"], 1125);
    assert_eq!(
        dribble["models"][1]["input_shape"],
        serde_json::json!([1, 1131])
    );
    assert_eq!(dribble["models"][1]["sha256"].as_str().unwrap().len(), 64);
    assert!(dribble["inference_p50_us"].as_f64().unwrap() > 0.0);
    let loco = skills.iter().find(|s| s["name"] == "loco_fast").unwrap();
    assert_eq!(loco["observation_len"], 2100);
}

fn assert_fails_with(dir: &Path, needle: &str) {
    let out = check(dir, false);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "check passed:\n{text}");
    assert!(
        text.contains("error: ") && text.contains(needle),
        "missing {needle:?} in\n{text}"
    );
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
}

/// A bad-package case: its name, how to break a copy of the bundled set, what the error says.
type BadCase = (&'static str, Box<dyn FnOnce(&Path)>, &'static str);

#[test]
fn each_bad_package_fails_with_its_problem_named() {
    let cases: Vec<BadCase> = vec![
        (
            "truncated",
            Box::new(|d: &Path| {
                let p = d.join("loco_fast/body.onnx");
                let bytes = std::fs::read(&p).unwrap();
                let cut = &bytes[..bytes.len() / 3];
                std::fs::write(&p, cut).unwrap();
                // Re-pin the hash so the loader reaches the decoder.
                replace(
                    &d.join("loco_fast/skill.toml"),
                    &dribble_skills::sha256_hex(&bytes),
                    &dribble_skills::sha256_hex(cut),
                );
            }),
            "loco_fast/body.onnx: not a valid ONNX model (truncated or corrupt protobuf",
        ),
        (
            "size",
            Box::new(|d: &Path| {
                replace(
                    &d.join("dribble_2/skill.toml"),
                    "history = 15",
                    "history = 14",
                )
            }),
            "input 'obs_history' has shape [batch, 1125], expected [1, 1050]",
        ),
        (
            "output",
            Box::new(|d: &Path| {
                replace(
                    &d.join("high_level/skill.toml"),
                    "tensor = \"z\"",
                    "tensor = \"zz\"",
                );
                replace(
                    &d.join("high_level/skill.toml"),
                    "\"estimator.z\"",
                    "\"estimator.zz\"",
                );
            }),
            "output 'zz' not found",
        ),
        (
            "sha",
            Box::new(|d: &Path| {
                replace(
                    &d.join("dribble_1/skill.toml"),
                    "sha256 = \"",
                    "sha256 = \"0",
                )
            }),
            "is not 64 hex digits",
        ),
        (
            "signal",
            Box::new(|d: &Path| {
                replace(
                    &d.join("loco_rough/skill.toml"),
                    "\"clock_phases\"",
                    "\"clock\"",
                )
            }),
            "unknown signal 'clock'",
        ),
        (
            "history",
            Box::new(|d: &Path| {
                replace(
                    &d.join("loco_rough/skill.toml"),
                    "history = 30",
                    "history = 0",
                )
            }),
            "observation.history: must be at least 1 (got 0)",
        ),
        (
            "nan",
            Box::new(|d: &Path| {
                replace(
                    &d.join("loco_rough/skill.toml"),
                    "scale = 0.05",
                    "scale = nan",
                )
            }),
            "scale: is NaN",
        ),
        (
            "syntax",
            Box::new(|d: &Path| replace(&d.join("dribble_1/skill.toml"), "[skill]", "[skill")),
            "dribble_1/skill.toml:5:",
        ),
        (
            "missing",
            Box::new(|d: &Path| std::fs::remove_file(d.join("high_level/actor.onnx")).unwrap()),
            "high_level/actor.onnx: model file cannot be read",
        ),
        (
            "skill_list",
            Box::new(|d: &Path| std::fs::remove_dir_all(d.join("loco_rough")).unwrap()),
            "high_level.skills names 'loco_rough', which is not in the directory",
        ),
    ];
    for (case, edit, needle) in cases {
        let dir = broken_copy(case, edit);
        assert_fails_with(&dir, needle);
    }
}

#[test]
fn empty_or_missing_directory_fails() {
    let empty = scratch("rt-check-empty");
    assert_fails_with(&empty, "no skill packages");
    let out = check(&empty.join("nope"), false);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot list skill packages"));
}

/// One package folder checks alone; `--robot` names the robot a directory must serve; a
/// directory mixing robots is an error; a package failing its hash is reported as that, and
/// the high level that names it says its package did not load (not that it is missing).
#[test]
fn single_folders_robots_and_hash_failures_are_reported_for_what_they_are() {
    let go1 = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/go1");
    let run = |args: &[&Path], extra: &[&str]| {
        let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
            .arg("check")
            .args(args)
            .args(extra)
            .output()
            .unwrap();
        (
            output.status.success(),
            String::from_utf8_lossy(&output.stdout).into_owned(),
        )
    };
    let (ok, text) = run(&[&go1.join("dribblebot")], &[]);
    assert!(ok, "{text}");
    assert!(
        text.contains("dribblebot") && text.contains("ok: 1 skills"),
        "{text}"
    );
    let (ok, text) = run(&[&go1], &["--robot", "go1"]);
    assert!(ok, "{text}");
    let (ok, text) = run(&[&go1], &["--robot", "go2"]);
    assert!(
        !ok && text.contains("trained for go1, the robot is go2"),
        "{text}"
    );

    let mixed = broken_copy("mixed", |root| {
        let to = root.join("dribblebot");
        std::fs::create_dir_all(&to).unwrap();
        for file in std::fs::read_dir(go1.join("dribblebot")).unwrap() {
            let file = file.unwrap().path();
            std::fs::copy(&file, to.join(file.file_name().unwrap())).unwrap();
        }
    });
    let (ok, text) = run(&[&mixed], &[]);
    assert!(!ok && text.contains("the directory mixes robots"), "{text}");
    assert!(
        text.contains("dribblebot (go1)") && text.contains("dribble_1 (go2)"),
        "{text}"
    );

    let tampered = broken_copy("hash", |root| {
        let body = root.join("dribble_1/body.onnx");
        let mut bytes = std::fs::read(&body).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&body, bytes).unwrap();
    });
    let (ok, text) = run(&[&tampered], &[]);
    assert!(!ok);
    assert!(text.contains("dribble_1/body.onnx: sha256 is"), "{text}");
    assert!(
        text.contains("high_level.skills names 'dribble_1', whose package did not load"),
        "{text}"
    );
    assert!(!text.contains("which is not in the directory"), "{text}");
}
