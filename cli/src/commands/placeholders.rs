//! `dribble-rt placeholders DIR [--version N] [--only NAME]`: write the bundled Go2 placeholder
//! skill packages (version 0, what `skills/placeholders` holds) or another version of them — the
//! same manifests and layouts with weights from other seeds, i.e. valid hot-swap candidates
//! for the bundled packages (swap drills, `make demo`'s live swap).

use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt placeholders`.
#[derive(clap::Args)]
pub struct PlaceholdersArgs {
    /// Where the package folders are written.
    pub dir: PathBuf,
    /// Which version (0: the bundled packages).
    #[arg(long, default_value_t = 0)]
    pub version: u64,
    /// Only this package (e.g. loco_rough).
    #[arg(long)]
    pub only: Option<String>,
}

/// Write the packages and list them.
pub fn run(args: PlaceholdersArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let dirs = dribble_skills::bundled::write_go2_package_versions(
        &args.dir,
        args.version,
        args.only.as_deref(),
    )
    .map_err(|e| format!("{}: {e}", args.dir.display()))?;
    if dirs.is_empty() {
        return Err(format!(
            "--only {:?}: no bundled package has that name; the packages are {}",
            args.only.unwrap_or_default(),
            dribble_skills::bundled::GO2_PACKAGE_NAMES.join(", ")
        )
        .into());
    }
    for d in dirs {
        println!("wrote {}", d.display());
    }
    Ok(ExitCode::SUCCESS)
}
