//! `dribble-rt check DIR`: validate skill packages (filled in by the Skills issue).

use std::process::ExitCode;

/// Arguments of `dribble-rt check`.
#[derive(clap::Args)]
pub struct CheckArgs {
    /// Directory of skill packages.
    pub dir: std::path::PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Run the check.
pub fn run(_args: CheckArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    Err("check is not implemented yet".into())
}
