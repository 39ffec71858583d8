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
    /// Run the daemon (`--config FILE`: the sim, lcm, can or unitree backend; default: the
    /// simulated Go2).
    Run(commands::run::RunArgs),
    /// Re-simulate a recorded sim run from its log and compare the logs byte for byte.
    #[cfg(feature = "sim")]
    Replay(commands::replay::ReplayArgs),
    /// Evaluate the skills on the simulated terrains (the paper's protocol) and report.
    #[cfg(feature = "sim")]
    Eval(commands::eval::EvalArgs),
    /// Write the bundled placeholder skill packages, or another version of them.
    Placeholders(commands::placeholders::PlaceholdersArgs),
    /// Validate a directory of skill packages without running the robot.
    Check(commands::check::CheckArgs),
    /// Export a telemetry log to MCAP (Foxglove), CSV or an LCM log.
    Export(commands::export::ExportArgs),
    /// Drive a running daemon from the keyboard through its control socket.
    Teleop(commands::teleop::TeleopArgs),
    /// Plot a run from its telemetry log (PNG).
    #[cfg(feature = "sim")]
    Plot(commands::plot::PlotArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        #[cfg(feature = "sim")]
        Command::Sim(args) => commands::sim::run(args),
        Command::Run(args) => commands::run::run_command(args),
        #[cfg(feature = "sim")]
        Command::Replay(args) => commands::replay::run_command(args),
        #[cfg(feature = "sim")]
        Command::Eval(args) => commands::eval::run(args),
        Command::Placeholders(args) => commands::placeholders::run(args),
        Command::Check(args) => commands::check::run(args),
        Command::Export(args) => commands::export::run(args),
        Command::Teleop(args) => commands::teleop::run(args),
        #[cfg(feature = "sim")]
        Command::Plot(args) => commands::plot::run(args),
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("dribble-rt: error: {error}");
            ExitCode::FAILURE
        }
    }
}
