//! `dribble-train-eval --package DIR [--trials N] [--seed S]`: the locomotion evaluation of an
//! exported package (see `dribble_train::evaluate`); prints a table and writes JSON.

use clap::Parser;
use dribble_train::evaluate::{Protocol, evaluate};
use std::path::PathBuf;
use std::process::ExitCode;

/// Evaluate a locomotion package: commanded vs measured velocity, falls under pushes.
#[derive(Parser, Debug)]
#[command(name = "dribble-train-eval", version)]
struct Args {
    /// The package folder.
    #[arg(long)]
    package: PathBuf,
    /// Trials.
    #[arg(long, default_value_t = 50)]
    trials: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Push force, N (0: no pushes).
    #[arg(long, default_value_t = 50.0)]
    push_n: f64,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Write the results here as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let protocol = Protocol {
        trials: args.trials,
        seed: args.seed,
        push_force_n: args.push_n,
        ..Protocol::default()
    };
    let summary = match evaluate(&args.package, &protocol, args.threads) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("dribble-train-eval: {}: {e}", args.package.display());
            return ExitCode::FAILURE;
        }
    };
    println!("| trials | lin error (m/s) | yaw error (rad/s) | falls |");
    println!("|---|---|---|---|");
    println!(
        "| {} | {:.3} | {:.3} | {} |",
        summary.trials.len(),
        summary.lin_error_m_s,
        summary.yaw_error_rad_s,
        summary.falls
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("dribble-train-eval: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
