//! The `dribble-rt run` daemon loop on the simulated robot, in virtual time (DESIGN.md §3, §4,
//! §6, §10).
//!
//! [`run_sim`] loads the skill packages, measures every task's execution time on the real
//! models, runs the response-time analysis (refusing to start when a deadline cannot be met,
//! unless [`DaemonConfig::force`]), and then runs the five tasks of
//! [`dribble_tasks`] on one [`Scheduler`] driven by a [`VirtualClock`] that steps MuJoCo in
//! lock-step:
//!
//! | task | period | job |
//! |---|---|---|
//! | `io` | 2 ms | read the state, supervisor step (modes, faults, PD bounds), write the command; publish the state snapshot; queue one telemetry record |
//! | `estimator` | 20 ms | take the ball detections that arrived, step the ball Kalman filter; publish the ball estimate |
//! | `skill` | 20 ms | arbitration, then the active low-level skill (observation → ONNX → decode); publish joint targets and gains |
//! | `high_level` | 100 ms | the high-level actor (with its context estimator): skill index and 5-d command |
//! | `telemetry` | 100 ms | hand the queued IO-period records to the writer thread |
//!
//! # Data between tasks
//!
//! Every hand-over is a [`LetCell`]: a job reads its inputs at its release and its output is
//! visible at release + deadline (= period). So the skill at release `t` commands with the
//! state the IO task read at `t − 2 ms`, the ball estimate of the estimator job released at
//! `t − 20 ms`, and the high-level decision released at or before `t − 100 ms`; its own
//! targets reach the motors from `t + 20 ms`. With the virtual clock no time passes while a
//! job runs, so no job misses and a seeded run is byte-reproducible (the telemetry log
//! records virtual timing only; wall-clock execution times go into the [`RunSummary`]).
//!
//! # Ownership of the simulator
//!
//! The virtual clock's callback must step physics while the IO and estimator jobs read and
//! write the same robot, so the [`SimRobot`] lives in an `Rc<RefCell<_>>`: the clock holds one
//! handle (borrowed only inside `sleep_until`, between ticks) and the jobs the other (borrowed
//! only for the duration of one HAL call). Single-threaded, so a borrow can never overlap.
//!
//! # Body velocity and base height (sim only)
//!
//! The ball estimator needs the body's planar velocity and the base height, and skills that
//! observe `base_linear_velocity` need the body velocity. On the robot these come from a state
//! estimator (leg odometry fused with the IMU), which does not exist yet; here the IO task
//! takes them from the simulator's ground truth ([`SimRobot::base_state`],
//! [`SimRobot::base_height_m`]) together with the state it reads.
//!
//! # Arbitration
//!
//! The high-level actor's decision (skill index into its `high_level.skills` list, and the
//! command) is read by the skill task at each skill release, so a switch happens only at a
//! skill-period boundary. The low-level skills are kept in the actor's order, so the index
//! selects the skill directly. The command reaches a skill through
//! [`Signals::high_level_command`]; each skill's observation plan takes the slice its manifest
//! declares (`[command] dims`: 0–1 for the dribbling skills, 2–4 for the locomotion skills).
//! Gains are the active skill's; the supervisor ramps them on a switch.
//!
//! **Known gap: inactive skills' histories.** The skills crate exposes no observation update
//! without inference (`Skill::step` always runs the models and the plan is not mutably
//! reachable), so inactive skills are not stepped; instead a skill is [`Skill::reset`] when it
//! becomes active (its history refilled by its manifest's reset rule, its gait clock restarted)
//! rather than starting from a stale history. A `Skill::observe(&Signals)` in the skills crate
//! would close this gap at the cost of one plan step per inactive skill and period.
//!
//! # Modes
//!
//! Passive for [`DaemonConfig::passive_s`], then the supervisor's stand-up, then Running once
//! the stand-up is complete, until [`DaemonConfig::duration_s`]. A fault sends the supervisor
//! to Damping, where the run stays. The skill task runs only in Running (the active skill is
//! reset on entry); the high level runs in StandUp and Running so a decision is ready when
//! Running starts; the estimator always runs.

use crate::pd::Gains;
use crate::schedule::{
    BASE_TICK_NS, Clock, JobOutcome, LetCell, MAX_TASKS, RtaTable, ScheduleError, Scheduler,
    TaskSpec, VirtualClock, dribble_tasks, response_time_analysis,
};
use crate::supervisor::{
    Cause, CycleInput, Mode, OperatorSource, SkillOutput as Target, Supervisor, SupervisorConfig,
};
use crate::telemetry::{
    LogHeader, OBSERVATION_SUMMARY_LEN, RecordTiming, TelemetryError, TelemetryRecord, create_log,
    spawn_writer,
};
use dribble_estimators::{
    BallEstimate, BallEstimator, BallEstimatorConfig, ConfigError, RobotMotion,
};
use dribble_hal::sim::cameras::ideal_detection;
use dribble_hal::sim::{SimConfig, SimRobot, rotate_inverse};
use dribble_hal::{Hal, HalError, JOINT_COUNT, LowState, RobotSpec};
use dribble_skills::{
    HighLevelDecision, MAX_SKILLS, Registry, RegistryError, Signals, Skill, SkillKind, SkillOutput,
    StepError,
};
use serde::Serialize;
use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Instant;

/// Telemetry `skill` byte when no low-level skill drives the robot (native stand-up, passive,
/// damping).
pub const NATIVE_SKILL: u8 = 255;

/// IO-period records buffered between two telemetry jobs: 50 per 100 ms period plus slack.
const RECORD_RING: usize = 64;

/// Un-timed calls before the timed ones when measuring execution times (caches, lazy init).
const WARM_UP_CALLS: usize = 20;

/// Skill switches kept in [`RunSummary::switch_log`] (the total is counted beyond it).
pub const SWITCH_LOG_LEN: usize = 64;

/// Everything a daemon run on the simulated robot is configured with.
#[derive(Clone, Debug)]
pub struct DaemonConfig {
    /// The simulated robot, terrain, ball and seed.
    pub sim: SimConfig,
    /// Directory of skill packages (the high-level actor and the low-level skills it names).
    pub skills_dir: PathBuf,
    /// Where the telemetry log is written (`None`: records are encoded and discarded, e.g. for
    /// evaluation trials, so the loop does the same work either way).
    pub telemetry_path: Option<PathBuf>,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Time in Passive before the stand-up is requested, s.
    pub passive_s: f64,
    /// Operator command: vx, vy (m/s), yaw rate (rad/s); the paper's terrain protocol holds
    /// (1.0, 0.0).
    pub user_command: [f32; 3],
    /// Start even when the response-time analysis says a deadline can be missed.
    pub force: bool,
    /// Timed calls per task when measuring execution times at start-up.
    pub measure_calls: usize,
    /// Factor applied to the measured execution times before the analysis (1.0: the measured
    /// maxima as they are). A few hundred calls at start-up do not see every cache miss or
    /// interrupt, so an operator may demand headroom, e.g. 2.0.
    pub wcet_margin: f64,
    /// Records the telemetry channel holds before it drops (counted).
    pub telemetry_capacity: usize,
    /// Supervisor thresholds and timings.
    pub supervisor: SupervisorConfig,
    /// Ball estimator configuration.
    pub ball_estimator: BallEstimatorConfig,
}

impl DaemonConfig {
    /// The demo configuration: 0.5 s passive, user command (1.0, 0.0), 300 timed calls per
    /// task, an 8192-record telemetry queue (16 s of IO periods: the writer may stall that long
    /// before anything is lost), default supervisor and estimator.
    pub fn new(
        sim: SimConfig,
        skills_dir: PathBuf,
        telemetry_path: Option<PathBuf>,
        duration_s: f64,
    ) -> Self {
        Self {
            sim,
            skills_dir,
            telemetry_path,
            duration_s,
            passive_s: 0.5,
            user_command: [1.0, 0.0, 0.0],
            force: false,
            measure_calls: 300,
            wcet_margin: 1.0,
            telemetry_capacity: 8192,
            supervisor: SupervisorConfig::default(),
            ball_estimator: BallEstimatorConfig::default(),
        }
    }
}

/// Why the daemon could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A configuration field is unusable.
    #[error("daemon config: {field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The skill packages did not load.
    #[error("{0}")]
    Skills(#[from] RegistryError),
    /// The packages lack what the daemon needs (a high-level actor, the skills it names).
    #[error("{dir}: {message}")]
    SkillSet {
        /// The packages directory.
        dir: PathBuf,
        /// What is missing.
        message: String,
    },
    /// The simulator failed.
    #[error(transparent)]
    Hal(#[from] HalError),
    /// The ball estimator configuration is invalid.
    #[error(transparent)]
    Estimator(#[from] ConfigError),
    /// The task set is malformed.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    /// A skill failed while its execution time was measured.
    #[error("measuring skill '{skill}': {source}")]
    Measure {
        /// The skill.
        skill: String,
        /// The step error.
        source: StepError,
    },
    /// A deadline cannot be met with the measured execution times (start with `force` to run
    /// anyway).
    #[error("task set not schedulable with the measured execution times:\n{table}")]
    Unschedulable {
        /// The response-time table.
        table: String,
    },
    /// The telemetry log could not be created or written.
    #[error(transparent)]
    Telemetry(#[from] TelemetryError),
    /// The telemetry writer failed.
    #[error("telemetry writer: {0}")]
    Writer(#[from] std::io::Error),
}

/// A task's execution time, for the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskTime {
    /// Task name.
    pub task: &'static str,
    /// Execution time, ns.
    pub ns: u64,
}

/// Deadline bookkeeping of one task over the run.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct TaskMisses {
    /// Task name.
    pub task: &'static str,
    /// Jobs released.
    pub releases: u64,
    /// Jobs that missed their deadline (skipped releases included).
    pub misses: u64,
}

/// One supervisor transition, for the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionEntry {
    /// When, s since start.
    pub time_s: f64,
    /// Mode left.
    pub from: String,
    /// Mode entered.
    pub to: String,
    /// Why.
    pub cause: String,
}

/// How often one low-level skill ran.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SkillUsage {
    /// Skill name.
    pub skill: String,
    /// Skill jobs it ran.
    pub invocations: u64,
}

/// One arbitration switch.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkillSwitch {
    /// When, s since start (a skill release).
    pub time_s: f64,
    /// Skill left.
    pub from: String,
    /// Skill entered.
    pub to: String,
}

/// What a daemon run did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    /// Robot name.
    pub robot: String,
    /// Terrain name.
    pub terrain: String,
    /// Seed.
    pub seed: u64,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// The response-time analysis with the start-up measurements, as printed.
    pub rta_table: String,
    /// Whether every task met its deadline in the analysis.
    pub schedulable: bool,
    /// Execution times measured at start-up (max over the timed calls, times the margin), ns.
    pub startup_wcet: Vec<TaskTime>,
    /// Supervisor transitions with causes, oldest first.
    pub transitions: Vec<TransitionEntry>,
    /// The mode at the end.
    pub final_mode: String,
    /// Skill jobs per low-level skill, in the high-level actor's order.
    pub skill_usage: Vec<SkillUsage>,
    /// Arbitration switches (the first [`SWITCH_LOG_LEN`] kept in `switch_log`).
    pub skill_switches: u64,
    /// The first arbitration switches.
    pub switch_log: Vec<SkillSwitch>,
    /// Skill or high-level steps that failed (non-finite output or inference error).
    pub step_errors: u64,
    /// Deadline misses per task, in virtual time.
    pub deadline_misses: Vec<TaskMisses>,
    /// Longest wall-clock execution per task during the run, ns.
    pub max_execution_wall: Vec<TaskTime>,
    /// Base height above the terrain at the end, m.
    pub final_base_height_m: f64,
    /// Lowest base height above the terrain while Running, m (`None` if never Running).
    pub min_base_height_running_m: Option<f64>,
    /// Planar distance between the base's start and end positions, m.
    pub distance_travelled_m: f64,
    /// Planar path length of the base, m.
    pub path_length_m: f64,
    /// Final base position (world), m.
    pub final_base_position_m: [f64; 3],
    /// Final ball position (world), m.
    pub final_ball_position_m: Option<[f64; 3]>,
    /// Ball detections handed to the estimator.
    pub ball_detections: u64,
    /// Fraction of estimator jobs whose estimate had `ball_seen`.
    pub ball_seen_fraction: f64,
    /// The telemetry log (empty when none was written).
    pub telemetry_path: String,
    /// Telemetry records written.
    pub telemetry_records_written: u64,
    /// Telemetry records dropped (queue full or record ring overflow).
    pub telemetry_records_dropped: u64,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
}

/// What the IO task publishes each period: the state it read, the mode after its supervisor
/// step, and the sim's ground truth of what a state estimator would provide.
#[derive(Clone, Copy, Debug)]
struct IoSnapshot {
    state: LowState,
    mode: Mode,
    /// Body linear velocity in the base frame, m/s (sim truth).
    body_velocity_base_m_s: [f64; 3],
    /// Body planar velocity in the heading frame (x forward, y left), m/s (sim truth).
    body_velocity_heading_m_s: [f64; 2],
    /// Base height above the terrain, m (sim truth).
    base_height_m: f64,
}

/// What the skill task publishes: the targets for the supervisor and what telemetry shows.
#[derive(Clone, Copy, Debug)]
struct SkillPublication {
    target: Target,
    skill: u8,
    observation: [f32; OBSERVATION_SUMMARY_LEN],
    observation_len: u8,
}

/// The last two raw actions sent, for the high level's `last_action` / `previous_action`.
#[derive(Clone, Copy, Debug)]
struct ActionPair {
    last: [f32; JOINT_COUNT],
    previous: [f32; JOINT_COUNT],
}

fn mode_name(mode: Mode) -> String {
    format!("{mode:?}")
}

fn cause_text(cause: &Cause) -> String {
    match cause {
        Cause::Operator(source) => format!("operator ({source:?})"),
        Cause::Fault(fault) => format!("fault: {fault}"),
    }
}

/// The sim's ground truth of body velocity (base frame, heading frame) and base height.
fn sim_truth(robot: &SimRobot) -> ([f64; 3], [f64; 2], f64) {
    let base = robot.base_state();
    let v = base.linear_velocity_m_s;
    let in_base = rotate_inverse(base.quaternion_wxyz, v);
    let [_, _, yaw] = dribble_hal::ImuSample {
        quaternion_wxyz: base.quaternion_wxyz,
        ..dribble_hal::ImuSample::LEVEL
    }
    .roll_pitch_yaw();
    let (s, c) = yaw.sin_cos();
    let heading = [c * v[0] + s * v[1], -s * v[0] + c * v[1]];
    (in_base, heading, robot.base_height_m())
}

/// Fill the signals every policy reads from the IO snapshot, the ball estimate and the user
/// command (one function for the skill and the high-level task).
fn fill_signals(
    signals: &mut Signals,
    io: &IoSnapshot,
    ball: &BallEstimate,
    user_command: [f32; 3],
) {
    signals.update_from_low_state(&io.state);
    signals.base_linear_velocity_m_s = io.body_velocity_base_m_s.map(|v| v as f32);
    signals.ball_position_m = ball.position_base_m.map(|v| v as f32);
    signals.ball_velocity_m_s = ball.velocity_base_m_s.map(|v| v as f32);
    signals.user_command = user_command;
}

/// The first [`OBSERVATION_SUMMARY_LEN`] floats of a skill's newest observation frame.
fn observation_summary(skill: &Skill) -> ([f32; OBSERVATION_SUMMARY_LEN], u8) {
    let frame = skill.plan().frame();
    let n = frame.len().min(OBSERVATION_SUMMARY_LEN);
    let mut out = [0.0; OBSERVATION_SUMMARY_LEN];
    out[..n].copy_from_slice(&frame[..n]);
    (out, n as u8)
}

/// What the skill task does with the high level's choice at a skill release.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Arbitration {
    /// First skill job in Running: start this skill from its reset state.
    Enter(usize),
    /// Keep the active skill.
    Keep(usize),
    /// Switch (at this skill-period boundary) and start the new skill from its reset state.
    Switch { from: usize, to: usize },
}

impl Arbitration {
    fn active(self) -> usize {
        match self {
            Arbitration::Enter(i) | Arbitration::Keep(i) => i,
            Arbitration::Switch { to, .. } => to,
        }
    }
}

/// Arbitration at a skill release: follow the visible high-level choice when it names one of
/// the `skill_count` skills, otherwise keep `active` (no decision yet, or an index out of
/// range).
fn arbitrate(
    active: usize,
    chosen: Option<usize>,
    skill_count: usize,
    was_running: bool,
) -> Arbitration {
    let chosen = chosen.filter(|&i| i < skill_count).unwrap_or(active);
    if !was_running {
        Arbitration::Enter(chosen)
    } else if chosen != active {
        Arbitration::Switch {
            from: active,
            to: chosen,
        }
    } else {
        Arbitration::Keep(active)
    }
}

/// The skill set the daemon runs: the high-level actor and its low-level skills in its order.
struct SkillSet {
    high_level: Skill,
    low: Vec<Skill>,
}

fn load_skills(config: &DaemonConfig) -> Result<SkillSet, DaemonError> {
    let registry = Registry::load(&config.skills_dir, config.sim.robot)?;
    let mut skills = registry.into_skills();
    let set_error = |message: String| DaemonError::SkillSet {
        dir: config.skills_dir.clone(),
        message,
    };
    let hl_at = skills
        .iter()
        .position(|s| s.kind() == SkillKind::HighLevel)
        .ok_or_else(|| set_error("no high_level package".into()))?;
    let high_level = skills.remove(hl_at);
    let names: Vec<String> = (0..MAX_SKILLS)
        .map_while(|i| high_level.skill_name(i).map(str::to_string))
        .collect();
    if names.is_empty() {
        return Err(set_error("the high-level actor names no skills".into()));
    }
    let mut low = Vec::with_capacity(names.len());
    for name in &names {
        let at = skills
            .iter()
            .position(|s| s.name() == name)
            .ok_or_else(|| set_error(format!("high_level.skills names '{name}', not loaded")))?;
        low.push(skills.remove(at));
    }
    Ok(SkillSet { high_level, low })
}

/// Max over timed calls of `job`, after [`WARM_UP_CALLS`] un-timed ones.
fn max_ns<E>(calls: usize, mut job: impl FnMut() -> Result<(), E>) -> Result<u64, E> {
    for _ in 0..WARM_UP_CALLS {
        job()?;
    }
    let mut max = 0u64;
    for _ in 0..calls {
        let started = Instant::now();
        job()?;
        max = max.max(started.elapsed().as_nanos() as u64);
    }
    Ok(max)
}

/// Measure each task's execution time (max) on scratch copies of the robot, the supervisor,
/// the estimator and the telemetry channel, and on the real models: `[io, estimator, skill,
/// high_level, telemetry]`, the order of [`dribble_tasks`]. Skills are reset afterwards, the
/// high level reseeded, so the run that follows is unaffected.
fn measure_wcets(config: &DaemonConfig, skills: &mut SkillSet) -> Result<[u64; 5], DaemonError> {
    let calls = config.measure_calls.max(1);
    let mut scratch = SimRobot::new(config.sim.clone())?;
    let spec: RobotSpec = scratch.spec().clone();
    let state = scratch.read_state()?;
    let mut sup = Supervisor::new(&spec, config.supervisor);
    let target = Target {
        position_rad: spec.default_position_rad,
        gains: Gains::STAND_UP,
    };
    fn step_input<'a>(now_ns: u64, state: &'a LowState, skill: &'a Target) -> CycleInput<'a> {
        CycleInput {
            now_ns,
            state: Some(state),
            skill,
            consecutive_misses: 0,
        }
    }
    sup.step(&step_input(state.stamp_ns, &state, &target));
    // Stand-up runs the full fault check and the bounded PD command, as Running does.
    let _ = sup.request(state.stamp_ns, Mode::StandUp, OperatorSource::Runtime);
    let io_ns = max_ns(calls, || -> Result<(), DaemonError> {
        let s = scratch.read_state()?;
        let command = sup.step(&step_input(s.stamp_ns, &s, &target));
        scratch.write_command(&command)?;
        let mut record = TelemetryRecord::empty(0);
        record.state = s;
        record.command = command;
        std::hint::black_box(record);
        Ok(())
    })?;

    let mut estimator = BallEstimator::new(config.ball_estimator)?;
    let radius = config.ball_estimator.ball_radius_m;
    let ball_base_m = [
        1.0,
        0.2,
        radius - config.ball_estimator.nominal_base_height_m,
    ];
    let mut now_ns = 1_000_000_000u64;
    let estimator_ns = max_ns(calls, || -> Result<(), DaemonError> {
        now_ns += 20_000_000;
        for camera in &config.ball_estimator.cameras {
            if let Some(d) = ideal_detection(camera, now_ns - 40_000_000, ball_base_m, radius) {
                estimator.push_detection(&d);
            }
        }
        let motion = RobotMotion::from_imu(state.imu, [0.0; 2], None);
        std::hint::black_box(estimator.step(now_ns, &motion));
        Ok(())
    })?;

    let mut signals = Signals::ZERO;
    signals.update_from_low_state(&state);
    let mut skill_ns = 0u64;
    let measure = |skill: &mut Skill| -> Result<u64, DaemonError> {
        let mut run = |n| skill.measure(&signals, n).map(|(step, _)| step.max_ns);
        let result = run(WARM_UP_CALLS).and_then(|_| run(calls));
        result.map_err(|source| DaemonError::Measure {
            skill: skill.name().to_string(),
            source,
        })
    };
    for skill in &mut skills.low {
        skill_ns = skill_ns.max(measure(skill)?);
    }
    let high_level_ns = measure(&mut skills.high_level)?;
    let seed = skills
        .high_level
        .manifest()
        .high_level
        .as_ref()
        .map_or(0, |h| h.seed);
    skills.high_level.reseed(seed);

    let (mut tx, writer) = spawn_writer(
        std::io::sink(),
        LogHeader {
            tick_ns: BASE_TICK_NS,
        },
        128,
    )?;
    let per_job = (crate::schedule::HIGH_LEVEL_PERIOD_NS / BASE_TICK_NS) as usize;
    let telemetry_ns = max_ns(calls, || -> Result<(), DaemonError> {
        for k in 0..per_job {
            tx.record(TelemetryRecord::empty(k as u64));
        }
        Ok(())
    })?;
    writer.finish(tx)?;
    Ok([io_ns, estimator_ns, skill_ns, high_level_ns, telemetry_ns])
}

/// What an observer of a sim run sees after every IO period (the evaluation bench's view of a
/// trial): the time, the supervisor's mode, the active low-level skill and the simulator itself
/// (ground truth, read-only).
pub struct PeriodView<'a> {
    /// Virtual time, ns since start.
    pub now_ns: u64,
    /// The supervisor's mode after this period.
    pub mode: Mode,
    /// The low-level skill driving the robot (index in the high-level actor's order), `None`
    /// while a native skill does (passive, stand-up, damping).
    pub active_skill: Option<usize>,
    /// The ball estimate visible to the skills at this time.
    pub ball_estimate: &'a BallEstimate,
    /// The simulated robot and world.
    pub robot: &'a SimRobot,
}

/// Run the daemon on the simulated robot in virtual time (see the module docs) and summarise.
pub fn run_sim(config: DaemonConfig) -> Result<RunSummary, DaemonError> {
    run_sim_observed(config, &mut |_| std::ops::ControlFlow::Continue(()))
}

/// [`run_sim`], calling `observer` after every IO period; the run ends early (summarised as
/// far as it went) when the observer returns `Break`.
pub fn run_sim_observed(
    config: DaemonConfig,
    observer: &mut dyn FnMut(&PeriodView<'_>) -> std::ops::ControlFlow<()>,
) -> Result<RunSummary, DaemonError> {
    if !(config.duration_s.is_finite() && config.duration_s > 0.0) {
        return Err(DaemonError::Config {
            field: "duration_s",
            message: format!("must be finite and > 0, got {}", config.duration_s),
        });
    }
    if !(config.passive_s.is_finite() && config.passive_s >= 0.0) {
        return Err(DaemonError::Config {
            field: "passive_s",
            message: format!("must be finite and ≥ 0, got {}", config.passive_s),
        });
    }
    if !(config.wcet_margin.is_finite() && config.wcet_margin >= 1.0) {
        return Err(DaemonError::Config {
            field: "wcet_margin",
            message: format!("must be finite and ≥ 1, got {}", config.wcet_margin),
        });
    }
    let mut skills = load_skills(&config)?;
    let wcet = measure_wcets(&config, &mut skills)?
        .map(|ns| (ns as f64 * config.wcet_margin).ceil() as u64);
    let tasks = dribble_tasks(wcet[0], wcet[1], wcet[2], wcet[3], wcet[4]);
    let table: RtaTable = response_time_analysis(&tasks);
    let schedulable = table.all_schedulable();
    if !schedulable && !config.force {
        return Err(DaemonError::Unschedulable {
            table: table.to_string(),
        });
    }
    let startup_wcet = tasks
        .iter()
        .map(|t| TaskTime {
            task: t.name,
            ns: t.wcet_ns,
        })
        .collect();

    let robot = Rc::new(RefCell::new(SimRobot::new(config.sim.clone())?));
    let spec: RobotSpec = robot.borrow().spec().clone();
    let terrain = robot.borrow().terrain().kind.name().to_string();
    let clock_robot = Rc::clone(&robot);
    let mut clock = VirtualClock::new(0, move |_, to_ns| clock_robot.borrow_mut().step_to(to_ns));
    let mut sched = Scheduler::new(&tasks, BASE_TICK_NS)?;
    let index = |name| sched.task_index(name).unwrap_or(0);
    let (io_task, est_task, skill_task, hl_task, tel_task) = (
        index("io"),
        index("estimator"),
        index("skill"),
        index("high_level"),
        index("telemetry"),
    );
    let mut sup = Supervisor::new(&spec, config.supervisor);
    let mut estimator = BallEstimator::new(config.ball_estimator)?;
    let header = LogHeader {
        tick_ns: BASE_TICK_NS,
    };
    let (mut tx, writer) = match &config.telemetry_path {
        Some(path) => create_log(path, header, config.telemetry_capacity)?,
        None => spawn_writer(std::io::sink(), header, config.telemetry_capacity)?,
    };

    let skill_count = skills.low.len();
    let initial_gains = skills.low[0]
        .manifest()
        .action
        .as_ref()
        .map_or(Gains::ZERO, |a| Gains {
            kp_nm_rad: a.kp,
            kd_nm_s_rad: a.kd,
        });
    let mut io_cell: LetCell<Option<IoSnapshot>> = LetCell::new(None);
    let mut ball_cell = LetCell::new(BallEstimate {
        stamp_ns: 0,
        position_base_m: [0.0; 3],
        velocity_base_m_s: [0.0; 3],
        position_covariance_base_m2: [[0.0; 3]; 3],
        ball_seen: false,
    });
    let mut skill_cell = LetCell::new(SkillPublication {
        target: Target {
            position_rad: spec.default_position_rad,
            gains: initial_gains,
        },
        skill: NATIVE_SKILL,
        observation: [0.0; OBSERVATION_SUMMARY_LEN],
        observation_len: 0,
    });
    let mut action_cell = LetCell::new(ActionPair {
        last: [0.0; JOINT_COUNT],
        previous: [0.0; JOINT_COUNT],
    });
    let mut hl_cell: LetCell<Option<HighLevelDecision>> = LetCell::new(None);

    let mut skill_signals = Signals::ZERO;
    let mut hl_signals = Signals::ZERO;
    let mut active = 0usize;
    let mut skill_was_running = false;
    let mut usage = [0u64; MAX_SKILLS];
    let mut switches = 0u64;
    let mut switch_log: heapless::Vec<(u64, usize, usize), SWITCH_LOG_LEN> = heapless::Vec::new();
    let mut step_errors = 0u64;
    let mut ring: heapless::Deque<TelemetryRecord, RECORD_RING> = heapless::Deque::new();
    let mut ring_overflow = 0u64;
    let mut wall_max = [0u64; MAX_TASKS];
    let mut detections = 0u64;
    let (mut estimates, mut seen) = (0u64, 0u64);
    let mut stand_up_requested = false;

    let start_position = robot.borrow().base_state().position_m;
    let mut last_xy = [start_position[0], start_position[1]];
    let mut path_length_m = 0.0;
    let mut min_running_height: Option<f64> = None;

    let passive_ns = (config.passive_s * 1e9).round() as u64;
    let ticks = ((config.duration_s * 1e9).round() as u64).div_ceil(BASE_TICK_NS);
    let started = Instant::now();
    let mut ticks_run = 0u64;
    for _ in 0..ticks {
        ticks_run += 1;
        let tick = sched.next_tick(&mut clock);
        let now_ns = tick.tick_ns;
        if !stand_up_requested && now_ns >= passive_ns && sup.mode() == Mode::Passive {
            // Refused only before the first state; asked again next tick then.
            stand_up_requested = sup
                .request(now_ns, Mode::StandUp, OperatorSource::Runtime)
                .is_ok();
        }
        if sup.mode() == Mode::StandUp && sup.stand_up_complete(now_ns) {
            let _ = sup.request(now_ns, Mode::Running, OperatorSource::Runtime);
        }
        for r in &tick.releases {
            let wall = Instant::now();
            let virtual_start_ns = clock.now_ns();
            if r.task == io_task {
                let (state, truth) = {
                    let mut hal = robot.borrow_mut();
                    (hal.read_state().ok(), sim_truth(&hal))
                };
                let visible = skill_cell.read(r.release_ns);
                let consecutive_misses = [io_task, est_task, skill_task]
                    .iter()
                    .map(|&t| sched.stats(t).consecutive_misses)
                    .max()
                    .unwrap_or(0);
                let command = sup.step(&CycleInput {
                    now_ns: r.release_ns,
                    state: state.as_ref(),
                    skill: &visible.target,
                    consecutive_misses,
                });
                // The sim's write cannot fail; on hardware a failed write is a stale command,
                // which the robot's own watchdog and the next period handle.
                let _ = robot.borrow_mut().write_command(&command);
                let mode = sup.mode();
                if sched.complete(r, virtual_start_ns, clock.now_ns()) == JobOutcome::Published
                    && let Some(state) = state
                {
                    io_cell.publish(
                        r,
                        Some(IoSnapshot {
                            state,
                            mode,
                            body_velocity_base_m_s: truth.0,
                            body_velocity_heading_m_s: truth.1,
                            base_height_m: truth.2,
                        }),
                    );
                }
                let running = mode == Mode::Running;
                let misses: u64 = (0..sched.tasks().len())
                    .map(|t| sched.stats(t).misses)
                    .sum();
                let record = TelemetryRecord {
                    tick: tick.index,
                    stamp_ns: tick.tick_ns,
                    mode: mode as u8,
                    fault: sup.last_fault().map_or(0, |f| f.code()),
                    skill: if running { visible.skill } else { NATIVE_SKILL },
                    observation_len: if running { visible.observation_len } else { 0 },
                    drops_before: 0,
                    state: state.unwrap_or(LowState::zeroed(0)),
                    observation: if running {
                        visible.observation
                    } else {
                        [0.0; OBSERVATION_SUMMARY_LEN]
                    },
                    command,
                    timing: RecordTiming {
                        wake_lateness_ns: tick.woke_ns - tick.tick_ns,
                        io_execution_ns: clock.now_ns() - virtual_start_ns,
                        deadline_misses: misses as u32,
                        skipped_ticks: sched.skipped_ticks() as u32,
                    },
                };
                if ring.is_full() {
                    ring.pop_front();
                    ring_overflow += 1;
                }
                let _ = ring.push_back(record);
            } else if r.task == est_task {
                let snapshot = io_cell.read(r.release_ns);
                {
                    let mut hal = robot.borrow_mut();
                    while let Some(d) = hal.poll_detection() {
                        estimator.push_detection(&d);
                        detections += 1;
                    }
                }
                let estimate = snapshot.map(|io| {
                    let motion = RobotMotion::from_imu(
                        io.state.imu,
                        io.body_velocity_heading_m_s,
                        Some(io.base_height_m),
                    );
                    estimator.step(r.release_ns, &motion)
                });
                if sched.complete(r, virtual_start_ns, clock.now_ns()) == JobOutcome::Published
                    && let Some(estimate) = estimate
                {
                    estimates += 1;
                    seen += u64::from(estimate.ball_seen);
                    ball_cell.publish(r, estimate);
                }
            } else if r.task == skill_task {
                let snapshot = io_cell.read(r.release_ns);
                let ball = ball_cell.read(r.release_ns);
                let decision = hl_cell.read(r.release_ns);
                let publication = match snapshot {
                    Some(io) if io.mode == Mode::Running => {
                        let choice = arbitrate(
                            active,
                            decision.map(|d| d.skill_index),
                            skill_count,
                            skill_was_running,
                        );
                        match choice {
                            Arbitration::Enter(i) => {
                                skill_signals.last_action = [0.0; JOINT_COUNT];
                                skill_signals.previous_action = [0.0; JOINT_COUNT];
                                skills.low[i].reset();
                            }
                            Arbitration::Switch { from, to } => {
                                if switch_log.len() < SWITCH_LOG_LEN {
                                    let _ = switch_log.push((r.release_ns, from, to));
                                }
                                switches += 1;
                                skills.low[to].reset();
                            }
                            Arbitration::Keep(_) => {}
                        }
                        active = choice.active();
                        skill_was_running = true;
                        fill_signals(&mut skill_signals, &io, &ball, config.user_command);
                        skill_signals.high_level_command =
                            decision.map_or([0.0; dribble_skills::COMMAND_DIMS], |d| d.command);
                        let skill = &mut skills.low[active];
                        let action = match skill.step(&skill_signals) {
                            Ok(SkillOutput::Action(a)) => Some(*a),
                            Ok(_) | Err(_) => None,
                        };
                        usage[active] += 1;
                        let (observation, observation_len) = observation_summary(skill);
                        let target = match action {
                            Some(a) => {
                                skill_signals.push_action(&a.raw_sdk);
                                Target {
                                    position_rad: a.position_rad,
                                    gains: Gains {
                                        kp_nm_rad: a.kp_nm_rad[0],
                                        kd_nm_s_rad: a.kd_nm_s_rad[0],
                                    },
                                }
                            }
                            None => {
                                // A failed step publishes non-finite targets: the supervisor
                                // holds the last finite ones and goes to Damping (DESIGN §6).
                                step_errors += 1;
                                Target {
                                    position_rad: [f64::NAN; JOINT_COUNT],
                                    gains: skill_cell.read(r.release_ns).target.gains,
                                }
                            }
                        };
                        Some(SkillPublication {
                            target,
                            skill: active as u8,
                            observation,
                            observation_len,
                        })
                    }
                    _ => {
                        skill_was_running = false;
                        None
                    }
                };
                if sched.complete(r, virtual_start_ns, clock.now_ns()) == JobOutcome::Published
                    && let Some(p) = publication
                {
                    skill_cell.publish(r, p);
                    action_cell.publish(
                        r,
                        ActionPair {
                            last: skill_signals.last_action,
                            previous: skill_signals.previous_action,
                        },
                    );
                }
            } else if r.task == hl_task {
                let snapshot = io_cell.read(r.release_ns);
                let ball = ball_cell.read(r.release_ns);
                let actions = action_cell.read(r.release_ns);
                let decision = match snapshot {
                    Some(io) if matches!(io.mode, Mode::StandUp | Mode::Running) => {
                        fill_signals(&mut hl_signals, &io, &ball, config.user_command);
                        hl_signals.last_action = actions.last;
                        hl_signals.previous_action = actions.previous;
                        match skills.high_level.step(&hl_signals) {
                            Ok(SkillOutput::HighLevel(d)) => Some(*d),
                            Ok(_) | Err(_) => {
                                // Hold the last decision.
                                step_errors += 1;
                                None
                            }
                        }
                    }
                    _ => None,
                };
                if sched.complete(r, virtual_start_ns, clock.now_ns()) == JobOutcome::Published
                    && let Some(d) = decision
                {
                    hl_cell.publish(r, Some(d));
                }
            } else if r.task == tel_task {
                // Records of IO jobs whose output is visible at this release (LET).
                while ring.front().is_some_and(|rec| rec.stamp_ns < r.release_ns) {
                    if let Some(rec) = ring.pop_front() {
                        tx.record(rec);
                    }
                }
                sched.complete(r, virtual_start_ns, clock.now_ns());
            }
            let elapsed = wall.elapsed().as_nanos() as u64;
            wall_max[r.task] = wall_max[r.task].max(elapsed);
        }
        let hal = robot.borrow();
        let p = hal.base_state().position_m;
        path_length_m += ((p[0] - last_xy[0]).powi(2) + (p[1] - last_xy[1]).powi(2)).sqrt();
        last_xy = [p[0], p[1]];
        let mode = sup.mode();
        if mode == Mode::Running {
            let h = hal.base_height_m();
            min_running_height = Some(min_running_height.map_or(h, |m: f64| m.min(h)));
        }
        let view = PeriodView {
            now_ns,
            mode,
            active_skill: (mode == Mode::Running && skill_was_running).then_some(active),
            ball_estimate: &ball_cell.read(now_ns),
            robot: &hal,
        };
        if observer(&view).is_break() {
            break;
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    while let Some(rec) = ring.pop_front() {
        tx.record(rec);
    }
    let dropped = tx.dropped() + ring_overflow;
    let written = writer.finish(tx)?;

    let hal = robot.borrow();
    let end = hal.base_state().position_m;
    let name = |i: usize| skills.low[i].name().to_string();
    let simulated_s = (ticks_run * BASE_TICK_NS) as f64 / 1e9;
    Ok(RunSummary {
        robot: spec.kind.name().to_string(),
        terrain,
        seed: config.sim.seed,
        simulated_s,
        rta_table: table.to_string(),
        schedulable,
        startup_wcet,
        transitions: sup
            .transitions()
            .iter()
            .map(|t| TransitionEntry {
                time_s: t.stamp_ns as f64 / 1e9,
                from: mode_name(t.from),
                to: mode_name(t.to),
                cause: cause_text(&t.cause),
            })
            .collect(),
        final_mode: mode_name(sup.mode()),
        skill_usage: (0..skill_count)
            .map(|i| SkillUsage {
                skill: name(i),
                invocations: usage[i],
            })
            .collect(),
        skill_switches: switches,
        switch_log: switch_log
            .iter()
            .map(|&(t, from, to)| SkillSwitch {
                time_s: t as f64 / 1e9,
                from: name(from),
                to: name(to),
            })
            .collect(),
        step_errors,
        deadline_misses: sched
            .tasks()
            .iter()
            .enumerate()
            .map(|(i, t)| TaskMisses {
                task: t.name,
                releases: sched.stats(i).releases,
                misses: sched.stats(i).misses,
            })
            .collect(),
        max_execution_wall: sched
            .tasks()
            .iter()
            .enumerate()
            .map(|(i, t): (usize, &TaskSpec)| TaskTime {
                task: t.name,
                ns: wall_max[i],
            })
            .collect(),
        final_base_height_m: hal.base_height_m(),
        min_base_height_running_m: min_running_height,
        distance_travelled_m: ((end[0] - start_position[0]).powi(2)
            + (end[1] - start_position[1]).powi(2))
        .sqrt(),
        path_length_m,
        final_base_position_m: end,
        final_ball_position_m: hal.ball_state().map(|b| b.position_m),
        ball_detections: detections,
        ball_seen_fraction: if estimates == 0 {
            0.0
        } else {
            seen as f64 / estimates as f64
        },
        telemetry_path: config
            .telemetry_path
            .as_ref()
            .map_or(String::new(), |p| p.display().to_string()),
        telemetry_records_written: written,
        telemetry_records_dropped: dropped,
        wall_s,
        real_time_factor: simulated_s / wall_s.max(1e-9),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arbitration_follows_the_high_level_and_ignores_bad_indices() {
        assert_eq!(arbitrate(0, None, 4, false), Arbitration::Enter(0));
        assert_eq!(arbitrate(0, Some(3), 4, false), Arbitration::Enter(3));
        assert_eq!(arbitrate(3, Some(3), 4, true), Arbitration::Keep(3));
        assert_eq!(
            arbitrate(3, Some(1), 4, true),
            Arbitration::Switch { from: 3, to: 1 }
        );
        assert_eq!(arbitrate(1, Some(4), 4, true), Arbitration::Keep(1));
        assert_eq!(arbitrate(1, None, 4, true), Arbitration::Keep(1));
        assert_eq!(arbitrate(2, Some(7), 4, false), Arbitration::Enter(2));
        assert_eq!(Arbitration::Switch { from: 3, to: 1 }.active(), 1);
    }
}
