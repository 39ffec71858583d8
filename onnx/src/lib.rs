//! tract-backed ONNX inference (placeholder until the Skills issue lands).
