//! The `dribble-rt` command line: the daemon and its tools.

mod commands;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// dribble-rt: the onboard runtime of a hierarchical RL ball-dribbling controller.
#[derive(Parser)]
#[command(name = "dribble-rt", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a built-in controller on the simulated robot and print a summary.
    #[cfg(feature = "sim")]
    Sim(commands::sim::SimArgs),
    /// Run the daemon on the simulated robot in virtual time.
    #[cfg(feature = "sim")]
    Run(commands::run::RunArgs),
    /// Validate a directory of skill packages without running the robot.
    Check(commands::check::CheckArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        #[cfg(feature = "sim")]
        Command::Sim(args) => commands::sim::run(args),
        #[cfg(feature = "sim")]
        Command::Run(args) => commands::run::run(args),
        Command::Check(args) => commands::check::run(args),
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("dribble-rt: error: {error}");
            ExitCode::FAILURE
        }
    }
}
