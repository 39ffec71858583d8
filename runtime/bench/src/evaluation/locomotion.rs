//! The locomotion evaluation (`dribble-rt eval --task locomotion`): a locomotion skill run by
//! the daemon as its fixed skill on the simulated robot — the IO task, the PD stage, the
//! supervisor and the schedule of a real run — with the velocity-tracking protocol of the
//! training issue: seeded trials of 20 s of running, a new command every 5 s drawn from
//! vx ∈ [−1.0, 1.5] m/s, vy ∈ [−0.5, 0.5] m/s, yaw rate ∈ [−1, 1] rad/s, and a 50 N push for
//! 0.2 s every 4 s in a random horizontal direction. Measured from the simulator's ground truth
//! in the body frame: the mean |commanded − measured| horizontal velocity and yaw rate after
//! 1 s of settling per command, and falls (base below 0.12 m or tilt beyond 1 rad, or the
//! supervisor leaving Running).
//!
//! The crossing protocol (`--task crossing`, [`LocomotionProtocol::crossing`]) is the rough
//! skill's acceptance: one forward command drawn from vx ∈ [0.5, 1.0] m/s per trial, no pushes,
//! on a 10 m tile (so the 5 m from the central platform to the edge are all terrain), and a
//! trial succeeds when the base is 5 m from where Running started before any fall.

use super::{EvalError, splitmix64, trial_seed};
use crate::PeriodView;
use dribble_hal::RobotKind;
use dribble_hal_sim::faults::Push;
use dribble_hal_sim::terrain::{TerrainKind, TerrainParams};
use dribble_hal_sim::{BallPlacement, SimConfig, rotate_inverse};
use dribble_runtime::config::{DaemonConfig, RunLength};
use dribble_runtime::fixed_skill::{FixedSkill, TimedCommand};
use dribble_runtime::supervisor::Mode;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Base height below which the robot has fallen, m.
pub const FALL_HEIGHT_M: f64 = 0.12;
/// Tilt beyond which the robot has fallen, rad.
pub const FALL_TILT_RAD: f64 = 1.0;
/// Samples of the traced trial per second (the figure).
const TRACE_HZ: u64 = 25;

/// The protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocomotionProtocol {
    /// Directory of skill packages.
    pub skills_dir: PathBuf,
    /// Which robot.
    pub robot: RobotKind,
    /// The locomotion skill (its `[command] dims`: vx, vy, yaw rate).
    pub skill: String,
    /// Terrain.
    pub terrain: TerrainKind,
    /// Trials.
    pub trials: usize,
    /// Seed of the whole evaluation.
    pub seed: u64,
    /// Running time per trial, s.
    pub running_s: f64,
    /// Command ranges: vx, vy (m/s), yaw rate (rad/s).
    pub ranges: [[f64; 2]; 3],
    /// A new command every this many seconds.
    pub command_period_s: f64,
    /// Seconds after each new command left out of the tracking error.
    pub settle_s: f64,
    /// Push force, N (0: none).
    pub push_force_n: f64,
    /// Push duration, s.
    pub push_duration_s: f64,
    /// A push every this many seconds of running.
    pub push_period_s: f64,
    /// Side of the terrain tile, m (the bench's is 5 m).
    pub tile_size_m: f64,
    /// Crossing protocol: the distance from the start that counts as crossed, m (the trial
    /// ends there); `None` for velocity tracking.
    #[serde(default)]
    pub cross_m: Option<f64>,
    /// Worker threads.
    pub jobs: usize,
}

impl LocomotionProtocol {
    /// The acceptance protocol of `skill` on flat ground.
    pub fn new(skills_dir: PathBuf, robot: RobotKind, skill: &str) -> Self {
        Self {
            skills_dir,
            robot,
            skill: skill.to_string(),
            terrain: TerrainKind::Flat,
            trials: 50,
            seed: 1,
            running_s: 20.0,
            ranges: [[-1.0, 1.5], [-0.5, 0.5], [-1.0, 1.0]],
            command_period_s: 5.0,
            settle_s: 1.0,
            push_force_n: 50.0,
            push_duration_s: 0.2,
            push_period_s: 4.0,
            tile_size_m: TerrainParams::default().tile_size_m,
            cross_m: None,
            jobs: 1,
        }
    }

    /// The crossing protocol of `skill` on `terrain`: 50 trials of up to 15 s at one forward
    /// command in [0.5, 1.0] m/s, no pushes, success at 5 m from the start on a 10 m tile.
    pub fn crossing(
        skills_dir: PathBuf,
        robot: RobotKind,
        skill: &str,
        terrain: TerrainKind,
    ) -> Self {
        Self {
            terrain,
            running_s: 15.0,
            ranges: [[0.5, 1.0], [0.0, 0.0], [0.0, 0.0]],
            command_period_s: 15.0,
            push_force_n: 0.0,
            tile_size_m: 10.0,
            cross_m: Some(5.0),
            ..Self::new(skills_dir, robot, skill)
        }
    }

    fn validate(&self) -> Result<(), EvalError> {
        let bad = |field, message: String| Err(EvalError::Config { field, message });
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.trials == 0 {
            return bad("trials", "must be at least 1".into());
        }
        for (field, v) in [
            ("running_s", self.running_s),
            ("command_period_s", self.command_period_s),
            ("push_period_s", self.push_period_s),
            ("tile_size_m", self.tile_size_m),
            ("cross_m", self.cross_m.unwrap_or(1.0)),
        ] {
            if !positive(v) {
                return bad(field, format!("must be finite and > 0, got {v}"));
            }
        }
        if self.terrain == TerrainKind::Course {
            return bad("terrain", "one tile, not the course".into());
        }
        Ok(())
    }

    /// Trial `index`'s commands (one per command period) and the daemon configuration that
    /// runs it.
    pub fn trial_config(&self, index: usize) -> (Vec<[f64; 3]>, DaemonConfig) {
        let mut rng = Uniform(trial_seed(self.seed, self.terrain, index));
        let count = (self.running_s / self.command_period_s).ceil() as usize;
        let commands: Vec<[f64; 3]> = (0..count)
            .map(|_| core::array::from_fn(|d| rng.within(self.ranges[d])))
            .collect();
        let sim = SimConfig {
            robot: self.robot,
            terrain: self.terrain,
            ball_placement: BallPlacement::At([-25.0, 15.0]),
            seed: rng.next(),
            start_yaw_rad: rng.within([-std::f64::consts::PI, std::f64::consts::PI]),
            terrain_params: TerrainParams {
                tile_size_m: self.tile_size_m,
                ..TerrainParams::default()
            },
            ..SimConfig::default()
        };
        let mut config = DaemonConfig::new(sim, self.skills_dir.clone(), None, 1.0);
        let lead_in_s = config.running_from_s();
        let mut t = self.push_period_s;
        while self.push_force_n > 0.0 && t < self.running_s {
            let heading = rng.within([0.0, std::f64::consts::TAU]);
            let f = self.push_force_n;
            config.sim.faults.pushes.push(Push {
                at_s: lead_in_s + t,
                duration_s: self.push_duration_s,
                force_n: [f * heading.cos(), f * heading.sin(), 0.0],
            });
            t += self.push_period_s;
        }
        let as_f32 = |c: &[f64; 3]| c.iter().map(|&v| v as f32).collect::<Vec<_>>();
        config.fixed_skill = Some(FixedSkill {
            skill: self.skill.clone(),
            command: as_f32(&commands[0]),
            schedule: commands
                .iter()
                .enumerate()
                .skip(1)
                .map(|(k, c)| TimedCommand {
                    at_s: lead_in_s + k as f64 * self.command_period_s,
                    command: as_f32(c),
                })
                .collect(),
        });
        config.measure_calls = 1;
        config.force = true;
        config.watch_skills = false;
        config.stop_damping_s = 0.0;
        config.duration_s = Some(RunLength::Seconds(lead_in_s + self.running_s));
        (commands, config)
    }
}

/// A trial's random stream: SplitMix64 from the trial's seed, as the dribbling trials draw
/// their start poses.
struct Uniform(u64);

impl Uniform {
    fn next(&mut self) -> u64 {
        splitmix64(&mut self.0)
    }

    /// Uniform in `[lo, hi)`.
    fn within(&mut self, [lo, hi]: [f64; 2]) -> f64 {
        let unit = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }
}

/// One sample of the traced trial.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TraceSample {
    /// Running time, s.
    pub t_s: f64,
    /// Commanded vx, vy (m/s), yaw rate (rad/s).
    pub command: [f64; 3],
    /// Measured body vx, vy (m/s), yaw rate (rad/s).
    pub measured: [f64; 3],
}

/// One trial's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocomotionTrial {
    /// Index.
    pub index: usize,
    /// Mean |commanded − measured| horizontal velocity (norm), m/s.
    pub lin_error_m_s: f64,
    /// Mean |commanded − measured| yaw rate, rad/s.
    pub yaw_error_rad_s: f64,
    /// Fell (or the supervisor left Running).
    pub fell: bool,
    /// Running time before the end or the fall, s.
    pub running_s: f64,
    /// Distance from where Running started, m.
    pub distance_m: f64,
    /// Mean height of the base above the terrain while running, m (a Go2 stands near 0.27 m;
    /// a skill that tracks its commands while crouching shows here, not in the errors).
    #[serde(default)]
    pub mean_base_height_m: f64,
    /// Crossing protocol: running time when the base was `cross_m` from the start (before
    /// any fall), s.
    #[serde(default)]
    pub crossed_at_s: Option<f64>,
    /// The commands, one per command period.
    pub commands: Vec<[f64; 3]>,
}

/// What the observer measures in one trial.
#[derive(Default)]
struct Tracking {
    lin_sum: f64,
    yaw_sum: f64,
    samples: usize,
    height_sum_m: f64,
    height_samples: usize,
    fell: bool,
    running_from_ns: Option<u64>,
    last_ns: u64,
    start_xy: [f64; 2],
    end_xy: [f64; 2],
    crossed_at_s: Option<f64>,
    trace: Vec<TraceSample>,
}

impl Tracking {
    fn observe(
        &mut self,
        p: &LocomotionProtocol,
        commands: &[[f64; 3]],
        lead_in_ns: u64,
        view: &PeriodView<'_>,
        traced: bool,
    ) -> ControlFlow<()> {
        let base = view.robot.base_state();
        let end_ns = lead_in_ns + (p.running_s * 1e9) as u64;
        if view.now_ns >= end_ns {
            return ControlFlow::Continue(());
        }
        if self.running_from_ns.is_none() {
            if view.now_ns < lead_in_ns || view.mode != Mode::Running {
                return ControlFlow::Continue(());
            }
            self.running_from_ns = Some(view.now_ns);
            self.start_xy = [base.position_m[0], base.position_m[1]];
        }
        self.last_ns = view.now_ns;
        self.end_xy = [base.position_m[0], base.position_m[1]];
        let tilt = dribble_hal::ImuSample {
            quaternion_wxyz: base.quaternion_wxyz,
            gyro_rad_s: [0.0; 3],
            accel_m_s2: [0.0; 3],
        }
        .projected_gravity();
        if view.mode != Mode::Running
            || view.robot.base_height_m() < FALL_HEIGHT_M
            || tilt[2] > -FALL_TILT_RAD.cos()
        {
            self.fell = true;
            return ControlFlow::Break(());
        }
        self.height_sum_m += view.robot.base_height_m();
        self.height_samples += 1;
        let t_s = (view.now_ns - lead_in_ns) as f64 / 1e9;
        if let Some(cross_m) = p.cross_m {
            let [x0, y0] = self.start_xy;
            if (base.position_m[0] - x0).hypot(base.position_m[1] - y0) >= cross_m {
                self.crossed_at_s = Some(t_s);
                return ControlFlow::Break(());
            }
        }
        let k = ((t_s / p.command_period_s) as usize).min(commands.len() - 1);
        let command = commands[k];
        let v = rotate_inverse(base.quaternion_wxyz, base.linear_velocity_m_s);
        let yaw_rate = base.angular_velocity_rad_s[2];
        if t_s - k as f64 * p.command_period_s > p.settle_s {
            self.lin_sum += (command[0] - v[0]).hypot(command[1] - v[1]);
            self.yaw_sum += (command[2] - yaw_rate).abs();
            self.samples += 1;
        }
        let period_ns = 1_000_000_000 / TRACE_HZ;
        if traced && (view.now_ns - lead_in_ns) / period_ns >= self.trace.len() as u64 {
            self.trace.push(TraceSample {
                t_s,
                command,
                measured: [v[0], v[1], yaw_rate],
            });
        }
        ControlFlow::Continue(())
    }
}

/// The evaluation's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocomotionResults {
    /// The protocol.
    pub protocol: LocomotionProtocol,
    /// Whether the skill is a placeholder (untrained weights).
    pub placeholder: bool,
    /// Mean over trials of the linear tracking error, m/s.
    pub lin_error_m_s: f64,
    /// Mean over trials of the yaw-rate tracking error, rad/s.
    pub yaw_error_rad_s: f64,
    /// Trials that fell.
    pub falls: usize,
    /// Crossing protocol: trials that crossed.
    #[serde(default)]
    pub crossed: usize,
    /// Every trial, in index order.
    pub trials: Vec<LocomotionTrial>,
    /// Trial 0, sampled over time (the figure).
    pub trace: Vec<TraceSample>,
}

fn run_trial(
    p: &LocomotionProtocol,
    index: usize,
) -> Result<(LocomotionTrial, Vec<TraceSample>), EvalError> {
    let (commands, config) = p.trial_config(index);
    let lead_in_ns = (config.running_from_s() * 1e9).round() as u64;
    let mut tracking = Tracking::default();
    let mut observe =
        |view: &PeriodView<'_>| tracking.observe(p, &commands, lead_in_ns, view, index == 0);
    crate::run_sim_observed(config, &mut observe).map_err(|source| EvalError::Trial {
        terrain: p.terrain.name(),
        trial: index,
        source,
    })?;
    let n = tracking.samples.max(1) as f64;
    let running_s = tracking
        .running_from_ns
        .map_or(0.0, |from| (tracking.last_ns - from) as f64 / 1e9);
    let (a, b) = (tracking.start_xy, tracking.end_xy);
    Ok((
        LocomotionTrial {
            index,
            lin_error_m_s: tracking.lin_sum / n,
            yaw_error_rad_s: tracking.yaw_sum / n,
            fell: tracking.fell || tracking.running_from_ns.is_none(),
            running_s,
            distance_m: (b[0] - a[0]).hypot(b[1] - a[1]),
            mean_base_height_m: tracking.height_sum_m / tracking.height_samples.max(1) as f64,
            crossed_at_s: tracking.crossed_at_s,
            commands,
        },
        tracking.trace,
    ))
}

/// Run the protocol's trials on `jobs` workers; `on_trial` sees each result as it comes.
pub fn run_locomotion(
    p: &LocomotionProtocol,
    on_trial: &(dyn Fn(&LocomotionTrial) + Sync),
) -> Result<LocomotionResults, EvalError> {
    p.validate()?;
    let registry = dribble_skills::Registry::load(&p.skills_dir, p.robot)?;
    let placeholder = registry
        .skills()
        .iter()
        .find(|s| s.name() == p.skill)
        .map(|s| s.manifest().skill.placeholder)
        .ok_or_else(|| EvalError::Config {
            field: "skill",
            message: format!("'{}' is not in {}", p.skill, p.skills_dir.display()),
        })?;
    drop(registry);
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<(LocomotionTrial, Vec<TraceSample>)>> = Mutex::new(Vec::new());
    let failed: Mutex<Option<EvalError>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..p.jobs.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= p.trials {
                        break;
                    }
                    match run_trial(p, i) {
                        Ok(result) => {
                            on_trial(&result.0);
                            done.lock().unwrap_or_else(|e| e.into_inner()).push(result);
                        }
                        Err(e) => {
                            *failed.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                            next.store(p.trials, Ordering::Relaxed);
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = failed.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    let mut done = done.into_inner().unwrap_or_else(|e| e.into_inner());
    done.sort_by_key(|(t, _)| t.index);
    let trace = done
        .first()
        .map(|(_, trace)| trace.clone())
        .unwrap_or_default();
    let trials: Vec<LocomotionTrial> = done.into_iter().map(|(t, _)| t).collect();
    let n = trials.len() as f64;
    Ok(LocomotionResults {
        protocol: p.clone(),
        placeholder,
        lin_error_m_s: trials.iter().map(|t| t.lin_error_m_s).sum::<f64>() / n,
        yaw_error_rad_s: trials.iter().map(|t| t.yaw_error_rad_s).sum::<f64>() / n,
        falls: trials.iter().filter(|t| t.fell).count(),
        crossed: trials.iter().filter(|t| t.crossed_at_s.is_some()).count(),
        trials,
        trace,
    })
}

/// Size of the figure, pixels.
pub const FIGURE_SIZE: (u32, u32) = (1200, 800);

/// The files [`write_outputs`] wrote.
#[derive(Clone, Debug)]
pub struct LocomotionFiles {
    /// `locomotion.json`: the results.
    pub results: PathBuf,
    /// `locomotion.md`: the table.
    pub table: PathBuf,
    /// `locomotion.png`: commanded and measured velocity of trial 0.
    pub figure: PathBuf,
}

/// The table's Markdown.
pub fn table_markdown(r: &LocomotionResults) -> String {
    let p = &r.protocol;
    let note = if r.placeholder {
        format!(
            "\n\n**{} is a placeholder (untrained weights)**: these numbers say nothing about a trained skill.",
            p.skill
        )
    } else {
        String::new()
    };
    format!(
        "# Locomotion: {} on {} ({})\n\n\
         {} trials of {} s running, seed {}; a command every {} s from vx {:?} m/s, vy {:?} m/s, \
         yaw rate {:?} rad/s; a {} N push for {} s every {} s; errors after {} s of settling, \
         body frame, simulator ground truth.{note}\n\n\
         | trials | linear error (m/s) | yaw-rate error (rad/s) | falls | mean distance (m) | mean base height (m) |\n\
         |---|---|---|---|---|---|\n\
         | {} | {:.3} | {:.3} | {} | {:.2} | {:.3} |\n",
        p.skill,
        p.terrain.name(),
        p.robot.name(),
        p.trials,
        p.running_s,
        p.seed,
        p.command_period_s,
        p.ranges[0],
        p.ranges[1],
        p.ranges[2],
        p.push_force_n,
        p.push_duration_s,
        p.push_period_s,
        p.settle_s,
        r.trials.len(),
        r.lin_error_m_s,
        r.yaw_error_rad_s,
        r.falls,
        r.trials.iter().map(|t| t.distance_m).sum::<f64>() / r.trials.len().max(1) as f64,
        mean_base_height_m(r),
    )
}

/// The mean over trials of each trial's mean base height, m.
pub fn mean_base_height_m(r: &LocomotionResults) -> f64 {
    r.trials.iter().map(|t| t.mean_base_height_m).sum::<f64>() / r.trials.len().max(1) as f64
}

/// The crossing protocol's table over `results` (one per terrain): crossed, the rate with its
/// Wilson 95 % interval, falls and the mean time to cross.
pub fn crossing_table(results: &[LocomotionResults]) -> String {
    let Some(first) = results.first() else {
        return String::new();
    };
    let p = &first.protocol;
    let mut md = format!(
        "# Crossing: {} ({})\n\n\
         {} trials per terrain, seed {}: one forward command from vx {:?} m/s, no pushes, on a \
         {} m tile; crossed = the base {} m from where Running started before any fall, within \
         {} s. Simulator ground truth.\n\n\
         | terrain | trials | crossed | rate (%) | 95 % interval (%) | falls | mean time to cross (s) | mean base height (m) |\n\
         |---|---|---|---|---|---|---|---|\n",
        p.skill,
        p.robot.name(),
        p.trials,
        p.seed,
        p.ranges[0],
        p.tile_size_m,
        p.cross_m.unwrap_or(f64::NAN),
        p.running_s,
    );
    for r in results {
        let n = r.trials.len();
        let (low, high) = super::wilson_interval(r.crossed, n, super::Z_95);
        let times: Vec<f64> = r.trials.iter().filter_map(|t| t.crossed_at_s).collect();
        let mean_time = times.iter().sum::<f64>() / times.len().max(1) as f64;
        md.push_str(&format!(
            "| {} | {n} | {} | {:.1} | {:.1}–{:.1} | {} | {:.1} | {:.3} |\n",
            r.protocol.terrain.name(),
            r.crossed,
            100.0 * r.crossed as f64 / n.max(1) as f64,
            100.0 * low,
            100.0 * high,
            r.falls,
            mean_time,
            mean_base_height_m(r)
        ));
    }
    if results.iter().any(|r| r.placeholder) {
        md.push_str(&format!(
            "\n**{} is a placeholder (untrained weights)**: these numbers say nothing about a trained skill.\n",
            p.skill
        ));
    }
    md
}

/// Write the results, the table and the figure into `dir`.
pub fn write_outputs(dir: &Path, r: &LocomotionResults) -> Result<LocomotionFiles, EvalError> {
    let output = |path: &Path, e: &dyn std::fmt::Display| EvalError::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| output(dir, &e))?;
    let files = LocomotionFiles {
        results: dir.join("locomotion.json"),
        table: dir.join("locomotion.md"),
        figure: dir.join("locomotion.png"),
    };
    let json = serde_json::to_string_pretty(r).map_err(|e| output(&files.results, &e))?;
    std::fs::write(&files.results, json).map_err(|e| output(&files.results, &e))?;
    std::fs::write(&files.table, table_markdown(r)).map_err(|e| output(&files.table, &e))?;
    draw_figure(&files.figure, r).map_err(|e| output(&files.figure, &e))?;
    Ok(files)
}

/// Commanded against measured forward velocity, sideways velocity and yaw rate of trial 0.
fn draw_figure(path: &Path, r: &LocomotionResults) -> Result<(), Box<dyn std::error::Error>> {
    use crate::plot::{COMMANDED, MEASURED, draw_lines, font};
    use plotters::prelude::*;
    super::figures::register_font()?;
    let root = BitMapBackend::new(path, FIGURE_SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(70);
    let mut heading = format!(
        "{} on {}: trial 0 of {} — mean errors {:.3} m/s, {:.3} rad/s; falls: {}",
        r.protocol.skill,
        r.protocol.terrain.name(),
        r.trials.len(),
        r.lin_error_m_s,
        r.yaw_error_rad_s,
        r.falls
    );
    if r.placeholder {
        heading.push_str(" (placeholder weights)");
    }
    title.draw_text(&heading, &font(20), (20, 25))?;
    let t_end_s = r.protocol.running_s;
    let panels = body.split_evenly((3, 1));
    let names = [
        "forward velocity vx, m/s",
        "sideways velocity vy, m/s",
        "yaw rate, rad/s",
    ];
    for (k, (panel, name)) in panels.iter().zip(names).enumerate() {
        let commanded = r.trace.iter().map(|s| (s.t_s, s.command[k])).collect();
        let measured = r.trace.iter().map(|s| (s.t_s, s.measured[k])).collect();
        let lines = [
            ("commanded", COMMANDED, commanded),
            ("measured", MEASURED, measured),
        ];
        draw_lines(panel, name, t_end_s, &lines, 0.1, k == 2)?;
    }
    root.present()?;
    Ok(())
}
