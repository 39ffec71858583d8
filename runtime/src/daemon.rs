//! The `dribble-rt run` daemon loop (ARCHITECTURE.md §4, §5, §8), on any backend.
//!
//! [`run`] loads the skill packages, measures every task's execution time on the real models,
//! runs the response-time analysis (refusing to start when a deadline cannot be met, unless
//! [`DaemonConfig::force`]), builds the backend the configuration names ([`crate::plant`]: the
//! simulator, the LCM bridge, the CAN buses, each with its clock) and runs the five tasks of
//! [`dribble_tasks`] on one [`Scheduler`]:
//!
//! | task | period | job |
//! |---|---|---|
//! | `io` | 2 ms | read the state, operator requests, supervisor step (modes, faults, PD bounds), write the command; publish the state snapshot; queue one telemetry record |
//! | `estimator` | 20 ms | take the ball detections that arrived, step the ball Kalman filter; publish the ball estimate |
//! | `skill` | 20 ms | arbitration, then the active low-level skill (observation → ONNX → decode); publish joint targets and gains |
//! | `high_level` | 100 ms | the high-level actor (with its context estimator): skill index and 5-d command |
//! | `telemetry` | 100 ms | hand the queued IO-period records to the writer thread |
//!
//! # Data between tasks
//!
//! Every hand-over is a [`LetCell`](crate::schedule::LetCell): a job reads its inputs at its
//! release and its output is visible at release + deadline (= period). So the skill at release `t` commands with the
//! state the IO task read at `t − 2 ms`, the ball estimate of the estimator job released at
//! `t − 20 ms`, and the high-level decision released at or before `t − 100 ms`; its own
//! targets reach the motors from `t + 20 ms`. With the virtual clock no time passes while a
//! job runs, so no job misses and a seeded run is byte-reproducible (the telemetry log
//! records virtual timing only; wall-clock execution times go into the [`RunSummary`]). On
//! the wall clock a job that finishes after its deadline publishes nothing (the previous
//! output stays visible), the miss is counted, and whole periods the loop slept through are
//! skipped and counted as misses; the supervisor damps after
//! [`SupervisorConfig::miss_limit`](crate::supervisor::SupervisorConfig::miss_limit)
//! consecutive misses of the IO, estimator or skill task.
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
//! Every skill period the inactive skills [`Skill::observe`] the same signals (their histories
//! and gait clocks advance, no inference), so a switch is bumpless: the new skill starts from a
//! current history. Skills are [`Skill::reset`] only when Running is entered.
//!
//! # Hot swap
//!
//! A [`SwapPort`] runs the skills crate's stager (load, validate against the running version
//! and the robot, warm up) and the skills-directory watcher off the real-time thread. Staged
//! versions are taken at a skill-period boundary, before arbitration, and put in their slot
//! (the low-level skills in the actor's order, then the actor itself): the new version adopts
//! the running version's history when the layout is the same and otherwise keeps its
//! manifest's reset state; the replaced version is dropped on the stager's reaper thread.
//! Telemetry records carry the count of activated swaps and the last slot swapped; the
//! summary carries the whole swap history.
//!
//! # Modes
//!
//! Passive for [`DaemonConfig::passive_s`] (or until an operator asks), then the supervisor's
//! stand-up, then Running once the stand-up is complete. A fault sends the supervisor to
//! Damping, where the run stays until an operator asks for Passive. A stop request (SIGINT,
//! SIGTERM) damps, keeps the loop running for [`DaemonConfig::stop_damping_s`] so the robot
//! sinks under damping and the logs catch up, and ends the run. The skill task runs only in
//! Running (the active skill is reset on entry); the high level runs in StandUp and Running so
//! a decision is ready when Running starts; the estimator always runs.

pub use crate::config::DaemonConfig;
pub use crate::plant::GroundTruth;

mod tasks;

use crate::control::{
    ControlHandlers, ControlPort, ControlServer, NATIVE_SKILL_INDEX as NATIVE_SKILL,
    OperatorRequest, StatusSnapshot,
};
use crate::fixed_skill::FixedDecisions;
use crate::pd::Gains;
use crate::plant::{BackendError, LoopView, Plant, build_backend};
use crate::schedule::{
    BASE_TICK_NS, JitterHistogram, JitterSummary, MAX_TASKS, Release, RtaTable, ScheduleError,
    Scheduler, TaskSpec, dribble_tasks, response_time_analysis,
};
use crate::supervisor::{
    Cause, CycleInput, MissStreak, Mode, OperatorSource, SkillOutput as Target, Supervisor,
};
use crate::telemetry::{
    EstimateRecord, LogHeader, OBSERVATION_SUMMARY_LEN, TelemetryError, TelemetryRecord,
    TelemetrySender, create_log, spawn_writer,
};
use dribble_estimators::{BallEstimate, BallEstimator, ConfigError, RobotMotion};
use dribble_hal::camera::ideal_detection;
use dribble_hal::clock::Clock;
use dribble_hal::{HalError, JOINT_COUNT, LowState, RobotSpec};
use dribble_skills::staging::{
    DirectoryWatcher, SlotContract, StagedSkill, Stager, StagerConfig, StagingError, SwapHandle,
    SwapHistory, SwapRecord, SwapRequest, SwapRequester, SwapState, WATCH_PERIOD,
};
use dribble_skills::{
    HighLevelDecision, MAX_SKILLS, Registry, RegistryError, Signals, Skill, SkillKind, StepError,
};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use std::time::Instant;
use tasks::{
    Counters, EstimatorTask, HighLevelTask, IoTask, JobContext, OperatorInputs, Period, Ports,
    SkillTask, Task, TelemetryTask,
};

/// IO-period records buffered between two telemetry jobs: 50 per 100 ms period plus slack.
const RECORD_RING: usize = 64;

/// The IO job's records waiting for the telemetry job.
type RecordRing = heapless::Deque<TelemetryRecord, RECORD_RING>;

/// Un-timed calls before the timed ones when measuring execution times (caches, lazy init).
const WARM_UP_CALLS: usize = 20;

/// Skill switches kept in [`RunSummary::switch_log`] (the total is counted beyond it).
pub const SWITCH_LOG_LEN: usize = 64;

/// Why the daemon could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A configuration field is unusable.
    #[error("daemon config: {field}: {message}")]
    Config {
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A stop was requested (SIGINT / SIGTERM) before the loop started: no command was sent.
    #[error("stopped during start-up, before any command was sent")]
    StoppedDuringStartUp,
    /// Another daemon holds a file this run would write (its telemetry log or control socket).
    #[error(transparent)]
    Instance(#[from] crate::instance::InstanceError),
    /// The loop panicked (a bug); the robot was damped, then left passive.
    #[error("the control loop panicked ({0}); the robot was damped, then left passive")]
    Panicked(String),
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
    /// The backend could not be built.
    #[error(transparent)]
    Backend(#[from] BackendError),
    /// The ball estimator configuration is invalid.
    #[error(transparent)]
    Estimator(#[from] ConfigError),
    /// The task set is malformed.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    /// A skill failed on the start-up input (the standing robot's state), so it would fail on
    /// the robot too: refused before any command is sent.
    #[error(
        "skill '{skill}' fails on the start-up input (the robot's first state): {source}; \
         nothing was sent to the robot"
    )]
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
    /// The control socket could not be opened.
    #[error("control socket: {0}")]
    Control(String),
    /// The skill stager or the directory watcher could not start.
    #[error("skill staging: {0}")]
    Staging(#[from] StagingError),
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
    /// Releases lost in periods the loop slept through (overruns).
    pub skipped_releases: u64,
}

/// Start lateness of one task's jobs (job start − release): the period jitter a task sees.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskJitter {
    /// Task name.
    pub task: &'static str,
    /// p50 / p99 / max, ns.
    pub jitter: JitterSummary,
}

/// One supervisor transition, for the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionEntry {
    /// When, s since start.
    pub time_s: f64,
    /// Mode left.
    pub from: Mode,
    /// Mode entered.
    pub to: Mode,
    /// Why.
    pub cause: Cause,
}

/// How often one low-level skill ran.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SkillUsage {
    /// Skill name.
    pub skill: String,
    /// Skill jobs it ran.
    pub invocations: u64,
    /// Its LET output offset: targets visible this long after the skill release, ns.
    pub output_offset_ns: u64,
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
    /// The backend (`sim`, `lcm`, `can`).
    pub hal: String,
    /// Terrain of the simulator behind the backend (`None` on a real robot).
    pub terrain: Option<String>,
    /// Seed of the simulator behind the backend (`None` on a real robot).
    pub seed: Option<u64>,
    /// Whether the loop ran on the virtual clock (otherwise the wall clock).
    pub virtual_time: bool,
    /// Time run on the daemon's clock, s.
    pub simulated_s: f64,
    /// The response-time analysis with the start-up measurements, as printed.
    pub rta_table: String,
    /// Whether every task met its deadline in the analysis.
    pub schedulable: bool,
    /// Execution times measured at start-up (max over the timed calls, times the margin), ns.
    pub startup_wcet: Vec<TaskTime>,
    /// Supervisor transitions with causes, oldest first (time since the loop started).
    pub transitions: Vec<TransitionEntry>,
    /// The mode when the run was ended (the duration ran out, a stop was requested, or the
    /// observer ended it): what the robot was doing.
    pub mode_at_stop: Mode,
    /// The mode at the end: Passive after the stop sequence.
    pub final_mode: Mode,
    /// Skill jobs per low-level skill, in the high-level actor's order.
    pub skill_usage: Vec<SkillUsage>,
    /// Arbitration switches (the first [`SWITCH_LOG_LEN`] kept in `switch_log`).
    pub skill_switches: u64,
    /// The first arbitration switches.
    pub switch_log: Vec<SkillSwitch>,
    /// Skill or high-level steps that failed (non-finite output or inference error).
    pub step_errors: u64,
    /// Operator mode requests the supervisor refused.
    pub operator_refusals: u64,
    /// Deadline misses per task, on the daemon's clock.
    pub deadline_misses: Vec<TaskMisses>,
    /// Ticks the loop slept through (overruns), all skipped.
    pub skipped_ticks: u64,
    /// Wake-up lateness of the loop (0 on the virtual clock).
    pub loop_jitter: JitterSummary,
    /// Start lateness per task.
    pub start_lateness: Vec<TaskJitter>,
    /// Longest wall-clock execution per task during the run, each task's first (cold) job
    /// left out, ns.
    pub max_execution_wall: Vec<TaskTime>,
    /// Real-time hygiene steps that could not be applied on the wall clock, with why (empty
    /// when all were, and in virtual time).
    pub hygiene_warnings: Vec<String>,
    /// Where the simulated robot ended up (sim-backed backends only).
    pub ground_truth: Option<GroundTruth>,
    /// Skill swaps activated.
    pub swaps_activated: u64,
    /// Every swap requested (the last 64): hashes, request / staging / activation times,
    /// rejection reasons.
    pub swaps: Vec<SwapRecord>,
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
    /// The backend's datagram counters at the end (LCM; `None` without a network link).
    pub link: Option<crate::control::LinkCounts>,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Daemon-clock seconds per wall second.
    pub real_time_factor: f64,
}

/// What the IO task publishes each period: the state it read, the mode after its supervisor
/// step, and the body motion beyond the HAL (see [`crate::plant`]).
#[derive(Clone, Copy, Debug)]
struct IoSnapshot {
    state: LowState,
    mode: Mode,
    motion: crate::plant::BodyMotion,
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

/// Fill the signals every policy reads from the IO snapshot, the ball estimate and the user
/// command (one function for the skill and the high-level task).
fn fill_signals(
    signals: &mut Signals,
    io: &IoSnapshot,
    ball: &BallEstimate,
    user_command: [f32; 3],
    imu_position_m: [f64; 3],
) {
    signals.update_from_low_state(&io.state);
    signals.set_base_velocity(io.motion.velocity_base_m_s, imu_position_m);
    signals.ball_position_m = ball.position_base_m.map(|v| v as f32);
    signals.ball_velocity_m_s = ball.velocity_base_m_s.map(|v| v as f32);
    signals.user_command = user_command;
}

/// What the skills were fed in a period, for the telemetry record.
fn estimate_record(ball: &BallEstimate, decision: Option<&HighLevelDecision>) -> EstimateRecord {
    EstimateRecord {
        ball_seen: ball.ball_seen,
        ball_position_base_m: ball.position_base_m.map(|v| v as f32),
        ball_velocity_base_m_s: ball.velocity_base_m_s.map(|v| v as f32),
        high_level_command: decision.map_or([0.0; dribble_skills::COMMAND_DIMS], |d| d.command),
    }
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

/// Where the skill choice and the command come from.
enum HighLevelSource {
    /// The high-level actor (boxed: a skill is far larger than a decision).
    Actor(Box<Skill>),
    /// One skill with a fixed command or a schedule of them ([`crate::fixed_skill`]).
    Fixed(FixedDecisions),
}

/// The skill set the daemon runs: the high-level source and its low-level skills in its order.
struct SkillSet {
    high_level: HighLevelSource,
    low: Vec<Skill>,
    /// Per low-level skill, its LET output offset ([`crate::let_offset`]), set once the
    /// schedule is analysed.
    output_offset_ns: Vec<u64>,
}

fn load_skills(config: &DaemonConfig) -> Result<SkillSet, DaemonError> {
    let registry = Registry::load(&config.skills_dir, config.robot)?;
    let mut skills = registry.into_skills();
    let set_error = |message: String| DaemonError::SkillSet {
        dir: config.skills_dir.clone(),
        message,
    };
    if let Some(fixed) = &config.fixed_skill {
        let at = skills
            .iter()
            .position(|s| s.name() == fixed.skill)
            .ok_or_else(|| {
                set_error(format!("fixed_skill.skill '{}' is not loaded", fixed.skill))
            })?;
        let skill = skills.remove(at);
        let decisions = fixed.decisions(&skill).map_err(set_error)?;
        return Ok(SkillSet {
            high_level: HighLevelSource::Fixed(decisions),
            low: vec![skill],
            output_offset_ns: vec![crate::schedule::SKILL_PERIOD_NS],
        });
    }
    let hl_at = skills
        .iter()
        .position(|s| s.kind() == SkillKind::HighLevel)
        .ok_or_else(|| {
            set_error("no high_level package (or run one skill with fixed_skill / --skill)".into())
        })?;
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
    let output_offset_ns = vec![crate::schedule::SKILL_PERIOD_NS; low.len()];
    Ok(SkillSet {
        high_level: HighLevelSource::Actor(Box::new(high_level)),
        low,
        output_offset_ns,
    })
}

/// The execution-time estimate of a task from timed calls: the 99th percentile times this. A
/// single slowest call on a shared host is a preemption (one 144 ms stall refused a run), not
/// the job's cost; the headroom covers the tail above the percentile.
const PERCENTILE_HEADROOM: f64 = 1.5;

/// The estimate from `samples_ns` (see [`PERCENTILE_HEADROOM`]).
fn wcet_estimate_ns(samples_ns: &mut [u64]) -> u64 {
    let p99 = dribble_onnx::LatencySummary::from_samples(samples_ns).p99_ns;
    (p99 as f64 * PERCENTILE_HEADROOM).ceil() as u64
}

/// A stop request as the start-up sees it (none when the run is not steered from outside).
type StopProbe<'a> = Option<&'a dyn Fn() -> bool>;

/// [`DaemonError::StoppedDuringStartUp`] when a stop was requested.
fn check_stop(stop: StopProbe<'_>) -> Result<(), DaemonError> {
    if stop.is_some_and(|stop| stop()) {
        Err(DaemonError::StoppedDuringStartUp)
    } else {
        Ok(())
    }
}

/// [`wcet_estimate_ns`] over timed calls of `job`, after [`WARM_UP_CALLS`] un-timed ones; a
/// stop request is honoured between calls (SIGTERM within one call of any task, whatever
/// `calls` is).
fn wcet_of_calls(
    calls: usize,
    stop: StopProbe<'_>,
    mut job: impl FnMut() -> Result<(), DaemonError>,
) -> Result<u64, DaemonError> {
    for _ in 0..WARM_UP_CALLS {
        job()?;
    }
    let mut samples = Vec::with_capacity(calls);
    for _ in 0..calls {
        check_stop(stop)?;
        let started = Instant::now();
        job()?;
        samples.push(started.elapsed().as_nanos() as u64);
    }
    Ok(wcet_estimate_ns(&mut samples))
}

/// The input the start-up measurement times the jobs on: the robot standing still in its
/// default pose, level, feet down. It needs no simulator and touches no robot: the backend is
/// built only once the analysis has accepted the task set, so nothing reaches the robot before.
pub fn nominal_standing_state(spec: &RobotSpec) -> LowState {
    LowState {
        joint_position_rad: spec.default_position_rad,
        foot_contact: Some([true; 4]),
        ..LowState::zeroed(0)
    }
}

/// Measure each task's execution time on [`nominal_standing_state`] with scratch copies of
/// the supervisor, the estimator and the telemetry channel, and on the real models: `[io,
/// estimator, skill, high_level, telemetry]`, the order of [`dribble_tasks`]. The IO job's
/// HAL read is a copy of the state the backend's receive side handed over; its write (one
/// datagram, twelve CAN frames) is not timed, as nothing may be sent yet. Skills are reset
/// afterwards, the high level reseeded, so the run that follows is unaffected.
fn measure_wcets(
    config: &DaemonConfig,
    skills: &mut SkillSet,
    stop: StopProbe<'_>,
) -> Result<[u64; 5], DaemonError> {
    let calls = config.measure_calls.max(1);
    let spec: &RobotSpec = config.robot.spec();
    let state = nominal_standing_state(spec);
    let mut sup = Supervisor::new(spec, config.supervisor);
    let target = Target {
        position_rad: spec.default_position_rad,
        gains: Gains::STAND_UP,
    };
    fn step_input<'a>(now_ns: u64, state: &'a LowState, skill: &'a Target) -> CycleInput<'a> {
        CycleInput {
            now_ns,
            state: Some(state),
            skill,
            misses: MissStreak::NONE,
        }
    }
    sup.step(&step_input(state.stamp_ns, &state, &target));
    // Stand-up runs the full fault check and the bounded PD command, as Running does.
    let _ = sup.request(state.stamp_ns, Mode::StandUp, OperatorSource::Runtime);
    let io_ns = wcet_of_calls(calls, stop, || -> Result<(), DaemonError> {
        let s = std::hint::black_box(state);
        let command = sup.step(&step_input(s.stamp_ns, &s, &target));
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
    let estimator_ns = wcet_of_calls(calls, stop, || -> Result<(), DaemonError> {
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
        let name = skill.name().to_string();
        let mut run = |n| {
            skill
                .measure(&signals, n)
                .map(|(step, _)| step.max_ns)
                .map_err(|source| DaemonError::Measure {
                    skill: name.clone(),
                    source,
                })
        };
        run(WARM_UP_CALLS)?;
        let mut samples = Vec::with_capacity(calls);
        for _ in 0..calls {
            check_stop(stop)?;
            samples.push(run(1)?);
        }
        Ok(wcet_estimate_ns(&mut samples))
    };
    for skill in &mut skills.low {
        skill_ns = skill_ns.max(measure(skill)?);
    }
    let high_level_ns = match &mut skills.high_level {
        HighLevelSource::Actor(actor) => {
            let ns = measure(actor)?;
            let seed = actor.manifest().high_level.as_ref().map_or(0, |h| h.seed);
            actor.reseed(seed);
            ns
        }
        HighLevelSource::Fixed(decisions) => wcet_of_calls(calls, stop, || {
            std::hint::black_box(*decisions.at(std::hint::black_box(0)));
            Ok(())
        })?,
    };

    let (mut tx, writer) = spawn_writer(std::io::sink(), LogHeader::default(), 128)?;
    let per_job = (crate::schedule::HIGH_LEVEL_PERIOD_NS / BASE_TICK_NS) as usize;
    let telemetry_ns = wcet_of_calls(calls, stop, || -> Result<(), DaemonError> {
        for k in 0..per_job {
            tx.record(TelemetryRecord::empty(k as u64));
        }
        Ok(())
    })?;
    writer.finish(tx)?;
    Ok([io_ns, estimator_ns, skill_ns, high_level_ns, telemetry_ns])
}

/// A wall-clock or virtual-time lateness histogram per task: job start − release.
struct TaskLateness {
    per_task: Vec<JitterHistogram>,
}

/// How a run is steered from outside the loop when it is embedded (tests, benches, the CLI):
/// a stop request (SIGINT / SIGTERM), a rescan request (SIGHUP), operator requests and a
/// status consumer. Each is polled once per IO period and must not block or allocate. The
/// daemon's own control socket ([`DaemonConfig::control_socket`]) feeds the same requests and
/// takes the same status.
#[derive(Default)]
pub struct RunControl<'a> {
    /// `true` starts the stop sequence (Damping, then exit after
    /// [`DaemonConfig::stop_damping_s`]).
    pub stop_requested: Option<&'a dyn Fn() -> bool>,
    /// `true` rescans the skills directory now.
    pub rescan_requested: Option<&'a dyn Fn() -> bool>,
    /// The next operator request, if any.
    pub operator: Option<&'a mut dyn FnMut() -> Option<OperatorRequest>>,
    /// Takes the loop's status every IO period.
    pub status: Option<&'a mut dyn FnMut(&StatusSnapshot)>,
    /// The simulated robots behind a configuration that names one (`dribble-bench`'s, which
    /// also let an observer see every period and end the run); `None` on a robot.
    pub simulator: Option<Box<dyn crate::plant::Simulator<'a> + 'a>>,
}

/// Apply one operator request: a mode change through the supervisor (its verdict returned),
/// or a new user command.
fn apply_operator(
    sup: &mut Supervisor,
    now_ns: u64,
    request: OperatorRequest,
    user_command: &mut [f32; 3],
) -> Result<(), crate::supervisor::TransitionRefused> {
    match request {
        OperatorRequest::Mode(mode) => sup.request(now_ns, mode, OperatorSource::ControlSocket),
        OperatorRequest::UserCommand(c) => {
            *user_command = c.to_array();
            Ok(())
        }
    }
}

/// The daemon's control socket at `path`: `swap` goes to the stager (stamped with the
/// daemon's clock), `status` carries the swap history.
fn control_socket(
    path: &std::path::Path,
    group: Option<&str>,
    swap: &SwapPort,
) -> Result<(ControlServer, ControlPort), DaemonError> {
    let control_error = |e: crate::control::ControlError| DaemonError::Control(e.to_string());
    let requester = swap.requester();
    let clock = Arc::clone(&swap.now_ns);
    let history = swap.history();
    let mut handlers = ControlHandlers::new(
        Box::new(move |skill, dir| {
            requester
                .request(SwapRequest {
                    slot: skill.to_string(),
                    package_dir: dir.to_path_buf(),
                    requested_ns: clock.load(Ordering::Relaxed),
                })
                .map(|ticket| serde_json::json!({ "ticket": ticket, "state": "requested" }))
                .map_err(|e| e.to_string())
        }),
        Box::new(move || serde_json::json!({ "swaps": history.to_json() })),
    );
    if let Some(name) = group {
        handlers.access.group = Some(crate::control::resolve_group(name).map_err(control_error)?);
    }
    ControlServer::bind(path, handlers).map_err(control_error)
}

/// Warm-up steps of a swap candidate may take at most this long each: half the skill period,
/// so a swapped-in version leaves the skill task's deadline the headroom the start-up analysis
/// assumed (checked again by the scheduler's miss counting once it runs).
const SWAP_STEP_BUDGET_NS: u64 = crate::schedule::SKILL_PERIOD_NS / 2;

/// How long a virtual-time run waits at its boundary for the stager's verdict on a scheduled
/// swap (wall time; loading, validating and warming up takes tens of milliseconds).
const SCHEDULED_SWAP_TIMEOUT: Duration = Duration::from_secs(60);

/// The daemon's side of hot swapping (ARCHITECTURE.md §6, skills::staging): the stager and watcher
/// threads, the real-time handle, and the daemon clock the swap history is stamped with.
pub struct SwapPort {
    stager: Stager,
    handle: SwapHandle,
    watcher: Option<DirectoryWatcher>,
    now_ns: Arc<AtomicU64>,
}

impl SwapPort {
    /// Start staging for `skills` (slots: the low-level skills in the actor's order, then the
    /// high-level actor), watching `config.skills_dir` when configured.
    fn start(config: &DaemonConfig, skills: &SkillSet) -> Result<Self, DaemonError> {
        let actor = match &skills.high_level {
            HighLevelSource::Actor(actor) => Some(actor.as_ref()),
            HighLevelSource::Fixed(_) => None,
        };
        let slots = skills
            .low
            .iter()
            .chain(actor)
            .map(|s| SlotContract::of(s).with_step_budget_ns(SWAP_STEP_BUDGET_NS))
            .collect();
        let now_ns = Arc::new(AtomicU64::new(0));
        let mut stager_config = StagerConfig::new(config.robot, slots);
        let clock = Arc::clone(&now_ns);
        stager_config.now_ns = Arc::new(move || clock.load(Ordering::Relaxed));
        let (stager, handle) = Stager::spawn(stager_config)?;
        let watcher = if config.watch_skills {
            Some(stager.watch(&config.skills_dir, WATCH_PERIOD)?)
        } else {
            None
        };
        Ok(Self {
            stager,
            handle,
            watcher,
            now_ns,
        })
    }

    /// Queues swap requests from other threads (the control socket).
    pub fn requester(&self) -> SwapRequester {
        self.stager.requester()
    }

    /// Every swap so far.
    pub fn history(&self) -> SwapHistory {
        self.stager.history()
    }

    /// The daemon's time, ns since the loop started, as the swap history is stamped.
    pub fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::Relaxed)
    }

    /// Stop the watcher and the stager once the loop is done, and return the complete swap
    /// history (every activation handed to the reaper recorded).
    fn finish(self) -> Vec<SwapRecord> {
        drop(self.watcher);
        self.stager.shutdown(vec![self.handle]).records()
    }

    /// Wait (virtual time only) until the reaper has recorded the activation of `ticket`,
    /// i.e. dropped the version it replaced; at most [`SCHEDULED_SWAP_TIMEOUT`].
    fn wait_recorded(&self, ticket: u64) {
        let history = self.history();
        let started = Instant::now();
        while started.elapsed() < SCHEDULED_SWAP_TIMEOUT
            && history
                .get(ticket)
                .is_some_and(|r| r.state == SwapState::Staged)
        {
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Scan the skills directory now (SIGHUP), when it is watched.
    pub fn rescan(&self) {
        if let Some(watcher) = &self.watcher {
            watcher.rescan();
        }
    }
}

/// Put a staged version in its slot: it takes over the replaced version's history when the
/// layout is the same (skills::Skill::adopt_history), otherwise it starts from its manifest's
/// reset state; the replaced version goes to the reaper thread. Returns the slot.
fn activate(
    skills: &mut SkillSet,
    staged: StagedSkill,
    handle: &mut SwapHandle,
    now_ns: u64,
) -> Option<usize> {
    let slot = staged.slot;
    let n = skills.low.len();
    let running = match slot {
        s if s < n => &mut skills.low[s],
        s if s == n
            && let HighLevelSource::Actor(actor) = &mut skills.high_level =>
        {
            actor.as_mut()
        }
        _ => {
            handle.discard(staged, "no such slot in this daemon");
            return None;
        }
    };
    let mut next = staged.skill;
    next.adopt_history(running);
    let replaced = std::mem::replace(running, next);
    handle.retire(replaced, now_ns);
    Some(slot)
}

/// Request `due` and wait for the stager: the ticket and the staged version, or `None` when it
/// was rejected (the reason is in the swap history) or the stager took longer than
/// [`SCHEDULED_SWAP_TIMEOUT`].
fn scheduled_swap(
    swap: &mut SwapPort,
    due: &crate::config::ScheduledSwap,
    now_ns: u64,
) -> Option<(u64, StagedSkill)> {
    let ticket = swap
        .requester()
        .request(SwapRequest {
            slot: due.skill.clone(),
            package_dir: due.package_dir.clone(),
            requested_ns: now_ns,
        })
        .ok()?;
    let history = swap.history();
    let started = Instant::now();
    while started.elapsed() < SCHEDULED_SWAP_TIMEOUT {
        if let Some(staged) = swap.handle.wait_ready(Duration::from_millis(5)) {
            return Some((ticket, staged));
        }
        if history
            .get(ticket)
            .is_some_and(|r| r.state == SwapState::Rejected)
        {
            return None;
        }
    }
    None
}

/// The checks of [`DaemonConfig::validate`] (configurations built in code, the command line's
/// overrides) and those that need the task set.
fn check_config(config: &DaemonConfig) -> Result<(), DaemonError> {
    config.validate().map_err(|invalid| DaemonError::Config {
        field: invalid.field,
        message: invalid.message,
    })?;
    if let Some(stall) = &config.bench.stall
        && !TASK_NAMES.contains(&stall.task.as_str())
    {
        return Err(DaemonError::Config {
            field: "stall.task".into(),
            message: format!("'{}' is not one of {TASK_NAMES:?}", stall.task),
        });
    }
    Ok(())
}

/// The task names of [`dribble_tasks`], in order.
const TASK_NAMES: [&str; 5] = ["io", "estimator", "skill", "high_level", "telemetry"];

/// Run the daemon with the backend `config` names (see the module docs).
pub fn run(config: &DaemonConfig, mut control: RunControl<'_>) -> Result<RunSummary, DaemonError> {
    check_config(config)?;
    // Before any file is opened: a second instance must not truncate the first's log.
    let _instance = crate::instance::InstanceLock::acquire(
        config
            .telemetry_path
            .iter()
            .chain(&config.control_socket)
            .map(PathBuf::as_path),
    )?;
    let stop = control.stop_requested;
    check_stop(stop)?;
    let mut skills = load_skills(config)?;
    let wcet = measure_wcets(config, &mut skills, stop)?
        .map(|ns| (ns as f64 * config.wcet_margin).ceil() as u64);
    let tasks = dribble_tasks(wcet[0], wcet[1], wcet[2], wcet[3], wcet[4]);
    let table: RtaTable = response_time_analysis(&tasks);
    let schedulable = table.all_schedulable();
    // Jobs take no virtual time, so there the offset depends on the manifest alone (and a
    // seeded run on nothing the host does).
    let skill_response_ns = if config.virtual_time() {
        0
    } else {
        table
            .rows
            .iter()
            .find(|row| row.task.name == "skill")
            .map_or(crate::schedule::SKILL_PERIOD_NS, |row| row.response_ns)
    };
    skills.output_offset_ns = skills
        .low
        .iter()
        .map(|s| {
            crate::let_offset::output_offset_ns(
                s.manifest().skill.trained_action_delay_s,
                skill_response_ns,
            )
        })
        .collect();
    // In virtual time no job can miss: a measurement inflated by host load is reported in
    // the summary, not a reason to refuse the run.
    if !schedulable && !config.force && !config.virtual_time() {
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
    // The log records what determines the run, not where its log went, so a replay writing
    // elsewhere produces the same bytes.
    let recorded = DaemonConfig {
        telemetry_path: None,
        ..config.clone()
    };
    let config_json = serde_json::to_string(&recorded).map_err(|e| DaemonError::Config {
        field: "config".into(),
        message: format!("cannot be recorded: {e}"),
    })?;
    let header = LogHeader {
        tick_ns: BASE_TICK_NS,
        run_description: config_json,
    };
    check_stop(stop)?;
    let (mut tx, writer) = match &config.telemetry_path {
        Some(path) => create_log(path, header, config.telemetry_capacity)?,
        None => spawn_writer(std::io::sink(), header, config.telemetry_capacity)?,
    };
    if !config.bench.swaps.is_empty() && !config.virtual_time() {
        return Err(DaemonError::Config {
            field: "bench.swaps".into(),
            message: "scheduled swaps need the virtual clock; on the wall clock swap through the control socket or the skills directory".into(),
        });
    }
    let mut swap = SwapPort::start(config, &skills)?;
    let mut socket = match &config.control_socket {
        Some(path) => Some(control_socket(
            path,
            config.control_group.as_deref(),
            &swap,
        )?),
        None => None,
    };
    let mut backend = build_backend(config, control.simulator.as_deref_mut())?;
    // Real-time hygiene on the wall clock (ARCHITECTURE.md §4): the loop thread runs all tasks
    // in rate order, so it takes the IO task's SCHED_FIFO priority when permitted (a warning
    // otherwise), is pinned to `cpu` when configured, and goes back to time sharing afterwards
    // (the pinning stays: the thread is the caller's). Memory locking is process-wide and
    // left to the daemon binary.
    let (hygiene_warnings, signal_mask): (Vec<String>, _) = if backend.virtual_time {
        (Vec::new(), None)
    } else {
        let fifo = crate::realtime::fifo_priority_for_rank(0);
        let (blocked, mask) = crate::realtime::block_operator_signals();
        let warnings = [blocked, crate::realtime::set_current_thread_fifo(fifo)]
            .into_iter()
            .chain(config.cpu.map(crate::realtime::pin_current_thread))
            .filter(|step| !step.applied())
            .map(|step| step.to_string())
            .collect();
        (warnings, Some(mask))
    };
    let mut lateness = TaskLateness {
        per_task: (0..tasks.len()).map(|_| JitterHistogram::new()).collect(),
    };
    // Owned here, not by the loop, so that the records of the last telemetry period still
    // reach the log when the loop panics.
    let mut ring = RecordRing::new();
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_loop(
            config,
            &tasks,
            &mut skills,
            backend.plant.as_mut(),
            backend.clock.as_mut(),
            &mut tx,
            &mut ring,
            &mut lateness,
            &mut swap,
            socket.as_mut().map(|(_, port)| port),
            control,
        )
    }))
    .unwrap_or_else(|panic| {
        emergency_stop(
            backend.plant.as_mut(),
            backend.clock.as_mut(),
            config.stop_damping_s,
        );
        Err(DaemonError::Panicked(panic_message(panic.as_ref())))
    });
    if let Some((server, _)) = socket {
        server.shutdown();
    }
    if let Some(mask) = &signal_mask {
        let _ = crate::realtime::set_current_thread_time_sharing();
        crate::realtime::restore_signal_mask(mask);
    }
    let ground_truth = backend.plant.finish();
    while let Some(rec) = ring.pop_front() {
        tx.record(rec);
    }
    let report = match outcome {
        Ok(report) => report,
        Err(e) => {
            // The log is whole up to the failure: wait for the writer before reporting it.
            let _ = writer.finish(tx);
            return Err(e);
        }
    };
    let world = simulated_world(config);
    Ok(RunSummary {
        robot: config.robot.spec().kind.name().to_string(),
        hal: config.hal.name().to_string(),
        terrain: world.as_ref().map(|(terrain, _)| terrain.clone()),
        seed: world.map(|(_, seed)| seed),
        virtual_time: backend.virtual_time,
        simulated_s: report.simulated_s,
        rta_table: table.to_string(),
        schedulable,
        startup_wcet,
        transitions: report.transitions,
        mode_at_stop: report.mode_at_stop,
        final_mode: report.final_mode,
        skill_usage: report.skill_usage,
        skill_switches: report.skill_switches,
        switch_log: report.switch_log,
        step_errors: report.step_errors,
        operator_refusals: report.operator_refusals,
        deadline_misses: report.deadline_misses,
        skipped_ticks: report.skipped_ticks,
        loop_jitter: report.loop_jitter,
        start_lateness: tasks
            .iter()
            .zip(&lateness.per_task)
            .map(|(t, h)| TaskJitter {
                task: t.name,
                jitter: h.summary(),
            })
            .collect(),
        max_execution_wall: report.max_execution_wall,
        hygiene_warnings,
        ground_truth,
        swaps_activated: report.swaps_activated,
        swaps: swap.finish(),
        ball_detections: report.ball_detections,
        ball_seen_fraction: report.ball_seen_fraction,
        telemetry_path: config
            .telemetry_path
            .as_ref()
            .map_or(String::new(), |p| p.display().to_string()),
        telemetry_records_written: writer.finish(tx)?,
        telemetry_records_dropped: report.telemetry_records_dropped,
        link: report.link,
        wall_s: report.wall_s,
        real_time_factor: report.real_time_factor,
    })
}

/// What the loop itself measured; [`run`] adds what the start-up and the shutdown know and
/// builds the [`RunSummary`] once.
struct LoopReport {
    simulated_s: f64,
    transitions: Vec<TransitionEntry>,
    mode_at_stop: Mode,
    final_mode: Mode,
    skill_usage: Vec<SkillUsage>,
    skill_switches: u64,
    switch_log: Vec<SkillSwitch>,
    step_errors: u64,
    operator_refusals: u64,
    deadline_misses: Vec<TaskMisses>,
    skipped_ticks: u64,
    loop_jitter: JitterSummary,
    max_execution_wall: Vec<TaskTime>,
    swaps_activated: u64,
    ball_detections: u64,
    ball_seen_fraction: f64,
    telemetry_records_dropped: u64,
    link: Option<crate::control::LinkCounts>,
    wall_s: f64,
    real_time_factor: f64,
}

/// The terrain and seed of the simulator behind the backend, if there is one.
#[cfg(feature = "sim")]
fn simulated_world(config: &DaemonConfig) -> Option<(String, u64)> {
    config
        .simulated_robot()
        .then(|| (config.sim.terrain.name().to_string(), config.sim.seed))
}

/// Without the simulator no backend has one.
#[cfg(not(feature = "sim"))]
fn simulated_world(_config: &DaemonConfig) -> Option<(String, u64)> {
    None
}

/// The way out of a loop that panicked (a bug): the stop sequence without the scheduler —
/// damping commands every IO period for `damping_s`, then one passive command.
fn emergency_stop(plant: &mut dyn Plant, clock: &mut dyn Clock, damping_s: f64) {
    let spec = plant.spec().clone();
    let start_ns = clock.now_ns();
    let end_ns = start_ns + (damping_s * 1e9).round() as u64;
    let mut next_ns = start_ns;
    while next_ns < end_ns {
        if let Ok(state) = plant.read_state() {
            let _ = plant.write_command(&crate::pd::damping_command(&spec, &state));
        }
        next_ns += BASE_TICK_NS;
        clock.sleep_until(next_ns);
    }
    let _ = plant.write_command(&dribble_hal::LowCommand::hold(
        spec.default_position_rad,
        0.0,
        0.0,
    ));
}

/// The text a panic carried.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// The five tasks on one scheduler until the duration, a stop request or the plant ends it.
#[allow(clippy::too_many_arguments)]
fn run_loop(
    config: &DaemonConfig,
    tasks: &[TaskSpec],
    skills: &mut SkillSet,
    plant: &mut dyn Plant,
    clock: &mut dyn Clock,
    tx: &mut TelemetrySender,
    ring: &mut RecordRing,
    lateness: &mut TaskLateness,
    swap: &mut SwapPort,
    port: Option<&mut ControlPort>,
    control: RunControl<'_>,
) -> Result<LoopReport, DaemonError> {
    let sched = Scheduler::new(tasks, BASE_TICK_NS)?;
    let wants_status = port.is_some() || control.status.is_some();
    let components = Components::new(config, &sched, skills, plant.spec(), wants_status)?;
    let mut l = DaemonLoop {
        config,
        ports: Ports::new(plant.spec(), skills, ring),
        sched,
        skills,
        plant,
        clock,
        tx,
        lateness,
        swap,
        port,
        control,
        tasks: components,
        operator: OperatorInputs::new(config),
        counters: Counters {
            swap_slot: crate::telemetry::NO_SWAP,
            ..Counters::default()
        },
        bench: BenchFaults::new(config),
        wall_max: [0; MAX_TASKS],
    };
    let started = Instant::now();
    let mut origin_ns: Option<u64> = None;
    let mut last_tick_ns;
    loop {
        let tick = l.sched.next_tick(l.clock);
        let origin = *origin_ns.get_or_insert(tick.tick_ns);
        let elapsed_ns = tick.tick_ns - origin;
        l.swap.now_ns.store(elapsed_ns, Ordering::Relaxed);
        l.between_ticks(tick.tick_ns, tick.index, elapsed_ns);
        let period = Period {
            tick_index: tick.index,
            origin_ns: origin,
            elapsed_ns,
            wake_lateness_ns: tick.woke_ns - tick.tick_ns,
            stop: l.operator.stop,
            user_command: l.operator.user_command,
        };
        for r in &tick.releases {
            l.run_job(r, &period);
        }
        last_tick_ns = elapsed_ns;
        if l.after_tick(tick.tick_ns, elapsed_ns) {
            break;
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    while let Some(rec) = l.ports.records.pop_front() {
        l.tx.record(rec);
    }
    let dropped = l.tx.dropped() + l.tasks.io.ring_overflow;
    Ok(l.report(origin_ns.unwrap_or(0), last_tick_ns, wall_s, dropped))
}

/// The five task components.
struct Components {
    io: IoTask,
    estimator: EstimatorTask,
    skill: SkillTask,
    high_level: HighLevelTask,
    telemetry: TelemetryTask,
    /// Per scheduler entry, which task it is.
    roles: Vec<Role>,
}

impl Components {
    fn new(
        config: &DaemonConfig,
        sched: &Scheduler,
        skills: &SkillSet,
        spec: &RobotSpec,
        wants_status: bool,
    ) -> Result<Self, DaemonError> {
        let index = |name| sched.task_index(name).unwrap_or(0);
        // The stand-up ends at the first skill's default pose, so Running starts without a
        // jump from the robot's built-in pose to the policy's home pose.
        let stand_spec = RobotSpec {
            default_position_rad: skills.low[0]
                .default_position_sdk()
                .copied()
                .unwrap_or(spec.default_position_rad),
            ..spec.clone()
        };
        let watched = [index("io"), index("estimator"), index("skill")];
        let supervisor = Supervisor::new(&stand_spec, config.supervisor);
        Ok(Self {
            io: IoTask::new(supervisor, watched, wants_status),
            estimator: EstimatorTask::new(BallEstimator::new(config.ball_estimator)?),
            skill: SkillTask::new(spec.imu_position_m),
            high_level: HighLevelTask::new(spec.imu_position_m),
            telemetry: TelemetryTask,
            roles: sched.tasks().iter().map(|t| Role::of(t.name)).collect(),
        })
    }

    fn task(&mut self, role: Role) -> &mut dyn Task {
        match role {
            Role::Io => &mut self.io,
            Role::Estimator => &mut self.estimator,
            Role::Skill => &mut self.skill,
            Role::HighLevel => &mut self.high_level,
            Role::Telemetry => &mut self.telemetry,
        }
    }
}

/// The bench's fault injection inside jobs: a stall of one task, a panic in the IO task.
struct BenchFaults {
    /// (task, at ns since start, for ns), until it happened.
    stall: Option<(String, u64, u64)>,
    panic_at_s: Option<f64>,
}

impl BenchFaults {
    fn new(config: &DaemonConfig) -> Self {
        let ns = |v: f64| (v * 1e9).round() as u64;
        Self {
            stall: config
                .bench
                .stall
                .as_ref()
                .map(|s| (s.task.clone(), ns(s.at_s), ns(s.duration_s))),
            panic_at_s: config.bench.panic_at_s,
        }
    }

    /// Before job `r` of task `name`, `since_start_ns` into the run.
    fn before_job(&mut self, name: &str, role: Role, since_start_ns: u64, clock: &mut dyn Clock) {
        if let Some((task, at_ns, stall_ns)) = &self.stall
            && task == name
            && since_start_ns >= *at_ns
        {
            // The injected stall: time passes (the simulator keeps moving) inside the job.
            clock.sleep_until(clock.now_ns() + stall_ns);
            self.stall = None;
        }
        if let Some(at_s) = self.panic_at_s
            && role == Role::Io
            && since_start_ns as f64 >= at_s * 1e9
        {
            panic!("bench: the panic injected at {at_s} s ([bench] panic_at_s)");
        }
    }
}

/// The loop's state: the scheduler, the task components and their ports, what steers the run,
/// and what the run borrows from [`run`].
struct DaemonLoop<'a, 'c, 'r> {
    config: &'a DaemonConfig,
    sched: Scheduler,
    skills: &'a mut SkillSet,
    plant: &'a mut dyn Plant,
    clock: &'a mut dyn Clock,
    tx: &'a mut TelemetrySender,
    lateness: &'a mut TaskLateness,
    swap: &'a mut SwapPort,
    port: Option<&'a mut ControlPort>,
    control: RunControl<'c>,
    ports: Ports<'r>,
    tasks: Components,
    operator: OperatorInputs,
    counters: Counters,
    bench: BenchFaults,
    /// Per task, the longest job after its first, wall clock, ns.
    wall_max: [u64; MAX_TASKS],
}

impl DaemonLoop<'_, '_, '_> {
    /// Before a tick's jobs: the stop sequence, a rescan, the operators' requests, the
    /// automatic stand-up.
    fn between_ticks(&mut self, now_ns: u64, tick_index: u64, elapsed_ns: u64) {
        let sup = &mut self.tasks.io.supervisor;
        let op = &mut self.operator;
        let stop_requested =
            op.stop.is_none() && self.control.stop_requested.is_some_and(|stop| stop());
        op.stop_sequence(sup, now_ns, tick_index, stop_requested);
        if self.control.rescan_requested.is_some_and(|rescan| rescan()) {
            self.swap.rescan();
        }
        while let Some(request) = self.control.operator.as_mut().and_then(|next| next()) {
            op.caller_request(sup, now_ns, request);
        }
        op.remote(sup, now_ns, self.plant);
        if let Some(port) = self.port.as_deref_mut() {
            op.control_socket(sup, now_ns, port);
        }
        op.automatic_modes(sup, now_ns, elapsed_ns);
    }

    /// One released job, on its task.
    fn run_job(&mut self, r: &Release, period: &Period) {
        let mut wall = Instant::now();
        let job_start_ns = self.clock.now_ns();
        let lateness = job_start_ns.saturating_sub(r.release_ns);
        self.lateness.per_task[r.task].record(lateness);
        let role = self.tasks.roles[r.task];
        let name = self.sched.tasks()[r.task].name;
        let since_start_ns = r.release_ns - period.origin_ns;
        self.bench
            .before_job(name, role, since_start_ns, self.clock);
        let mut cx = JobContext {
            config: self.config,
            sched: &mut self.sched,
            clock: &mut *self.clock,
            plant: &mut *self.plant,
            skills: &mut *self.skills,
            ports: &mut self.ports,
            period,
            counters: &mut self.counters,
            telemetry: &mut *self.tx,
            swap: &mut *self.swap,
        };
        // The wait for the bench's stager is not the task's time.
        wall += self.tasks.task(role).process(r, job_start_ns, &mut cx);
        // Each task's first job runs cold (page faults, caches): start-up, not the loop.
        if r.job_index > 0 {
            let elapsed = wall.elapsed().as_nanos() as u64;
            self.wall_max[r.task] = self.wall_max[r.task].max(elapsed);
        }
    }

    /// After a tick's jobs: the status to whoever takes it, the plant's period hook. `true`
    /// ends the run.
    fn after_tick(&mut self, now_ns: u64, elapsed_ns: u64) -> bool {
        if let Some(status) = self.tasks.io.take_status() {
            if let Some(port) = self.port.as_deref_mut() {
                port.publish_status(&status);
            }
            if let Some(consume) = self.control.status.as_mut() {
                consume(&status);
            }
        }
        let mode = self.tasks.io.supervisor.mode();
        let skill = &self.tasks.skill;
        let view = LoopView {
            now_ns: elapsed_ns,
            mode,
            active_skill: (mode == Mode::Running && skill.was_running).then_some(skill.active),
            ball_estimate: &self.ports.ball.read(now_ns),
        };
        self.plant.after_period(&view).is_break() || self.operator.stopped(now_ns, mode)
    }
}

/// Which task a scheduler entry is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Io,
    Estimator,
    Skill,
    HighLevel,
    Telemetry,
}

impl Role {
    /// The role of the task named `name` (one of [`TASK_NAMES`]).
    fn of(name: &str) -> Self {
        match name {
            "estimator" => Role::Estimator,
            "skill" => Role::Skill,
            "high_level" => Role::HighLevel,
            "telemetry" => Role::Telemetry,
            _ => Role::Io,
        }
    }
}

impl DaemonLoop<'_, '_, '_> {
    /// What the loop measured.
    fn report(
        &mut self,
        origin_ns: u64,
        last_tick_ns: u64,
        wall_s: f64,
        dropped: u64,
    ) -> LoopReport {
        let (sched, skills, tasks) = (&self.sched, &*self.skills, &self.tasks);
        let sup = &tasks.io.supervisor;
        let name = |i: usize| skills.low[i].name().to_string();
        let simulated_s = (last_tick_ns + BASE_TICK_NS) as f64 / 1e9;
        let est = &tasks.estimator;
        LoopReport {
            simulated_s,
            transitions: sup
                .transitions()
                .iter()
                .map(|t| TransitionEntry {
                    time_s: t.stamp_ns.saturating_sub(origin_ns) as f64 / 1e9,
                    from: t.from,
                    to: t.to,
                    cause: t.cause,
                })
                .collect(),
            mode_at_stop: self.operator.mode_at_stop.unwrap_or(sup.mode()),
            final_mode: sup.mode(),
            skill_usage: (0..skills.low.len())
                .map(|i| SkillUsage {
                    skill: name(i),
                    invocations: tasks.skill.usage[i],
                    output_offset_ns: skills.output_offset_ns[i],
                })
                .collect(),
            skill_switches: self.counters.switches,
            switch_log: tasks
                .skill
                .switch_log
                .iter()
                .map(|&(t, from, to)| SkillSwitch {
                    time_s: t as f64 / 1e9,
                    from: name(from),
                    to: name(to),
                })
                .collect(),
            step_errors: self.counters.step_errors,
            operator_refusals: self.operator.refusals,
            deadline_misses: sched
                .tasks()
                .iter()
                .enumerate()
                .map(|(i, t)| TaskMisses {
                    task: t.name,
                    releases: sched.stats(i).releases,
                    misses: sched.stats(i).misses,
                    skipped_releases: sched.stats(i).skipped_releases,
                })
                .collect(),
            skipped_ticks: sched.skipped_ticks(),
            loop_jitter: sched.jitter(),
            max_execution_wall: sched
                .tasks()
                .iter()
                .enumerate()
                .map(|(i, t): (usize, &TaskSpec)| TaskTime {
                    task: t.name,
                    ns: self.wall_max[i],
                })
                .collect(),
            swaps_activated: self.counters.swaps_activated,
            ball_detections: est.detections,
            ball_seen_fraction: if est.estimates == 0 {
                0.0
            } else {
                est.seen as f64 / est.estimates as f64
            },
            telemetry_records_dropped: dropped,
            link: self.plant.link_counts(),
            wall_s,
            real_time_factor: simulated_s / wall_s.max(1e-9),
        }
    }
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
