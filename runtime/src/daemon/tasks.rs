//! The daemon's five tasks as components: each a struct that owns its state, reads its inputs
//! from the logical-execution-time [`Ports`] at its release and publishes its output there when
//! the scheduler accepts the job. [`super::run_loop`] releases the jobs each tick in priority
//! order and hands each to its task's [`Task::process`]; what the loop itself does between
//! ticks (the stop sequence, operator requests, the automatic stand-up) is [`OperatorInputs`].

use super::{
    ActionPair, Arbitration, HighLevelSource, IoSnapshot, NATIVE_SKILL, RecordRing, SWITCH_LOG_LEN,
    SkillPublication, SkillSet, SwapPort, activate, apply_operator, arbitrate, estimate_record,
    fill_signals, observation_summary, scheduled_swap,
};
use crate::config::{DaemonConfig, RunLength};
use crate::control::{ControlPort, OperatorRequest, StatusSnapshot, UserCommand};
use crate::pd::Gains;
use crate::plant::Plant;
use crate::remote::RemoteOperator;
use crate::schedule::{BASE_TICK_NS, JobOutcome, LetCell, Release, Scheduler};
use crate::supervisor::{
    CycleInput, MissStreak, Mode, OperatorSource, SkillOutput as Target, Supervisor,
};
use crate::telemetry::{OBSERVATION_SUMMARY_LEN, RecordTiming, TelemetryRecord, TelemetrySender};
use dribble_estimators::{BallEstimate, BallEstimator, RobotMotion};
use dribble_hal::clock::Clock;
use dribble_hal::{JOINT_COUNT, LowState, RobotSpec};
use dribble_skills::{HighLevelDecision, MAX_SKILLS, Signals, SkillOutput};
use std::time::{Duration, Instant};

/// The ports between the tasks: each written by one task, read by the others at their own
/// release (a value becomes visible at the writer's deadline or LET offset).
pub(super) struct Ports<'r> {
    /// IO → estimator, skill, high level: the state, the mode and the body motion.
    pub io: LetCell<Option<IoSnapshot>>,
    /// Estimator → IO (telemetry), skill, high level.
    pub ball: LetCell<BallEstimate>,
    /// Skill → IO: the targets.
    pub skill: LetCell<SkillPublication>,
    /// Skill → high level: the last two actions.
    pub action: LetCell<ActionPair>,
    /// High level → IO (telemetry), skill.
    pub high_level: LetCell<Option<HighLevelDecision>>,
    /// IO → telemetry: one record per IO period (owned by the caller, so a panic loses none).
    pub records: &'r mut RecordRing,
}

impl<'r> Ports<'r> {
    /// Empty ports; the skill port starts at `spec`'s default pose with the first skill's gains.
    pub fn new(spec: &RobotSpec, skills: &SkillSet, records: &'r mut RecordRing) -> Self {
        let initial_gains = skills.low[0]
            .manifest()
            .action
            .as_ref()
            .map_or(Gains::ZERO, |a| Gains {
                kp_nm_rad: a.kp,
                kd_nm_s_rad: a.kd,
            });
        Self {
            io: LetCell::new(None),
            ball: LetCell::new(BallEstimate {
                stamp_ns: 0,
                position_base_m: [0.0; 3],
                velocity_base_m_s: [0.0; 3],
                position_covariance_base_m2: [[0.0; 3]; 3],
                ball_seen: false,
            }),
            skill: LetCell::new(SkillPublication {
                target: Target {
                    position_rad: spec.default_position_rad,
                    gains: initial_gains,
                },
                skill: NATIVE_SKILL,
                observation: [0.0; OBSERVATION_SUMMARY_LEN],
                observation_len: 0,
            }),
            action: LetCell::new(ActionPair {
                last: [0.0; JOINT_COUNT],
                previous: [0.0; JOINT_COUNT],
            }),
            high_level: LetCell::new(None),
            records,
        }
    }
}

/// This tick, as every task sees it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Period {
    /// Tick number since start.
    pub tick_index: u64,
    /// The first tick's time, ns (the run's time zero).
    pub origin_ns: u64,
    /// This tick's time since the start, ns.
    pub elapsed_ns: u64,
    /// How late the loop woke for this tick, ns.
    pub wake_lateness_ns: u64,
    /// The stop sequence: when its damping ends and who asked (no skill output is used then).
    pub stop: Option<(u64, OperatorSource)>,
    /// The operator's velocity command.
    pub user_command: [f32; 3],
}

impl Period {
    /// Time since the run's start of a release, ns.
    fn since_start_ns(&self, r: &Release) -> u64 {
        r.release_ns - self.origin_ns
    }
}

/// Counters one task keeps and another reports (the IO task's records and status).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Counters {
    /// Skill switches.
    pub switches: u64,
    /// Hot swaps activated.
    pub swaps_activated: u64,
    /// The slot of the last swap ([`crate::telemetry::NO_SWAP`] before the first).
    pub swap_slot: u8,
    /// Policy steps that failed (the skill's or the high level's).
    pub step_errors: u64,
}

/// What a job may use besides its task's own state.
pub(super) struct JobContext<'c, 'r> {
    /// The daemon's configuration.
    pub config: &'c DaemonConfig,
    /// Completes the job (deadline bookkeeping; whether its output is published).
    pub sched: &'c mut Scheduler,
    /// The loop's clock.
    pub clock: &'c mut dyn Clock,
    /// The robot (or the simulator) behind the HAL.
    pub plant: &'c mut dyn Plant,
    /// The skills and the high level.
    pub skills: &'c mut SkillSet,
    /// The ports.
    pub ports: &'c mut Ports<'r>,
    /// This tick.
    pub period: &'c Period,
    /// Counters shared for reporting.
    pub counters: &'c mut Counters,
    /// The telemetry writer's queue.
    pub telemetry: &'c mut TelemetrySender,
    /// The hot-swap stager.
    pub swap: &'c mut SwapPort,
}

/// One task: created at start-up (its state allocated there), then one [`Task::process`] per
/// release, then its report is read by the loop.
pub(super) trait Task {
    /// Run the job released at `r`, which started at `start_ns` on the loop's clock; complete it
    /// with the scheduler and publish its output if the job was on time. Returns the time spent
    /// waiting for the bench (a scheduled swap's verdict), which is not the task's execution.
    fn process(&mut self, r: &Release, start_ns: u64, cx: &mut JobContext<'_, '_>) -> Duration;
}

/// The IO task: read the state, step the supervisor with the visible targets, write the
/// command, publish the snapshot, and record the period for telemetry and the status.
pub(super) struct IoTask {
    /// The supervisor (the operator's requests go to it between ticks).
    pub supervisor: Supervisor,
    /// The tasks whose miss streaks the supervisor sees: IO, estimator, skill.
    watched: [usize; 3],
    /// Build the status each period (someone takes it).
    wants_status: bool,
    status: Option<StatusSnapshot>,
    /// Records lost because the telemetry task fell behind.
    pub ring_overflow: u64,
}

impl IoTask {
    /// The task with its supervisor; `watched` are the IO, estimator and skill task indices.
    pub fn new(supervisor: Supervisor, watched: [usize; 3], wants_status: bool) -> Self {
        Self {
            supervisor,
            watched,
            wants_status,
            status: None,
            ring_overflow: 0,
        }
    }

    /// The status of the last IO job, once.
    pub fn take_status(&mut self) -> Option<StatusSnapshot> {
        self.status.take()
    }

    /// The longest current miss streak, named by its task (IO first on a tie).
    fn miss_streak(&self, sched: &Scheduler) -> MissStreak {
        self.watched
            .iter()
            .map(|&t| MissStreak::of(sched.tasks()[t].name, sched.stats(t).consecutive_misses))
            .reduce(|a, b| if b.consecutive > a.consecutive { b } else { a })
            .unwrap_or(MissStreak::NONE)
    }

    /// The period's telemetry record.
    fn record(&self, r: &Release, cx: &mut JobContext<'_, '_>, job: &IoJob) -> TelemetryRecord {
        let IoJob {
            state,
            command,
            visible,
            execution_ns: io_execution_ns,
            link,
        } = *job;
        let mode = self.supervisor.mode();
        let running = mode == Mode::Running;
        let sched = &*cx.sched;
        let misses: u64 = (0..sched.tasks().len())
            .map(|t| sched.stats(t).misses)
            .sum();
        let c = *cx.counters;
        TelemetryRecord {
            tick: cx.period.tick_index,
            stamp_ns: cx.period.elapsed_ns,
            mode: mode as u8,
            fault: self.supervisor.last_fault().map_or(0, |f| f.code()),
            skill: if running { visible.skill } else { NATIVE_SKILL },
            observation_len: if running { visible.observation_len } else { 0 },
            swap_slot: c.swap_slot,
            swaps: c.swaps_activated.min(u64::from(u16::MAX)) as u16,
            drops_before: 0,
            state: state.unwrap_or(LowState::zeroed(0)),
            observation: if running {
                visible.observation
            } else {
                [0.0; OBSERVATION_SUMMARY_LEN]
            },
            command,
            timing: RecordTiming {
                wake_lateness_ns: cx.period.wake_lateness_ns,
                io_execution_ns,
                deadline_misses: misses as u32,
                skipped_ticks: sched.skipped_ticks() as u32,
            },
            estimate: estimate_record(
                &cx.ports.ball.read(r.release_ns),
                cx.ports.high_level.read(r.release_ns).as_ref(),
            ),
            truth: cx.plant.truth(),
            link: link.unwrap_or_default(),
        }
    }

    fn build_status(&mut self, cx: &JobContext<'_, '_>, record: &TelemetryRecord, job: &IoJob) {
        let mut status = StatusSnapshot {
            time_ns: record.stamp_ns,
            mode: self.supervisor.mode(),
            last_fault_code: record.fault,
            active_skill: record.skill,
            user_command: UserCommand::from_array(cx.period.user_command),
            skill_switches: cx.counters.switches,
            telemetry_dropped: cx.telemetry.dropped() + self.ring_overflow,
            link: job.link,
            ..StatusSnapshot::EMPTY
        };
        status.set_tasks(cx.sched);
        self.status = Some(status);
    }
}

/// What one IO job read, sent and measured, for its record and the status.
#[derive(Clone, Copy)]
struct IoJob {
    state: Option<LowState>,
    command: dribble_hal::LowCommand,
    visible: SkillPublication,
    execution_ns: u64,
    link: Option<crate::control::LinkCounts>,
}

impl Task for IoTask {
    fn process(&mut self, r: &Release, start_ns: u64, cx: &mut JobContext<'_, '_>) -> Duration {
        let state = cx.plant.read_state().ok();
        let motion = cx.plant.body_motion();
        let visible = cx.ports.skill.read(r.release_ns);
        let misses = self.miss_streak(cx.sched);
        let command = self.supervisor.step(&CycleInput {
            now_ns: r.release_ns,
            state: state.as_ref(),
            skill: &visible.target,
            misses,
        });
        // A failed write is a stale command on the robot, which its own watchdog and the next
        // period handle; the supervisor sees the link through the state.
        let _ = cx.plant.write_command(&command);
        let mode = self.supervisor.mode();
        let end_ns = cx.clock.now_ns();
        if cx.sched.complete(r, start_ns, end_ns) == JobOutcome::Published
            && let Some(state) = state
        {
            let snapshot = IoSnapshot {
                state,
                mode,
                motion,
            };
            cx.ports.io.publish(r, Some(snapshot));
        }
        let job = IoJob {
            state,
            command,
            visible,
            execution_ns: end_ns - start_ns,
            link: cx.plant.link_counts(),
        };
        let record = self.record(r, cx, &job);
        if cx.ports.records.is_full() {
            cx.ports.records.pop_front();
            self.ring_overflow += 1;
        }
        let _ = cx.ports.records.push_back(record);
        if self.wants_status {
            self.build_status(cx, &record, &job);
        }
        Duration::ZERO
    }
}

/// The estimator task: the ball filter over the detections that arrived, in the robot's
/// motion frame from the IO snapshot.
pub(super) struct EstimatorTask {
    filter: BallEstimator,
    /// Detections taken from the HAL.
    pub detections: u64,
    /// Estimates published.
    pub estimates: u64,
    /// Of those, with the ball seen.
    pub seen: u64,
}

impl EstimatorTask {
    /// The task around its filter.
    pub fn new(filter: BallEstimator) -> Self {
        Self {
            filter,
            detections: 0,
            estimates: 0,
            seen: 0,
        }
    }
}

impl Task for EstimatorTask {
    fn process(&mut self, r: &Release, start_ns: u64, cx: &mut JobContext<'_, '_>) -> Duration {
        let snapshot = cx.ports.io.read(r.release_ns);
        if let Some(source) = cx.plant.detections() {
            while let Some(d) = source.poll_detection() {
                self.filter.push_detection(&d);
                self.detections += 1;
            }
        }
        let estimate = snapshot.map(|io| {
            let motion = RobotMotion::from_imu(
                io.state.imu,
                io.motion.velocity_heading_m_s,
                io.motion.base_height_m,
            );
            self.filter.step(r.release_ns, &motion)
        });
        if cx.sched.complete(r, start_ns, cx.clock.now_ns()) == JobOutcome::Published
            && let Some(estimate) = estimate
        {
            self.estimates += 1;
            self.seen += u64::from(estimate.ball_seen);
            cx.ports.ball.publish(r, estimate);
        }
        Duration::ZERO
    }
}

/// The skill task: activate swaps at the period boundary, arbitrate the high level's choice,
/// step the active skill (the others observe), publish its targets at the skill's LET offset.
pub(super) struct SkillTask {
    signals: Signals,
    imu_position_m: [f64; 3],
    /// The active skill.
    pub active: usize,
    /// Whether the last skill job ran (Running): the next one enters or keeps.
    pub was_running: bool,
    /// Steps per skill.
    pub usage: [u64; MAX_SKILLS],
    /// The first switches: (time since start ns, from, to).
    pub switch_log: heapless::Vec<(u64, usize, usize), SWITCH_LOG_LEN>,
    /// The next of the bench's scheduled swaps.
    next_scheduled: usize,
}

impl SkillTask {
    /// The task for a robot whose IMU sits at `imu_position_m` in the base frame.
    pub fn new(imu_position_m: [f64; 3]) -> Self {
        Self {
            signals: Signals::ZERO,
            imu_position_m,
            active: 0,
            was_running: false,
            usage: [0; MAX_SKILLS],
            switch_log: heapless::Vec::new(),
            next_scheduled: 0,
        }
    }

    /// Swaps take effect here, at a skill-period boundary, before arbitration. Returns the time
    /// waited for a scheduled swap's verdict (the bench's, not the task's).
    fn apply_swaps(&mut self, r: &Release, cx: &mut JobContext<'_, '_>) -> Duration {
        let at_ns = cx.period.since_start_ns(r);
        let mut waited = Duration::ZERO;
        if let Some(due) = cx.config.bench.swaps.get(self.next_scheduled)
            && at_ns >= (due.at_s * 1e9).round() as u64
        {
            self.next_scheduled += 1;
            let started = Instant::now();
            // Virtual time only (checked at start-up): the bench path may allocate and block;
            // it waits for the verdict so the run stays deterministic.
            if let Some((ticket, staged)) = scheduled_swap(cx.swap, due, at_ns)
                && let Some(slot) = activate(cx.skills, staged, &mut cx.swap.handle, at_ns)
            {
                cx.counters.swaps_activated += 1;
                cx.counters.swap_slot = slot as u8;
                // ... and for the reaper to drop the replaced version, so memory and the
                // history are settled at the same point of every run.
                cx.swap.wait_recorded(ticket);
            }
            waited = started.elapsed();
        }
        while let Some(staged) = cx.swap.handle.take_ready() {
            if let Some(slot) = activate(cx.skills, staged, &mut cx.swap.handle, at_ns) {
                cx.counters.swaps_activated += 1;
                cx.counters.swap_slot = slot as u8;
            }
        }
        waited
    }

    /// Follow the visible choice: enter (reset) or switch (bumpless) or keep.
    fn arbitrate(&mut self, r: &Release, cx: &mut JobContext<'_, '_>, chosen: Option<usize>) {
        let choice = arbitrate(self.active, chosen, cx.skills.low.len(), self.was_running);
        match choice {
            Arbitration::Enter(i) => {
                self.signals.last_action = [0.0; JOINT_COUNT];
                self.signals.previous_action = [0.0; JOINT_COUNT];
                cx.skills.low[i].reset();
            }
            Arbitration::Switch { from, to } => {
                if self.switch_log.len() < SWITCH_LOG_LEN {
                    let _ = self
                        .switch_log
                        .push((cx.period.since_start_ns(r), from, to));
                }
                cx.counters.switches += 1;
                // No reset: inactive skills observe every period (below), so the new skill's
                // history is current and the switch is bumpless.
            }
            Arbitration::Keep(_) => {}
        }
        self.active = choice.active();
        self.was_running = true;
    }

    /// Step the active skill on `io` and the visible estimates; the others observe.
    fn step(
        &mut self,
        r: &Release,
        cx: &mut JobContext<'_, '_>,
        io: &IoSnapshot,
        decision: Option<HighLevelDecision>,
    ) -> SkillPublication {
        let ball = cx.ports.ball.read(r.release_ns);
        self.arbitrate(r, cx, decision.map(|d| d.skill_index));
        let user_command = cx.period.user_command;
        fill_signals(
            &mut self.signals,
            io,
            &ball,
            user_command,
            self.imu_position_m,
        );
        self.signals.high_level_command =
            decision.map_or([0.0; dribble_skills::COMMAND_DIMS], |d| d.command);
        let skill = &mut cx.skills.low[self.active];
        let action = match skill.step(&self.signals) {
            Ok(SkillOutput::Action(a)) => Some(*a),
            Ok(_) | Err(_) => None,
        };
        self.usage[self.active] += 1;
        let (observation, observation_len) = observation_summary(skill);
        for (i, other) in cx.skills.low.iter_mut().enumerate() {
            if i != self.active {
                other.observe(&self.signals);
            }
        }
        let target = match action {
            Some(a) => {
                self.signals.push_action(&a.raw_sdk);
                Target {
                    position_rad: a.position_rad,
                    gains: Gains {
                        kp_nm_rad: a.kp_nm_rad[0],
                        kd_nm_s_rad: a.kd_nm_s_rad[0],
                    },
                }
            }
            None => {
                // A failed step publishes non-finite targets: the supervisor holds the last
                // finite ones and goes to Damping (ARCHITECTURE.md §5).
                cx.counters.step_errors += 1;
                Target {
                    position_rad: [f64::NAN; JOINT_COUNT],
                    gains: cx.ports.skill.read(r.release_ns).target.gains,
                }
            }
        };
        SkillPublication {
            target,
            skill: self.active as u8,
            observation,
            observation_len,
        }
    }
}

impl Task for SkillTask {
    fn process(&mut self, r: &Release, start_ns: u64, cx: &mut JobContext<'_, '_>) -> Duration {
        let waited = self.apply_swaps(r, cx);
        let snapshot = cx.ports.io.read(r.release_ns);
        let decision = cx.ports.high_level.read(r.release_ns);
        // Once the stop sequence has begun no skill output can be used: no job runs.
        let publication = match snapshot {
            Some(io) if io.mode == Mode::Running && cx.period.stop.is_none() => {
                Some(self.step(r, cx, &io, decision))
            }
            _ => {
                self.was_running = false;
                None
            }
        };
        if cx.sched.complete(r, start_ns, cx.clock.now_ns()) == JobOutcome::Published
            && let Some(p) = publication
        {
            let offset_ns = cx.skills.output_offset_ns[usize::from(p.skill)];
            cx.ports.skill.publish_at(r, r.release_ns + offset_ns, p);
            let actions = ActionPair {
                last: self.signals.last_action,
                previous: self.signals.previous_action,
            };
            cx.ports.action.publish(r, actions);
        }
        waited
    }
}

/// The high-level task: the actor's (or the fixed skill's) choice and command from the IO
/// snapshot, the ball estimate and the skill's last actions.
pub(super) struct HighLevelTask {
    signals: Signals,
    imu_position_m: [f64; 3],
}

impl HighLevelTask {
    /// The task for a robot whose IMU sits at `imu_position_m` in the base frame.
    pub fn new(imu_position_m: [f64; 3]) -> Self {
        Self {
            signals: Signals::ZERO,
            imu_position_m,
        }
    }

    fn decide(
        &mut self,
        r: &Release,
        cx: &mut JobContext<'_, '_>,
        io: &IoSnapshot,
    ) -> Option<HighLevelDecision> {
        let ball = cx.ports.ball.read(r.release_ns);
        let actions = cx.ports.action.read(r.release_ns);
        let user_command = cx.period.user_command;
        fill_signals(
            &mut self.signals,
            io,
            &ball,
            user_command,
            self.imu_position_m,
        );
        self.signals.last_action = actions.last;
        self.signals.previous_action = actions.previous;
        match &mut cx.skills.high_level {
            HighLevelSource::Fixed(d) => Some(*d.at(r.release_ns)),
            HighLevelSource::Actor(actor) => match actor.step(&self.signals) {
                Ok(SkillOutput::HighLevel(d)) => Some(*d),
                Ok(_) | Err(_) => {
                    // Hold the last decision.
                    cx.counters.step_errors += 1;
                    None
                }
            },
        }
    }
}

impl Task for HighLevelTask {
    fn process(&mut self, r: &Release, start_ns: u64, cx: &mut JobContext<'_, '_>) -> Duration {
        let snapshot = cx.ports.io.read(r.release_ns);
        let decision = match snapshot {
            Some(io)
                if matches!(io.mode, Mode::StandUp | Mode::Running) && cx.period.stop.is_none() =>
            {
                self.decide(r, cx, &io)
            }
            _ => None,
        };
        if cx.sched.complete(r, start_ns, cx.clock.now_ns()) == JobOutcome::Published
            && let Some(d) = decision
        {
            cx.ports.high_level.publish(r, Some(d));
        }
        Duration::ZERO
    }
}

/// The telemetry task: hand the IO records whose output is visible at this release (LET) to
/// the log writer.
pub(super) struct TelemetryTask;

impl Task for TelemetryTask {
    fn process(&mut self, r: &Release, start_ns: u64, cx: &mut JobContext<'_, '_>) -> Duration {
        let visible_before_ns = cx.period.since_start_ns(r);
        while cx
            .ports
            .records
            .front()
            .is_some_and(|rec| rec.stamp_ns < visible_before_ns)
        {
            if let Some(rec) = cx.ports.records.pop_front() {
                cx.telemetry.record(rec);
            }
        }
        cx.sched.complete(r, start_ns, cx.clock.now_ns());
        Duration::ZERO
    }
}

/// What steers the run between ticks: the stop sequence (a signal or the run length), the
/// operator's requests (embedding caller, remote controller, control socket) and the automatic
/// stand-up after the timed Passive.
pub(super) struct OperatorInputs {
    remote: RemoteOperator,
    passive_ns: Option<u64>,
    total_ticks: Option<u64>,
    stop_damping_ns: u64,
    stand_up_requested: bool,
    /// When the stop sequence's damping ends, and who asked for the stop.
    pub stop: Option<(u64, OperatorSource)>,
    /// The mode when the stop began.
    pub mode_at_stop: Option<Mode>,
    /// Requests refused (by the supervisor, or because the daemon is stopping).
    pub refusals: u64,
    /// The operator's velocity command.
    pub user_command: [f32; 3],
}

impl OperatorInputs {
    /// Per `config`: its run length, timed Passive and stop damping.
    pub fn new(config: &DaemonConfig) -> Self {
        Self {
            remote: RemoteOperator::default(),
            passive_ns: config
                .stand_up()
                .after_s()
                .map(|s| (s * 1e9).round() as u64),
            total_ticks: match config.run_length() {
                RunLength::Seconds(d) => Some(((d * 1e9).round() as u64).div_ceil(BASE_TICK_NS)),
                RunLength::UntilStopped => None,
            },
            stop_damping_ns: (config.stop_damping_s * 1e9).round() as u64,
            stand_up_requested: false,
            stop: None,
            mode_at_stop: None,
            refusals: 0,
            user_command: config.user_command,
        }
    }

    /// The stop sequence: Damping for `stop_damping_s`, then Passive for one last IO period.
    pub fn stop_sequence(
        &mut self,
        sup: &mut Supervisor,
        now_ns: u64,
        tick_index: u64,
        stop_requested: bool,
    ) {
        if self.stop.is_none() {
            let source = if stop_requested {
                Some(OperatorSource::Signal)
            } else if self.total_ticks.is_some_and(|n| tick_index >= n) {
                Some(OperatorSource::Duration)
            } else {
                None
            };
            if let Some(source) = source {
                self.mode_at_stop = Some(sup.mode());
                let _ = sup.request(now_ns, Mode::Damping, source);
                self.stop = Some((now_ns + self.stop_damping_ns, source));
            }
        }
        if let Some((at, source)) = self.stop
            && now_ns >= at
        {
            let _ = sup.request(now_ns, Mode::Passive, source);
        }
    }

    /// A request from the embedding caller.
    pub fn caller_request(&mut self, sup: &mut Supervisor, now_ns: u64, request: OperatorRequest) {
        if self.stop.is_some()
            || apply_operator(sup, now_ns, request, &mut self.user_command).is_err()
        {
            self.refusals += 1;
        }
    }

    /// The remote controller's chord, if any.
    pub fn remote(&mut self, sup: &mut Supervisor, now_ns: u64, plant: &mut dyn Plant) {
        if self.stop.is_none()
            && let Some(mode) = plant
                .remote()
                .and_then(|source| source.poll_remote())
                .and_then(|input| self.remote.request(&input))
            && sup
                .request(now_ns, mode, OperatorSource::RemoteController)
                .is_err()
        {
            self.refusals += 1;
        }
    }

    /// Every request waiting on the control socket; mode requests get their verdict.
    pub fn control_socket(&mut self, sup: &mut Supervisor, now_ns: u64, port: &mut ControlPort) {
        while let Some(request) = port.try_request() {
            let verdict = match (request, self.stop) {
                // Stopping: Damping (an e-stop) is where the run already is.
                (OperatorRequest::Mode(to), Some(_)) if to != Mode::Damping => {
                    Err(crate::supervisor::TransitionRefused {
                        from: sup.mode(),
                        to,
                        reason: ": the daemon is stopping",
                    })
                }
                _ => apply_operator(sup, now_ns, request, &mut self.user_command),
            };
            if verdict.is_err() {
                self.refusals += 1;
            }
            if matches!(request, OperatorRequest::Mode(_)) {
                port.report_mode_result(verdict);
            }
        }
    }

    /// After the timed Passive, stand up; once standing, run.
    pub fn automatic_modes(&mut self, sup: &mut Supervisor, now_ns: u64, elapsed_ns: u64) {
        if !self.stand_up_requested
            && self.stop.is_none()
            && self.passive_ns.is_some_and(|p| elapsed_ns >= p)
            && sup.mode() == Mode::Passive
        {
            // Refused only before the first state; asked again next tick then.
            self.stand_up_requested = sup
                .request(now_ns, Mode::StandUp, OperatorSource::Runtime)
                .is_ok();
        }
        if sup.mode() == Mode::StandUp && sup.stand_up_complete(now_ns) {
            let _ = sup.request(now_ns, Mode::Running, OperatorSource::Runtime);
        }
    }

    /// Whether the stop sequence has run its course (Passive after the damping).
    pub fn stopped(&self, now_ns: u64, mode: Mode) -> bool {
        self.stop.is_some_and(|(at, _)| now_ns >= at) && mode == Mode::Passive
    }
}
