//! Ball perception (placeholder until the Perception issue lands).
