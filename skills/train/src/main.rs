//! `dribble-train --config FILE --out DIR [--resume]`: train a skill, write checkpoints,
//! curves and the exported package under DIR.

use clap::Parser;
use dribble_train::config::HighLevelUpdate;
use dribble_train::run::{RunOptions, compare, serve_worker, train};
use std::path::PathBuf;
use std::process::ExitCode;

/// Train a skill on the MuJoCo robot with PPO and export it as a skill package.
#[derive(Parser, Debug)]
#[command(name = "dribble-train", version)]
struct Args {
    /// The training configuration (TOML).
    #[arg(long, required_unless_present = "compare")]
    config: Option<PathBuf>,
    /// Output folder: checkpoint.*, curves.csv, curves.png, package/<skill>/ (with
    /// `--compare`: the figure's file).
    #[arg(long, required_unless_present = "worker")]
    out: Option<PathBuf>,
    /// Compare methods over seeds instead of training: NAME=RUN_DIR,RUN_DIR… (repeat per
    /// method); draws mean return and episode length with their spread to `--out`.
    #[arg(long)]
    compare: Vec<String>,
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
    /// Override the configuration's seed (the provenance records the one used).
    #[arg(long)]
    seed: Option<u64>,
    /// Override a high-level run's policy update, `dsf_po` or `ppo` (the provenance records
    /// it): the baseline runs the same configuration file.
    #[arg(long)]
    update: Option<HighLevelUpdate>,
    /// Serve worlds FIRST:COUNT to a parent run on stdin / stdout (`[run] processes`).
    #[arg(long, hide = true)]
    worker: Option<String>,
}

/// Keep glibc's mmap threshold fixed at its 128 KiB default. Every episode builds a fresh world
/// whose MuJoCo data arena (20 MiB) is freed at the next reset; with the dynamic threshold, glibc
/// raises the threshold after the first such free and serves later arenas from the heaps of the
/// worker threads, which fragment and grow by hundreds of MiB a minute. Fixed, each arena is its
/// own mapping and goes back to the OS whole.
fn fix_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes an allocator tunable; any value is valid.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
}

fn main() -> ExitCode {
    fix_mmap_threshold();
    let args = Args::parse();
    if !args.compare.is_empty() {
        let out = args.out.unwrap_or_else(|| PathBuf::from("comparison.png"));
        return match compare(&args.compare, &out) {
            Ok(summary) => {
                println!("{summary}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("dribble-train --compare: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let options = RunOptions {
        config: args.config.unwrap_or_default(),
        out: args.out.unwrap_or_default(),
        resume: args.resume,
        iterations: args.iterations,
        threads: args.threads,
        worlds: args.worlds,
        seed: args.seed,
        update: args.update,
    };
    if let Some(share) = &args.worker {
        return match serve_worker(&options, share) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("dribble-train --worker {share}: {e}");
                ExitCode::FAILURE
            }
        };
    }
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
