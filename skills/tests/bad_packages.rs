//! Each bad package is refused with a clear message naming the file and field, never a panic.

use dribble_skills::{Skill, SkillError, sha256_hex};
use dribble_test_support::{Scratch, scratch};
use std::path::{Path, PathBuf};

fn placeholder_set(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("placeholders")
        .join(name)
}

/// A copy of the placeholder `dribble_1` package in a fresh folder.
fn copy_of_dribble(case: &str) -> Scratch {
    let dir = scratch(&format!("skills-bad-{case}"));
    for entry in std::fs::read_dir(placeholder_set("dribble_1")).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
    }
    dir
}

fn edit_manifest(dir: &Path, from: &str, to: &str) {
    let path = dir.join("skill.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "fixture lacks {from:?}");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
}

fn error_of(dir: &Path) -> String {
    Skill::load(dir).unwrap_err().to_string()
}

#[test]
fn truncated_onnx() {
    let dir = copy_of_dribble("truncated");
    let body = dir.join("body.onnx");
    let bytes = std::fs::read(&body).unwrap();
    let cut = &bytes[..bytes.len() - 1000];
    std::fs::write(&body, cut).unwrap();
    let old = sha256_hex(&bytes);
    edit_manifest(&dir, &old, &sha256_hex(cut));
    let text = error_of(&dir);
    assert!(
        text.contains("body.onnx: not a valid ONNX model (truncated or corrupt protobuf"),
        "{text}"
    );
    assert!(text.contains("skill 'dribble_1', model 'body'"), "{text}");
}

#[test]
fn input_size_not_matching_the_observation() {
    let dir = copy_of_dribble("size");
    // Drop the yaw term: 74 per frame, 1110 in the history, but the file takes 1125.
    edit_manifest(&dir, "[[observation.term]]\nsignal = \"yaw\"\n\n", "");
    let text = error_of(&dir);
    assert!(
        text.contains(
            "adaptation.onnx: input 'obs_history' has shape [batch, 1125], expected [1, 1110]"
        ),
        "{text}"
    );
    assert!(text.contains("input = 15 frames × 74"), "{text}");
}

#[test]
fn missing_output_name() {
    let dir = copy_of_dribble("output");
    edit_manifest(&dir, "tensor = \"actions\"", "tensor = \"action\"");
    edit_manifest(
        &dir,
        "output = \"body.actions\"",
        "output = \"body.action\"",
    );
    let text = error_of(&dir);
    assert!(
        text.contains(
            "body.onnx: output 'action' not found; the model's outputs are [\"actions\"]"
        ),
        "{text}"
    );
}

#[test]
fn sha256_mismatch() {
    let dir = copy_of_dribble("sha");
    let real = sha256_hex(&std::fs::read(dir.join("body.onnx")).unwrap());
    let wrong = "0".repeat(64);
    edit_manifest(&dir, &real, &wrong);
    let error = Skill::load(&dir).unwrap_err();
    assert!(matches!(error, SkillError::Sha256 { .. }));
    assert_eq!(
        error.to_string(),
        format!(
            "{}: sha256 is {real}, the manifest says {wrong}",
            dir.join("body.onnx").display()
        )
    );
}

#[test]
fn unknown_signal_name() {
    let dir = copy_of_dribble("signal");
    edit_manifest(&dir, "signal = \"ball_position\"", "signal = \"ball_pos\"");
    let text = error_of(&dir);
    assert!(
        text.contains("skill.toml: observation.term[0].signal: unknown signal 'ball_pos'; known signals: projected_gravity,"),
        "{text}"
    );
}

#[test]
fn history_zero() {
    let dir = copy_of_dribble("history");
    edit_manifest(&dir, "history = 15", "history = 0");
    let text = error_of(&dir);
    assert!(
        text.ends_with("skill.toml: observation.history: must be at least 1 (got 0)"),
        "{text}"
    );
}

#[test]
fn nan_scale() {
    let dir = copy_of_dribble("nan");
    edit_manifest(&dir, "scale = 0.05", "scale = nan");
    let text = error_of(&dir);
    assert!(
        text.ends_with("skill.toml: observation.term[5].scale: is NaN"),
        "{text}"
    );
}

#[test]
fn a_scale_finite_in_f64_but_not_in_f32_is_refused() {
    let dir = copy_of_dribble("f32_scale");
    edit_manifest(&dir, "scale = 0.05", "scale = 1e39");
    let text = error_of(&dir);
    assert!(
        text.ends_with(
            "skill.toml: observation.term[5].scale: 1000000000000000000000000000000000000000 is not finite in f32 (the models' precision)"
        ),
        "{text}"
    );
}

#[test]
fn toml_syntax_error_shows_line_and_column() {
    let dir = copy_of_dribble("syntax");
    edit_manifest(&dir, "rate_hz = 50.0", "rate_hz = = 50.0");
    let text = error_of(&dir);
    // rate_hz is on line 10; the second '=' is at column 11.
    assert!(text.contains("skill.toml:10:11: "), "{text}");
}

#[test]
fn model_file_missing() {
    let dir = copy_of_dribble("missing");
    std::fs::remove_file(dir.join("adaptation.onnx")).unwrap();
    let text = error_of(&dir);
    assert!(
        text.contains("adaptation.onnx: model file cannot be read"),
        "{text}"
    );
}

#[test]
fn unknown_field_and_bad_joint_are_named() {
    let dir = copy_of_dribble("field");
    edit_manifest(&dir, "clip = 10.0", "clip = 10.0\nklip = 1.0");
    let text = error_of(&dir);
    assert!(text.contains("unknown field `klip`"), "{text}");
    let dir = copy_of_dribble("joint");
    edit_manifest(&dir, "    \"RR_calf_joint\",", "    \"RR_knee_joint\",");
    edit_manifest(&dir, "RR_calf_joint = -1.5", "RR_knee_joint = -1.5");
    let text = error_of(&dir);
    assert!(
        text.contains("joints.policy_order: unknown joint 'RR_knee_joint'"),
        "{text}"
    );
}

/// A body exported the dynamo way (symbolic batch in every `value_info`) with its weights in
/// `body.onnx.data`: it loads, and its pinned hash covers the external weights too.
#[test]
fn external_weights_are_covered_by_the_hash() {
    use dribble_onnx::author::{Activation, BatchAxis, LinearStyle, OnnxGraph, WeightStorage};
    let dir = copy_of_dribble("external");
    let body = dir.join("body.onnx");
    let old = sha256_hex(&std::fs::read(&body).unwrap());
    let mut g = OnnxGraph::new("body", 5, BatchAxis::Dynamic).declare_intermediates();
    let x = g.input("obs", 1131);
    let h = g.mlp(&x, &[64], Activation::Elu, LinearStyle::MatMulAdd);
    let y = g.linear(&h, 12, LinearStyle::MatMulAdd, 0.02);
    g.output("actions", &y);
    g.write(&body, WeightStorage::External).unwrap();
    let pinned = dribble_skills::model_sha256(&body, &std::fs::read(&body).unwrap()).unwrap();
    assert_ne!(
        pinned,
        sha256_hex(&std::fs::read(&body).unwrap()),
        "covers more than body.onnx"
    );
    edit_manifest(&dir, &old, &pinned);
    Skill::load(&dir).expect("dynamo-style body with external data loads");

    let data = dir.join("body.onnx.data");
    let mut bytes = std::fs::read(&data).unwrap();
    bytes[100] ^= 0x40;
    std::fs::write(&data, &bytes).unwrap();
    let text = error_of(&dir);
    assert!(text.contains("body.onnx: sha256 is"), "{text}");
    assert!(
        text.contains(&format!("the manifest says {pinned}")),
        "{text}"
    );

    std::fs::remove_file(&data).unwrap();
    let text = error_of(&dir);
    assert!(
        text.contains("body.onnx.data: model file cannot be read"),
        "{text}"
    );
}
