//! `dribble-rt sim`: a built-in controller on the simulated robot.

use std::process::ExitCode;

/// Arguments of `dribble-rt sim`.
#[derive(clap::Args)]
pub struct SimArgs {}

/// Run the simulation.
pub fn run(_args: SimArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    Err("sim is not implemented yet".into())
}
