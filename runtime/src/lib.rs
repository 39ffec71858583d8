//! The onboard daemon of dribble-rt: the daemon ([`daemon`], configured by [`config`], driving a
//! backend through [`plant`]), the scheduler and its clocks ([`schedule`]), real-time set-up
//! ([`realtime`]), the PD stage ([`pd`]) and the supervisor ([`supervisor`]), telemetry logs
//! ([`telemetry`], exported by [`export`]) and the control socket ([`control`]).
//!
//! No simulator is linked: the daemon drives the `lcm`, `can` and `unitree` backends of real
//! robots. A simulated robot behind a backend comes from the caller through
//! [`plant::Simulator`] (the `dribble-bench` crate, which also holds the evaluation bench);
//! the `sim` feature only lets the configuration name one (its `[sim]` and `[bench]`
//! sections). The `dribble-rt` binary is the `dribble-cli` crate.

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
