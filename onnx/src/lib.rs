//! tract-backed ONNX inference for policies, and ONNX authoring for fixtures.
//!
//! This crate knows nothing of robots: it loads a model file, checks its inputs and outputs
//! against what the caller expects (names, shapes, element type), fixes the shapes to batch 1,
//! and runs it into pre-allocated buffers with one reused tract state ([`Model`]). It measures
//! every call's latency and, when the [`CountingAllocator`] is the global allocator, how many
//! heap allocations tract made inside it. [`author`] writes ONNX files shaped like
//! `torch.onnx.export` output from Rust, with seeded weights.

pub mod allocation;
pub mod author;
mod model;
mod weights;

pub use allocation::{CountingAllocator, counting_active, live_heap_bytes, thread_allocations};
pub use model::{
    DeclaredDim, LatencySummary, Model, ModelError, RunError, RunStats, TensorSpec,
    external_data_files,
};
pub use weights::{GemmLayer, gemm_layers};
