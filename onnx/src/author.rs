//! Writing ONNX files shaped like `torch.onnx.export` output, for fixtures and placeholder
//! skills, without Python.
//!
//! A graph is built from the operators MLP policies export to — `Gemm` (as `nn.Linear`
//! exports: weight `[out, in]`, `transB = 1`) or `MatMul` + `Add` (weight `[in, out]`), `Elu`,
//! `Tanh`, `Softmax`, `Concat` — with opset 17 and, by default, a dynamic batch axis declared as
//! `dim_param: "batch"` the way `dynamic_axes={"obs": {0: "batch"}}` writes it. Weights are drawn
//! from a seeded ChaCha8 generator (PyTorch's default `nn.Linear` bounds, ±1/√fan_in, times a
//! per-layer gain), so the same seed always writes the same bytes. Weights can be embedded or
//! stored in one external data file next to the model, as `torch.onnx.export` does for large
//! models (tensors of 1 KiB or more go external, like onnx's `convert_model_to_external_data`).
//!
//! The encoding uses tract-onnx's own protobuf types (`tract_onnx::pb`, prost).

use prost::Message;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use tract_onnx::pb;
use tract_onnx::pb::tensor_shape_proto::{Dimension, dimension::Value as DimValue};

/// The opset torch.onnx.export writes by default in recent releases (and the one tract is
/// tested against).
pub const OPSET: i64 = 17;

/// IR version matching opset 17.
pub const IR_VERSION: i64 = 8;

/// Tensors at least this large (bytes) go to the external data file when one is used.
pub const EXTERNAL_THRESHOLD_BYTES: usize = 1024;

/// How the batch axis of inputs and outputs is declared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BatchAxis {
    /// `dim_param: "batch"`, as `dynamic_axes` exports it.
    Dynamic,
    /// A fixed batch of 1.
    Fixed,
}

/// How a fully connected layer is expressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinearStyle {
    /// One `Gemm` node, weight `[out, in]`, `transB = 1` (what `nn.Linear` exports).
    Gemm,
    /// `MatMul` with weight `[in, out]` followed by `Add` of the bias.
    MatMulAdd,
}

/// Where weights are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightStorage {
    /// Inside the `.onnx` file (`raw_data`).
    Embedded,
    /// Large tensors in `<file name>.data` beside the model (`data_location = EXTERNAL`).
    External,
}

/// A value in the graph being built: its name and its width (features per batch row).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Value {
    /// The tensor name.
    pub name: String,
    /// Number of features.
    pub width: usize,
}

/// The parameters of one fully connected layer as written, so tests can recompute the network
/// independently: `y = W x + b` with `weight` row-major `[out][in]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearLayer {
    /// Input value name.
    pub input: String,
    /// Output value name.
    pub output: String,
    /// Input features.
    pub in_features: usize,
    /// Output features.
    pub out_features: usize,
    /// Weights, row-major `[out][in]`.
    pub weight: Vec<f32>,
    /// Biases, `[out]`.
    pub bias: Vec<f32>,
}

impl LinearLayer {
    /// `W x + b` for one input vector.
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        (0..self.out_features)
            .map(|o| {
                let row = &self.weight[o * self.in_features..(o + 1) * self.in_features];
                self.bias[o] + row.iter().zip(x).map(|(w, v)| w * v).sum::<f32>()
            })
            .collect()
    }
}

struct Initializer {
    name: String,
    dims: Vec<i64>,
    data: Vec<f32>,
}

/// An ONNX graph under construction.
pub struct OnnxGraph {
    name: String,
    batch: BatchAxis,
    rng: ChaCha8Rng,
    nodes: Vec<pb::NodeProto>,
    initializers: Vec<Initializer>,
    inputs: Vec<Value>,
    outputs: Vec<Value>,
    layers: Vec<LinearLayer>,
    next_id: usize,
    /// Every node output with its width, for `value_info` (see [`OnnxGraph::declare_intermediates`]).
    intermediates: Vec<Value>,
    declare_intermediates: bool,
}

fn attribute_float(name: &str, value: f32) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Float as i32,
        f: value,
        ..Default::default()
    }
}

fn attribute_int(name: &str, value: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i: value,
        ..Default::default()
    }
}

impl OnnxGraph {
    /// An empty graph named `name` whose weights come from `seed`.
    pub fn new(name: &str, seed: u64, batch: BatchAxis) -> Self {
        Self {
            name: name.to_string(),
            batch,
            rng: ChaCha8Rng::seed_from_u64(seed),
            nodes: Vec::new(),
            initializers: Vec::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            layers: Vec::new(),
            next_id: 0,
            intermediates: Vec::new(),
            declare_intermediates: false,
        }
    }

    /// Declare the shape of every intermediate value in `graph.value_info`, batch axis
    /// included (symbolic `batch` with [`BatchAxis::Dynamic`]), as torch's default dynamo
    /// exporter (`torch.onnx.export(..., dynamo=True)`, torch ≥ 2.5) writes its models.
    pub fn declare_intermediates(mut self) -> Self {
        self.declare_intermediates = true;
        self
    }

    /// A node output of `width` features.
    fn value(&mut self, name: String, width: usize) -> Value {
        let value = Value { name, width };
        self.intermediates.push(value.clone());
        value
    }

    fn fresh(&mut self, stem: &str) -> String {
        self.next_id += 1;
        format!("/{stem}_{}", self.next_id)
    }

    fn node(&mut self, op: &str, inputs: &[&str], attributes: Vec<pb::AttributeProto>) -> String {
        let output = self.fresh(&op.to_lowercase());
        self.nodes.push(pb::NodeProto {
            name: format!("{op}{output}"),
            op_type: op.to_string(),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.clone()],
            attribute: attributes,
            ..Default::default()
        });
        output
    }

    /// Declare a graph input `[batch, width]`.
    pub fn input(&mut self, name: &str, width: usize) -> Value {
        let value = Value {
            name: name.to_string(),
            width,
        };
        self.inputs.push(value.clone());
        value
    }

    /// A fully connected layer to `out_features`, weights and biases uniform in
    /// ±`gain`/√fan_in.
    pub fn linear(
        &mut self,
        x: &Value,
        out_features: usize,
        style: LinearStyle,
        gain: f32,
    ) -> Value {
        let in_features = x.width;
        let bound = gain / (in_features as f32).sqrt();
        let weight: Vec<f32> = (0..in_features * out_features)
            .map(|_| self.rng.random_range(-bound..=bound))
            .collect();
        let bias: Vec<f32> = (0..out_features)
            .map(|_| self.rng.random_range(-bound..=bound))
            .collect();
        self.linear_with(x, weight, bias, style)
    }

    /// A fully connected layer with given parameters: `weight` row-major `[out][in]` (as
    /// `nn.Linear` stores it), `bias` `[out]`; the output width is `bias.len()`. Used to export
    /// trained networks.
    pub fn linear_with(
        &mut self,
        x: &Value,
        weight: Vec<f32>,
        bias: Vec<f32>,
        style: LinearStyle,
    ) -> Value {
        let in_features = x.width;
        let out_features = bias.len();
        assert_eq!(
            weight.len(),
            in_features * out_features,
            "weight of {} elements for a {in_features} -> {out_features} layer",
            weight.len()
        );
        let layer_id = self.layers.len();
        let weight_name = format!("layer{layer_id}.weight");
        let bias_name = format!("layer{layer_id}.bias");
        let output = match style {
            LinearStyle::Gemm => {
                self.initializers.push(Initializer {
                    name: weight_name.clone(),
                    dims: vec![out_features as i64, in_features as i64],
                    data: weight.clone(),
                });
                self.initializers.push(Initializer {
                    name: bias_name.clone(),
                    dims: vec![out_features as i64],
                    data: bias.clone(),
                });
                self.node(
                    "Gemm",
                    &[&x.name, &weight_name, &bias_name],
                    vec![
                        attribute_float("alpha", 1.0),
                        attribute_float("beta", 1.0),
                        attribute_int("transB", 1),
                    ],
                )
            }
            LinearStyle::MatMulAdd => {
                let mut transposed = vec![0.0; weight.len()];
                for o in 0..out_features {
                    for i in 0..in_features {
                        transposed[i * out_features + o] = weight[o * in_features + i];
                    }
                }
                self.initializers.push(Initializer {
                    name: weight_name.clone(),
                    dims: vec![in_features as i64, out_features as i64],
                    data: transposed,
                });
                self.initializers.push(Initializer {
                    name: bias_name.clone(),
                    dims: vec![out_features as i64],
                    data: bias.clone(),
                });
                let product = self.node("MatMul", &[&x.name, &weight_name], Vec::new());
                self.value(product.clone(), out_features);
                self.node("Add", &[&product, &bias_name], Vec::new())
            }
        };
        self.layers.push(LinearLayer {
            input: x.name.clone(),
            output: output.clone(),
            in_features,
            out_features,
            weight,
            bias,
        });
        self.value(output, out_features)
    }

    /// ELU with alpha 1 (what `nn.ELU()` exports).
    pub fn elu(&mut self, x: &Value) -> Value {
        let name = self.node("Elu", &[&x.name], vec![attribute_float("alpha", 1.0)]);
        self.value(name, x.width)
    }

    /// Hyperbolic tangent.
    pub fn tanh(&mut self, x: &Value) -> Value {
        let name = self.node("Tanh", &[&x.name], Vec::new());
        self.value(name, x.width)
    }

    /// Softmax over the feature axis.
    pub fn softmax(&mut self, x: &Value) -> Value {
        let name = self.node("Softmax", &[&x.name], vec![attribute_int("axis", -1)]);
        self.value(name, x.width)
    }

    /// Concatenation along the feature axis.
    pub fn concat(&mut self, parts: &[&Value]) -> Value {
        let names: Vec<&str> = parts.iter().map(|v| v.name.as_str()).collect();
        let name = self.node("Concat", &names, vec![attribute_int("axis", 1)]);
        let width = parts.iter().map(|v| v.width).sum();
        self.value(name, width)
    }

    /// Declare `value` a graph output named `name` (renaming the tensor, as `output_names`
    /// does in torch.onnx.export).
    pub fn output(&mut self, name: &str, value: &Value) -> Value {
        for node in &mut self.nodes {
            for tensor in node.input.iter_mut().chain(node.output.iter_mut()) {
                if *tensor == value.name {
                    *tensor = name.to_string();
                }
            }
        }
        for v in &mut self.intermediates {
            if v.name == value.name {
                v.name = name.to_string();
            }
        }
        for layer in &mut self.layers {
            if layer.output == value.name {
                layer.output = name.to_string();
            }
            if layer.input == value.name {
                layer.input = name.to_string();
            }
        }
        let renamed = Value {
            name: name.to_string(),
            width: value.width,
        };
        self.outputs.push(renamed.clone());
        renamed
    }

    /// The fully connected layers in creation order.
    pub fn layers(&self) -> &[LinearLayer] {
        &self.layers
    }

    fn value_info(&self, value: &Value) -> pb::ValueInfoProto {
        let batch = match self.batch {
            BatchAxis::Dynamic => DimValue::DimParam("batch".to_string()),
            BatchAxis::Fixed => DimValue::DimValue(1),
        };
        let dims = [batch, DimValue::DimValue(value.width as i64)]
            .into_iter()
            .map(|v| Dimension {
                value: Some(v),
                ..Default::default()
            })
            .collect();
        pb::ValueInfoProto {
            name: value.name.clone(),
            r#type: Some(pb::TypeProto {
                value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                    elem_type: pb::tensor_proto::DataType::Float as i32,
                    shape: Some(pb::TensorShapeProto { dim: dims }),
                })),
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    /// The model protobuf and, for [`WeightStorage::External`], the external data bytes that
    /// must be written to `external_location` beside the model.
    pub fn to_proto(
        &self,
        storage: WeightStorage,
        external_location: &str,
    ) -> (pb::ModelProto, Vec<u8>) {
        let mut external = Vec::new();
        let initializer = self
            .initializers
            .iter()
            .map(|init| {
                let raw: Vec<u8> = init.data.iter().flat_map(|v| v.to_le_bytes()).collect();
                let mut tensor = pb::TensorProto {
                    name: init.name.clone(),
                    dims: init.dims.clone(),
                    data_type: pb::tensor_proto::DataType::Float as i32,
                    ..Default::default()
                };
                if storage == WeightStorage::External && raw.len() >= EXTERNAL_THRESHOLD_BYTES {
                    // 64-byte aligned offsets, so every tensor can be mapped as f32 in place.
                    while external.len() % 64 != 0 {
                        external.push(0);
                    }
                    let entry = |key: &str, value: String| pb::StringStringEntryProto {
                        key: key.to_string(),
                        value,
                    };
                    tensor.data_location = Some(pb::tensor_proto::DataLocation::External as i32);
                    tensor.external_data = vec![
                        entry("location", external_location.to_string()),
                        entry("offset", external.len().to_string()),
                        entry("length", raw.len().to_string()),
                    ];
                    external.extend_from_slice(&raw);
                } else {
                    tensor.raw_data = raw;
                }
                tensor
            })
            .collect();
        let graph = pb::GraphProto {
            name: self.name.clone(),
            node: self.nodes.clone(),
            initializer,
            input: self.inputs.iter().map(|v| self.value_info(v)).collect(),
            output: self.outputs.iter().map(|v| self.value_info(v)).collect(),
            value_info: self
                .intermediates
                .iter()
                .filter(|v| self.declare_intermediates && !self.outputs.contains(v))
                .map(|v| self.value_info(v))
                .collect(),
            ..Default::default()
        };
        let model = pb::ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "dribble-onnx".to_string(),
            producer_version: env!("CARGO_PKG_VERSION").to_string(),
            graph: Some(graph),
            ..Default::default()
        };
        (model, external)
    }

    /// Encode the model to bytes (external data, if any, discarded: use [`OnnxGraph::write`]).
    pub fn to_bytes(&self) -> Vec<u8> {
        self.to_proto(WeightStorage::Embedded, "").0.encode_to_vec()
    }

    /// Write the model to `path` (and, for [`WeightStorage::External`], its weights to
    /// `<file name>.data` beside it); returns the files written.
    pub fn write(&self, path: &Path, storage: WeightStorage) -> std::io::Result<Vec<PathBuf>> {
        let file_name = path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| std::io::Error::other(format!("{}: no file name", path.display())))?;
        let location = format!("{file_name}.data");
        let (model, external) = self.to_proto(storage, &location);
        std::fs::write(path, model.encode_to_vec())?;
        let mut written = vec![path.to_path_buf()];
        if storage == WeightStorage::External {
            let data_path = path.with_file_name(&location);
            std::fs::write(&data_path, external)?;
            written.push(data_path);
        }
        Ok(written)
    }
}

/// The nonlinearity after a layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// ELU (alpha 1).
    Elu,
    /// Hyperbolic tangent.
    Tanh,
    /// None (a linear layer).
    Identity,
}

impl OnnxGraph {
    /// Apply an activation.
    pub fn activate(&mut self, x: &Value, activation: Activation) -> Value {
        match activation {
            Activation::Elu => self.elu(x),
            Activation::Tanh => self.tanh(x),
            Activation::Identity => x.clone(),
        }
    }

    /// A stack of linear layers with `activation` after each: the trunk of every legged_gym
    /// actor (`hidden = [512, 256, 128]`, ELU).
    pub fn mlp(
        &mut self,
        x: &Value,
        hidden: &[usize],
        activation: Activation,
        style: LinearStyle,
    ) -> Value {
        let mut h = x.clone();
        for &width in hidden {
            let linear = self.linear(&h, width, style, 1.0);
            h = self.activate(&linear, activation);
        }
        h
    }
}
