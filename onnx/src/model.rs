//! Loading, validating and running one ONNX model with tract.
//!
//! On loading, the file's declared inputs and outputs are checked against what
//! the caller expects (names and shapes; a symbolic dimension such as torch.onnx.export's
//! dynamic `batch` axis matches any size), the inputs are then fixed to the caller's concrete
//! shapes *before* `into_optimized` (a symbolic batch costs about 20 % at run time), and one
//! `SimpleState` is created and reused for every call. Running copies the caller's input
//! buffers into tensors owned by the model and tract's outputs into buffers owned by the model,
//! so the caller's side allocates nothing; what tract itself allocates inside `run` is counted
//! (when [`crate::CountingAllocator`] is installed) and reported by [`Model::stats`].

use crate::allocation::thread_allocations;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use tract_onnx::pb;
use tract_onnx::pb::tensor_shape_proto::dimension::Value as DimValue;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::InferenceFact;

/// A tensor the caller feeds or reads: its name in the ONNX graph and its concrete shape
/// (batch included, e.g. `[1, 1131]`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSpec {
    /// Name of the graph input or output.
    pub name: String,
    /// Concrete shape the caller uses; the element count is the buffer length.
    pub shape: Vec<usize>,
}

impl TensorSpec {
    /// A `[1, len]` tensor: one observation or one output vector, batch 1.
    pub fn vector(name: &str, len: usize) -> Self {
        Self {
            name: name.to_string(),
            shape: vec![1, len],
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the tensor holds no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A shape as the file declares it: fixed sizes and symbolic names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DeclaredDim {
    /// A fixed size.
    Fixed(usize),
    /// A symbolic size such as `batch`; any size matches.
    Symbolic(String),
    /// The file gives no size.
    Unknown,
}

impl fmt::Display for DeclaredDim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeclaredDim::Fixed(n) => write!(f, "{n}"),
            DeclaredDim::Symbolic(s) => f.write_str(s),
            DeclaredDim::Unknown => f.write_str("?"),
        }
    }
}

/// Formats `[a, b, c]`.
fn shape_text<T: fmt::Display>(dims: &[T]) -> String {
    let inner: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    format!("[{}]", inner.join(", "))
}

/// Why a model could not be loaded. Every variant names the file; tensor errors name the tensor
/// and both shapes.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file (or an external weight file) could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The model file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bytes are not an ONNX protobuf (truncated or corrupt).
    #[error(
        "{path}: not a valid ONNX model (truncated or corrupt protobuf, {bytes} bytes): {reason}"
    )]
    Decode {
        /// The model file.
        path: PathBuf,
        /// The file's size.
        bytes: usize,
        /// The protobuf decoder's message.
        reason: String,
    },
    /// A layer's weights cannot be read back ([`crate::gemm_layers`]).
    #[error("{path}: cannot read the weights: {reason}")]
    Weights {
        /// The model file.
        path: PathBuf,
        /// Which node or initializer, and what is wrong.
        reason: String,
    },
    /// The protobuf has no graph.
    #[error("{path}: the ONNX model has no graph")]
    NoGraph {
        /// The model file.
        path: PathBuf,
    },
    /// An input the caller feeds is not an input of the graph.
    #[error("{path}: input '{name}' not found; the model's inputs are {available:?}")]
    MissingInput {
        /// The model file.
        path: PathBuf,
        /// The input the caller expected.
        name: String,
        /// The graph's inputs.
        available: Vec<String>,
    },
    /// The graph has an input the caller does not feed.
    #[error(
        "{path}: the model has input '{name}' that nothing feeds (expected inputs {expected:?})"
    )]
    UnexpectedInput {
        /// The model file.
        path: PathBuf,
        /// The graph input.
        name: String,
        /// What the caller feeds.
        expected: Vec<String>,
    },
    /// An output the caller reads is not an output of the graph.
    #[error("{path}: output '{name}' not found; the model's outputs are {available:?}")]
    MissingOutput {
        /// The model file.
        path: PathBuf,
        /// The output the caller expected.
        name: String,
        /// The graph's outputs.
        available: Vec<String>,
    },
    /// A tensor's shape differs from the caller's.
    #[error("{path}: {role} '{name}' has shape {found}, expected {expected}")]
    Shape {
        /// The model file.
        path: PathBuf,
        /// `input` or `output`.
        role: &'static str,
        /// The tensor.
        name: String,
        /// The shape in the file (or as tract computed it).
        found: String,
        /// The shape the caller expects.
        expected: String,
    },
    /// A tensor is not float32.
    #[error("{path}: {role} '{name}' has element type {found}, expected float32")]
    ElementType {
        /// The model file.
        path: PathBuf,
        /// `input` or `output`.
        role: &'static str,
        /// The tensor.
        name: String,
        /// The ONNX element type found.
        found: String,
    },
    /// tract refused the model (unsupported operator, missing external data, …).
    #[error("{path}: tract could not {stage}: {reason}")]
    Tract {
        /// The model file.
        path: PathBuf,
        /// What tract was doing.
        stage: &'static str,
        /// tract's error chain.
        reason: String,
    },
}

/// Why one inference call failed (tract error at run time; should not happen for a model that
/// loaded, since shapes are fixed).
#[derive(Debug, thiserror::Error)]
#[error("{path}: inference failed: {reason}")]
pub struct RunError {
    /// The model file.
    pub path: PathBuf,
    /// tract's error chain.
    pub reason: String,
}

/// Timing and allocation figures of the calls made so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Calls completed.
    pub runs: u64,
    /// Duration of the last call, ns.
    pub last_ns: u64,
    /// Longest call, ns.
    pub max_ns: u64,
    /// Sum of all call durations, ns.
    pub total_ns: u64,
    /// Heap allocations tract made during the last call (0 when the counting allocator is not
    /// installed: check [`crate::counting_active`]).
    pub last_allocations: u64,
    /// Fewest allocations in one call (after the first call).
    pub min_allocations: u64,
    /// Most allocations in one call.
    pub max_allocations: u64,
}

/// Percentiles of a set of latency samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LatencySummary {
    /// Number of samples.
    pub samples: usize,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Slowest sample, ns.
    pub max_ns: u64,
}

impl LatencySummary {
    /// Summarise `samples_ns` (sorted in place; nearest-rank percentiles).
    pub fn from_samples(samples_ns: &mut [u64]) -> Self {
        if samples_ns.is_empty() {
            return Self::default();
        }
        samples_ns.sort_unstable();
        let rank = |p: f64| {
            let n = samples_ns.len();
            let idx = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
            samples_ns[idx]
        };
        Self {
            samples: samples_ns.len(),
            p50_ns: rank(0.50),
            p99_ns: rank(0.99),
            max_ns: samples_ns[samples_ns.len() - 1],
        }
    }
}

/// One loaded, optimised model with fixed shapes, its reused state and its I/O buffers.
pub struct Model {
    path: PathBuf,
    state: TypedSimpleState,
    input_specs: Vec<TensorSpec>,
    output_specs: Vec<TensorSpec>,
    input_buffers: Vec<Vec<f32>>,
    input_tensors: Vec<Arc<Tensor>>,
    output_buffers: Vec<Vec<f32>>,
    stats: RunStats,
    producer: String,
    opset: i64,
}

impl fmt::Debug for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("inputs", &self.input_specs)
            .field("outputs", &self.output_specs)
            .finish_non_exhaustive()
    }
}

/// The declared element type and shape of a graph input or output.
fn declared_type(info: &pb::ValueInfoProto) -> (Option<i32>, Option<Vec<DeclaredDim>>) {
    let Some(pb::type_proto::Value::TensorType(tensor)) =
        info.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        return (None, None);
    };
    let shape = tensor.shape.as_ref().map(|shape| {
        shape
            .dim
            .iter()
            .map(|d| match &d.value {
                Some(DimValue::DimValue(v)) if *v >= 0 => DeclaredDim::Fixed(*v as usize),
                Some(DimValue::DimParam(p)) if !p.is_empty() => DeclaredDim::Symbolic(p.clone()),
                _ => DeclaredDim::Unknown,
            })
            .collect()
    });
    (Some(tensor.elem_type), shape)
}

/// Name of an ONNX element type code.
fn element_type_name(code: i32) -> String {
    pb::tensor_proto::DataType::try_from(code)
        .map(|t| t.as_str_name().to_lowercase())
        .unwrap_or_else(|_| format!("code {code}"))
}

/// Check one declared tensor against the caller's spec.
fn check_declared(
    path: &Path,
    role: &'static str,
    info: &pb::ValueInfoProto,
    spec: &TensorSpec,
) -> Result<(), ModelError> {
    let (elem_type, shape) = declared_type(info);
    let float = pb::tensor_proto::DataType::Float as i32;
    if let Some(code) = elem_type
        && code != float
    {
        return Err(ModelError::ElementType {
            path: path.to_path_buf(),
            role,
            name: spec.name.clone(),
            found: element_type_name(code),
        });
    }
    if let Some(dims) = shape {
        let matches = dims.len() == spec.shape.len()
            && dims.iter().zip(&spec.shape).all(|(d, &want)| match d {
                DeclaredDim::Fixed(n) => *n == want,
                DeclaredDim::Symbolic(_) | DeclaredDim::Unknown => true,
            });
        if !matches {
            return Err(ModelError::Shape {
                path: path.to_path_buf(),
                role,
                name: spec.name.clone(),
                found: shape_text(&dims),
                expected: shape_text(&spec.shape),
            });
        }
    }
    Ok(())
}

/// The external data files a model's weights live in (`location` of every initializer stored
/// externally), in order of first reference, relative to the model's folder.
pub fn external_data_files(path: &Path, bytes: &[u8]) -> Result<Vec<String>, ModelError> {
    use prost::Message;
    let proto = pb::ModelProto::decode(bytes).map_err(|e| ModelError::Decode {
        path: path.to_path_buf(),
        bytes: bytes.len(),
        reason: e.to_string(),
    })?;
    let mut files: Vec<String> = Vec::new();
    let initializers = proto.graph.iter().flat_map(|g| &g.initializer);
    for entry in initializers.flat_map(|t| &t.external_data) {
        if entry.key == "location" && !files.contains(&entry.value) {
            files.push(entry.value.clone());
        }
    }
    Ok(files)
}

fn tract_error(path: &Path, stage: &'static str, error: impl fmt::Display) -> ModelError {
    ModelError::Tract {
        path: path.to_path_buf(),
        stage,
        reason: format!("{error:#}"),
    }
}

impl Model {
    /// Load `path`, expecting exactly the graph inputs `inputs` (fed in that order) and reading
    /// the graph outputs `outputs` (in that order; other outputs are pruned).
    pub fn load(
        path: &Path,
        inputs: &[TensorSpec],
        outputs: &[TensorSpec],
    ) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(path, &bytes, inputs, outputs)
    }

    /// Load a model whose bytes the caller already read (e.g. to hash them); `path` names the
    /// file in messages and locates external weight files (relative to its folder).
    pub fn from_bytes(
        path: &Path,
        bytes: &[u8],
        inputs: &[TensorSpec],
        outputs: &[TensorSpec],
    ) -> Result<Self, ModelError> {
        use prost::Message;
        let mut proto = pb::ModelProto::decode(bytes).map_err(|e| ModelError::Decode {
            path: path.to_path_buf(),
            bytes: bytes.len(),
            reason: e.to_string(),
        })?;
        // Shapes of intermediate values are hints tract re-derives from the inputs. The dynamo
        // exporter declares them with the symbolic batch, which tract would then have to
        // unify with the concrete batch fixed below ("Impossible to unify Val(1) with
        // Sym(batch)"): drop them.
        if let Some(graph) = proto.graph.as_mut() {
            graph.value_info.clear();
        }
        let graph = proto.graph.as_ref().ok_or_else(|| ModelError::NoGraph {
            path: path.to_path_buf(),
        })?;
        let initializers: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let graph_inputs: Vec<&pb::ValueInfoProto> = graph
            .input
            .iter()
            .filter(|i| !initializers.contains(&i.name.as_str()))
            .collect();
        let input_names: Vec<String> = graph_inputs.iter().map(|i| i.name.clone()).collect();
        let output_names: Vec<String> = graph.output.iter().map(|o| o.name.clone()).collect();
        for spec in inputs {
            let info = graph_inputs
                .iter()
                .find(|i| i.name == spec.name)
                .ok_or_else(|| ModelError::MissingInput {
                    path: path.to_path_buf(),
                    name: spec.name.clone(),
                    available: input_names.clone(),
                })?;
            check_declared(path, "input", info, spec)?;
        }
        if let Some(extra) = input_names
            .iter()
            .find(|name| !inputs.iter().any(|s| &s.name == *name))
        {
            return Err(ModelError::UnexpectedInput {
                path: path.to_path_buf(),
                name: extra.clone(),
                expected: inputs.iter().map(|s| s.name.clone()).collect(),
            });
        }
        for spec in outputs {
            let info = graph
                .output
                .iter()
                .find(|o| o.name == spec.name)
                .ok_or_else(|| ModelError::MissingOutput {
                    path: path.to_path_buf(),
                    name: spec.name.clone(),
                    available: output_names.clone(),
                })?;
            check_declared(path, "output", info, spec)?;
        }

        let dir = path
            .parent()
            .map(|d| {
                if d.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    d
                }
            })
            .unwrap_or(Path::new("."));
        let dir_text = dir.to_str().ok_or_else(|| ModelError::Tract {
            path: path.to_path_buf(),
            stage: "resolve external data",
            reason: "the model's folder is not valid UTF-8".to_string(),
        })?;
        let parsed = tract_onnx::onnx()
            .parse(&proto, Some(dir_text))
            .map_err(|e| tract_error(path, "parse the graph", e))?;
        if !parsed.unresolved_inputs.is_empty() {
            return Err(tract_error(
                path,
                "parse the graph",
                format!("unresolved inputs {:?}", parsed.unresolved_inputs),
            ));
        }
        let mut model = parsed.model;
        model
            .set_input_names(inputs.iter().map(|s| s.name.as_str()))
            .map_err(|e| tract_error(path, "select the inputs", e))?;
        for (ix, spec) in inputs.iter().enumerate() {
            let fact = InferenceFact::dt_shape(f32::datum_type(), spec.shape.as_slice());
            model
                .set_input_fact(ix, fact)
                .map_err(|e| tract_error(path, "fix the input shapes", e))?;
        }
        model
            .select_outputs_by_name(outputs.iter().map(|s| s.name.as_str()))
            .map_err(|e| tract_error(path, "select the outputs", e))?;
        let typed = model
            .into_optimized()
            .map_err(|e| tract_error(path, "optimise the model", e))?;
        for (ix, spec) in outputs.iter().enumerate() {
            let fact = typed
                .output_fact(ix)
                .map_err(|e| tract_error(path, "type the outputs", e))?;
            let concrete = fact.shape.as_concrete();
            if concrete != Some(spec.shape.as_slice()) {
                return Err(ModelError::Shape {
                    path: path.to_path_buf(),
                    role: "output",
                    name: spec.name.clone(),
                    found: format!("{:?}", fact.shape),
                    expected: shape_text(&spec.shape),
                });
            }
            if fact.datum_type != f32::datum_type() {
                return Err(ModelError::ElementType {
                    path: path.to_path_buf(),
                    role: "output",
                    name: spec.name.clone(),
                    found: format!("{:?}", fact.datum_type),
                });
            }
        }
        let plan = typed
            .into_runnable()
            .map_err(|e| tract_error(path, "plan the model", e))?;
        let state = TypedSimpleState::new(&plan)
            .map_err(|e| tract_error(path, "create the model state", e))?;
        let mut input_tensors = Vec::with_capacity(inputs.len());
        for spec in inputs {
            let tensor = Tensor::zero::<f32>(&spec.shape)
                .map_err(|e| tract_error(path, "allocate the inputs", e))?;
            input_tensors.push(Arc::new(tensor));
        }
        let opset = proto
            .opset_import
            .iter()
            .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
            .map(|o| o.version)
            .unwrap_or(0);
        Ok(Self {
            path: path.to_path_buf(),
            state,
            input_buffers: inputs.iter().map(|s| vec![0.0; s.len()]).collect(),
            output_buffers: outputs.iter().map(|s| vec![0.0; s.len()]).collect(),
            input_specs: inputs.to_vec(),
            output_specs: outputs.to_vec(),
            input_tensors,
            stats: RunStats::default(),
            producer: proto.producer_name.clone(),
            opset,
        })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The inputs, in feeding order.
    pub fn inputs(&self) -> &[TensorSpec] {
        &self.input_specs
    }

    /// The outputs, in reading order.
    pub fn outputs(&self) -> &[TensorSpec] {
        &self.output_specs
    }

    /// `producer_name` from the file (e.g. `pytorch`).
    pub fn producer(&self) -> &str {
        &self.producer
    }

    /// The default-domain opset the file imports.
    pub fn opset(&self) -> i64 {
        self.opset
    }

    /// The buffer of input `index`, to fill before [`Model::run`]. Panics if `index` is not an
    /// input index (a programming error: indices come from [`Model::inputs`]).
    pub fn input_mut(&mut self, index: usize) -> &mut [f32] {
        &mut self.input_buffers[index]
    }

    /// The contents of input `index` (what the last [`Model::run`] was fed).
    pub fn input(&self, index: usize) -> &[f32] {
        &self.input_buffers[index]
    }

    /// The buffer of output `index`, valid after [`Model::run`].
    pub fn output(&self, index: usize) -> &[f32] {
        &self.output_buffers[index]
    }

    /// Timing and allocation figures so far.
    pub fn stats(&self) -> RunStats {
        self.stats
    }

    /// Run the model on the input buffers, filling the output buffers.
    pub fn run(&mut self) -> Result<(), RunError> {
        let allocations_before = thread_allocations();
        let started = Instant::now();
        let result = self.run_inner();
        let elapsed_ns = started.elapsed().as_nanos() as u64;
        let allocations = thread_allocations() - allocations_before;
        let s = &mut self.stats;
        s.min_allocations = if s.runs == 0 {
            allocations
        } else {
            s.min_allocations.min(allocations)
        };
        s.max_allocations = s.max_allocations.max(allocations);
        s.last_allocations = allocations;
        s.runs += 1;
        s.last_ns = elapsed_ns;
        s.max_ns = s.max_ns.max(elapsed_ns);
        s.total_ns += elapsed_ns;
        result.map_err(|e| RunError {
            path: self.path.clone(),
            reason: format!("{e:#}"),
        })
    }

    fn run_inner(&mut self) -> TractResult<()> {
        let mut values: TVec<TValue> = tvec![];
        for (tensor, buffer) in self.input_tensors.iter_mut().zip(&self.input_buffers) {
            // Exclusive again once the previous run's values were dropped: no copy, no
            // allocation. Should tract ever keep a reference, `make_mut` clones instead.
            Arc::make_mut(tensor)
                .try_as_plain_ram_mut()?
                .as_slice_mut::<f32>()?
                .copy_from_slice(buffer);
            values.push(TValue::from_const(Arc::clone(tensor)));
        }
        let outputs = self.state.run(values)?;
        for (value, buffer) in outputs.iter().zip(self.output_buffers.iter_mut()) {
            buffer.copy_from_slice(value.try_as_plain_ram()?.as_slice::<f32>()?);
        }
        Ok(())
    }

    /// Run `calls` times on the current inputs and summarise the latencies; for `check` and
    /// benchmarks, not for real-time threads (it allocates the sample buffer).
    pub fn measure(&mut self, calls: usize) -> Result<LatencySummary, RunError> {
        let mut samples = Vec::with_capacity(calls);
        for _ in 0..calls {
            self.run()?;
            samples.push(self.stats.last_ns);
        }
        Ok(LatencySummary::from_samples(&mut samples))
    }
}
