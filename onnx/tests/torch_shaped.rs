//! Models shaped like torch.onnx.export output load and compute what an independent plain-Rust
//! forward pass computes; malformed files and mismatched expectations fail with clear errors.

use dribble_onnx::author::{
    Activation, BatchAxis, LinearLayer, LinearStyle, OnnxGraph, WeightStorage,
};
use dribble_onnx::{Model, ModelError, TensorSpec};
use dribble_test_support::scratch;
use std::path::{Path, PathBuf};
use tract_onnx::pb;

fn elu(x: f32) -> f32 {
    if x > 0.0 { x } else { x.exp() - 1.0 }
}

/// The reference: the recorded layers applied with ELU between them, in f64-free plain Rust.
fn reference_mlp(layers: &[LinearLayer], x: &[f32], hidden_layers: usize) -> Vec<f32> {
    let mut h = x.to_vec();
    for layer in &layers[..hidden_layers] {
        h = layer.apply(&h).into_iter().map(elu).collect();
    }
    layers[hidden_layers].apply(&h)
}

/// A deterministic, non-trivial observation.
fn observation(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i as f32) * 0.37).sin() * 1.5).collect()
}

fn body_graph(style: LinearStyle, batch: BatchAxis, seed: u64) -> OnnxGraph {
    let mut g = OnnxGraph::new("body", seed, batch);
    let x = g.input("obs", 1131);
    let h = g.mlp(&x, &[512, 256, 128], Activation::Elu, style);
    let y = g.linear(&h, 12, style, 1.0);
    g.output("actions", &y);
    g
}

fn assert_close(got: &[f32], want: &[f32], tolerance: f32) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tolerance,
            "element {i}: tract {g} vs reference {w} (|diff| {})",
            (g - w).abs()
        );
    }
}

fn load_body(path: &Path) -> Result<Model, ModelError> {
    Model::load(
        path,
        &[TensorSpec::vector("obs", 1131)],
        &[TensorSpec::vector("actions", 12)],
    )
}

/// torch's default (dynamo) exporter declares every intermediate value with the symbolic
/// batch and, for models over 2 GiB or when asked, writes the weights to `.onnx.data`.
#[test]
fn dynamo_style_model_with_symbolic_value_info_and_external_data_loads_and_runs() {
    let dir = scratch("dynamo");
    let path = dir.join("body.onnx");
    let g = body_graph(LinearStyle::MatMulAdd, BatchAxis::Dynamic, 13).declare_intermediates();
    let written = g.write(&path, WeightStorage::External).unwrap();
    assert_eq!(written.len(), 2, "model and its .onnx.data");
    // The fixture is what it claims: every node output is declared, batch symbolic.
    let (proto, _) = g.to_proto(WeightStorage::External, "body.onnx.data");
    let graph = proto.graph.unwrap();
    assert_eq!(
        graph.value_info.len(),
        graph.node.len() - 1,
        "all but the output"
    );
    for info in &graph.value_info {
        let Some(pb::type_proto::Value::TensorType(t)) =
            info.r#type.as_ref().and_then(|t| t.value.clone())
        else {
            panic!("{}: no tensor type", info.name);
        };
        let batch = t.shape.unwrap().dim[0].value.clone();
        assert_eq!(
            batch,
            Some(pb::tensor_shape_proto::dimension::Value::DimParam(
                "batch".into()
            )),
            "{}",
            info.name
        );
    }
    let mut model = load_body(&path).unwrap();
    let x = observation(1131);
    model.input_mut(0).copy_from_slice(&x);
    model.run().unwrap();
    assert_close(model.output(0), &reference_mlp(g.layers(), &x, 3), 1e-5);
}

#[test]
fn gemm_elu_with_dynamic_batch_matches_reference() {
    let dir = scratch("gemm");
    let path = dir.join("body.onnx");
    let g = body_graph(LinearStyle::Gemm, BatchAxis::Dynamic, 11);
    g.write(&path, WeightStorage::Embedded).unwrap();
    let mut model = load_body(&path).unwrap();
    assert_eq!(model.opset(), 17);
    let x = observation(1131);
    model.input_mut(0).copy_from_slice(&x);
    model.run().unwrap();
    let want = reference_mlp(g.layers(), &x, 3);
    assert_close(model.output(0), &want, 1e-5);
    // Outputs are not trivially zero: the comparison means something.
    assert!(want.iter().any(|v| v.abs() > 1e-2), "{want:?}");
    assert_eq!(model.stats().runs, 1);
    assert!(model.stats().last_ns > 0);
}

#[test]
fn matmul_add_with_external_weights_matches_reference() {
    let dir = scratch("external");
    let path = dir.join("body.onnx");
    let g = body_graph(LinearStyle::MatMulAdd, BatchAxis::Dynamic, 12);
    let written = g.write(&path, WeightStorage::External).unwrap();
    assert_eq!(written, vec![path.clone(), dir.join("body.onnx.data")]);
    // The weights really are outside the model file.
    let model_bytes = std::fs::metadata(&path).unwrap().len();
    let data_bytes = std::fs::metadata(dir.join("body.onnx.data")).unwrap().len();
    assert!(model_bytes < 20_000, "{model_bytes}");
    assert!(data_bytes > 4 * 700_000, "{data_bytes}");
    let mut model = load_body(&path).unwrap();
    let x = observation(1131);
    model.input_mut(0).copy_from_slice(&x);
    model.run().unwrap();
    assert_close(model.output(0), &reference_mlp(g.layers(), &x, 3), 1e-5);
}

#[test]
fn fixed_batch_and_two_heads_selected_by_name() {
    // The paper's high-level actor: shared trunk, softmax index head, tanh command head.
    let dir = scratch("heads");
    let path = dir.join("actor.onnx");
    let mut g = OnnxGraph::new("actor", 5, BatchAxis::Fixed);
    let x = g.input("obs", 53);
    let h = g.mlp(&x, &[512, 256, 128], Activation::Elu, LinearStyle::Gemm);
    let logits = g.linear(&h, 4, LinearStyle::Gemm, 1.0);
    let probs = g.softmax(&logits);
    let command = g.linear(&h, 5, LinearStyle::Gemm, 1.0);
    let command = g.tanh(&command);
    g.output("skill_probs", &probs);
    g.output("command", &command);
    g.write(&path, WeightStorage::Embedded).unwrap();
    // Ask for the outputs in the other order than the file declares them.
    let mut model = Model::load(
        &path,
        &[TensorSpec::vector("obs", 53)],
        &[
            TensorSpec::vector("command", 5),
            TensorSpec::vector("skill_probs", 4),
        ],
    )
    .unwrap();
    let x = observation(53);
    model.input_mut(0).copy_from_slice(&x);
    model.run().unwrap();
    let layers = g.layers();
    let mut trunk = x.clone();
    for layer in &layers[..3] {
        trunk = layer.apply(&trunk).into_iter().map(elu).collect();
    }
    let logits = layers[3].apply(&trunk);
    let max = logits.iter().cloned().fold(f32::MIN, f32::max);
    let exp: Vec<f32> = logits.iter().map(|l| (l - max).exp()).collect();
    let sum: f32 = exp.iter().sum();
    let probs: Vec<f32> = exp.iter().map(|e| e / sum).collect();
    let command: Vec<f32> = layers[4].apply(&trunk).into_iter().map(f32::tanh).collect();
    assert_close(model.output(0), &command, 1e-5);
    assert_close(model.output(1), &probs, 1e-5);
}

#[test]
fn same_seed_writes_the_same_bytes() {
    let a = body_graph(LinearStyle::Gemm, BatchAxis::Dynamic, 3).to_bytes();
    let b = body_graph(LinearStyle::Gemm, BatchAxis::Dynamic, 3).to_bytes();
    let c = body_graph(LinearStyle::Gemm, BatchAxis::Dynamic, 4).to_bytes();
    assert_eq!(a, b);
    assert_ne!(a, c);
}

fn small_model(dir: &Path) -> PathBuf {
    let path = dir.join("small.onnx");
    let mut g = OnnxGraph::new("small", 1, BatchAxis::Dynamic);
    let x = g.input("obs", 8);
    let h = g.mlp(&x, &[16], Activation::Elu, LinearStyle::Gemm);
    let y = g.linear(&h, 3, LinearStyle::Gemm, 1.0);
    g.output("actions", &y);
    g.write(&path, WeightStorage::Embedded).unwrap();
    path
}

fn load_small(path: &Path, input: usize, output: &str) -> Result<Model, ModelError> {
    Model::load(
        path,
        &[TensorSpec::vector("obs", input)],
        &[TensorSpec::vector(output, 3)],
    )
}

#[test]
fn truncated_file_is_a_decode_error_naming_the_file() {
    let dir = scratch("truncated");
    let path = small_model(&dir);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let error = load_small(&path, 8, "actions").unwrap_err();
    let text = error.to_string();
    assert!(matches!(error, ModelError::Decode { .. }), "{text}");
    assert!(text.contains("small.onnx"), "{text}");
    assert!(text.contains("truncated or corrupt"), "{text}");
}

#[test]
fn input_shape_mismatch_names_tensor_and_both_shapes() {
    let dir = scratch("shape");
    let path = small_model(&dir);
    let text = load_small(&path, 9, "actions").unwrap_err().to_string();
    assert_eq!(
        text,
        format!(
            "{}: input 'obs' has shape [batch, 8], expected [1, 9]",
            path.display()
        )
    );
}

#[test]
fn missing_output_lists_the_outputs() {
    let dir = scratch("output");
    let path = small_model(&dir);
    let text = load_small(&path, 8, "action").unwrap_err().to_string();
    assert_eq!(
        text,
        format!(
            "{}: output 'action' not found; the model's outputs are [\"actions\"]",
            path.display()
        )
    );
}

#[test]
fn output_size_mismatch_is_caught() {
    let dir = scratch("outshape");
    let path = small_model(&dir);
    let error = Model::load(
        &path,
        &[TensorSpec::vector("obs", 8)],
        &[TensorSpec::vector("actions", 12)],
    )
    .unwrap_err();
    assert_eq!(
        error.to_string(),
        format!(
            "{}: output 'actions' has shape [batch, 3], expected [1, 12]",
            path.display()
        )
    );
}

#[test]
fn missing_model_and_missing_external_data_are_io_errors() {
    let dir = scratch("missing");
    let error = load_small(&dir.join("nope.onnx"), 8, "actions").unwrap_err();
    assert!(matches!(error, ModelError::Io { .. }));
    assert!(
        error.to_string().contains("nope.onnx: cannot read"),
        "{error}"
    );

    let path = dir.join("body.onnx");
    body_graph(LinearStyle::Gemm, BatchAxis::Dynamic, 1)
        .write(&path, WeightStorage::External)
        .unwrap();
    std::fs::remove_file(dir.join("body.onnx.data")).unwrap();
    let text = load_body(&path).unwrap_err().to_string();
    assert!(
        text.starts_with(&format!("{}: tract could not", path.display())),
        "{text}"
    );
    assert!(text.contains("body.onnx.data"), "{text}");
}

#[test]
fn unfed_input_is_reported() {
    let dir = scratch("unfed");
    let path = dir.join("two.onnx");
    let mut g = OnnxGraph::new("two", 1, BatchAxis::Dynamic);
    let a = g.input("obs", 4);
    let b = g.input("latent", 2);
    let c = g.concat(&[&a, &b]);
    let y = g.linear(&c, 3, LinearStyle::Gemm, 1.0);
    g.output("actions", &y);
    g.write(&path, WeightStorage::Embedded).unwrap();
    let text = Model::load(
        &path,
        &[TensorSpec::vector("obs", 4)],
        &[TensorSpec::vector("actions", 3)],
    )
    .unwrap_err()
    .to_string();
    assert!(text.contains("input 'latent' that nothing feeds"), "{text}");
}
