//! `dribble-train --config FILE --out DIR [--resume]`: train a skill, write checkpoints,
//! curves and the exported package under DIR.

use clap::Parser;
use dribble_train::run::{RunOptions, train};
use std::path::PathBuf;
use std::process::ExitCode;

/// Train a skill on the MuJoCo robot with PPO and export it as a skill package.
#[derive(Parser, Debug)]
#[command(name = "dribble-train", version)]
struct Args {
    /// The training configuration (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Output folder: checkpoint.*, curves.csv, curves.png, package/<skill>/.
    #[arg(long)]
    out: PathBuf,
    /// Continue from DIR's checkpoint.
    #[arg(long)]
    resume: bool,
    /// Override the configuration's iteration count.
    #[arg(long)]
    iterations: Option<usize>,
    /// Override the configuration's thread count (0: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Override the configuration's world count.
    #[arg(long)]
    worlds: Option<usize>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let options = RunOptions {
        config: args.config,
        out: args.out,
        resume: args.resume,
        iterations: args.iterations,
        threads: args.threads,
        worlds: args.worlds,
    };
    match train(&options) {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("dribble-train: {e}");
            ExitCode::FAILURE
        }
    }
}
