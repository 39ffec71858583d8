//! Hot-swap staging: swap a skill while the robot runs — validated, warmed up,
//! handed over atomically at a skill-period boundary, the old version dropped off the
//! real-time threads, every swap recorded.
//!
//! # Threads
//!
//! - The **stager** thread ([`Stager::spawn`]) receives [`SwapRequest`]s, loads the package
//!   exactly as the registry does ([`Skill::load`]: manifest, SHA-256 of every model, model
//!   shapes), validates it against the slot it replaces ([`SlotContract`]) and the robot, runs
//!   a warm-up on synthetic observations (the standing robot at the robot spec's default pose
//!   with small seeded perturbations, [`WARMUP_STEPS`] steps by default) and hands the ready
//!   skill to the real-time side. A rejected candidate is recorded with a reason naming the
//!   file, field or tensor; the running skill keeps running.
//! - The **real-time** side holds a [`SwapHandle`]: [`SwapHandle::take_ready`] is a
//!   non-blocking, allocation-free channel receive, called at a skill-period boundary;
//!   [`SwapHandle::retire`] sends the replaced skill to the **reaper** thread, which records
//!   the activation and drops it (no deallocation on the real-time thread).
//! - The optional **watcher** thread ([`Stager::watch`]) polls the skills directory and
//!   requests a swap when a package folder's files change; [`DirectoryWatcher::rescan`]
//!   scans at once (the daemon calls it on SIGHUP).
//!
//! Spawn the stager and the watcher from a normal-priority thread: threads inherit the
//! scheduling policy of the thread that spawns them, and loading and warm-up must never run
//! at a real-time priority.
//!
//! # What a slot guarantees its consumers
//!
//! A candidate replaces the running skill of the same name (`skill.name` must equal the slot:
//! the high-level actor and the daemon find skills by name). It must have the same kind, be
//! trained for the robot the daemon drives, run at the same rate (the task period is fixed by
//! the schedule), build an observation of the same frame length and history (the slot's
//! history, kept current by [`Skill::observe`], and the schedule's measured execution time are
//! for that layout), take the same command dims (low-level skills), choose among the same
//! skills in the same order (the high-level actor: the daemon indexes its skills by that list)
//! and produce an estimate of the same size (estimators). Weights, models, hidden sizes, the
//! adaptation latent, joint order (mapped by name), gains and action scales may change. A
//! layout change is a new skill set: restart the daemon.
//!
//! # Activation rule (what the daemon does with a staged skill)
//!
//! A staged skill arrives reset (history per its manifest's `reset_fill`, gait clock at 0,
//! sampling reseeded from its manifest). At the boundary the daemon calls
//! [`Skill::adopt_history`] on it with the running version: when the two observations compile
//! to the same plan (same terms, scales, clips, history, clock) the new version continues the
//! running one's history and gait phase, so the switch is bumpless; otherwise it keeps its
//! reset state. Then the daemon puts it in the slot, [`SwapHandle::retire`]s the old one and
//! steps (active) or observes (inactive) the new one from the current signals as in any
//! period.

use crate::manifest::SkillKind;
use crate::signals::{COMMAND_DIMS, Signals};
use crate::skill::{MANIFEST_FILE, Skill, SkillOutput, StepError};
use dribble_hal::{JOINT_COUNT, RobotKind, RobotSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

/// Warm-up steps a candidate runs before it is handed over (one second of a 50 Hz skill).
pub const WARMUP_STEPS: usize = 50;

/// Warm-up steps left out of the worst-case step time: tract sizes its scratch space on the
/// first calls.
const WARMUP_SETTLE_STEPS: usize = 3;

/// Staged skills waiting for the real-time side; a request beyond it is rejected.
pub const READY_CAPACITY: usize = 4;

/// Replaced skills on their way to the reaper thread.
const RETIRE_CAPACITY: usize = 8;

/// Swap records kept by [`SwapHistory`] (older ones are counted, not kept).
pub const HISTORY_CAPACITY: usize = 64;

/// Poll period of the directory watcher.
pub const WATCH_PERIOD: Duration = Duration::from_millis(200);

/// The clock swap times are stamped with, ns (the daemon passes its own).
pub type NowNs = Arc<dyn Fn() -> u64 + Send + Sync>;

/// A request to replace the running skill of `slot` by the package in `package_dir`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SwapRequest {
    /// Name of the running skill to replace (`dribble_1`, `high_level`, an estimator's name).
    pub slot: String,
    /// The candidate package folder (`skill.toml` and its models).
    pub package_dir: PathBuf,
    /// When the swap was asked for, ns on the daemon's clock.
    pub requested_ns: u64,
}

/// SHA-256 of one model of a package, for the swap history.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ModelHash {
    /// The manifest's model name (`adaptation`, `body`, `estimator`, `actor`).
    pub model: String,
    /// Lowercase hex SHA-256 of its file (verified at load).
    pub sha256: String,
}

fn model_hashes(skill: &Skill) -> Vec<ModelHash> {
    skill
        .model_summaries()
        .iter()
        .map(|m| ModelHash {
            model: m.name.clone(),
            sha256: m.sha256.clone(),
        })
        .collect()
}

/// What the consumers of a slot rely on, taken from the running skill; a candidate must keep
/// it (see the module docs for why each field is fixed).
#[derive(Clone, Debug, PartialEq)]
pub struct SlotContract {
    /// The slot: the running skill's name.
    pub slot: String,
    /// Its kind.
    pub kind: SkillKind,
    /// The robot it drives.
    pub robot: RobotKind,
    /// Its rate, Hz.
    pub rate_hz: f64,
    /// Elements per observation frame.
    pub frame_len: usize,
    /// Frames of history.
    pub history_len: usize,
    /// Dims of the high-level command a low-level skill takes (empty for other kinds).
    pub command_dims: Vec<usize>,
    /// Skill names of a high-level actor's distribution, in order (empty for other kinds).
    pub skills: Vec<String>,
    /// Elements of an estimator's estimate (0 for other kinds).
    pub estimate_len: usize,
    /// The running version's package folder (the watcher maps folders to slots by it).
    pub package_dir: PathBuf,
    /// The running version's model hashes.
    pub models: Vec<ModelHash>,
    /// Median warm-up step a candidate may take, ns (the schedule's budget for the task);
    /// `None` skips the check.
    pub step_budget_ns: Option<u64>,
    /// SHA-256 of the running version's `skill.toml` (a candidate with the same manifest and
    /// model hashes is refused as unchanged).
    pub manifest_sha256: String,
    /// Which [`SwapHandle`] receives the slot's staged versions (see [`Stager::spawn_split`]:
    /// one handle per real-time task that owns slots); 0 with [`Stager::spawn`].
    pub handle: usize,
}

impl SlotContract {
    /// The contract of the running `skill`, without a step budget.
    pub fn of(skill: &Skill) -> Self {
        let manifest = skill.manifest();
        Self {
            slot: skill.name().to_string(),
            kind: skill.kind(),
            robot: skill.robot(),
            rate_hz: manifest.skill.rate_hz,
            frame_len: skill.plan().frame_len(),
            history_len: skill.plan().history_len(),
            command_dims: skill.command_dims().to_vec(),
            skills: manifest
                .high_level
                .as_ref()
                .map_or_else(Vec::new, |h| h.skills.clone()),
            estimate_len: estimate_len(skill),
            package_dir: skill.dir().to_path_buf(),
            models: model_hashes(skill),
            step_budget_ns: None,
            manifest_sha256: skill.manifest_sha256().to_string(),
            handle: 0,
        }
    }

    /// The same contract with a step budget for the median warm-up step, ns (e.g. the execution time the
    /// daemon's response-time analysis assumed for the task).
    pub fn with_step_budget_ns(mut self, budget_ns: u64) -> Self {
        self.step_budget_ns = Some(budget_ns);
        self
    }

    /// The same contract, its staged versions delivered to [`SwapHandle`] `handle`.
    pub fn on_handle(mut self, handle: usize) -> Self {
        self.handle = handle;
        self
    }

    /// Whether `candidate` may replace the slot's skill on `robot`; the error names the
    /// manifest file and field.
    pub fn check(&self, candidate: &Skill, robot: RobotKind) -> Result<(), String> {
        let manifest = candidate.manifest();
        let path = candidate.dir().join(MANIFEST_FILE);
        let at = |field: &str, message: String| format!("{}: {field}: {message}", path.display());
        if candidate.name() != self.slot {
            return Err(at(
                "skill.name",
                format!(
                    "'{}', but the slot is '{}' (a package replaces the running skill of its own name)",
                    candidate.name(),
                    self.slot
                ),
            ));
        }
        if candidate.robot() != robot {
            return Err(at(
                "skill.robot",
                format!("trained for {}, the robot is {robot}", candidate.robot()),
            ));
        }
        if candidate.kind() != self.kind {
            return Err(at(
                "skill.kind",
                format!(
                    "'{}', but slot '{}' runs a '{}' package",
                    candidate.kind().name(),
                    self.slot,
                    self.kind.name()
                ),
            ));
        }
        if manifest.skill.rate_hz != self.rate_hz {
            return Err(at(
                "skill.rate_hz",
                format!(
                    "{} Hz, but the slot runs at {} Hz (the task period is fixed by the schedule)",
                    manifest.skill.rate_hz, self.rate_hz
                ),
            ));
        }
        let (frame, history) = (candidate.plan().frame_len(), candidate.plan().history_len());
        if (frame, history) != (self.frame_len, self.history_len) {
            return Err(at(
                "observation",
                format!(
                    "{frame} per frame × {history} frames, but the running '{}' builds {} × {} (a layout change needs a restart)",
                    self.slot, self.frame_len, self.history_len
                ),
            ));
        }
        if candidate.command_dims() != self.command_dims.as_slice() {
            return Err(at(
                "command.dims",
                format!(
                    "{:?}, but the slot takes dims {:?} of the high-level command",
                    candidate.command_dims(),
                    self.command_dims
                ),
            ));
        }
        let skills = manifest
            .high_level
            .as_ref()
            .map_or(&[][..], |h| h.skills.as_slice());
        if skills != self.skills.as_slice() {
            return Err(at(
                "high_level.skills",
                format!(
                    "{skills:?}, but the running actor chooses among {:?} (the daemon orders its skills by this list)",
                    self.skills
                ),
            ));
        }
        let estimate = estimate_len(candidate);
        if estimate != self.estimate_len {
            return Err(at(
                "estimator.output",
                format!(
                    "{estimate} elements, but the slot's consumers read {}",
                    self.estimate_len
                ),
            ));
        }
        Ok(())
    }
}

fn estimate_len(skill: &Skill) -> usize {
    let manifest = skill.manifest();
    manifest.estimator.as_ref().map_or(0, |e| {
        manifest
            .output_size(&e.output, manifest.model.len())
            .unwrap_or(0)
    })
}

/// The result of a successful warm-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WarmUp {
    /// Steps run.
    pub steps: usize,
    /// Worst step (observation, inference, decoding) after the first few, ns. What the step
    /// budget is checked against: like the daemon's start-up measurement, it includes any
    /// preemption, so give the budget a margin on a loaded machine.
    pub max_step_ns: u64,
    /// Median step after the first few, ns.
    pub median_step_ns: u64,
}

/// The synthetic state of warm-up step: the standing robot at `spec`'s default pose, level,
/// with small perturbations drawn from `rng` (joints ±0.05 rad, ±0.3 rad/s; tilt ±0.05;
/// gyro ±0.1 rad/s; ball 0.3–0.5 m ahead; commands ±0.5).
fn perturb(signals: &mut Signals, spec: &RobotSpec, rng: &mut ChaCha8Rng) {
    let mut u = |bound: f32| rng.random_range(-bound..=bound);
    for j in 0..JOINT_COUNT {
        signals.joint_position_rad[j] = spec.default_position_rad[j] as f32 + u(0.05);
        signals.joint_velocity_rad_s[j] = u(0.3);
    }
    let (gx, gy) = (u(0.05), u(0.05));
    let norm = (gx * gx + gy * gy + 1.0).sqrt();
    signals.projected_gravity = [gx / norm, gy / norm, -1.0 / norm];
    signals.base_angular_velocity_rad_s = [u(0.1), u(0.1), u(0.1)];
    signals.base_linear_velocity_m_s = [u(0.1), u(0.1), u(0.05)];
    signals.yaw_rad = [u(0.1)];
    signals.ball_position_m = [0.4 + u(0.1), u(0.1), 0.09];
    signals.ball_velocity_m_s = [u(0.2), u(0.2), 0.0];
    signals.user_command = [u(0.5), u(0.5), u(0.5)];
    signals.high_level_command = core::array::from_fn(|_| u(0.5));
}

/// What one warm-up step decoded, copied out of the skill.
enum Decoded {
    Action([f32; JOINT_COUNT], [f64; JOINT_COUNT]),
    Command([f32; COMMAND_DIMS]),
    Estimate,
}

/// The first non-finite element among every output of every model of `skill`.
fn non_finite_output(skill: &Skill, step: usize) -> Option<String> {
    for model in skill.models() {
        for (o, spec) in model.outputs().iter().enumerate() {
            if let Some((i, v)) = model
                .output(o)
                .iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite())
            {
                return Some(format!(
                    "{}: output '{}' element {i} is {v} at warm-up step {step}",
                    model.path().display(),
                    spec.name
                ));
            }
        }
    }
    None
}

/// Run `steps` warm-up steps of `skill` on the standing robot of `robot` (seed `seed`): every
/// output of every model finite; a low-level skill's raw actions within its manifest's
/// `action.clip` and its targets within the robot's joint range; a high-level command within
/// `command_scale`. Resets the skill (and reseeds a high-level actor from its manifest)
/// afterwards. The error names the file, tensor or joint and the step.
pub fn warm_up(
    skill: &mut Skill,
    robot: RobotKind,
    steps: usize,
    seed: u64,
) -> Result<WarmUp, String> {
    let spec = robot.spec();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut signals = Signals::ZERO;
    let manifest = skill.manifest().clone();
    let raw_source = manifest.action.as_ref().and_then(|a| {
        let (model, tensor) = a.output.split_once('.')?;
        let m = manifest.model.iter().position(|e| e.name == model)?;
        let o = manifest.model[m]
            .outputs
            .iter()
            .position(|t| t.tensor == tensor)?;
        Some((m, o, a.clip as f32))
    });
    let command_scale = manifest
        .high_level
        .as_ref()
        .map_or([0.0; COMMAND_DIMS], |h| h.command_scale.map(|v| v as f32));
    let mut samples_ns = Vec::with_capacity(steps);
    for step in 0..steps {
        perturb(&mut signals, spec, &mut rng);
        let started = Instant::now();
        let decoded = skill.step(&signals).map(|out| match out {
            SkillOutput::Action(a) => Decoded::Action(a.raw_sdk, a.position_rad),
            SkillOutput::HighLevel(d) => Decoded::Command(d.command),
            SkillOutput::Estimate(_) => Decoded::Estimate,
        });
        let elapsed_ns = started.elapsed().as_nanos() as u64;
        if step >= WARMUP_SETTLE_STEPS.min(steps.saturating_sub(1)) {
            samples_ns.push(elapsed_ns);
        }
        let decoded = match decoded {
            Err(StepError::Inference(e)) => return Err(format!("{e} at warm-up step {step}")),
            Err(e @ StepError::NonFinite { .. }) => {
                return Err(non_finite_output(skill, step)
                    .unwrap_or_else(|| format!("{e} at warm-up step {step}")));
            }
            Ok(d) => d,
        };
        if let Some(problem) = non_finite_output(skill, step) {
            return Err(problem);
        }
        match decoded {
            Decoded::Action(raw_sdk, position_rad) => {
                if let Some((m, o, clip)) = raw_source {
                    let model = &skill.models()[m];
                    if let Some((i, v)) = model
                        .output(o)
                        .iter()
                        .enumerate()
                        .find(|(_, v)| v.abs() > clip)
                    {
                        return Err(format!(
                            "{}: output '{}' element {i} is {v}, beyond action.clip {clip} at warm-up step {step} (the standing robot must not saturate the policy)",
                            model.path().display(),
                            model.outputs()[o].name
                        ));
                    }
                }
                for (j, &q) in position_rad.iter().enumerate() {
                    let (lo, hi) = (spec.position_min_rad[j], spec.position_max_rad[j]);
                    if !(lo..=hi).contains(&q) {
                        return Err(format!(
                            "{}: action: target {q:.4} rad for {} is outside the {robot}'s range [{lo}, {hi}] at warm-up step {step}",
                            skill.dir().join(MANIFEST_FILE).display(),
                            spec.joint_names[j]
                        ));
                    }
                }
                signals.push_action(&raw_sdk);
            }
            Decoded::Command(command) => {
                for (k, (&c, &s)) in command.iter().zip(&command_scale).enumerate() {
                    if c.abs() > s.abs() * (1.0 + 1e-6) {
                        return Err(format!(
                            "{}: high_level.command: element {k} is {c}, beyond command_scale {s} at warm-up step {step}",
                            skill.dir().join(MANIFEST_FILE).display()
                        ));
                    }
                }
            }
            Decoded::Estimate => {}
        }
    }
    skill.reset();
    if let Some(h) = &manifest.high_level {
        skill.reseed(h.seed);
    }
    samples_ns.sort_unstable();
    Ok(WarmUp {
        steps,
        max_step_ns: samples_ns.last().copied().unwrap_or(0),
        median_step_ns: samples_ns.get(samples_ns.len() / 2).copied().unwrap_or(0),
    })
}

/// Where a swap is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SwapState {
    /// Queued for the stager.
    Requested,
    /// Refused; the running skill keeps running (see [`SwapRecord::rejection`]).
    Rejected,
    /// Validated and warmed up, waiting for the real-time side.
    Staged,
    /// Running in its slot.
    Active,
    /// Was active, replaced by a later swap.
    Replaced,
    /// Taken by the real-time side but not activated ([`SwapHandle::discard`]).
    Discarded,
}

/// One swap, from request to activation or rejection.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SwapRecord {
    /// Sequence number of the request (from 1).
    pub ticket: u64,
    /// The slot.
    pub slot: String,
    /// The candidate package folder.
    pub package_dir: String,
    /// Where the swap is.
    pub state: SwapState,
    /// Model hashes of the version replaced (of the version running when the request was
    /// staged; set again from the skill actually replaced at activation).
    pub old_sha256: Vec<ModelHash>,
    /// SHA-256 of the replaced version's `skill.toml` (a gains-only change shows here).
    pub old_manifest_sha256: String,
    /// Model hashes of the candidate (empty when it did not load).
    pub new_sha256: Vec<ModelHash>,
    /// SHA-256 of the candidate's `skill.toml` (empty when it did not load).
    pub new_manifest_sha256: String,
    /// When it was requested, ns.
    pub requested_ns: u64,
    /// When it was validated and warmed up, ns.
    pub staged_ns: Option<u64>,
    /// When the real-time side put it in its slot, ns.
    pub activated_ns: Option<u64>,
    /// Why it was refused (names the file, field or tensor).
    pub rejection: Option<String>,
    /// Worst warm-up step, ns.
    pub warmup_max_step_ns: Option<u64>,
    /// Median warm-up step, ns.
    pub warmup_median_step_ns: Option<u64>,
}

#[derive(Debug)]
struct HistoryInner {
    records: VecDeque<SwapRecord>,
    total: u64,
}

/// Every swap, visible from any thread (the control socket's `status`); cheap to clone.
#[derive(Clone, Debug)]
pub struct SwapHistory {
    inner: Arc<Mutex<HistoryInner>>,
}

impl SwapHistory {
    fn new() -> Self {
        Self {
            inner: Arc::new(Mutex::new(HistoryInner {
                records: VecDeque::with_capacity(HISTORY_CAPACITY),
                total: 0,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, HistoryInner> {
        // A panic elsewhere never hides the history: the records are plain data.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn push(&self, record: SwapRecord) {
        let mut h = self.lock();
        if h.records.len() == HISTORY_CAPACITY {
            h.records.pop_front();
        }
        h.records.push_back(record);
        h.total += 1;
    }

    fn update(&self, ticket: u64, f: impl FnOnce(&mut SwapRecord)) {
        if let Some(r) = self.lock().records.iter_mut().find(|r| r.ticket == ticket) {
            f(r);
        }
    }

    /// The kept records, oldest first (the last [`HISTORY_CAPACITY`]).
    pub fn records(&self) -> Vec<SwapRecord> {
        self.lock().records.iter().cloned().collect()
    }

    /// The record of request `ticket`, if kept.
    pub fn get(&self, ticket: u64) -> Option<SwapRecord> {
        self.lock()
            .records
            .iter()
            .find(|r| r.ticket == ticket)
            .cloned()
    }

    /// Requests ever recorded (kept or not).
    pub fn total(&self) -> u64 {
        self.lock().total
    }

    /// `{"total": n, "swaps": [record, …]}` for the control socket's `status`.
    pub fn to_json(&self) -> serde_json::Value {
        let h = self.lock();
        serde_json::json!({
            "total": h.total,
            "swaps": h.records.iter().map(|r| serde_json::to_value(r).unwrap_or_default()).collect::<Vec<_>>(),
        })
    }
}

/// Why a swap request was not queued.
#[derive(Debug, thiserror::Error)]
pub enum StagingError {
    /// The stager thread has stopped.
    #[error("the skill stager has stopped")]
    Stopped,
    /// A slot names a handle that [`Stager::spawn_split`] does not create.
    #[error("slot '{slot}' is delivered to handle {handle}, but only {handles} handles exist")]
    Handle {
        /// The slot.
        slot: String,
        /// Its handle.
        handle: usize,
        /// Handles created.
        handles: usize,
    },
    /// A thread could not be started.
    #[error("cannot start the {thread} thread: {source}")]
    Spawn {
        /// Which thread.
        thread: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
}

enum StagerMessage {
    Request(u64, SwapRequest),
    Stop,
}

/// Queues swap requests from any non-real-time thread (the control socket, the watcher);
/// cheap to clone.
#[derive(Clone)]
pub struct SwapRequester {
    tx: Sender<StagerMessage>,
    next_ticket: Arc<AtomicU64>,
    history: SwapHistory,
    contracts: Arc<Mutex<Vec<SlotContract>>>,
}

impl SwapRequester {
    /// Queue `request`; returns its ticket (its [`SwapRecord::ticket`]). The record is visible
    /// at once, in state [`SwapState::Requested`].
    pub fn request(&self, request: SwapRequest) -> Result<u64, StagingError> {
        let ticket = self.next_ticket.fetch_add(1, Ordering::Relaxed) + 1;
        let (old_sha256, old_manifest_sha256) = lock_contracts(&self.contracts)
            .iter()
            .find(|c| c.slot == request.slot)
            .map_or_else(Default::default, |c| {
                (c.models.clone(), c.manifest_sha256.clone())
            });
        self.history.push(SwapRecord {
            ticket,
            slot: request.slot.clone(),
            package_dir: request.package_dir.display().to_string(),
            state: SwapState::Requested,
            old_sha256,
            old_manifest_sha256,
            new_sha256: Vec::new(),
            new_manifest_sha256: String::new(),
            requested_ns: request.requested_ns,
            staged_ns: None,
            activated_ns: None,
            rejection: None,
            warmup_max_step_ns: None,
            warmup_median_step_ns: None,
        });
        self.tx
            .send(StagerMessage::Request(ticket, request))
            .map_err(|_| {
                self.history.update(ticket, |r| {
                    r.state = SwapState::Rejected;
                    r.rejection = Some("the skill stager has stopped".into());
                });
                StagingError::Stopped
            })
            .map(|()| ticket)
    }
}

fn lock_contracts(c: &Mutex<Vec<SlotContract>>) -> MutexGuard<'_, Vec<SlotContract>> {
    c.lock().unwrap_or_else(|e| e.into_inner())
}

/// A validated, warmed-up skill, ready to go into its slot.
#[derive(Debug)]
pub struct StagedSkill {
    /// Index of the slot in [`StagerConfig::slots`].
    pub slot: usize,
    /// The new version (reset, see the module docs' activation rule).
    pub skill: Skill,
    /// Its request's ticket.
    pub ticket: u64,
}

enum Retirement {
    Replaced {
        old: Skill,
        activated_ns: u64,
    },
    Discarded {
        staged: StagedSkill,
        reason: &'static str,
    },
}

/// The real-time side of staging: takes ready skills and hands replaced ones back, without
/// allocating, blocking or deallocating.
pub struct SwapHandle {
    ready: Receiver<StagedSkill>,
    retired: SyncSender<Retirement>,
    overflow: Option<Retirement>,
    dropped_on_rt: u64,
}

impl SwapHandle {
    /// A staged skill, if one is ready. Non-blocking and allocation-free; call it at a
    /// skill-period boundary.
    pub fn take_ready(&mut self) -> Option<StagedSkill> {
        self.flush_overflow();
        self.ready.try_recv().ok()
    }

    /// Wait up to `timeout` for a staged skill. Blocking: only for the virtual-clock (sim)
    /// mode, where a run stays deterministic when the daemon waits at a chosen boundary for
    /// the swap it requested instead of taking it whenever staging happens to finish.
    pub fn wait_ready(&mut self, timeout: Duration) -> Option<StagedSkill> {
        self.flush_overflow();
        self.ready.recv_timeout(timeout).ok()
    }

    /// Hand the replaced `old` skill to the reaper thread, which records `activated_ns` (ns,
    /// the boundary the new version took over at) in the swap history and drops it.
    /// Non-blocking and allocation-free.
    pub fn retire(&mut self, old: Skill, activated_ns: u64) {
        self.send(Retirement::Replaced { old, activated_ns });
    }

    /// Give back a staged skill the daemon decided not to activate (e.g. the slot is gone);
    /// recorded as [`SwapState::Discarded`] with `reason`, dropped off the real-time thread.
    pub fn discard(&mut self, staged: StagedSkill, reason: &'static str) {
        self.send(Retirement::Discarded { staged, reason });
    }

    /// Skills that had to be dropped on the real-time thread because the reaper's queue was
    /// full twice over (expected 0).
    pub fn dropped_on_rt(&self) -> u64 {
        self.dropped_on_rt
    }

    fn flush_overflow(&mut self) {
        if let Some(r) = self.overflow.take() {
            match self.retired.try_send(r) {
                Ok(()) => {}
                Err(TrySendError::Full(r)) => self.overflow = Some(r),
                Err(TrySendError::Disconnected(r)) => {
                    self.dropped_on_rt += 1;
                    drop(r);
                }
            }
        }
    }

    fn send(&mut self, r: Retirement) {
        self.flush_overflow();
        match self.retired.try_send(r) {
            Ok(()) => {}
            Err(TrySendError::Full(r)) if self.overflow.is_none() => self.overflow = Some(r),
            Err(TrySendError::Full(r) | TrySendError::Disconnected(r)) => {
                self.dropped_on_rt += 1;
                drop(r);
            }
        }
    }
}

/// How the stager validates and warms up candidates.
#[derive(Clone)]
pub struct StagerConfig {
    /// The robot the daemon drives.
    pub robot: RobotKind,
    /// The running skills' contracts; [`StagedSkill::slot`] indexes this list.
    pub slots: Vec<SlotContract>,
    /// Warm-up steps per candidate.
    pub warmup_steps: usize,
    /// Seed of the warm-up perturbations.
    pub seed: u64,
    /// The clock `staged_ns` (and the watcher's `requested_ns`) are read from.
    pub now_ns: NowNs,
}

impl StagerConfig {
    /// [`WARMUP_STEPS`] steps, seed 0, a monotonic clock counting from now.
    pub fn new(robot: RobotKind, slots: Vec<SlotContract>) -> Self {
        let epoch = Instant::now();
        Self {
            robot,
            slots,
            warmup_steps: WARMUP_STEPS,
            seed: 0,
            now_ns: Arc::new(move || epoch.elapsed().as_nanos() as u64),
        }
    }
}

/// The staging threads and their non-real-time controls; dropping it stops the stager (a
/// request being warmed up finishes first).
pub struct Stager {
    requester: SwapRequester,
    contracts: Arc<Mutex<Vec<SlotContract>>>,
    now_ns: NowNs,
    thread: Option<JoinHandle<()>>,
    reaper: Option<JoinHandle<()>>,
}

impl Stager {
    /// Start the stager and reaper threads; returns the controls and the real-time handle
    /// that receives every slot's staged versions.
    pub fn spawn(config: StagerConfig) -> Result<(Self, SwapHandle), StagingError> {
        let mut config = config;
        for slot in &mut config.slots {
            slot.handle = 0;
        }
        let (stager, mut handles) = Self::spawn_split(config, 1)?;
        let handle = handles.pop().ok_or(StagingError::Stopped)?;
        Ok((stager, handle))
    }

    /// Like [`Stager::spawn`], with `handles` real-time handles: slot `s`'s staged versions
    /// go to handle `config.slots[s].handle`, so each real-time task (e.g. the skill task and
    /// the high-level task) takes its own slots' versions at its own period boundary.
    pub fn spawn_split(
        config: StagerConfig,
        handles: usize,
    ) -> Result<(Self, Vec<SwapHandle>), StagingError> {
        if let Some(c) = config.slots.iter().find(|c| c.handle >= handles) {
            return Err(StagingError::Handle {
                slot: c.slot.clone(),
                handle: c.handle,
                handles,
            });
        }
        let history = SwapHistory::new();
        let contracts = Arc::new(Mutex::new(config.slots.clone()));
        let (tx, rx) = mpsc::channel();
        let (ready_tx, ready_rx): (Vec<_>, Vec<_>) = (0..handles)
            .map(|_| mpsc::sync_channel(READY_CAPACITY))
            .unzip();
        fix_mmap_threshold();
        let (retired_tx, retired_rx) = mpsc::sync_channel(RETIRE_CAPACITY);
        let reaper_history = history.clone();
        let reaper_contracts = Arc::clone(&contracts);
        let reaper = std::thread::Builder::new()
            .name("skill-reaper".into())
            .spawn(move || reap(&retired_rx, &reaper_history, &reaper_contracts))
            .map_err(|source| StagingError::Spawn {
                thread: "skill-reaper",
                source,
            })?;
        let worker = StagerWorker {
            config: config.clone(),
            contracts: Arc::clone(&contracts),
            history: history.clone(),
            ready: ready_tx,
        };
        let thread = std::thread::Builder::new()
            .name("skill-stager".into())
            .spawn(move || worker.run(&rx))
            .map_err(|source| StagingError::Spawn {
                thread: "skill-stager",
                source,
            })?;
        Ok((
            Self {
                requester: SwapRequester {
                    tx,
                    next_ticket: Arc::new(AtomicU64::new(0)),
                    history,
                    contracts: Arc::clone(&contracts),
                },
                contracts,
                now_ns: config.now_ns,
                thread: Some(thread),
                reaper: Some(reaper),
            },
            ready_rx
                .into_iter()
                .map(|ready| SwapHandle {
                    ready,
                    retired: retired_tx.clone(),
                    overflow: None,
                    dropped_on_rt: 0,
                })
                .collect(),
        ))
    }

    /// Queue a swap; returns its ticket.
    pub fn request(&self, request: SwapRequest) -> Result<u64, StagingError> {
        self.requester.request(request)
    }

    /// A requester for other threads (the control socket).
    pub fn requester(&self) -> SwapRequester {
        self.requester.clone()
    }

    /// The swap history.
    pub fn history(&self) -> SwapHistory {
        self.requester.history.clone()
    }

    /// The slots' current contracts (with the hashes of the latest staged versions).
    pub fn contracts(&self) -> Vec<SlotContract> {
        lock_contracts(&self.contracts).clone()
    }

    /// Watch the skills directory `dir`, polling every `period` ([`WATCH_PERIOD`] normally):
    /// the folders present now are the baseline; a folder whose files change afterwards is
    /// requested as a swap of the slot whose running package has the same folder name (or of
    /// the slot named like the folder).
    pub fn watch(&self, dir: &Path, period: Duration) -> Result<DirectoryWatcher, StagingError> {
        let mut scanner = Scanner {
            dir: dir.to_path_buf(),
            known: BTreeMap::new(),
            requester: self.requester.clone(),
            contracts: Arc::clone(&self.contracts),
            now_ns: Arc::clone(&self.now_ns),
        };
        scanner.known = scanner.fingerprints();
        let (control, rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("skill-watcher".into())
            .spawn(move || scanner.run(&rx, period))
            .map_err(|source| StagingError::Spawn {
                thread: "skill-watcher",
                source,
            })?;
        Ok(DirectoryWatcher {
            control,
            thread: Some(thread),
        })
    }
}

impl Stager {
    /// Stop staging once the real-time side is done: drop its `handles` (which ends the
    /// reaper once it has recorded every activation handed to it), wait for both threads and
    /// return the complete history.
    pub fn shutdown(mut self, handles: Vec<SwapHandle>) -> SwapHistory {
        drop(handles);
        let history = self.history();
        let _ = self.requester.tx.send(StagerMessage::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        // The stager's own handle clones are gone with its thread; the reaper ends when the
        // last sender is dropped.
        if let Some(t) = self.reaper.take() {
            let _ = t.join();
        }
        history
    }
}

impl Drop for Stager {
    fn drop(&mut self) {
        let _ = self.requester.tx.send(StagerMessage::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct StagerWorker {
    config: StagerConfig,
    contracts: Arc<Mutex<Vec<SlotContract>>>,
    history: SwapHistory,
    ready: Vec<SyncSender<StagedSkill>>,
}

impl StagerWorker {
    fn run(self, rx: &Receiver<StagerMessage>) {
        while let Ok(StagerMessage::Request(ticket, request)) = rx.recv() {
            self.handle(ticket, &request);
        }
    }

    fn reject(&self, ticket: u64, reason: String) {
        self.history.update(ticket, |r| {
            r.state = SwapState::Rejected;
            r.rejection = Some(reason);
        });
    }

    fn handle(&self, ticket: u64, request: &SwapRequest) {
        let contracts = lock_contracts(&self.contracts).clone();
        let Some(slot) = contracts.iter().position(|c| c.slot == request.slot) else {
            let known: Vec<&str> = contracts.iter().map(|c| c.slot.as_str()).collect();
            return self.reject(
                ticket,
                format!(
                    "no running skill in slot '{}' (slots: {}); a new slot needs a restart",
                    request.slot,
                    known.join(", ")
                ),
            );
        };
        let contract = &contracts[slot];
        let mut skill = match Skill::load(&request.package_dir) {
            Ok(s) => s,
            Err(e) => return self.reject(ticket, e.to_string()),
        };
        let new_sha256 = model_hashes(&skill);
        self.history.update(ticket, |r| {
            r.new_sha256 = new_sha256.clone();
            r.new_manifest_sha256 = skill.manifest_sha256().to_string();
        });
        if skill.manifest_sha256() == contract.manifest_sha256 && new_sha256 == contract.models {
            return self.reject(
                ticket,
                format!(
                    "{}: unchanged: the same manifest and model hashes as the running '{}'",
                    request.package_dir.display(),
                    contract.slot
                ),
            );
        }
        if let Err(reason) = contract.check(&skill, self.config.robot) {
            return self.reject(ticket, reason);
        }
        let warm = match warm_up(
            &mut skill,
            self.config.robot,
            self.config.warmup_steps,
            self.config.seed,
        ) {
            Ok(w) => w,
            Err(reason) => return self.reject(ticket, reason),
        };
        self.history.update(ticket, |r| {
            r.warmup_max_step_ns = Some(warm.max_step_ns);
            r.warmup_median_step_ns = Some(warm.median_step_ns);
        });
        // The median, not the worst step: the stager is an ordinary thread, so its worst step
        // includes whatever preempted it, while a model too slow for its slot is slow on
        // every step.
        if let Some(budget) = contract.step_budget_ns
            && warm.median_step_ns > budget
        {
            return self.reject(
                ticket,
                format!(
                    "{}: warm-up: median step {} ns exceeds the slot's budget of {budget} ns (the schedule's response-time analysis assumed it)",
                    request.package_dir.display(),
                    warm.median_step_ns
                ),
            );
        }
        let staged_ns = (self.config.now_ns)();
        let Some(ready) = self.ready.get(contract.handle) else {
            return self.reject(ticket, "the slot's real-time handle does not exist".into());
        };
        let manifest_sha256 = skill.manifest_sha256().to_string();
        // The record and the slot's contract say "staged" before the real-time side can see
        // the version: it may activate it (and the reaper record that) at once.
        self.history.update(ticket, |r| {
            r.state = SwapState::Staged;
            r.staged_ns = Some(staged_ns);
        });
        let previous = lock_contracts(&self.contracts).get_mut(slot).map(|c| {
            (
                std::mem::replace(&mut c.models, new_sha256),
                std::mem::replace(&mut c.manifest_sha256, manifest_sha256),
                std::mem::replace(&mut c.package_dir, request.package_dir.clone()),
            )
        });
        let sent = ready.try_send(StagedSkill {
            slot,
            skill,
            ticket,
        });
        if sent.is_err()
            && let (Some(c), Some((models, manifest, dir))) =
                (lock_contracts(&self.contracts).get_mut(slot), previous)
        {
            c.models = models;
            c.manifest_sha256 = manifest;
            c.package_dir = dir;
        }
        match sent {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.reject(
                ticket,
                format!(
                    "{READY_CAPACITY} staged skills are already waiting for the real-time side"
                ),
            ),
            Err(TrySendError::Disconnected(_)) => {
                self.reject(ticket, "the real-time side has gone".into())
            }
        }
    }
}

/// Keep glibc's mmap threshold at its default of 128 KiB instead of letting it rise after a
/// large buffer is freed: a model's weights and plans (hundreds of KiB each) then always live in
/// their own mappings, which go back to the OS whole when a replaced version is dropped, so
/// swapping versions over and over does not fragment the heap. Process-wide; real-time paths
/// make no allocations, and tract's per-call buffers for these models are far below it.
fn fix_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes an allocator tunable; any value is valid.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
}

/// Hand the heap pages freed by a dropped skill back to the OS. A model's buffers are large and
/// glibc raises its mmap threshold after freeing one, so later models come from the heap and
/// resident memory would grow a step at a time over many swaps; trimming here, on the reaper
/// thread, keeps it flat.
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free memory at the top of the heaps to the OS.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// The reaper: records activations and drops replaced skills, off the real-time threads.
///
/// A discarded version's slot contract goes back to the hashes of the version it would have
/// replaced (the stager advanced it when it staged the version).
fn reap(rx: &Receiver<Retirement>, history: &SwapHistory, contracts: &Mutex<Vec<SlotContract>>) {
    while let Ok(r) = rx.recv() {
        match r {
            Retirement::Replaced { old, activated_ns } => {
                let old_sha256 = model_hashes(&old);
                let old_manifest_sha256 = old.manifest_sha256().to_string();
                let slot = old.name().to_string();
                // Dropped before the activation is recorded: whoever sees the record active
                // knows the replaced version's memory is gone.
                drop(old);
                release_freed_memory();
                let mut h = history.lock();
                // The oldest staged version of this slot is the one that replaced `old`.
                if let Some(at) = h
                    .records
                    .iter()
                    .position(|r| r.slot == slot && r.state == SwapState::Staged)
                {
                    for r in h.records.iter_mut() {
                        if r.slot == slot && r.state == SwapState::Active {
                            r.state = SwapState::Replaced;
                        }
                    }
                    let r = &mut h.records[at];
                    r.state = SwapState::Active;
                    r.activated_ns = Some(activated_ns);
                    r.old_sha256 = old_sha256;
                    r.old_manifest_sha256 = old_manifest_sha256;
                }
            }
            Retirement::Discarded { staged, reason } => {
                let mut previous = None;
                history.update(staged.ticket, |r| {
                    r.state = SwapState::Discarded;
                    r.rejection = Some(reason.to_string());
                    previous = Some((r.old_sha256.clone(), r.old_manifest_sha256.clone()));
                });
                if let (Some((models, manifest_sha256)), Some(c)) =
                    (previous, lock_contracts(contracts).get_mut(staged.slot))
                    && c.manifest_sha256 == staged.skill.manifest_sha256()
                {
                    c.models = models;
                    c.manifest_sha256 = manifest_sha256;
                }
                drop(staged);
            }
        }
    }
}

enum WatchMessage {
    Rescan,
    Stop,
}

/// The skills-directory watcher thread; dropping it stops the thread.
pub struct DirectoryWatcher {
    control: Sender<WatchMessage>,
    thread: Option<JoinHandle<()>>,
}

impl DirectoryWatcher {
    /// Scan now instead of at the next poll (the daemon calls it on SIGHUP).
    pub fn rescan(&self) {
        let _ = self.control.send(WatchMessage::Rescan);
    }
}

impl Drop for DirectoryWatcher {
    fn drop(&mut self) {
        let _ = self.control.send(WatchMessage::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One file of a package folder as the watcher sees it: name, size, modification time, inode.
type FileStamp = (std::ffi::OsString, u64, Option<SystemTime>, u64);

/// A package folder's state: its resolved path (a symlink swap changes it) and its files.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Fingerprint {
    resolved: Option<PathBuf>,
    files: Vec<FileStamp>,
}

/// Whether the watcher ignores a file: work in progress under the write-then-rename
/// convention (hidden files, `*.tmp`, `*.part`, editor backups `*~`).
fn in_progress(name: &str) -> bool {
    name.starts_with('.')
        || name.ends_with(".tmp")
        || name.ends_with(".part")
        || name.ends_with('~')
}

#[cfg(unix)]
fn inode(m: &std::fs::Metadata) -> u64 {
    std::os::unix::fs::MetadataExt::ino(m)
}

#[cfg(not(unix))]
fn inode(_: &std::fs::Metadata) -> u64 {
    0
}

struct Scanner {
    dir: PathBuf,
    known: BTreeMap<PathBuf, Fingerprint>,
    requester: SwapRequester,
    contracts: Arc<Mutex<Vec<SlotContract>>>,
    now_ns: NowNs,
}

impl Scanner {
    fn run(mut self, rx: &Receiver<WatchMessage>, period: Duration) {
        loop {
            match rx.recv_timeout(period) {
                Ok(WatchMessage::Rescan) | Err(RecvTimeoutError::Timeout) => self.scan(),
                Ok(WatchMessage::Stop) | Err(RecvTimeoutError::Disconnected) => return,
            }
        }
    }

    /// Every package folder (a sub-folder holding `skill.toml`) and its fingerprint.
    fn fingerprints(&self) -> BTreeMap<PathBuf, Fingerprint> {
        let mut out = BTreeMap::new();
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return out;
        };
        for entry in entries.flatten() {
            let folder = entry.path();
            let hidden = folder
                .file_name()
                .and_then(|n| n.to_str())
                .is_none_or(in_progress);
            if hidden || !folder.join(MANIFEST_FILE).is_file() {
                continue;
            }
            let Ok(files) = std::fs::read_dir(&folder) else {
                continue;
            };
            let mut stamps: Vec<FileStamp> = files
                .flatten()
                .filter(|f| f.file_name().to_str().is_some_and(|n| !in_progress(n)))
                .filter_map(|f| {
                    let m = std::fs::metadata(f.path()).ok()?;
                    m.is_file()
                        .then(|| (f.file_name(), m.len(), m.modified().ok(), inode(&m)))
                })
                .collect();
            stamps.sort();
            out.insert(
                folder.clone(),
                Fingerprint {
                    resolved: std::fs::canonicalize(&folder).ok(),
                    files: stamps,
                },
            );
        }
        out
    }

    fn slot_of(&self, folder: &Path) -> String {
        let name = folder.file_name().unwrap_or_default();
        lock_contracts(&self.contracts)
            .iter()
            .find(|c| c.package_dir.file_name() == Some(name))
            .map_or_else(|| name.to_string_lossy().into_owned(), |c| c.slot.clone())
    }

    fn scan(&mut self) {
        let now = self.fingerprints();
        for (folder, print) in &now {
            if self.known.get(folder) != Some(print) {
                let _ = self.requester.request(SwapRequest {
                    slot: self.slot_of(folder),
                    package_dir: folder.clone(),
                    requested_ns: (self.now_ns)(),
                });
            }
        }
        self.known = now;
    }
}
