//! The evaluation bench on top of the daemon: the simulated robots behind every backend
//! ([`simulator`]: the in-process MuJoCo robot, the emulated LCM bridge and Go2, the
//! simulated CAN bus, with the fault injection of the `[bench]` section), the built-in
//! controllers of `dribble-rt sim` ([`builtin`]), the paper's evaluation protocol with its
//! report and figures ([`evaluation`]), plots of telemetry logs ([`plot`]), recordings of sim
//! runs ([`recording`]) and the live viewer ([`viewer`]).
//!
//! The daemon (`dribble-runtime`) links no simulator; [`run`] is the daemon with these robots
//! behind it.

pub mod builtin;
pub mod evaluation;
pub mod plot;
pub mod recording;
pub mod simulator;
pub mod viewer;

pub use simulator::{Observer, PeriodView, SimulatedRobots};

use dribble_runtime::daemon::{self, DaemonConfig, DaemonError, RunControl, RunSummary};

/// [`daemon::run`] with the bench's simulated robots behind the backend, unless `control`
/// brings its own.
pub fn run(config: &DaemonConfig, control: RunControl<'_>) -> Result<RunSummary, DaemonError> {
    let simulator = control
        .simulator
        .unwrap_or_else(|| Box::new(SimulatedRobots::default()));
    daemon::run(
        config,
        RunControl {
            simulator: Some(simulator),
            ..control
        },
    )
}

/// The daemon on the simulated robot `config` describes, summarised.
pub fn run_sim(config: DaemonConfig) -> Result<RunSummary, DaemonError> {
    run(&config, RunControl::default())
}

/// [`run_sim`], calling `observer` after every IO period; the run ends early (summarised as
/// far as it went) when the observer returns `Break`.
pub fn run_sim_observed(
    config: DaemonConfig,
    observer: Observer<'_>,
) -> Result<RunSummary, DaemonError> {
    run(
        &config,
        RunControl {
            simulator: Some(Box::new(SimulatedRobots::observed(observer))),
            ..RunControl::default()
        },
    )
}
