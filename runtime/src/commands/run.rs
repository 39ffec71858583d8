//! `dribble-rt run`: the daemon on the simulated robot in virtual time (the hardware-in-the-loop
//! bench). The `lcm` and `can` HALs, the wall clock, the TOML config and the control socket are
//! the Runtime issue's remaining work.

use dribble_hal::RobotKind;
use dribble_hal::sim::SimConfig;
use dribble_hal::sim::terrain::TerrainKind;
use dribble_runtime::daemon::{DaemonConfig, RunSummary, run_sim};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Robot: go2 or go1.
    #[arg(long, default_value = "go2", value_parser = super::sim::parse_robot)]
    pub robot: RobotKind,
    /// Terrain: flat, ramp_up, ramp_down, rough, stairs or course.
    #[arg(long, default_value = "course", value_parser = super::sim::parse_terrain)]
    pub terrain: TerrainKind,
    /// Directory of skill packages.
    #[arg(long, default_value = "skills/packages")]
    pub skills: PathBuf,
    /// Telemetry log to write.
    #[arg(long, default_value = "out/telemetry.log")]
    pub telemetry: PathBuf,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start even when the response-time analysis finds a deadline that cannot be met.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run the daemon and print what it did.
pub fn run(args: RunArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    if let Some(dir) = args
        .telemetry
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let sim = SimConfig {
        robot: args.robot,
        terrain: args.terrain,
        seed: args.seed,
        ..SimConfig::default()
    };
    let mut config = DaemonConfig::new(sim, args.skills, Some(args.telemetry), args.duration);
    config.force = args.force;
    let summary = run_sim(config)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_report(&summary);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_report(s: &RunSummary) {
    println!("schedulability (measured at start-up):\n{}", s.rta_table);
    println!("mode transitions:");
    for t in &s.transitions {
        println!(
            "  {:7.3} s  {} -> {}  ({})",
            t.time_s, t.from, t.to, t.cause
        );
    }
    println!("final mode: {}", s.final_mode);
    println!("skill usage (skill-period invocations):");
    for u in &s.skill_usage {
        println!("  {:12} {}", u.skill, u.invocations);
    }
    println!("skill switches: {}", s.skill_switches);
    println!("deadline misses (virtual time):");
    for m in &s.deadline_misses {
        println!("  {:12} {} of {} releases", m.task, m.misses, m.releases);
    }
    println!("longest execution per task (wall clock):");
    for t in &s.max_execution_wall {
        println!("  {:12} {:.1} us", t.task, t.ns as f64 / 1e3);
    }
    println!(
        "{} on {}: {:.1} s simulated in {:.2} s ({:.0}x real time); base height {:.3} m at the end (min while running {}); telemetry {} records to {} ({} dropped)",
        s.robot,
        s.terrain,
        s.simulated_s,
        s.wall_s,
        s.real_time_factor,
        s.final_base_height_m,
        s.min_base_height_running_m
            .map_or("-".to_string(), |h| format!("{h:.3} m")),
        s.telemetry_records_written,
        s.telemetry_path,
        s.telemetry_records_dropped
    );
}
