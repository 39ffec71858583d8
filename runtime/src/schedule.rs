//! Timing: the task set, exact response-time analysis, the two clocks and the release loop.
//!
//! The runtime's work is split into periodic tasks (ARCHITECTURE.md §4): IO/safety every 2 ms, the
//! ball estimator and the active skill every 20 ms, the high-level policy every 100 ms and
//! telemetry at the lowest priority. Periods are harmonic multiples of one base tick, so one
//! loop that wakes every tick and releases the tasks whose period starts at that tick, in
//! rate-monotonic order, serves them all.
//!
//! Data between tasks follows logical-execution-time (LET) semantics: a job reads its inputs at
//! its release and its output becomes visible at release + deadline ([`LetCell`]). A job that
//! finishes after its deadline publishes nothing ([`JobOutcome::Missed`]) and the miss is
//! counted; a release that fell in skipped periods counts as a miss too. The supervisor turns
//! consecutive misses into damping.
//!
//! The loop is the same for both clocks of `dribble_hal::clock` ([`Clock`]):
//! [`MonotonicClock`](dribble_hal::clock::MonotonicClock) sleeps to absolute deadlines with
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`,
//! [`VirtualClock`](dribble_hal::clock::VirtualClock) jumps and calls back so the simulator can
//! step physics in lock-step. With the virtual clock no
//! time passes while a job runs, so every job meets its deadline and runs are deterministic.
//!
//! Jobs released at one tick run one after another in priority order on the calling thread
//! (a non-preemptive cyclic executive); [`response_time_analysis`] bounds that executive,
//! blocking by a lower-priority job included, and the scheduler measures what each job really
//! took.

use dribble_hal::clock::Clock;
use std::fmt;

/// Most tasks a [`Scheduler`] handles; fixed so per-tick bookkeeping needs no allocation.
pub const MAX_TASKS: usize = 8;

/// The base tick: the IO/safety period, 2 ms (500 Hz, the Go2's low-level rate).
pub const BASE_TICK_NS: u64 = 2_000_000;
/// The skill and estimator period, 20 ms (50 Hz).
pub const SKILL_PERIOD_NS: u64 = 20_000_000;
/// The high-level policy and telemetry period, 100 ms (10 Hz).
pub const HIGH_LEVEL_PERIOD_NS: u64 = 100_000_000;

/// One periodic task: what response-time analysis and the scheduler need to know.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskSpec {
    /// Name used in tables and logs.
    pub name: &'static str,
    /// Release period, ns.
    pub period_ns: u64,
    /// Relative deadline and LET output offset, ns (0 < deadline ≤ period).
    pub deadline_ns: u64,
    /// Worst-case execution time, ns (measured, or an estimate before measuring).
    pub wcet_ns: u64,
}

impl TaskSpec {
    /// A task whose output offset equals its period (the plain LET case).
    pub const fn implicit(name: &'static str, period_ns: u64, wcet_ns: u64) -> Self {
        Self {
            name,
            period_ns,
            deadline_ns: period_ns,
            wcet_ns,
        }
    }
}

/// The dribble-rt task set with the given execution times (ns), in rate-monotonic order:
/// `io` (2 ms), `estimator` (20 ms, before the skill that reads its output), `skill` (20 ms),
/// `high_level` (100 ms), `telemetry` (100 ms, lowest). Deadlines equal periods.
pub const fn dribble_tasks(
    io_wcet_ns: u64,
    estimator_wcet_ns: u64,
    skill_wcet_ns: u64,
    high_level_wcet_ns: u64,
    telemetry_wcet_ns: u64,
) -> [TaskSpec; 5] {
    [
        TaskSpec::implicit("io", BASE_TICK_NS, io_wcet_ns),
        TaskSpec::implicit("estimator", SKILL_PERIOD_NS, estimator_wcet_ns),
        TaskSpec::implicit("skill", SKILL_PERIOD_NS, skill_wcet_ns),
        TaskSpec::implicit("high_level", HIGH_LEVEL_PERIOD_NS, high_level_wcet_ns),
        TaskSpec::implicit("telemetry", HIGH_LEVEL_PERIOD_NS, telemetry_wcet_ns),
    ]
}

/// Why a task set cannot be scheduled by the tick loop.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    /// No tasks, or more than [`MAX_TASKS`].
    #[error("a task set needs 1..={MAX_TASKS} tasks, got {0}")]
    TaskCount(usize),
    /// The base tick is zero.
    #[error("the base tick must be positive")]
    ZeroTick,
    /// A period is not a positive multiple of the base tick.
    #[error(
        "task {task}: period {period_ns} ns is not a positive multiple of the {tick_ns} ns tick"
    )]
    PeriodNotTickMultiple {
        /// The task.
        task: &'static str,
        /// Its period, ns.
        period_ns: u64,
        /// The base tick, ns.
        tick_ns: u64,
    },
    /// Two periods do not divide one another.
    #[error("periods are not harmonic: {a} ({a_ns} ns) and {b} ({b_ns} ns)")]
    NotHarmonic {
        /// One task.
        a: &'static str,
        /// Its period, ns.
        a_ns: u64,
        /// The other task.
        b: &'static str,
        /// Its period, ns.
        b_ns: u64,
    },
    /// A deadline outside (0, period].
    #[error("task {task}: deadline {deadline_ns} ns must be in (0, {period_ns}] ns")]
    Deadline {
        /// The task.
        task: &'static str,
        /// Its deadline, ns.
        deadline_ns: u64,
        /// Its period, ns.
        period_ns: u64,
    },
}

/// Indices of `tasks` in rate-monotonic priority order: shorter period first, ties in declared
/// order. One function serves the analysis and the scheduler so they can never disagree.
fn rate_monotonic_order(tasks: &[TaskSpec]) -> heapless::Vec<usize, MAX_TASKS> {
    let mut order: heapless::Vec<usize, MAX_TASKS> = (0..tasks.len().min(MAX_TASKS)).collect();
    order.sort_by_key(|&i| (tasks[i].period_ns, i));
    order
}

/// One row of a response-time analysis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtaRow {
    /// The task.
    pub task: TaskSpec,
    /// Worst-case response time, ns; when unschedulable, the first iterate beyond the deadline.
    pub response_ns: u64,
    /// Whether `response_ns` ≤ deadline.
    pub schedulable: bool,
}

/// The result of [`response_time_analysis`], rows in priority order (highest first).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtaTable {
    /// One row per task, highest priority first.
    pub rows: Vec<RtaRow>,
}

impl RtaTable {
    /// Whether every task meets its deadline.
    pub fn all_schedulable(&self) -> bool {
        self.rows.iter().all(|r| r.schedulable)
    }

    /// Total utilisation Σ C/T.
    pub fn utilization(&self) -> f64 {
        self.rows
            .iter()
            .map(|r| r.task.wcet_ns as f64 / r.task.period_ns as f64)
            .sum()
    }
}

impl fmt::Display for RtaTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<12} {:>10} {:>10} {:>10} {:>10}  schedulable",
            "task", "T_ms", "D_ms", "C_us", "R_us"
        )?;
        for row in &self.rows {
            writeln!(
                f,
                "{:<12} {:>10.3} {:>10.3} {:>10.1} {:>10.1}  {}",
                row.task.name,
                row.task.period_ns as f64 / 1e6,
                row.task.deadline_ns as f64 / 1e6,
                row.task.wcet_ns as f64 / 1e3,
                row.response_ns as f64 / 1e3,
                if row.schedulable { "yes" } else { "NO" }
            )?;
        }
        write!(f, "utilization {:.3}", self.utilization())
    }
}

/// Response-time analysis for the loop as it runs: fixed rate-monotonic priorities,
/// **non-preemptive** (one thread runs every released job to completion, so a job that started
/// just before a higher-priority release blocks it). The start time of a job of task `i` is the
/// least fixed point of `w_i = B_i + Σ_{j ∈ hp(i)} (⌊w_i / T_j⌋ + 1) C_j` and its response time
/// `R_i = w_i + C_i`, with the blocking `B_i = max(C_i, max_{k ∈ lp(i)} C_k)`: the sufficient
/// form of Davis, Burns, Bril & Lukkien (2007), which stays safe when a task's own previous job
/// pushes the next one. Iterated from `B_i + Σ_{j ∈ hp(i)} C_j` and stopped as soon as
/// `R_i` exceeds the deadline. Start-up only (it allocates the table).
pub fn response_time_analysis(tasks: &[TaskSpec]) -> RtaTable {
    let mut by_priority: Vec<TaskSpec> = tasks.to_vec();
    // A stable sort by period is exactly the rate-monotonic order with declared tie-breaks.
    by_priority.sort_by_key(|t| t.period_ns);
    let rows = (0..by_priority.len())
        .map(|i| non_preemptive_response(&by_priority, i))
        .collect();
    RtaTable { rows }
}

/// The row of task `i` of `by_priority` (highest priority first).
fn non_preemptive_response(by_priority: &[TaskSpec], i: usize) -> RtaRow {
    let (higher, rest) = by_priority.split_at(i);
    let task = rest[0];
    let blocking_ns = rest.iter().map(|t| t.wcet_ns).max().unwrap_or(0);
    let start_after = |w_ns: u64| -> u64 {
        blocking_ns
            + higher
                .iter()
                .map(|t| (w_ns / t.period_ns.max(1) + 1) * t.wcet_ns)
                .sum::<u64>()
    };
    let mut start_ns = start_after(0);
    loop {
        let response_ns = start_ns + task.wcet_ns;
        if response_ns > task.deadline_ns {
            return RtaRow {
                task,
                response_ns,
                schedulable: false,
            };
        }
        let next_ns = start_after(start_ns);
        if next_ns == start_ns {
            return RtaRow {
                task,
                response_ns,
                schedulable: true,
            };
        }
        start_ns = next_ns;
    }
}

/// One job released at a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Release {
    /// Index of the task in the scheduler's priority order ([`Scheduler::tasks`]).
    pub task: usize,
    /// Which job of the task this is (release time / period since start).
    pub job_index: u64,
    /// Logical release time, ns: inputs are the snapshot at this instant.
    pub release_ns: u64,
    /// Absolute deadline, ns: the output becomes visible exactly then.
    pub deadline_ns: u64,
}

/// What a tick releases, highest priority first.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Tick number since start (skipped ticks included).
    pub index: u64,
    /// Logical time of the tick, ns.
    pub tick_ns: u64,
    /// When the loop actually woke, ns.
    pub woke_ns: u64,
    /// Whole periods skipped just before this tick (overrun).
    pub skipped_ticks: u64,
    /// Released jobs in rate-monotonic order.
    pub releases: heapless::Vec<Release, MAX_TASKS>,
}

/// Whether a finished job may publish.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JobOutcome {
    /// Finished by its deadline: publish at the deadline.
    Published,
    /// Finished late: publish nothing this period.
    Missed,
}

/// Per-task counters, updated without allocation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TaskStats {
    /// Jobs released, those lost in skipped periods included.
    pub releases: u64,
    /// Jobs that missed their deadline, skipped releases included.
    pub misses: u64,
    /// Misses since the last job that met its deadline.
    pub consecutive_misses: u32,
    /// Releases lost in skipped periods.
    pub skipped_releases: u64,
    /// Longest measured execution time, ns.
    pub max_execution_ns: u64,
}

/// Wake-up lateness histogram with 1 µs bins up to 20 ms (larger values land in the last bin;
/// the maximum is kept exactly). Allocated once at construction.
#[derive(Clone, Debug)]
pub struct JitterHistogram {
    bins: Box<[u32]>,
    count: u64,
    max_ns: u64,
}

/// Width of one [`JitterHistogram`] bin, ns.
const JITTER_BIN_NS: u64 = 1_000;
/// Number of [`JitterHistogram`] bins.
const JITTER_BINS: usize = 20_000;

/// Percentiles of the loop's wake-up lateness (actual wake − the tick it slept for, so an
/// overrun counts in full), ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct JitterSummary {
    /// Samples.
    pub count: u64,
    /// Median, ns (upper edge of its 1 µs bin).
    pub p50_ns: u64,
    /// 99th percentile, ns (upper edge of its 1 µs bin).
    pub p99_ns: u64,
    /// Maximum, ns (exact).
    pub max_ns: u64,
}

impl fmt::Display for JitterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "over {} samples: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
            self.count,
            self.p50_ns as f64 / 1e3,
            self.p99_ns as f64 / 1e3,
            self.max_ns as f64 / 1e3
        )
    }
}

impl Default for JitterHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl JitterHistogram {
    /// An empty histogram (allocates its bins once, here).
    pub fn new() -> Self {
        Self {
            bins: vec![0; JITTER_BINS].into_boxed_slice(),
            count: 0,
            max_ns: 0,
        }
    }

    /// Count one sample, ns. Allocation-free.
    pub fn record(&mut self, lateness_ns: u64) {
        let bin = ((lateness_ns / JITTER_BIN_NS) as usize).min(JITTER_BINS - 1);
        self.bins[bin] = self.bins[bin].saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(lateness_ns);
    }

    fn percentile_ns(&self, fraction: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((self.count as f64 * fraction).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return ((i as u64 + 1) * JITTER_BIN_NS).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// p50, p99 and max.
    pub fn summary(&self) -> JitterSummary {
        JitterSummary {
            count: self.count,
            p50_ns: self.percentile_ns(0.50),
            p99_ns: self.percentile_ns(0.99),
            max_ns: self.max_ns,
        }
    }
}

/// The release loop: wakes every base tick on a [`Clock`], skips and counts whole periods on
/// overrun, releases jobs in rate-monotonic order and judges their completion.
#[derive(Clone, Debug)]
pub struct Scheduler {
    tasks: heapless::Vec<TaskSpec, MAX_TASKS>,
    period_ticks: heapless::Vec<u64, MAX_TASKS>,
    stats: [TaskStats; MAX_TASKS],
    tick_ns: u64,
    origin_ns: Option<u64>,
    next_index: u64,
    skipped_ticks: u64,
    jitter: JitterHistogram,
}

impl Scheduler {
    /// A scheduler for `tasks` on a base tick of `tick_ns`. Checks that periods are harmonic
    /// multiples of the tick and deadlines lie in (0, period]. Tasks are kept in rate-monotonic
    /// order; [`Release::task`] indexes that order.
    pub fn new(tasks: &[TaskSpec], tick_ns: u64) -> Result<Self, ScheduleError> {
        if tasks.is_empty() || tasks.len() > MAX_TASKS {
            return Err(ScheduleError::TaskCount(tasks.len()));
        }
        if tick_ns == 0 {
            return Err(ScheduleError::ZeroTick);
        }
        for t in tasks {
            if t.period_ns == 0 || !t.period_ns.is_multiple_of(tick_ns) {
                return Err(ScheduleError::PeriodNotTickMultiple {
                    task: t.name,
                    period_ns: t.period_ns,
                    tick_ns,
                });
            }
            if t.deadline_ns == 0 || t.deadline_ns > t.period_ns {
                return Err(ScheduleError::Deadline {
                    task: t.name,
                    deadline_ns: t.deadline_ns,
                    period_ns: t.period_ns,
                });
            }
        }
        let ordered: heapless::Vec<TaskSpec, MAX_TASKS> = rate_monotonic_order(tasks)
            .iter()
            .map(|&i| tasks[i])
            .collect();
        for pair in ordered.windows(2) {
            if !pair[1].period_ns.is_multiple_of(pair[0].period_ns) {
                return Err(ScheduleError::NotHarmonic {
                    a: pair[0].name,
                    a_ns: pair[0].period_ns,
                    b: pair[1].name,
                    b_ns: pair[1].period_ns,
                });
            }
        }
        Ok(Self {
            period_ticks: ordered.iter().map(|t| t.period_ns / tick_ns).collect(),
            tasks: ordered,
            stats: [TaskStats::default(); MAX_TASKS],
            tick_ns,
            origin_ns: None,
            next_index: 0,
            skipped_ticks: 0,
            jitter: JitterHistogram::new(),
        })
    }

    /// Start the time line at `origin_ns` instead of at the first [`Scheduler::next_tick`]:
    /// schedulers on several threads (one per rate, for preemption on the wall clock) then
    /// share one release grid.
    pub fn with_origin_ns(mut self, origin_ns: u64) -> Self {
        self.origin_ns = Some(origin_ns);
        self
    }

    /// The tasks in priority order (highest first), with their configured execution times.
    pub fn tasks(&self) -> &[TaskSpec] {
        &self.tasks
    }

    /// Index of the task named `name` in priority order.
    pub fn task_index(&self, name: &str) -> Option<usize> {
        self.tasks.iter().position(|t| t.name == name)
    }

    /// Counters of task `task` (priority-order index).
    pub fn stats(&self, task: usize) -> TaskStats {
        self.stats[task]
    }

    /// Whole ticks skipped on overrun since start.
    pub fn skipped_ticks(&self) -> u64 {
        self.skipped_ticks
    }

    /// Wake-up lateness percentiles since start.
    pub fn jitter(&self) -> JitterSummary {
        self.jitter.summary()
    }

    /// The task set with each task's measured worst-case execution time in place of the
    /// configured one (tasks never run keep theirs), ready for [`response_time_analysis`].
    pub fn measured_tasks(&self) -> heapless::Vec<TaskSpec, MAX_TASKS> {
        self.tasks
            .iter()
            .zip(self.stats.iter())
            .map(|(t, s)| TaskSpec {
                wcet_ns: if s.releases > s.skipped_releases {
                    s.max_execution_ns
                } else {
                    t.wcet_ns
                },
                ..*t
            })
            .collect()
    }

    /// Wait for the next tick and return its releases. The first call starts the time line at
    /// the clock's current time without sleeping. When the loop wakes a whole tick or more
    /// late, the fully elapsed ticks are skipped (their releases counted as misses) and the
    /// tick whose period is still running is released, late. Allocation-free.
    pub fn next_tick<C: Clock + ?Sized>(&mut self, clock: &mut C) -> Tick {
        let origin_ns = *self.origin_ns.get_or_insert_with(|| clock.now_ns());
        let target_index = self.next_index;
        let target_ns = origin_ns + target_index * self.tick_ns;
        clock.sleep_until(target_ns);
        let woke_ns = clock.now_ns();
        let skipped = woke_ns.saturating_sub(target_ns) / self.tick_ns;
        let index = target_index + skipped;
        if skipped > 0 {
            self.skipped_ticks += skipped;
            for (i, &p) in self.period_ticks.iter().enumerate() {
                // Releases at multiples of p in [target_index, index).
                let lost = index.div_ceil(p) - target_index.div_ceil(p);
                let s = &mut self.stats[i];
                s.skipped_releases += lost;
                s.misses += lost;
                s.releases += lost;
                s.consecutive_misses = s.consecutive_misses.saturating_add(lost as u32);
            }
        }
        let tick_ns = origin_ns + index * self.tick_ns;
        // Lateness against the tick the loop meant to wake for, so overruns show in full.
        self.jitter.record(woke_ns.saturating_sub(target_ns));
        self.next_index = index + 1;
        let mut releases = heapless::Vec::new();
        for (i, &p) in self.period_ticks.iter().enumerate() {
            if index.is_multiple_of(p) {
                self.stats[i].releases += 1;
                // Cannot fail: at most one release per task and tasks ≤ MAX_TASKS.
                let _ = releases.push(Release {
                    task: i,
                    job_index: index / p,
                    release_ns: tick_ns,
                    deadline_ns: tick_ns + self.tasks[i].deadline_ns,
                });
            }
        }
        Tick {
            index,
            tick_ns,
            woke_ns,
            skipped_ticks: skipped,
            releases,
        }
    }

    /// Record that the job of `release` ran from `started_ns` to `finished_ns` (clock time)
    /// and say whether it may publish: a job that finished after its deadline publishes
    /// nothing and counts as a miss.
    pub fn complete(&mut self, release: &Release, started_ns: u64, finished_ns: u64) -> JobOutcome {
        let s = &mut self.stats[release.task];
        s.max_execution_ns = s
            .max_execution_ns
            .max(finished_ns.saturating_sub(started_ns));
        if finished_ns > release.deadline_ns {
            s.misses += 1;
            s.consecutive_misses = s.consecutive_misses.saturating_add(1);
            JobOutcome::Missed
        } else {
            s.consecutive_misses = 0;
            JobOutcome::Published
        }
    }
}

/// A value passed between tasks with LET semantics: the producer writes its job's output with
/// the job's [`Release`]; readers see it from the release's deadline on, and the previous
/// value until then. `Copy` values only, so it never allocates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LetCell<T: Copy> {
    visible: T,
    pending: Option<(u64, T)>,
}

impl<T: Copy> LetCell<T> {
    /// A cell showing `initial` until the first output is published.
    pub const fn new(initial: T) -> Self {
        Self {
            visible: initial,
            pending: None,
        }
    }

    /// Publish the output of the job of `release`; it becomes visible at its deadline. Call
    /// only for [`JobOutcome::Published`] jobs.
    pub fn publish(&mut self, release: &Release, value: T) {
        // The previous output became visible at or before this release (deadline ≤ period).
        self.read(release.release_ns);
        self.pending = Some((release.deadline_ns, value));
    }

    /// Publish the output of the job of `release` visible from `visible_at_ns`, an output
    /// offset between the job's proven response time and its deadline (checked by the caller,
    /// [`crate::let_offset`]).
    pub fn publish_at(&mut self, release: &Release, visible_at_ns: u64, value: T) {
        self.read(release.release_ns);
        self.pending = Some((visible_at_ns.min(release.deadline_ns), value));
    }

    /// The value visible at `now_ns`. Readers call this at their own release to take their
    /// input snapshot.
    pub fn read(&mut self, now_ns: u64) -> T {
        if let Some((visible_at_ns, value)) = self.pending
            && visible_at_ns <= now_ns
        {
            self.visible = value;
            self.pending = None;
        }
        self.visible
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dribble_hal::clock::{MonotonicClock, VirtualClock};

    fn t(name: &'static str, period: u64, wcet: u64) -> TaskSpec {
        TaskSpec::implicit(name, period, wcet)
    }

    #[test]
    fn rta_of_a_schedulable_dribble_set_by_hand() {
        // C (µs): io 300, estimator 200, skill 500, high_level 800, telemetry 100.
        // io: B = 800 (the high level may have just started), R = 800 + 300 = 1100.
        // estimator: B = 800, w = 800 + 1·300 = 1100 (⌊1100/2000⌋ = 0: fixed), R = 1300.
        // skill: B = 800, w = 800 + 300 + 200 = 1300, R = 1800.
        // high_level: B = 800 (its own), w = 800 + 300 + 200 + 500 = 1800, R = 2600.
        // telemetry: B = 100 (its own), w = 100 + 300 + 200 + 500 + 800 = 1900, R = 2000.
        let us = 1_000;
        let table = response_time_analysis(&dribble_tasks(
            300 * us,
            200 * us,
            500 * us,
            800 * us,
            100 * us,
        ));
        let got: Vec<u64> = table.rows.iter().map(|r| r.response_ns / us).collect();
        assert_eq!(got, [1100, 1300, 1800, 2600, 2000]);
        assert!(table.all_schedulable());
        let text = table.to_string();
        assert!(
            text.contains("high_level      100.000    100.000      800.0     2600.0  yes"),
            "{text}"
        );
    }

    #[test]
    fn a_long_low_priority_job_blocks_the_io_task() {
        // C (µs): io 300, estimator 200, skill 1500, high_level 4000, telemetry 500: the
        // preemptive bound gives io 300 µs, but one thread runs a started 4 ms high-level job
        // to completion, so the IO job released meanwhile answers after up to 4300 µs > 2 ms.
        let us = 1_000;
        let table = response_time_analysis(&dribble_tasks(
            300 * us,
            200 * us,
            1500 * us,
            4000 * us,
            500 * us,
        ));
        assert_eq!(table.rows[0].task.name, "io");
        assert_eq!(table.rows[0].response_ns, 4300 * us);
        assert!(!table.rows[0].schedulable);
        assert!(!table.all_schedulable());
        assert!(table.to_string().contains("NO"));
    }

    #[test]
    fn iteration_counts_every_higher_release_up_to_the_start() {
        // (T, C) = (10, 2), (50, 7), (50, 1). a: B = 7, R = 9. b: B = 7 plus a's release at 0
        // (w = 9 < 10: its next release is later), R = 16. c: B = 1 (its own) plus a and b
        // once, w = 10, which now includes a's release at 10: w = 1 + 4 + 7 = 12, R = 13.
        let table = response_time_analysis(&[t("a", 10, 2), t("b", 50, 7), t("c", 50, 1)]);
        let got: Vec<(&str, u64, bool)> = table
            .rows
            .iter()
            .map(|r| (r.task.name, r.response_ns, r.schedulable))
            .collect();
        assert_eq!(got, [("a", 9, true), ("b", 16, true), ("c", 13, true)]);
    }

    #[test]
    fn scheduler_rejects_bad_sets() {
        assert_eq!(
            Scheduler::new(&[t("a", 2, 1), t("b", 3, 1)], 1).unwrap_err(),
            ScheduleError::NotHarmonic {
                a: "a",
                a_ns: 2,
                b: "b",
                b_ns: 3
            }
        );
        assert!(matches!(
            Scheduler::new(&[t("a", 3, 1)], 2),
            Err(ScheduleError::PeriodNotTickMultiple { .. })
        ));
        let mut bad = t("a", 4, 1);
        bad.deadline_ns = 5;
        assert!(matches!(
            Scheduler::new(&[bad], 2),
            Err(ScheduleError::Deadline { .. })
        ));
    }

    #[test]
    fn releases_follow_rate_monotonic_order_and_harmonic_periods() {
        let mut sched = Scheduler::new(&dribble_tasks(0, 0, 0, 0, 0), BASE_TICK_NS).unwrap();
        let mut advanced = Vec::new();
        let mut clock = VirtualClock::new(0, |from, to| advanced.push((from, to)));
        let mut per_tick = Vec::new();
        for _ in 0..51 {
            let tick = sched.next_tick(&mut clock);
            per_tick.push(tick.releases.iter().map(|r| r.task).collect::<Vec<_>>());
        }
        assert_eq!(per_tick[0], [0, 1, 2, 3, 4]);
        assert_eq!(per_tick[1], [0]);
        assert_eq!(per_tick[10], [0, 1, 2]);
        assert_eq!(per_tick[50], [0, 1, 2, 3, 4]);
        assert_eq!(per_tick.iter().filter(|r| r.contains(&2)).count(), 6);
        assert_eq!(advanced.len(), 50);
        assert_eq!(advanced[0], (0, 2_000_000));
        assert_eq!(advanced[49], (98_000_000, 100_000_000));
        assert_eq!(sched.jitter().max_ns, 0);
    }

    #[test]
    fn let_probe_output_derives_from_release_snapshot_and_appears_at_the_offset() {
        // IO (2 ms) publishes its tick index; the probe (20 ms period, 10 ms output offset)
        // reads it at release and publishes 1000 + snapshot.
        let io = t("io", 2_000_000, 0);
        let probe = TaskSpec {
            name: "probe",
            period_ns: 20_000_000,
            deadline_ns: 10_000_000,
            wcet_ns: 0,
        };
        let sched = Scheduler::new(&[probe, io], 2_000_000).unwrap();
        assert_eq!(sched.tasks()[0].name, "io");
        let mut clock = VirtualClock::new(0, |_, _| {});
        let mut sched = sched.with_origin_ns(5_000);
        let mut counter = LetCell::new(u64::MAX);
        let mut probe_out = LetCell::new(0u64);
        let mut seen = Vec::new();
        for _ in 0..45 {
            let tick = sched.next_tick(&mut clock);
            seen.push((tick.index, probe_out.read(tick.tick_ns)));
            for r in &tick.releases {
                let start = clock.now_ns();
                match sched.tasks()[r.task].name {
                    "io" => {
                        if sched.complete(r, start, clock.now_ns()) == JobOutcome::Published {
                            counter.publish(r, tick.index);
                        }
                    }
                    _ => {
                        let snapshot = counter.read(r.release_ns);
                        assert_eq!(r.release_ns, 5_000 + r.job_index * 20_000_000);
                        if sched.complete(r, start, clock.now_ns()) == JobOutcome::Published {
                            probe_out.publish(r, 1000u64.wrapping_add(snapshot));
                        }
                    }
                }
            }
        }
        // Probe job k is released at tick 10k and reads IO's output of tick 10k − 1 (visible at
        // tick 10k); its output is visible from tick 10k + 5 exactly.
        let expected: Vec<(u64, u64)> = (0..45u64)
            .map(|i| {
                let v = match i {
                    0..=4 => 0,
                    5..=14 => 1000u64.wrapping_add(u64::MAX),
                    15..=24 => 1009,
                    25..=34 => 1019,
                    _ => 1029,
                };
                (i, v)
            })
            .collect();
        assert_eq!(seen, expected);
    }

    #[test]
    fn ticks_releases_and_let_cells_allocate_nothing() {
        let mut sched = Scheduler::new(&dribble_tasks(0, 0, 0, 0, 0), BASE_TICK_NS).unwrap();
        let mut stepped_to = 0u64;
        let mut clock = VirtualClock::new(0, |_, to| stepped_to = to);
        let mut cell = LetCell::new([0.0f64; 12]);
        let (allocations, released) = dribble_test_support::allocations_during(|| {
            let mut released = 0usize;
            for _ in 0..1000 {
                let tick = sched.next_tick(&mut clock);
                for r in &tick.releases {
                    let now = clock.now_ns();
                    let input = cell.read(r.release_ns);
                    if sched.complete(r, now, now) == JobOutcome::Published {
                        cell.publish(r, input);
                    }
                    released += 1;
                }
            }
            released
        });
        assert_eq!(allocations, 0);
        // 1000 io + 2·100 (estimator, skill) + 2·20 (high level, telemetry).
        assert_eq!(released, 1240);
        assert_eq!(stepped_to, 999 * BASE_TICK_NS);
    }

    #[test]
    fn a_late_job_publishes_nothing_and_counts() {
        let mut sched = Scheduler::new(&[t("a", 10, 0)], 10).unwrap();
        let mut clock = VirtualClock::new(0, |_, _| {});
        let tick = sched.next_tick(&mut clock);
        let r = tick.releases[0];
        assert_eq!(sched.complete(&r, 0, 11), JobOutcome::Missed);
        assert_eq!(sched.complete(&r, 0, 10), JobOutcome::Published);
        let s = sched.stats(0);
        assert_eq!(
            (s.misses, s.consecutive_misses, s.max_execution_ns),
            (1, 0, 11)
        );
        assert_eq!(sched.measured_tasks()[0].wcet_ns, 11);
    }

    #[test]
    fn wall_clock_stall_skips_whole_periods_and_reports_jitter() {
        // 10 ms tick; the job at tick 5 stalls 35 ms: at least ticks 6 and 7 have fully elapsed
        // when the loop wakes (at ≥ 8.5 ticks), so they are skipped and a later tick runs late.
        // The machine is shared, so other wakes may be late too: the accounting is checked
        // exactly against the gaps actually seen, not against one expected schedule.
        const TICK: u64 = 10_000_000;
        let mut sched = Scheduler::new(&[t("io", TICK, 0), t("slow", 4 * TICK, 0)], TICK).unwrap();
        let mut clock = MonotonicClock;
        let mut indices = Vec::new();
        let mut outcomes = Vec::new();
        let mut stalled = 0;
        for k in 0..12 {
            let tick = sched.next_tick(&mut clock);
            indices.push(tick.index);
            for r in &tick.releases {
                let start = clock.now_ns();
                // The sixth tick the loop runs (tick 5 unless the host already made it skip).
                if k == 5 && r.task == 0 {
                    stalled = tick.index;
                    std::thread::sleep(std::time::Duration::from_millis(35));
                }
                outcomes.push((tick.index, r.task, sched.complete(r, start, clock.now_ns())));
            }
        }
        let at = 5;
        let gaps: Vec<u64> = indices.windows(2).map(|w| w[1] - w[0] - 1).collect();
        assert!(gaps[at] >= 2, "the stall skipped whole ticks: {indices:?}");
        assert_eq!(
            sched.skipped_ticks(),
            gaps.iter().sum::<u64>(),
            "{indices:?}"
        );
        assert!(outcomes.contains(&(stalled, 0, JobOutcome::Missed)));
        let io = sched.stats(0);
        let last = *indices.last().unwrap();
        let missed_jobs = outcomes
            .iter()
            .filter(|(_, task, o)| *task == 0 && *o == JobOutcome::Missed)
            .count() as u64;
        // Every tick up to the last was released or lost; misses = late jobs + lost releases.
        assert_eq!(io.releases, last + 1);
        assert_eq!(io.skipped_releases, sched.skipped_ticks());
        assert_eq!(io.misses, missed_jobs + io.skipped_releases);
        // The slow task loses exactly the multiples of 4 inside the gaps.
        let slow_lost: u64 = indices
            .windows(2)
            .map(|w| (w[0] + 1..w[1]).filter(|k| k % 4 == 0).count() as u64)
            .sum();
        assert_eq!(sched.stats(1).skipped_releases, slow_lost);
        let jitter = sched.jitter();
        eprintln!("{jitter}");
        assert_eq!(jitter.count, 12);
        assert!(jitter.max_ns >= 25_000_000, "{jitter}");
        assert!(jitter.p50_ns <= jitter.p99_ns && jitter.p99_ns <= jitter.max_ns);
    }

    /// 5 s at 500 Hz on the wall clock, printing the jitter summary (host-dependent, so not
    /// part of `cargo test`): `cargo test -p dribble-runtime --lib -- --ignored --nocapture
    /// wall_clock_jitter_at_500_hz`.
    #[test]
    #[ignore]
    fn wall_clock_jitter_at_500_hz() {
        let mut sched = Scheduler::new(&dribble_tasks(0, 0, 0, 0, 0), BASE_TICK_NS).unwrap();
        let mut clock = MonotonicClock;
        for _ in 0..2500 {
            let tick = sched.next_tick(&mut clock);
            for r in &tick.releases {
                let now = clock.now_ns();
                sched.complete(r, now, now);
            }
        }
        let jitter = sched.jitter();
        eprintln!("{jitter}; skipped ticks {}", sched.skipped_ticks());
        assert_eq!(jitter.count, 2500);
    }
}
