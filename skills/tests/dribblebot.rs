//! The bundled DribbleBot package (skills/go1/dribblebot): its networks, loaded by the runtime's
//! tract path, reproduce the TorchScript originals' outputs, and the package loads as a Go1
//! skill set without a high level.

use dribble_hal::RobotKind;
use dribble_onnx::{Model, TensorSpec};
use dribble_skills::{Registry, Skill};
use serde_json::Value;
use std::path::{Path, PathBuf};

const TOLERANCE: f32 = 1e-4;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn rows(v: &Value) -> Vec<Vec<f32>> {
    v.as_array()
        .expect("rows")
        .iter()
        .map(|r| match r {
            Value::Array(xs) => xs
                .iter()
                .map(|x| x.as_f64().expect("number") as f32)
                .collect(),
            x => vec![x.as_f64().expect("number") as f32],
        })
        .collect()
}

/// Run `file` on every input row as one batch and return the largest deviation.
fn max_deviation(
    file: &Path,
    input: &str,
    output: &str,
    inputs: &[Vec<f32>],
    expected: &[Vec<f32>],
) -> f32 {
    let batch = inputs.len();
    let (width_in, width_out) = (inputs[0].len(), expected[0].len());
    let mut model = Model::load(
        file,
        &[TensorSpec {
            name: input.into(),
            shape: vec![batch, width_in],
        }],
        &[TensorSpec {
            name: output.into(),
            shape: vec![batch, width_out],
        }],
    )
    .expect("model loads");
    model.input_mut(0).copy_from_slice(&inputs.concat());
    model.run().expect("runs");
    model
        .output(0)
        .iter()
        .zip(expected.concat())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

#[test]
fn dribblebot_networks_reproduce_torchscript() {
    let dir = root().join("go1/dribblebot");
    let text = std::fs::read_to_string(dir.join("reference_outputs.json")).expect("reference");
    let reference: Value = serde_json::from_str(&text).expect("json");
    let cases = [
        (
            dir.join("adaptation.onnx"),
            "obs_history",
            "latent",
            "adaptation",
            "input",
            "output",
        ),
        (
            dir.join("body.onnx"),
            "obs",
            "actions",
            "body",
            "input",
            "output",
        ),
        (
            root().join("../hal/sim/actuators/go1/actuator_net.onnx"),
            "history",
            "torque",
            "actuator_net",
            "input_history",
            "torque",
        ),
    ];
    for (file, input, output, key, input_key, output_key) in cases {
        let inputs = rows(&reference[key][input_key]);
        let expected = rows(&reference[key][output_key]);
        assert!(
            !inputs.is_empty() && inputs.len() == expected.len(),
            "{key}"
        );
        let deviation = max_deviation(&file, input, output, &inputs, &expected);
        println!(
            "{key}: {} rows, max |tract - TorchScript| = {deviation:.2e}",
            inputs.len()
        );
        assert!(deviation <= TOLERANCE, "{key}: {deviation} > {TOLERANCE}");
        // The outputs are not trivially small: the tolerance is meaningful.
        let largest = expected.concat().iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!(largest > 0.1, "{key}: reference outputs up to {largest}");
    }
}

#[test]
fn dribblebot_package_loads_for_the_go1_alone() {
    let dir = root().join("go1/dribblebot");
    let skill = Skill::load(&dir).expect("loads");
    assert_eq!(skill.robot(), RobotKind::Go1);
    assert!(!skill.manifest().skill.placeholder);
    // 75 per frame x 15 frames, as DribbleBot's env.num_observations x num_observation_history.
    assert_eq!(skill.plan().frame_len(), 75);
    let registry = Registry::load(&root().join("go1"), RobotKind::Go1).expect("go1 directory");
    assert_eq!(registry.skills().len(), 1);
    let err = Registry::load(&root().join("go1"), RobotKind::Go2).expect_err("not a Go2 set");
    assert!(err.to_string().contains("trained for go1"), "{err}");
}
