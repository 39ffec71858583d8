//! Reading a fully connected network's weights back out of an ONNX file: the `Gemm` layers of
//! an MLP exported as `torch.onnx.export` writes `nn.Linear` (and as [`crate::author`] writes
//! them), so a trained policy can initialise a new training run.

use crate::model::ModelError;
use std::path::Path;
use tract_onnx::pb;

/// One `Gemm` layer: `y = x Wᵀ + b`.
#[derive(Clone, Debug, PartialEq)]
pub struct GemmLayer {
    /// Input width.
    pub in_features: usize,
    /// Output width.
    pub out_features: usize,
    /// Weight, row-major `[out][in]` (`nn.Linear`'s layout).
    pub weight: Vec<f32>,
    /// Bias, `[out]`.
    pub bias: Vec<f32>,
}

fn malformed(path: &Path, reason: String) -> ModelError {
    ModelError::Weights {
        path: path.to_path_buf(),
        reason,
    }
}

/// The float32 values of an embedded initializer.
fn floats(tensor: &pb::TensorProto) -> Result<Vec<f32>, String> {
    if tensor.data_type != pb::tensor_proto::DataType::Float as i32 {
        return Err(format!("initializer '{}' is not float32", tensor.name));
    }
    if !tensor.external_data.is_empty() {
        return Err(format!(
            "initializer '{}' is stored externally (only embedded weights are read)",
            tensor.name
        ));
    }
    if !tensor.float_data.is_empty() {
        return Ok(tensor.float_data.clone());
    }
    if !tensor.raw_data.len().is_multiple_of(4) {
        return Err(format!(
            "initializer '{}' has {} raw bytes, not a whole number of float32",
            tensor.name,
            tensor.raw_data.len()
        ));
    }
    Ok(tensor
        .raw_data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn layer(node: &pb::NodeProto, initializers: &[pb::TensorProto]) -> Result<GemmLayer, String> {
    let initializer = |name: &str| initializers.iter().find(|t| t.name == name);
    let int_attribute = |name: &str, default: i64| {
        node.attribute
            .iter()
            .find(|a| a.name == name)
            .map_or(default, |a| a.i)
    };
    let float_attribute = |name: &str| {
        node.attribute
            .iter()
            .find(|a| a.name == name)
            .map_or(1.0, |a| a.f)
    };
    let node_name = if node.name.is_empty() {
        &node.output[0]
    } else {
        &node.name
    };
    if int_attribute("transA", 0) != 0
        || float_attribute("alpha") != 1.0
        || float_attribute("beta") != 1.0
    {
        return Err(format!(
            "Gemm '{node_name}' is not a plain linear layer (transA, alpha or beta)"
        ));
    }
    let [_, w_name, b_name] = node.input.as_slice() else {
        return Err(format!("Gemm '{node_name}' has no bias input"));
    };
    let w = initializer(w_name)
        .ok_or_else(|| format!("Gemm '{node_name}': weight '{w_name}' is not an initializer"))?;
    let b = initializer(b_name)
        .ok_or_else(|| format!("Gemm '{node_name}': bias '{b_name}' is not an initializer"))?;
    let [d0, d1] = w.dims.as_slice() else {
        return Err(format!(
            "weight '{w_name}' has dims {:?}, expected two",
            w.dims
        ));
    };
    let (d0, d1) = (*d0 as usize, *d1 as usize);
    let values = floats(w)?;
    let bias = floats(b)?;
    if values.len() != d0 * d1 {
        return Err(format!(
            "weight '{w_name}' has {} values for dims [{d0}, {d1}]",
            values.len()
        ));
    }
    // transB = 1 stores [out, in] (nn.Linear); transB = 0 stores [in, out].
    let (out_features, in_features, weight) = if int_attribute("transB", 0) == 1 {
        (d0, d1, values)
    } else {
        let mut t = vec![0.0; values.len()];
        for i in 0..d0 {
            for o in 0..d1 {
                t[o * d0 + i] = values[i * d1 + o];
            }
        }
        (d1, d0, t)
    };
    if bias.len() != out_features {
        return Err(format!(
            "bias '{b_name}' has {} values for {out_features} outputs",
            bias.len()
        ));
    }
    Ok(GemmLayer {
        in_features,
        out_features,
        weight,
        bias,
    })
}

/// The `Gemm` layers of the model at `path`, in graph order. Errors name the file and the node
/// or initializer (a weight stored externally, not float32, or of the wrong size).
pub fn gemm_layers(path: &Path) -> Result<Vec<GemmLayer>, ModelError> {
    use prost::Message;
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let proto = pb::ModelProto::decode(bytes.as_slice()).map_err(|e| ModelError::Decode {
        path: path.to_path_buf(),
        bytes: bytes.len(),
        reason: e.to_string(),
    })?;
    let graph = proto.graph.as_ref().ok_or_else(|| ModelError::NoGraph {
        path: path.to_path_buf(),
    })?;
    graph
        .node
        .iter()
        .filter(|n| n.op_type == "Gemm")
        .map(|n| layer(n, &graph.initializer).map_err(|r| malformed(path, r)))
        .collect()
}
