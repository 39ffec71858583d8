//! The evaluation bench: the paper's terrain protocol (ARCHITECTURE.md §9) run on the daemon's own
//! control stack in the simulator, in parallel, with results, a report and figures.
//!
//! # Protocol
//!
//! Every trial is one [`run_sim_observed`] call — the same code path as `dribble-rt run`: the
//! skill packages loaded, the tasks scheduled in virtual time, the supervisor, the PD stage —
//! with its own [`SimConfig`]:
//!
//! The geometry is the environment the paper's protocol comes from (DribbleBot's):
//!
//! - a single terrain is one 5 m × 5 m tile; the robot starts at its centre, offset by up to
//!   ±[`START_OFFSET_M`] in x and y, with a uniformly random yaw (on the course: on the start
//!   apron at x = −1 m facing +x); the ball is placed by [`BallPlacement::WithinTwoMetres`]
//!   (0.5–2 m ahead, within ±45° of the heading); all seeded per trial by [`trial_seed`] from
//!   the run's seed, the terrain and the trial index;
//! - 0.5 s Passive, the supervisor's 2 s stand-up, then Running with the user command
//!   (1.0, 0.0) m/s (or the fixed skill's command) held for the whole trial;
//! - judged by the [`outcome`] classifier (fall, boundary, out of bounds, timeout: see its
//!   docs) on ground-truth samples taken every [`SAMPLE_PERIOD_NS`]; the trial stops at the
//!   sample that decides it. Success is the paper's: the tile's boundary reached without a
//!   fall; the stricter rate with the ball within 1 m there is reported beside it;
//! - the time limit is [`EvalConfig::time_limit_per_tile_s`] (20 s, DribbleBot's episodes) of
//!   Running per tile: 20 s on a single terrain, 100 s on the five-tile course.
//!
//! No telemetry log is written (`telemetry_path = None`; records are still encoded and
//! discarded, so the loop does the same work). The start-up execution-time measurement runs
//! with one timed call and `force = true`: in virtual time no job can miss a deadline, so the
//! analysis has no bearing on the trial, and a refusal caused by a wall-clock preemption of
//! that measurement on a loaded machine would make the outcome depend on the machine instead
//! of the seed.
//!
//! # Parallelism and determinism
//!
//! [`EvalConfig::jobs`] worker threads pull trial indices from an atomic counter; each trial
//! is independent (its own simulator, models and seed) and its record is stored by index, so
//! the results do not depend on the number of workers or on scheduling. Wall-clock numbers
//! (trials per minute, real-time factor) are returned beside the results
//! ([`EvalRun`]), never inside them, so `results.json` is byte-identical for the same command.
//!
//! # Summaries
//!
//! Per terrain: outcome counts, the success rate with a Wilson score 95 % interval
//! ([`wilson_interval`]), and the skill usage of the paper's heat map: the skill steps of the
//! terrain's trials taken in trial order, whole trials, until at least [`HEAT_MAP_STEPS`]
//! (10,000, the paper's count) are counted (all trials if they have fewer; the count used is
//! recorded). Along the course: trial 0's active skill, ball speed and ball heading against
//! the base's position along the course, every [`TRACE_PERIOD_NS`].

pub mod figures;
pub mod locomotion;
pub mod outcome;
pub mod report;
pub mod shard;

use crate::{PeriodView, run_sim_observed};
use dribble_hal::{ImuSample, RobotKind};
use dribble_hal_sim::terrain::{Terrain, TerrainKind, TerrainParams};
use dribble_hal_sim::{
    BALL_PLACEMENT_BEARING_RAD, BALL_PLACEMENT_DISTANCE_M, BallPlacement, SimConfig,
};
use dribble_runtime::config::RunLength;
use dribble_runtime::daemon::{DaemonConfig, DaemonError, TransitionEntry};
use dribble_runtime::fixed_skill::FixedSkill;
use dribble_runtime::supervisor::{Cause, Mode};
use outcome::{Classifier, Criteria, Geometry, Outcome, Sample};
use serde::{Deserialize, Serialize};
pub use shard::{Shard, merge};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

/// Ground-truth samples for the classifier: every 10th IO period, 20 ms (2 cm at 1 m/s).
pub const SAMPLE_PERIOD_NS: u64 = 20_000_000;

/// Course trace points: every 100 ms, one per high-level decision.
pub const TRACE_PERIOD_NS: u64 = 100_000_000;

/// Skill steps per terrain in the usage heat map (the paper's 10,000).
pub const HEAT_MAP_STEPS: u64 = 10_000;

/// z of the two-sided 95 % normal quantile (the success-rate intervals).
pub const Z_95: f64 = 1.959_963_984_540_054;

/// A trial's start is offset from the tile centre by up to this in x and y, m (DribbleBot's
/// `x_init_range`, `y_init_range`).
pub const START_OFFSET_M: f64 = 0.2;

/// The paper's Table I, DribbleBot's success rates per single terrain, % (flat, ramp up, ramp
/// down, rough, stair descent).
pub const PAPER_DRIBBLEBOT_PCT: [(TerrainKind, f64); 5] = [
    (TerrainKind::Flat, 100.0),
    (TerrainKind::RampUp, 89.0),
    (TerrainKind::RampDown, 90.0),
    (TerrainKind::Rough, 53.0),
    (TerrainKind::Stairs, 61.0),
];

/// Stack of a worker thread: MuJoCo and tract are called from it.
const WORKER_STACK_BYTES: usize = 16 << 20;

/// What an evaluation runs.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Directory of skill packages.
    pub skills_dir: PathBuf,
    /// Which robot.
    pub robot: RobotKind,
    /// Terrains, in report order (the course may be one of them).
    pub terrains: Vec<TerrainKind>,
    /// Trials per single terrain.
    pub trials: usize,
    /// Trials on the course (it is five tiles long, so it gets its own count).
    pub course_trials: usize,
    /// Running time allowed per 10 m tile, s.
    pub time_limit_per_tile_s: f64,
    /// Worker threads.
    pub jobs: usize,
    /// Seed of the whole evaluation.
    pub seed: u64,
    /// Run this one skill with its command instead of the high-level actor.
    pub fixed_skill: Option<FixedSkill>,
    /// The simulated actuation (ideal PD or the actuator network) and its delay.
    pub actuation: dribble_hal_sim::actuation::Actuation,
    /// Run only this shard of the trials (a batch engine's array job).
    pub shard: Option<Shard>,
}

/// Why an evaluation could not run or write its outputs.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A configuration field is unusable.
    #[error("eval config: {field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The skill packages did not load (checked once before the trials).
    #[error("{0}")]
    Skills(#[from] dribble_skills::RegistryError),
    /// A trial failed to run.
    #[error("trial {trial} on {terrain}: {source}")]
    Trial {
        /// Terrain name.
        terrain: &'static str,
        /// Trial index.
        trial: usize,
        /// The daemon's error.
        source: DaemonError,
    },
    /// A trial panicked (a bug: trials report failures as errors).
    #[error("trial {trial} on {terrain}: the worker running it panicked")]
    Panicked {
        /// Terrain name.
        terrain: &'static str,
        /// Trial index.
        trial: usize,
    },
    /// An output file could not be written or read back.
    #[error("{path}: {message}")]
    Output {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
}

/// The protocol as run, recorded in `results.json` (every number the report states comes
/// from here or from the summaries).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// Robot name.
    pub robot: String,
    /// The skill packages directory as given.
    pub skills_dir: String,
    /// Seed of the evaluation.
    pub seed: u64,
    /// Trials per single terrain.
    pub trials_per_terrain: usize,
    /// Trials on the course.
    pub course_trials: usize,
    /// User command held: vx, vy (m/s), yaw rate (rad/s).
    pub user_command: [f64; 3],
    /// The fixed skill and its command, when the high level was left out.
    pub fixed_skill: Option<FixedSkill>,
    /// The simulated actuation.
    pub actuation: dribble_hal_sim::actuation::Actuation,
    /// Ball placement: nearest distance ahead, m.
    pub ball_distance_min_m: f64,
    /// Ball placement: farthest distance ahead, m.
    pub ball_distance_max_m: f64,
    /// Ball placement: largest bearing off the heading, degrees.
    pub ball_bearing_max_deg: f64,
    /// Largest start offset from the tile centre in x and y, m (single terrains).
    pub start_offset_max_m: f64,
    /// Robot start position along x on the course, m.
    pub course_start_x_m: f64,
    /// Time in Passive before the stand-up, s.
    pub passive_s: f64,
    /// Stand-up duration, s.
    pub stand_up_s: f64,
    /// Running time allowed per tile, s.
    pub time_limit_per_tile_s: f64,
    /// The classifier's thresholds (`time_limit_s` for one tile).
    pub criteria: Criteria,
    /// Classifier sample period, s.
    pub sample_period_s: f64,
    /// Course trace period, s.
    pub trace_period_s: f64,
    /// Skill steps per terrain in the heat map.
    pub heat_map_steps: u64,
    /// Confidence of the success-rate interval, %.
    pub confidence_pct: f64,
    /// The shard these results hold (`None`: every trial, or merged shards).
    pub shard: Option<Shard>,
    /// Terrain parameters (tile size, slopes, rough range, stairs).
    pub terrain_params: TerrainParams,
}

/// One trial's record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Terrain name.
    pub terrain: String,
    /// Trial index on this terrain.
    pub trial: usize,
    /// The trial's simulator seed.
    pub seed: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Why.
    pub cause: String,
    /// Running time at the decision, s.
    pub time_s: f64,
    /// Forward progress of the base at the decision, m: its planar distance from where
    /// Running began on a single tile (left in any direction), its progress along +x on the
    /// course.
    pub progress_m: f64,
    /// Planar base–ball distance at the decision, m.
    pub ball_distance_m: f64,
    /// A success with the ball within the control radius at the boundary.
    pub with_ball: bool,
    /// The robot's heading at the start, degrees from +x.
    pub start_yaw_deg: f64,
    /// Direction of the ball's travel during Running relative to the commanded direction in
    /// the world frame (the policies observe the global yaw, so a command (1, 0) means +x),
    /// degrees (positive: to the left; `None` when it moved less than 0.5 m).
    pub ball_heading_drift_deg: Option<f64>,
    /// Skill steps per low-level skill (the `skills` order).
    pub skill_steps: Vec<u64>,
    /// Supervisor mode when the trial ended (before the stop sequence).
    pub final_mode: String,
}

/// Outcome counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutcomeCounts {
    /// Successes.
    pub success: usize,
    /// Falls.
    pub fall: usize,
    /// Out of bounds.
    pub out_of_bounds: usize,
    /// Timeouts.
    pub timeout: usize,
}

impl OutcomeCounts {
    /// The count of one outcome.
    pub fn get(&self, outcome: Outcome) -> usize {
        match outcome {
            Outcome::Success => self.success,
            Outcome::Fall => self.fall,
            Outcome::OutOfBounds => self.out_of_bounds,
            Outcome::Timeout => self.timeout,
        }
    }

    fn add(&mut self, outcome: Outcome) {
        let slot = match outcome {
            Outcome::Success => &mut self.success,
            Outcome::Fall => &mut self.fall,
            Outcome::OutOfBounds => &mut self.out_of_bounds,
            Outcome::Timeout => &mut self.timeout,
        };
        *slot += 1;
    }
}

/// A terrain's row of the paper's heat map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeatRow {
    /// Trials counted (the first ones, whole).
    pub trials_counted: usize,
    /// Skill steps counted.
    pub steps: u64,
    /// Steps per skill.
    pub counts: Vec<u64>,
    /// Fraction per skill (3 decimals; all 0 when no step was counted).
    pub fractions: Vec<f64>,
}

/// Everything about one terrain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TerrainSummary {
    /// Terrain name.
    pub terrain: String,
    /// The name as the paper's Table I heads it, with its parameters.
    pub title: String,
    /// The boundary to reach, m.
    pub boundary_x_m: f64,
    /// Half-width, m.
    pub half_width_m: f64,
    /// Back edge of the apron, m.
    pub back_x_m: f64,
    /// Running time allowed, s.
    pub time_limit_s: f64,
    /// Trials run.
    pub trials: usize,
    /// Outcome counts.
    pub outcomes: OutcomeCounts,
    /// Success rate, % (1 decimal).
    pub success_rate_pct: f64,
    /// Lower end of the Wilson 95 % interval, % (1 decimal).
    pub ci95_low_pct: f64,
    /// Upper end of the Wilson 95 % interval, % (1 decimal).
    pub ci95_high_pct: f64,
    /// Successes with the ball within the control radius at the boundary, % (1 decimal).
    pub success_with_ball_pct: f64,
    /// The paper's Table I figure for DribbleBot on this terrain, %.
    pub paper_dribblebot_pct: Option<f64>,
    /// Mean Running time at the decision, s (2 decimals).
    pub mean_time_s: f64,
    /// Mean forward progress, m (2 decimals).
    pub mean_progress_m: f64,
    /// Mean speed of the successful trials (progress over time), m/s (3 decimals).
    pub mean_success_speed_m_s: f64,
    /// Mean ball heading drift over the trials that have one, degrees (1 decimal).
    pub mean_ball_heading_drift_deg: Option<f64>,
    /// Skill usage for the heat map.
    pub heat_map: HeatRow,
}

/// A tile of the course, for the course figure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileSpan {
    /// Tile terrain name.
    pub terrain: String,
    /// Start along x, m.
    pub x_start_m: f64,
    /// End along x, m.
    pub x_end_m: f64,
}

/// One point of the course trace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoursePoint {
    /// Time since the run started, s (3 decimals; 0 in results written before it was kept).
    #[serde(default)]
    pub time_s: f64,
    /// Base position along the course (x), m (3 decimals).
    pub x_m: f64,
    /// Active low-level skill index, `None` while a native skill drives.
    pub skill: Option<usize>,
    /// Planar ball speed, m/s (3 decimals).
    pub ball_speed_m_s: f64,
    /// Direction of the ball's planar velocity from +x, degrees (1 decimal; `None` below
    /// [`BALL_HEADING_MIN_SPEED_M_S`], where it is noise).
    pub ball_heading_deg: Option<f64>,
}

/// Below this ball speed no heading is recorded, m/s.
pub const BALL_HEADING_MIN_SPEED_M_S: f64 = 0.05;

/// The course trace (trial 0 on the course).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CourseTrace {
    /// Trial index.
    pub trial: usize,
    /// Its seed.
    pub seed: u64,
    /// Its outcome.
    pub outcome: Outcome,
    /// Its cause.
    pub cause: String,
    /// The course's tiles.
    pub tiles: Vec<TileSpan>,
    /// Points from the start of Running to the decision.
    pub points: Vec<CoursePoint>,
}

/// Everything `results.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResults {
    /// The protocol as run.
    pub protocol: Protocol,
    /// Low-level skills in the high-level actor's order.
    pub skills: Vec<String>,
    /// Packages whose manifests mark them as untrained placeholders.
    pub placeholder_skills: Vec<String>,
    /// Per-terrain summaries, in the configured order.
    pub terrains: Vec<TerrainSummary>,
    /// Every trial, by terrain then index.
    pub trials: Vec<TrialRecord>,
    /// The course trace, when the course was run.
    pub course: Option<CourseTrace>,
}

/// Results plus the wall-clock performance of the run (kept out of the results so they stay
/// reproducible).
#[derive(Clone, Debug)]
pub struct EvalRun {
    /// The results.
    pub results: EvalResults,
    /// Wall time of all trials, s.
    pub wall_s: f64,
    /// Simulated time of all trials (stand-up included), s.
    pub simulated_s: f64,
}

impl EvalRun {
    /// Trials completed per wall-clock minute.
    pub fn trials_per_minute(&self) -> f64 {
        self.results.trials.len() as f64 * 60.0 / self.wall_s.max(1e-9)
    }

    /// Simulated seconds per wall second, all workers together.
    pub fn real_time_factor(&self) -> f64 {
        self.simulated_s / self.wall_s.max(1e-9)
    }
}

/// The Wilson score interval for `successes` of `trials` at normal quantile `z`, as fractions
/// (`(0, 1)` for no trials). Unlike the normal approximation it stays inside [0, 1] and is
/// informative at 0 % and 100 %, the rates a bench of 100 trials often sees.
pub fn wilson_interval(successes: usize, trials: usize, z: f64) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denominator = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denominator;
    let half = z / denominator * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 and n successes the ends are exactly 0 and 1 (the formula leaves an ulp).
    let low = if successes == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let high = if successes >= trials {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (low, high)
}

fn round_to(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

pub(crate) fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A trial's start on a single tile, from its seed: the offset from the centre, uniform in
/// ±[`START_OFFSET_M`] per axis, and the yaw, uniform in [−π, π).
fn start_pose(seed: u64) -> ([f64; 2], f64) {
    let mut state = seed ^ 0x5EED_0F57_A127_0000;
    let mut unit = || (splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
    let offset = [
        START_OFFSET_M * (2.0 * unit() - 1.0),
        START_OFFSET_M * (2.0 * unit() - 1.0),
    ];
    (offset, std::f64::consts::PI * (2.0 * unit() - 1.0))
}

/// The simulator seed of one trial: a SplitMix64 hash of the evaluation seed, the terrain and
/// the trial index, so trials are independent and a trial's seed does not depend on which
/// other terrains or how many trials run.
pub fn trial_seed(seed: u64, terrain: TerrainKind, trial: usize) -> u64 {
    let terrain_code = [TerrainKind::SINGLE.as_slice(), &[TerrainKind::Course]]
        .concat()
        .iter()
        .position(|&t| t == terrain)
        .unwrap_or(0) as u64;
    let mut state = seed;
    let mut h = splitmix64(&mut state);
    state = h ^ terrain_code.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h = splitmix64(&mut state);
    state = h ^ (trial as u64).wrapping_mul(0xA076_1D64_78BD_642F);
    splitmix64(&mut state)
}

impl EvalConfig {
    /// Trials to run on `terrain`.
    pub fn trials_on(&self, terrain: TerrainKind) -> usize {
        if terrain == TerrainKind::Course {
            self.course_trials
        } else {
            self.trials
        }
    }

    /// Running time allowed on `terrain`, s: the per-tile limit times its tiles.
    pub fn time_limit_s(&self, terrain: TerrainKind) -> f64 {
        self.time_limit_per_tile_s * terrain.tiles().len() as f64
    }

    fn validate(&self) -> Result<(), EvalError> {
        let bad = |field, message: String| Err(EvalError::Config { field, message });
        if self.terrains.is_empty() {
            return bad("terrains", "no terrain selected".into());
        }
        for (i, t) in self.terrains.iter().enumerate() {
            if self.terrains[..i].contains(t) {
                return bad("terrains", format!("{} named twice", t.name()));
            }
            if self.trials_on(*t) == 0 {
                let field = if *t == TerrainKind::Course {
                    "course_trials"
                } else {
                    "trials"
                };
                return bad(field, format!("must be ≥ 1 to run {}", t.name()));
            }
        }
        if self.jobs == 0 {
            return bad("jobs", "must be ≥ 1".into());
        }
        if !(self.time_limit_per_tile_s.is_finite() && self.time_limit_per_tile_s > 0.0) {
            return bad(
                "time_limit_per_tile_s",
                format!("must be finite and > 0, got {}", self.time_limit_per_tile_s),
            );
        }
        Ok(())
    }

    fn sim_config(&self, terrain: TerrainKind, trial: usize) -> SimConfig {
        let seed = trial_seed(self.seed, terrain, trial);
        let (start_offset_m, start_yaw_rad) = if terrain == TerrainKind::Course {
            ([0.0; 2], 0.0)
        } else {
            start_pose(seed)
        };
        SimConfig {
            robot: self.robot,
            terrain,
            ball_placement: BallPlacement::WithinTwoMetres,
            seed,
            start_offset_m,
            start_yaw_rad,
            physics_dt_s: self
                .actuation
                .physics_dt_s(SimConfig::default().physics_dt_s),
            actuation: self.actuation.clone(),
            ..SimConfig::default()
        }
    }

    /// The daemon configuration of trial `trial` on `terrain` (what `eval --record-trials`
    /// re-runs to record it).
    pub fn daemon_config(&self, terrain: TerrainKind, trial: usize) -> DaemonConfig {
        let mut daemon = DaemonConfig::new(
            self.sim_config(terrain, trial),
            self.skills_dir.clone(),
            None,
            1.0,
        );
        daemon.measure_calls = 1;
        daemon.force = true;
        daemon.user_command = [1.0, 0.0, 0.0];
        daemon.fixed_skill = self.fixed_skill.clone();
        // Up to and including the sample at which the time limit expires.
        // Trials never touch the skills directory: no watcher thread per trial.
        daemon.watch_skills = false;
        // A trial ends when its time is up: the stop sequence's damping would only add
        // periods after the verdict.
        daemon.stop_damping_s = 0.0;
        daemon.duration_s = Some(RunLength::Seconds(
            daemon.running_from_s() + self.time_limit_s(terrain) + SAMPLE_PERIOD_NS as f64 / 1e9,
        ));
        daemon
    }

    /// The protocol record of this configuration.
    pub fn protocol(&self) -> Protocol {
        let daemon = self.daemon_config(TerrainKind::Flat, 0);
        let sim = &daemon.sim;
        Protocol {
            robot: self.robot.name().to_string(),
            skills_dir: self.skills_dir.display().to_string(),
            seed: self.seed,
            trials_per_terrain: self.trials,
            course_trials: self.course_trials,
            user_command: daemon.user_command.map(f64::from),
            fixed_skill: self.fixed_skill.clone(),
            actuation: self.actuation.clone(),
            // The range `BallPlacement::WithinTwoMetres` draws from.
            ball_distance_min_m: BALL_PLACEMENT_DISTANCE_M[0],
            ball_distance_max_m: BALL_PLACEMENT_DISTANCE_M[1],
            ball_bearing_max_deg: BALL_PLACEMENT_BEARING_RAD.to_degrees(),
            start_offset_max_m: START_OFFSET_M,
            course_start_x_m: dribble_hal_sim::terrain::COURSE_START_X_M,
            passive_s: daemon.stand_up().after_s().unwrap_or(0.0),
            stand_up_s: daemon.supervisor.stand_up_duration_ns as f64 / 1e9,
            time_limit_per_tile_s: self.time_limit_per_tile_s,
            criteria: Criteria::with_time_limit(self.time_limit_per_tile_s),
            sample_period_s: SAMPLE_PERIOD_NS as f64 / 1e9,
            trace_period_s: TRACE_PERIOD_NS as f64 / 1e9,
            heat_map_steps: HEAT_MAP_STEPS,
            confidence_pct: 95.0,
            shard: self.shard,
            terrain_params: sim.terrain_params,
        }
    }
}

/// The terrain's name as the paper's Table I heads it, with its parameters.
pub fn terrain_title(kind: TerrainKind, p: &TerrainParams) -> String {
    match kind {
        TerrainKind::Flat => "Flat".to_string(),
        TerrainKind::RampUp => format!("Ramp up (slope {})", p.ramp_slope),
        TerrainKind::RampDown => format!("Ramp down (slope -{})", p.ramp_slope),
        TerrainKind::Rough => format!("Rough ({} m range)", p.rough_elevation_range_m),
        TerrainKind::Stairs => format!(
            "Stair descent ({} m x {} m)",
            p.stair_height_m, p.stair_tread_m
        ),
        TerrainKind::Course => "Course (stairs to flat)".to_string(),
    }
}

/// The geometry the classifier judges `terrain` against.
fn geometry_of(terrain: &Terrain) -> Geometry {
    let centred = terrain.is_centred();
    Geometry {
        boundary_x_m: terrain.end_x_m(),
        half_width_m: terrain.half_width_m(),
        back_x_m: if centred {
            terrain.tiles[0].x_start_m
        } else {
            -terrain.params.apron_m
        },
        every_edge_is_boundary: centred,
    }
}

/// Below this ball displacement no heading drift is recorded, m.
const DRIFT_MIN_DISPLACEMENT_M: f64 = 0.5;

/// The ball's travel direction from `from` to `to` relative to the direction `yaw_rad`,
/// degrees in (−180, 180] (positive: to the left), when it moved far enough.
fn heading_drift_deg(from: [f64; 3], to: [f64; 3], yaw_rad: f64) -> Option<f64> {
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    if dx.hypot(dy) < DRIFT_MIN_DISPLACEMENT_M {
        return None;
    }
    let relative = dy.atan2(dx) - yaw_rad;
    let wrapped = relative.sin().atan2(relative.cos());
    Some(round_to(wrapped.to_degrees(), 1))
}

/// A ground-truth sample of the period the daemon just ran.
fn sample_of(view: &PeriodView<'_>) -> Sample {
    let robot = view.robot;
    let base = robot.base_state();
    let [roll_rad, pitch_rad, _] = ImuSample {
        quaternion_wxyz: base.quaternion_wxyz,
        ..ImuSample::LEVEL
    }
    .roll_pitch_yaw();
    // The generated scenes always hold the ball; without one it is never under control.
    let (ball_position_m, ball_velocity_m_s) = robot
        .ball_state()
        .map_or(([f64::INFINITY, f64::INFINITY, 0.0], [0.0; 3]), |b| {
            (b.position_m, b.linear_velocity_m_s)
        });
    Sample {
        time_s: view.now_ns as f64 / 1e9,
        mode: view.mode,
        active_skill: view.active_skill.map(|i| i as u8),
        base_position_m: base.position_m,
        roll_rad,
        pitch_rad,
        base_height_m: robot.base_height_m(),
        ball_position_m,
        ball_velocity_m_s,
    }
}

fn course_point(s: &Sample) -> CoursePoint {
    let [vx, vy, _] = s.ball_velocity_m_s;
    let speed = (vx * vx + vy * vy).sqrt();
    CoursePoint {
        time_s: round_to(s.time_s, 3),
        x_m: round_to(s.base_position_m[0], 3),
        skill: s.active_skill.map(usize::from),
        ball_speed_m_s: round_to(speed, 3),
        ball_heading_deg: (speed >= BALL_HEADING_MIN_SPEED_M_S)
            .then(|| round_to(vy.atan2(vx).to_degrees(), 1)),
    }
}

/// One trial's result before assembly.
struct TrialRun {
    record: TrialRecord,
    skills: Vec<String>,
    simulated_s: f64,
    trace: Option<Vec<CoursePoint>>,
}

#[derive(Clone, Copy)]
struct TrialSpec {
    terrain: TerrainKind,
    trial: usize,
}

fn run_trial(config: &EvalConfig, spec: TrialSpec) -> Result<TrialRun, DaemonError> {
    let daemon = config.daemon_config(spec.terrain, spec.trial);
    let seed = daemon.sim.seed;
    let terrain = Terrain::build(spec.terrain, daemon.sim.terrain_params);
    let criteria = Criteria::with_time_limit(config.time_limit_s(spec.terrain));
    let start_yaw_rad = daemon.sim.start_yaw_rad;
    let command = config
        .fixed_skill
        .as_ref()
        .map_or([daemon.user_command[0], daemon.user_command[1]], |f| {
            [0, 1].map(|k| f.command.get(k).copied().unwrap_or(0.0))
        });
    let command_direction_rad = f64::from(command[1]).atan2(f64::from(command[0]));
    let mut classifier = Classifier::new(criteria, geometry_of(&terrain));
    let traced = spec.terrain == TerrainKind::Course && spec.trial == 0;
    let mut trace = Vec::new();
    let mut first_running: Option<Sample> = None;
    let summary = run_sim_observed(daemon, &mut |view| {
        if view.now_ns % SAMPLE_PERIOD_NS != 0 {
            return ControlFlow::Continue(());
        }
        let sample = sample_of(view);
        if sample.mode == Mode::Running && first_running.is_none() {
            first_running = Some(sample);
        }
        if traced && view.mode == Mode::Running && view.now_ns % TRACE_PERIOD_NS == 0 {
            trace.push(course_point(&sample));
        }
        match classifier.push(&sample) {
            Some(_) => ControlFlow::Break(()),
            None => ControlFlow::Continue(()),
        }
    })?;
    let verdict = classifier.finish();
    let centred = terrain.is_centred();
    let (progress_m, ball_distance_m, drift) = match (first_running, verdict.at) {
        (Some(from), Some(at)) => {
            let [dx, dy, _] =
                core::array::from_fn(|k| at.base_position_m[k] - from.base_position_m[k]);
            let progress = if centred { dx.hypot(dy) } else { dx };
            let drift = heading_drift_deg(
                from.ball_position_m,
                at.ball_position_m,
                command_direction_rad,
            );
            (progress, at.ball_distance_m(), drift)
        }
        (_, at) => (0.0, at.map_or(0.0, |s| s.ball_distance_m()), None),
    };
    let with_ball = verdict.with_ball(criteria.control_radius_m);
    let damped = verdict.at.is_some_and(|s| s.mode == Mode::Damping);
    let cause = match damping_cause(&summary.transitions) {
        Some(fault) if damped => format!("supervisor entered Damping ({fault})"),
        _ => verdict.cause,
    };
    let record = TrialRecord {
        terrain: spec.terrain.name().to_string(),
        trial: spec.trial,
        seed,
        outcome: verdict.outcome,
        cause,
        time_s: round_to(verdict.time_s, 3),
        progress_m: round_to(progress_m, 3),
        ball_distance_m: round_to(ball_distance_m, 3),
        with_ball,
        start_yaw_deg: round_to(start_yaw_rad.to_degrees(), 1),
        ball_heading_drift_deg: drift,
        skill_steps: summary.skill_usage.iter().map(|u| u.invocations).collect(),
        final_mode: format!("{:?}", summary.mode_at_stop),
    };
    Ok(TrialRun {
        record,
        skills: summary.skill_usage.into_iter().map(|u| u.skill).collect(),
        simulated_s: summary.simulated_s,
        trace: traced.then_some(trace),
    })
}

/// The fault that first switched the supervisor to Damping, when one did: the classifier sees
/// only the mode, the daemon's transition log says why (tilt, joint limit, torque, …).
fn damping_cause(transitions: &[TransitionEntry]) -> Option<String> {
    transitions
        .iter()
        .find(|t| t.to == Mode::Damping && matches!(t.cause, Cause::Fault(_)))
        .map(|t| t.cause.to_string())
}

fn heat_row(trials: &[&TrialRecord], skills: usize) -> HeatRow {
    let mut counts = vec![0u64; skills];
    let mut steps = 0u64;
    let mut trials_counted = 0;
    for t in trials {
        if steps >= HEAT_MAP_STEPS {
            break;
        }
        for (c, s) in counts.iter_mut().zip(&t.skill_steps) {
            *c += s;
        }
        steps += t.skill_steps.iter().sum::<u64>();
        trials_counted += 1;
    }
    let fractions = counts
        .iter()
        .map(|&c| {
            if steps == 0 {
                0.0
            } else {
                round_to(c as f64 / steps as f64, 3)
            }
        })
        .collect();
    HeatRow {
        trials_counted,
        steps,
        counts,
        fractions,
    }
}

fn summarise(
    terrain: TerrainKind,
    protocol: &Protocol,
    trials: &[&TrialRecord],
    skills: usize,
) -> TerrainSummary {
    let built = Terrain::build(terrain, protocol.terrain_params);
    let geometry = geometry_of(&built);
    let time_limit_s = protocol.time_limit_per_tile_s * terrain.tiles().len() as f64;
    let mut outcomes = OutcomeCounts::default();
    for t in trials {
        outcomes.add(t.outcome);
    }
    let n = trials.len();
    let (low, high) = wilson_interval(outcomes.success, n, Z_95);
    let mean = |f: fn(&TrialRecord) -> f64| {
        if n == 0 {
            0.0
        } else {
            round_to(trials.iter().map(|t| f(t)).sum::<f64>() / n as f64, 2)
        }
    };
    let pct = |count: usize| {
        if n == 0 {
            0.0
        } else {
            round_to(100.0 * count as f64 / n as f64, 1)
        }
    };
    let speeds: Vec<f64> = trials
        .iter()
        .filter(|t| t.outcome == Outcome::Success && t.time_s > 0.0)
        .map(|t| t.progress_m / t.time_s)
        .collect();
    let drifts: Vec<f64> = trials
        .iter()
        .filter_map(|t| t.ball_heading_drift_deg)
        .collect();
    let average = |xs: &[f64], decimals| {
        (!xs.is_empty()).then(|| round_to(xs.iter().sum::<f64>() / xs.len() as f64, decimals))
    };
    TerrainSummary {
        terrain: terrain.name().to_string(),
        title: terrain_title(terrain, &built.params),
        boundary_x_m: geometry.boundary_x_m,
        half_width_m: geometry.half_width_m,
        back_x_m: geometry.back_x_m,
        time_limit_s,
        trials: n,
        outcomes,
        success_rate_pct: pct(outcomes.success),
        ci95_low_pct: round_to(100.0 * low, 1),
        ci95_high_pct: round_to(100.0 * high, 1),
        success_with_ball_pct: pct(trials.iter().filter(|t| t.with_ball).count()),
        paper_dribblebot_pct: PAPER_DRIBBLEBOT_PCT
            .iter()
            .find(|(t, _)| *t == terrain)
            .map(|(_, p)| *p),
        mean_time_s: mean(|t| t.time_s),
        mean_progress_m: mean(|t| t.progress_m),
        mean_success_speed_m_s: average(&speeds, 3).unwrap_or(0.0),
        mean_ball_heading_drift_deg: average(&drifts, 1),
        heat_map: heat_row(trials, skills),
    }
}

/// Run the evaluation (see the module docs); `on_trial` is called from the workers as each
/// trial finishes (for a progress bar).
pub fn run_eval(
    config: &EvalConfig,
    on_trial: &(dyn Fn(&TrialRecord) + Sync),
) -> Result<EvalRun, EvalError> {
    config.validate()?;
    // Loaded once up front: a bad directory fails before any worker starts, and the report
    // can say whether the weights are placeholders.
    let registry = dribble_skills::Registry::load(&config.skills_dir, config.robot)?;
    let placeholder_skills = registry
        .skills()
        .iter()
        .filter(|s| s.manifest().skill.placeholder)
        .map(|s| s.name().to_string())
        .collect();
    drop(registry);
    let specs: Vec<TrialSpec> = config
        .terrains
        .iter()
        .flat_map(|&terrain| {
            (0..config.trials_on(terrain)).map(move |trial| TrialSpec { terrain, trial })
        })
        .enumerate()
        .filter(|(k, _)| config.shard.is_none_or(|s| s.holds(*k)))
        .map(|(_, spec)| spec)
        .collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Mutex<Vec<Option<Result<TrialRun, DaemonError>>>> =
        Mutex::new((0..specs.len()).map(|_| None).collect());
    let started = Instant::now();
    std::thread::scope(|scope| -> Result<(), EvalError> {
        let workers = config.jobs.min(specs.len());
        let mut handles = Vec::with_capacity(workers);
        for w in 0..workers {
            let worker = || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= specs.len() || failed.load(Ordering::Relaxed) {
                        break;
                    }
                    let result = run_trial(config, specs[i]);
                    match &result {
                        Ok(run) => on_trial(&run.record),
                        Err(_) => failed.store(true, Ordering::Relaxed),
                    }
                    if let Ok(mut slots) = slots.lock() {
                        slots[i] = Some(result);
                    }
                }
            };
            let handle = std::thread::Builder::new()
                .name(format!("eval-{w}"))
                .stack_size(WORKER_STACK_BYTES)
                .spawn_scoped(scope, worker)
                .map_err(|e| EvalError::Config {
                    field: "jobs",
                    message: format!("cannot start worker {w}: {e}"),
                })?;
            handles.push(handle);
        }
        for h in handles {
            // A panicking trial leaves its slot empty; reported below.
            let _ = h.join();
        }
        Ok(())
    })?;
    let wall_s = started.elapsed().as_secs_f64();
    let slots = slots.into_inner().unwrap_or_else(|e| e.into_inner());
    let mut runs = Vec::with_capacity(specs.len());
    for (spec, slot) in specs.iter().zip(slots) {
        match slot {
            Some(Ok(run)) => runs.push(run),
            Some(Err(source)) => {
                return Err(EvalError::Trial {
                    terrain: spec.terrain.name(),
                    trial: spec.trial,
                    source,
                });
            }
            None if failed.load(Ordering::Relaxed) => {}
            None => {
                return Err(EvalError::Panicked {
                    terrain: spec.terrain.name(),
                    trial: spec.trial,
                });
            }
        }
    }
    let skills = runs.first().map(|r| r.skills.clone()).unwrap_or_default();
    let simulated_s = runs.iter().map(|r| r.simulated_s).sum();
    let protocol = config.protocol();
    let course = runs.iter_mut().find_map(|r| {
        r.trace
            .take()
            .map(|points| course_trace(&protocol, &r.record, points))
    });
    let trials: Vec<TrialRecord> = runs.into_iter().map(|r| r.record).collect();
    let terrains: Vec<String> = config
        .terrains
        .iter()
        .map(|t| t.name().to_string())
        .collect();
    Ok(EvalRun {
        results: assemble(
            protocol,
            &terrains,
            skills,
            placeholder_skills,
            trials,
            course,
        ),
        wall_s,
        simulated_s,
    })
}

/// The course trace of `record`'s trial.
fn course_trace(
    protocol: &Protocol,
    record: &TrialRecord,
    points: Vec<CoursePoint>,
) -> CourseTrace {
    let built = Terrain::build(TerrainKind::Course, protocol.terrain_params);
    CourseTrace {
        trial: record.trial,
        seed: record.seed,
        outcome: record.outcome,
        cause: record.cause.clone(),
        tiles: built
            .tiles
            .iter()
            .map(|t| TileSpan {
                terrain: t.kind.name().to_string(),
                x_start_m: t.x_start_m,
                x_end_m: t.x_start_m + built.params.tile_size_m,
            })
            .collect(),
        points,
    }
}

/// The results of `trials` (in terrain then trial order) summarised per terrain, in the order
/// `terrains` names them: one function for a run and for merged shards, so both give the same
/// bytes.
fn assemble(
    protocol: Protocol,
    terrains: &[String],
    skills: Vec<String>,
    placeholder_skills: Vec<String>,
    trials: Vec<TrialRecord>,
    course: Option<CourseTrace>,
) -> EvalResults {
    let summaries = terrains
        .iter()
        .filter_map(|name| TerrainKind::from_name(name))
        .map(|terrain| {
            let on: Vec<&TrialRecord> = trials
                .iter()
                .filter(|t| t.terrain == terrain.name())
                .collect();
            summarise(terrain, &protocol, &on, skills.len())
        })
        .collect();
    EvalResults {
        protocol,
        skills,
        placeholder_skills,
        terrains: summaries,
        trials,
        course,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        // Reference values of the Wilson score interval (z = 1.95996).
        let (l, h) = wilson_interval(0, 100, Z_95);
        assert_eq!(l, 0.0);
        assert!((h - 0.036_994).abs() < 1e-5, "{h}");
        let (l, h) = wilson_interval(50, 100, Z_95);
        assert!(
            (l - 0.403_832).abs() < 1e-5 && (h - 0.596_168).abs() < 1e-5,
            "{l} {h}"
        );
        let (l, h) = wilson_interval(100, 100, Z_95);
        assert!((l - 0.963_006).abs() < 1e-5 && h == 1.0, "{l} {h}");
        assert_eq!(wilson_interval(0, 0, Z_95), (0.0, 1.0));
    }

    #[test]
    fn trial_seeds_differ_per_terrain_and_trial_and_are_stable() {
        let a = trial_seed(1, TerrainKind::Flat, 0);
        assert_eq!(a, trial_seed(1, TerrainKind::Flat, 0));
        let mut all = vec![];
        for t in [TerrainKind::Flat, TerrainKind::Rough, TerrainKind::Course] {
            for i in 0..50 {
                all.push(trial_seed(1, t, i));
            }
        }
        all.push(trial_seed(2, TerrainKind::Flat, 0));
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n);
    }

    #[test]
    fn the_heat_map_takes_whole_trials_until_the_step_count() {
        let record = |steps: Vec<u64>| TrialRecord {
            terrain: "flat".into(),
            trial: 0,
            seed: 0,
            outcome: Outcome::Fall,
            cause: String::new(),
            time_s: 0.0,
            progress_m: 0.0,
            ball_distance_m: 0.0,
            with_ball: false,
            start_yaw_deg: 0.0,
            ball_heading_drift_deg: None,
            skill_steps: steps,
            final_mode: "Damping".into(),
        };
        let a = record(vec![6000, 0, 0, 0]);
        let b = record(vec![0, 3000, 500, 499]);
        let c = record(vec![0, 0, 0, 7]);
        let d = record(vec![500, 0, 0, 0]);
        let row = heat_row(&[&a, &b, &c, &d], 4);
        assert_eq!(row.trials_counted, 3);
        // 6000 + 3999 < 10000, so the third trial counts; the fourth does not.
        assert_eq!(row.steps, 10006);
        assert_eq!(row.counts, [6000, 3000, 500, 506]);
        assert_eq!(row.fractions, [0.6, 0.3, 0.05, 0.051]);
        let empty = heat_row(&[], 4);
        assert_eq!((empty.steps, empty.fractions), (0, vec![0.0; 4]));
    }
}
