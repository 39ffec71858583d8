//! `dribble-rt sim`: a built-in controller on the simulated robot.

use dribble_bench::builtin::{BuiltinController, run_builtin};
use dribble_hal::RobotKind;
use dribble_hal_sim::SimConfig;
use dribble_hal_sim::terrain::TerrainKind;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt sim`.
#[derive(clap::Args)]
pub struct SimArgs {
    /// Robot: go2 or go1.
    #[arg(long, default_value = "go2", value_parser = super::parse_robot)]
    pub robot: RobotKind,
    /// Terrain: flat, ramp_up, ramp_down, rough, stairs or course.
    #[arg(long, default_value = "flat", value_parser = parse_terrain)]
    pub terrain: TerrainKind,
    /// Controller: passive (zero torque) or stand (PD to the default pose).
    #[arg(long, default_value = "stand", value_parser = ["passive", "stand"])]
    pub controller: String,
    /// Position gain of the stand controller, N·m/rad.
    #[arg(long, default_value_t = 20.0)]
    pub kp: f64,
    /// Velocity gain of the stand controller, N·m·s/rad.
    #[arg(long, default_value_t = 0.5)]
    pub kd: f64,
    /// Simulated duration, s (positive).
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true, value_parser = parse_duration_s)]
    pub duration: f64,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Physics step, s (must divide the 2 ms IO period).
    #[arg(long, default_value_t = 0.002)]
    pub physics_dt: f64,
    /// Use this MJCF scene instead of the generated one.
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the generated scene (robot, terrain, ball) as MJCF to this file and exit; view it
    /// with `python -m mujoco.viewer --mjcf FILE`.
    #[arg(long, conflicts_with = "mjcf")]
    pub export_mjcf: Option<PathBuf>,
}

/// Parse a duration in seconds for clap: a positive, finite number (`-1` reaches here as a value
/// and is refused with the reason, not taken for a flag).
pub fn parse_duration_s(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(s),
        Ok(_) => Err("must be a positive, finite number of seconds".into()),
        Err(_) => Err("not a number of seconds".into()),
    }
}

/// Parse a terrain name for clap.
pub fn parse_terrain(name: &str) -> Result<TerrainKind, String> {
    TerrainKind::from_name(name).ok_or_else(|| {
        format!("unknown terrain '{name}' (flat, ramp_up, ramp_down, rough, stairs, course)")
    })
}

/// Run the simulation and print the summary.
pub fn run(args: SimArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let config = SimConfig {
        robot: args.robot,
        terrain: args.terrain,
        seed: args.seed,
        mjcf: args.mjcf,
        physics_dt_s: args.physics_dt,
        ..SimConfig::default()
    };
    if let Some(path) = &args.export_mjcf {
        let xml = dribble_hal_sim::generated_scene(&config);
        std::fs::write(path, xml).map_err(|e| format!("{}: {e}", path.display()))?;
        println!(
            "wrote {} ({} on {}); view it with: python -m mujoco.viewer --mjcf {}",
            path.display(),
            config.robot,
            config.terrain.name(),
            path.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let controller = match args.controller.as_str() {
        "passive" => BuiltinController::Passive,
        _ => BuiltinController::Stand {
            kp_nm_rad: args.kp,
            kd_nm_s_rad: args.kd,
        },
    };
    let summary = run_builtin(config, controller, args.duration)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{} on {}: base height {:.3}..{:.3} m (final {:.3}), max |roll| {:.3} rad, max |pitch| {:.3} rad, {:.1} s simulated in {:.2} s ({:.0}x real time)",
            summary.robot,
            summary.terrain,
            summary.min_base_height_m,
            summary.max_base_height_m,
            summary.final_base_height_m,
            summary.max_abs_roll_rad,
            summary.max_abs_pitch_rad,
            summary.simulated_s,
            summary.wall_s,
            summary.real_time_factor
        );
    }
    Ok(ExitCode::SUCCESS)
}
