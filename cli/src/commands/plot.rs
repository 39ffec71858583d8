//! `dribble-rt plot LOG`: a PNG of a run (see `dribble_bench::plot`).

use dribble_bench::plot::plot_log;
use dribble_runtime::export::RunInfo;
use dribble_runtime::telemetry::read_log_file;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    /// The telemetry log (written by `dribble-rt run`).
    pub log: PathBuf,
    /// The PNG to write [default: LOG with extension .png].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Plot and say what was drawn.
pub fn run(args: PlotArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let log = read_log_file(&args.log)?;
    let info = RunInfo::of(&log, std::path::Path::new("."));
    let out = args.out.unwrap_or_else(|| args.log.with_extension("png"));
    let s = plot_log(&log, &info, &out)?;
    println!(
        "{}: {} records, {:.1} s ({} with ground truth), {} deadline misses -> {}",
        args.log.display(),
        s.records,
        s.duration_s,
        s.with_truth,
        s.deadline_misses,
        out.display()
    );
    if !info.placeholder_skills.is_empty() {
        println!(
            "note: placeholder skills (untrained weights): {}",
            info.placeholder_skills.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}
