//! The robot side of a protocol, emulated in real time on its own thread: the loop the LCM
//! bridge emulator (`dribble_hal_lcm::BridgeEmulator`) and the Go2's DDS emulator
//! (`dribble_hal_unitree::Emulator`) share.
//!
//! The thread ticks at a fixed rate with emulator time = time since it started, takes
//! SCHED_FIFO when permitted (the robot side is never late because of the controller under
//! test; without the permission it runs as a normal thread), and never catches up on missed
//! ticks: after a host stall the next tick is at once and the grid restarts from there.

use crate::types::RemoteInput;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

/// A robot-side emulator the [`EmulatorThread`] ticks.
pub trait RobotSideEmulator: Send + 'static {
    /// The model behind the protocol.
    type Robot;
    /// Why publishing a state failed (counted, the emulator keeps running).
    type PublishError;
    /// The model (its ground truth, once the thread has stopped).
    fn robot(&self) -> &Self::Robot;
    /// One tick at emulator time `t_ns`: take the newest command, advance the model, publish
    /// the state when `publish` is set.
    fn tick(&mut self, t_ns: u64, publish: bool) -> Result<(), Self::PublishError>;
    /// The remote-controller input to publish from now on.
    fn set_remote(&mut self, remote: &RemoteInput);
}

/// What the handle and the thread share.
struct Control {
    stop: AtomicBool,
    publishing: AtomicBool,
    ticks: AtomicU64,
    publish_errors: AtomicU64,
    remote: Mutex<Option<RemoteInput>>,
}

/// An emulator running on its own thread; stopping (or dropping) the handle joins it.
pub struct EmulatorThread<E> {
    control: Arc<Control>,
    thread: Option<JoinHandle<E>>,
}

/// SCHED_FIFO priority of an emulator thread when permitted: above the runtime's tasks (49 and
/// below).
pub const EMULATOR_FIFO_PRIORITY: i32 = 60;

impl<E: RobotSideEmulator> EmulatorThread<E> {
    /// Run `emulator` on a thread named `name`, `rate_hz` ticks per second.
    pub fn spawn(emulator: E, name: &str, rate_hz: u32) -> std::io::Result<Self> {
        let control = Arc::new(Control {
            stop: AtomicBool::new(false),
            publishing: AtomicBool::new(true),
            ticks: AtomicU64::new(0),
            publish_errors: AtomicU64::new(0),
            remote: Mutex::new(None),
        });
        let shared = Arc::clone(&control);
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || tick_until_stopped(emulator, &shared, rate_hz))?;
        Ok(Self {
            control,
            thread: Some(thread),
        })
    }
}

fn tick_until_stopped<E: RobotSideEmulator>(mut emulator: E, shared: &Control, rate_hz: u32) -> E {
    let param = libc::sched_param {
        sched_priority: EMULATOR_FIFO_PRIORITY,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is this thread.
    let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    let period_ns = 1_000_000_000 / u64::from(rate_hz);
    let start = crate::clock::monotonic_ns();
    let mut next = start;
    while !shared.stop.load(Ordering::Relaxed) {
        let remote = shared
            .remote
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        if let Some(remote) = remote {
            emulator.set_remote(&remote);
        }
        let publish = shared.publishing.load(Ordering::Relaxed);
        if emulator.tick(next - start, publish).is_err() {
            shared.publish_errors.fetch_add(1, Ordering::Relaxed);
        }
        shared.ticks.fetch_add(1, Ordering::Relaxed);
        next += period_ns;
        let now = crate::clock::monotonic_ns();
        if next > now {
            std::thread::sleep(Duration::from_nanos(next - now));
        } else {
            next = now;
        }
    }
    emulator
}

impl<E> EmulatorThread<E> {
    /// Stop or resume publishing state (the model keeps running): the dead-link bench.
    pub fn set_publishing(&self, on: bool) {
        self.control.publishing.store(on, Ordering::Relaxed);
    }

    /// Publish `remote` from the next tick on.
    pub fn set_remote(&self, remote: RemoteInput) {
        *self
            .control
            .remote
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(remote);
    }

    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.control.ticks.load(Ordering::Relaxed)
    }

    /// Ticks whose publishing failed (e.g. a full socket buffer).
    pub fn publish_errors(&self) -> u64 {
        self.control.publish_errors.load(Ordering::Relaxed)
    }

    /// Stop the thread and return the emulator (to inspect its robot); `None` if the thread
    /// panicked.
    pub fn stop(mut self) -> Option<E> {
        self.control.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl<E> Drop for EmulatorThread<E> {
    fn drop(&mut self) {
        self.control.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
