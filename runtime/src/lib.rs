//! The dribble-rt runtime: the daemon ([`daemon`], configured by [`config`], driving a
//! backend through [`plant`]), the scheduler and its clocks ([`schedule`]), real-time set-up
//! ([`realtime`]), the PD stage ([`pd`]) and the supervisor ([`supervisor`]), telemetry logs
//! ([`telemetry`]) and the control socket ([`control`]).
//!
//! Without default features (the onboard build) no MuJoCo is linked: the daemon runs the
//! `lcm`, `can` and `unitree` backends against real robots. The `sim` feature adds the
//! simulated robot and what is built on it: the emulated robot sides of those backends, the
//! evaluation bench ([`evaluation`]), figures and plots, recordings and the viewer, and the built-in
//! controllers of `dribble-rt sim` ([`bench`]).

#[cfg(feature = "sim")]
pub mod bench;
#[cfg(feature = "sim")]
pub mod evaluation;
#[cfg(feature = "sim")]
pub mod plot;
#[cfg(feature = "sim")]
pub mod recording;
#[cfg(feature = "sim")]
pub mod viewer;

/// The unit tests prove real-time paths allocate nothing
/// (`dribble_test_support::allocations_during`).
#[cfg(test)]
#[global_allocator]
static ALLOCATOR: dribble_test_support::CountingAllocator = dribble_test_support::CountingAllocator;

pub mod config;
pub mod control;
pub mod daemon;
pub mod export;
pub mod fixed_skill;
pub mod instance;
pub mod let_offset;
pub mod pd;
pub mod plant;
pub mod realtime;
pub mod remote;
pub mod schedule;
pub mod shutdown;
pub mod supervisor;
pub mod telemetry;
