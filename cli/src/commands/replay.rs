//! `dribble-rt replay LOG`: re-simulate a recorded sim run from the configuration in its log
//! header and compare the new log with the recorded one byte for byte.

use dribble_bench::run;
use dribble_runtime::config::HalKind;
use dribble_runtime::daemon::{DaemonConfig, RunControl};
use dribble_runtime::telemetry::{LogComparison, compare, read_log};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The telemetry log of the run to reproduce.
    pub log: PathBuf,
    /// Where the re-simulated log goes (default: LOG with `.replay` appended).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Replay and report; exit status 0 when the logs are byte-identical, 1 otherwise.
pub fn run_command(args: ReplayArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let recorded = std::fs::read(&args.log).map_err(|e| format!("{}: {e}", args.log.display()))?;
    let log = read_log(&recorded).map_err(|e| format!("{}: {e}", args.log.display()))?;
    let mut config: DaemonConfig = serde_json::from_str(&log.header.run_description)
        .map_err(|e| format!("{}: run description: {e}", args.log.display()))?;
    if config.hal != HalKind::Sim || config.realtime {
        return Err(format!(
            "{}: a {} run{} cannot be re-simulated (only hal = \"sim\" in virtual time)",
            args.log.display(),
            config.hal.name(),
            if config.realtime {
                " on the wall clock"
            } else {
                ""
            }
        )
        .into());
    }
    let out = args.out.unwrap_or_else(|| {
        let mut name = args.log.clone().into_os_string();
        name.push(".replay");
        PathBuf::from(name)
    });
    // The replay must write exactly what the run wrote, so its header carries the recorded
    // configuration unchanged: only the output path differs, and it is not recorded.
    let recorded_path = config.telemetry_path.replace(out.clone());
    let summary = run(&config, RunControl::default())?;
    let replayed = std::fs::read(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let verdict = compare(&recorded, &replayed);
    println!(
        "replayed {} ({} records, {:.1} s simulated, recorded as {}) into {}: {verdict}",
        args.log.display(),
        summary.telemetry_records_written,
        summary.simulated_s,
        recorded_path.map_or("-".into(), |p| p.display().to_string()),
        out.display()
    );
    Ok(if verdict == LogComparison::Identical {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
