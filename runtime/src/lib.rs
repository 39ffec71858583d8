//! The dribble-rt runtime.
//!
//! For now: fixed built-in controllers on the simulated robot ([`bench`]), used by
//! `dribble-rt sim` and the foundation tests.

#[cfg(feature = "sim")]
pub mod bench;
