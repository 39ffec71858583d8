//! The dribble-rt runtime: the scheduler and its clocks ([`schedule`]), real-time set-up
//! ([`realtime`]), the PD stage ([`pd`]) and the supervisor ([`supervisor`]), telemetry logs
//! ([`telemetry`]), and fixed built-in controllers on the simulated robot ([`bench`]) used by
//! `dribble-rt sim`.

#[cfg(feature = "sim")]
pub mod bench;
#[cfg(feature = "sim")]
pub mod config;
#[cfg(feature = "sim")]
pub mod daemon;
#[cfg(feature = "sim")]
pub mod evaluation;
#[cfg(feature = "sim")]
pub mod fixed_skill;
#[cfg(feature = "sim")]
pub mod plant;

#[cfg(test)]
mod alloc_probe;
pub mod control;
pub mod instance;
pub mod let_offset;
pub mod pd;
pub mod realtime;
pub mod remote;
pub mod schedule;
pub mod shutdown;
pub mod supervisor;
pub mod telemetry;
