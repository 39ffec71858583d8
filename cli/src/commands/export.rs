//! `dribble-rt export LOG --format mcap|csv|lcm`: a telemetry log in a format robotics tools
//! read (see `dribble_runtime::export`).

use dribble_hal_lcm::LcmChannels;
use dribble_runtime::export::{RunInfo, csv, lcm, mcap};
use dribble_runtime::telemetry::read_log_file;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// The telemetry log (written by `dribble-rt run`).
    pub log: PathBuf,
    /// Output format: mcap (Foxglove), csv (one row per IO period) or lcm (an LCM log of the
    /// walk-these-ways channels).
    #[arg(long, value_parser = ["mcap", "csv", "lcm"])]
    pub format: String,
    /// Output file [default: LOG with the format's extension].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Export and print what was written.
pub fn run(args: ExportArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let log = read_log_file(&args.log)?;
    let info = RunInfo::of(&log, std::path::Path::new("."));
    let extension = match args.format.as_str() {
        "lcm" => "lcmlog",
        other => other,
    };
    let out = args
        .out
        .unwrap_or_else(|| args.log.with_extension(extension));
    let named = |e: &dyn std::fmt::Display| format!("{}: {e}", out.display());
    let file = std::fs::File::create(&out).map_err(|e| named(&e))?;
    let written = match args.format.as_str() {
        "csv" => {
            let rows = csv::write_csv(&log, &info, file).map_err(|e| named(&e))?;
            format!("{rows} rows")
        }
        "lcm" => {
            let events =
                lcm::write_lcm_log(&log, &LcmChannels::default(), file).map_err(|e| named(&e))?;
            format!("{events} events")
        }
        _ => {
            let counts = mcap::write_mcap(&log, &info, std::io::BufWriter::new(file))
                .map_err(|e| named(&e))?;
            counts
                .iter()
                .map(|(topic, n)| format!("{topic} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    println!(
        "{}: {} records -> {} ({written})",
        args.log.display(),
        log.records.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
