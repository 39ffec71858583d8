//! What `dribble-rt run` adds with the simulator: its flags, the default configuration (the
//! Go2 on the course), and the sim observer (the live status's speed and ball distance, the
//! `--record` video, the `--view` window).

use super::super::status::LiveStatus;
use super::create_parent;
use dribble_bench::PeriodView;
use dribble_bench::recording::Recording;
use dribble_bench::viewer::Viewer;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_runtime::config::{HalKind, RunLength};
use dribble_runtime::daemon::{DaemonConfig, RunSummary};
use std::ops::ControlFlow;
use std::path::PathBuf;

/// The simulator's flags of `dribble-rt run`.
#[derive(clap::Args)]
pub struct SimRunArgs {
    /// Terrain of the simulator: flat, ramp_up, ramp_down, rough, stairs or course [default:
    /// course].
    #[arg(long, value_parser = super::super::sim::parse_terrain)]
    pub terrain: Option<TerrainKind>,
    /// Seed of every random stream [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Pace the simulator with the wall clock (hardware-in-the-loop mode).
    #[arg(long)]
    pub realtime: bool,
    /// Render the sim run offscreen into this video, 30 frames/s, the camera following the
    /// robot, the ball estimate drawn (.gif; .mp4 through ffmpeg when installed).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Show the sim run in a window (X11), in real time, the camera following the robot, the
    /// ball estimate drawn; closing the window ends the run.
    #[arg(long)]
    pub view: bool,
}

impl SimRunArgs {
    /// Apply the flags given to `config`.
    pub fn apply(&self, config: &mut DaemonConfig) {
        if let Some(terrain) = self.terrain {
            config.sim.terrain = terrain;
        }
        if let Some(seed) = self.seed {
            config.sim.seed = seed;
        }
        // A window is watched at the wall clock's pace.
        config.realtime |= self.realtime || self.view;
    }
}

/// The configuration without `--config`: the simulated Go2 on the course, telemetry to
/// out/telemetry.log.
pub fn course_config() -> DaemonConfig {
    let mut config = DaemonConfig {
        telemetry_path: Some(PathBuf::from("out/telemetry.log")),
        ..DaemonConfig::default()
    };
    config.sim.terrain = TerrainKind::Course;
    config
}

/// The live status's view of a sim period.
type StatusObserver = Box<dyn FnMut(&PeriodView<'_>) -> ControlFlow<()>>;

/// The sim observer of one run.
pub struct SimView {
    status: Option<StatusObserver>,
    recording: Option<(Recording, PathBuf)>,
    viewer: Option<Viewer>,
}

impl SimView {
    /// The observer for `config`: status lines when `watched` on `hal = "sim"`, and the
    /// recording `--record` asks for and the `--view` window, their renderers built (and EGL
    /// and the display checked) before the run.
    pub fn start(
        args: &SimRunArgs,
        config: &DaemonConfig,
        live: &LiveStatus,
        watched: bool,
    ) -> Result<Self, Box<dyn std::error::Error>> {
        let sim_lines = watched && config.hal == HalKind::Sim;
        Ok(Self {
            status: sim_lines.then(|| Box::new(live.observer()) as _),
            recording: start_recording(config, args)?,
            viewer: start_viewer(config, args)?,
        })
    }

    /// Whether the run needs the observer at all.
    pub fn wanted(&self) -> bool {
        self.status.is_some() || self.recording.is_some() || self.viewer.is_some()
    }

    /// One IO period.
    pub fn observe(&mut self, view: &PeriodView<'_>) -> ControlFlow<()> {
        if let Some(status) = self.status.as_mut() {
            let _ = status(view);
        }
        if let Some((r, _)) = self.recording.as_mut() {
            r.observe(view);
        }
        match self.viewer.as_mut() {
            Some(viewer) => viewer.observe(view),
            None => ControlFlow::Continue(()),
        }
    }

    /// Close the window and write the recording, if any.
    pub fn finish(self, summary: &RunSummary) -> Result<(), Box<dyn std::error::Error>> {
        if let Some(viewer) = self.viewer {
            viewer.close()?;
        }
        if let Some((recording, path)) = self.recording {
            let frames = recording.write(&path)?;
            eprintln!(
                "dribble-rt: recorded {frames} frames ({} frames/s, {:.3} s run) to {}",
                dribble_bench::recording::FRAME_RATE_HZ,
                summary.simulated_s,
                path.display()
            );
        }
        Ok(())
    }
}

/// The recording `--record` asks for, its renderer built (and EGL checked) before the run.
fn start_recording(
    config: &DaemonConfig,
    args: &SimRunArgs,
) -> Result<Option<(Recording, PathBuf)>, Box<dyn std::error::Error>> {
    let Some(path) = &args.record else {
        return Ok(None);
    };
    if config.hal != HalKind::Sim {
        return Err(format!(
            "--record {}: renders the simulator; this configuration drives hal = \"{}\"",
            path.display(),
            config.hal.name()
        )
        .into());
    }
    let RunLength::Seconds(duration_s) = config.run_length() else {
        return Err(format!("--record {}: needs a duration (--duration)", path.display()).into());
    };
    create_parent(path)?;
    let recording = Recording::new(&config.sim_config(), duration_s)
        .map_err(|e| format!("--record {}: {e}", path.display()))?;
    Ok(Some((recording, path.clone())))
}

/// The window `--view` asks for (the simulator's scene only).
fn start_viewer(
    config: &DaemonConfig,
    args: &SimRunArgs,
) -> Result<Option<Viewer>, Box<dyn std::error::Error>> {
    if !args.view {
        return Ok(None);
    }
    if config.hal != HalKind::Sim {
        return Err(format!(
            "--view: shows the simulator; this configuration drives hal = \"{}\"",
            config.hal.name()
        )
        .into());
    }
    Ok(Some(Viewer::open(&config.sim_config())?))
}
