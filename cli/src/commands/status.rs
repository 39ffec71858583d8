//! The live status of `dribble-rt run`: a line per wall-clock second on stderr (mode, skill,
//! user command, base velocity, ball distance, deadline misses), and a warning when a hardware
//! backend has still not delivered a robot state a second after it was due.
//!
//! The daemon's loop only copies its status into a slot with `try_lock` (never blocks, never
//! allocates); a printer thread reads the slot and writes the lines.

#[cfg(feature = "sim")]
use dribble_bench::PeriodView;
use dribble_runtime::control::{NATIVE_SKILL_INDEX, StatusSnapshot};
use dribble_runtime::supervisor::Mode;
#[cfg(feature = "sim")]
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the sim observer adds: planar base speed (m/s) and ball distance (m).
#[derive(Clone, Copy, Debug, Default)]
struct SimExtras {
    base_speed_m_s: f64,
    ball_distance_m: f64,
}

#[derive(Default)]
struct Slot {
    status: Option<StatusSnapshot>,
    extras: Option<SimExtras>,
}

/// What the printer needs to know about the run.
pub struct StatusOptions {
    /// Print a line per second.
    pub lines: bool,
    /// Warn when the robot is still Passive at this loop time although the daemon asked it to
    /// stand up (which it refuses until a first state arrived), naming the backend; `None` for
    /// the simulator and when standing up is left to the operator.
    pub no_state_warning: Option<(Duration, String)>,
    /// Skill names by index.
    pub skills: Vec<String>,
}

/// The shared slot and the printer thread.
pub struct LiveStatus {
    slot: Arc<Mutex<Slot>>,
    done: Arc<AtomicBool>,
    printer: Option<JoinHandle<()>>,
}

fn skill_name(skills: &[String], index: u8) -> String {
    if index == NATIVE_SKILL_INDEX {
        return "native".into();
    }
    skills
        .get(usize::from(index))
        .cloned()
        .unwrap_or_else(|| format!("skill {index}"))
}

/// The status line of `s` (and the sim's extras when known).
fn line(s: &StatusSnapshot, extras: Option<SimExtras>, skills: &[String]) -> String {
    let misses: u64 = s.tasks[..usize::from(s.task_count)]
        .iter()
        .map(|t| t.misses)
        .sum();
    let c = s.user_command;
    let sim = extras.map_or(String::new(), |e| {
        format!(
            "  speed {:.2} m/s  ball {:.2} m",
            e.base_speed_m_s, e.ball_distance_m
        )
    });
    format!(
        "[{:7.1} s] {:?}  skill {}  command vx {:.2} vy {:.2} yaw {:.2}{sim}  misses {misses}",
        s.time_ns as f64 / 1e9,
        s.mode,
        skill_name(skills, s.active_skill),
        c.vx_m_s,
        c.vy_m_s,
        c.yaw_rate_rad_s
    )
}

impl LiveStatus {
    /// Start the printer.
    pub fn start(options: StatusOptions) -> Self {
        let slot = Arc::new(Mutex::new(Slot::default()));
        let done = Arc::new(AtomicBool::new(false));
        let printer = {
            let (slot, done) = (Arc::clone(&slot), Arc::clone(&done));
            std::thread::Builder::new()
                .name("status-printer".into())
                .spawn(move || print_loop(&slot, &done, &options))
                .ok()
        };
        Self {
            slot,
            done,
            printer,
        }
    }

    /// The daemon's status consumer: copy into the slot unless the printer holds it.
    pub fn consumer(&self) -> impl FnMut(&StatusSnapshot) + 'static {
        let slot = Arc::clone(&self.slot);
        move |s| {
            if let Ok(mut slot) = slot.try_lock() {
                slot.status = Some(*s);
            }
        }
    }

    /// A sim observer adding the base speed and the ball distance.
    #[cfg(feature = "sim")]
    pub fn observer(&self) -> impl FnMut(&PeriodView<'_>) -> ControlFlow<()> + 'static {
        let slot = Arc::clone(&self.slot);
        move |view| {
            if let Ok(mut slot) = slot.try_lock() {
                let v = view.robot.base_state().linear_velocity_m_s;
                let b = view.ball_estimate.position_base_m;
                slot.extras = Some(SimExtras {
                    base_speed_m_s: v[0].hypot(v[1]),
                    ball_distance_m: b[0].hypot(b[1]),
                });
            }
            ControlFlow::Continue(())
        }
    }

    /// Stop the printer.
    pub fn finish(mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(printer) = self.printer.take() {
            let _ = printer.join();
        }
    }
}

fn print_loop(slot: &Mutex<Slot>, done: &AtomicBool, options: &StatusOptions) {
    let started = Instant::now();
    let mut next_line = started + Duration::from_secs(1);
    // Warned once, or never to warn: once the robot has left Passive its state did arrive,
    // and the Passive at the end of the stop sequence is no reason to warn.
    let mut warning_settled = false;
    while !done.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
        let (status, extras) = match slot.lock() {
            Ok(s) => (s.status, s.extras),
            Err(_) => return,
        };
        warning_settled |= status.is_some_and(|s| s.mode != Mode::Passive);
        if let Some((after, backend)) = &options.no_state_warning
            && !warning_settled
            && let Some(s) = status
            && s.time_ns >= after.as_nanos() as u64
            && s.mode == Mode::Passive
        {
            warning_settled = true;
            eprintln!(
                "dribble-rt: warning: no robot state from {backend} after {:.1} s: the daemon \
                 stays in Passive until the robot's state arrives (is the bridge running, and \
                 publishing to this address?)",
                after.as_secs_f64()
            );
        }
        if options.lines
            && Instant::now() >= next_line
            && let Some(s) = status
        {
            next_line += Duration::from_secs(1);
            eprintln!("{}", line(&s, extras, &options.skills));
        }
    }
}
