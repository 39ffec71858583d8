//! Process signals for the daemon (a signal is one of the operator's sources, ARCHITECTURE.md §5).
//!
//! - `SIGINT` and `SIGTERM` request a stop: the daemon asks the supervisor for `Damping`
//!   (source `OperatorSource::Signal`), flushes its logs and exits with status 0. Further
//!   stop signals are counted but change nothing: the process never dies mid-command from a
//!   second Ctrl-C, so the robot always gets its damping command (`SIGKILL` remains for a hung
//!   process).
//! - `SIGHUP` requests a rescan of the skill packages; [`ShutdownSignals::take_rescan`] consumes
//!   it (several `SIGHUP`s before the daemon looks make one rescan).
//!
//! The handlers only store to atomics (async-signal-safe) and are installed with `SA_RESTART`,
//! so blocking calls on other threads resume instead of failing with `EINTR`. The flags are
//! process-wide: every [`ShutdownSignals`] handle sees the same ones, and installing twice is
//! harmless. The handlers stay installed for the life of the process.

use std::io;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, Ordering};

static STOP_SIGNALS: AtomicU32 = AtomicU32::new(0);
static FIRST_STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);
static RESCAN: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop(signal: libc::c_int) {
    // Only atomics: async-signal-safe.
    let _ = FIRST_STOP_SIGNAL.compare_exchange(0, signal, Ordering::AcqRel, Ordering::Acquire);
    STOP_SIGNALS.fetch_add(1, Ordering::AcqRel);
}

extern "C" fn on_rescan(_signal: libc::c_int) {
    RESCAN.store(true, Ordering::Release);
}

/// Install `handler` for `signal` with `SA_RESTART` and all signals blocked while it runs.
fn install(signal: libc::c_int, handler: extern "C" fn(libc::c_int)) -> io::Result<()> {
    // SAFETY: sigaction is plain old data; all-zero is a valid starting value.
    let mut action: libc::sigaction = unsafe { std::mem::zeroed() };
    action.sa_sigaction = handler as libc::sighandler_t;
    action.sa_flags = libc::SA_RESTART;
    // SAFETY: `sa_mask` is a valid sigset_t to fill; `action` is fully initialised and the
    // handler only touches atomics.
    let rc = unsafe {
        libc::sigfillset(&mut action.sa_mask);
        libc::sigaction(signal, &action, std::ptr::null_mut())
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// The daemon's view of the stop and rescan signals.
#[derive(Debug)]
pub struct ShutdownSignals {
    _installed: (),
}

impl ShutdownSignals {
    /// Install the handlers for `SIGINT`, `SIGTERM` (stop) and `SIGHUP` (rescan).
    pub fn install() -> Result<Self, io::Error> {
        install(libc::SIGINT, on_stop)?;
        install(libc::SIGTERM, on_stop)?;
        install(libc::SIGHUP, on_rescan)?;
        Ok(Self { _installed: () })
    }

    /// Whether a `SIGINT` or `SIGTERM` has arrived (stays true). Allocation-free, lock-free.
    pub fn stop_requested(&self) -> bool {
        STOP_SIGNALS.load(Ordering::Acquire) > 0
    }

    /// The first stop signal received (`libc::SIGINT` or `libc::SIGTERM`), for the log.
    pub fn stop_signal(&self) -> Option<libc::c_int> {
        match FIRST_STOP_SIGNAL.load(Ordering::Acquire) {
            0 => None,
            signal => Some(signal),
        }
    }

    /// Stop signals received so far.
    pub fn stop_signal_count(&self) -> u32 {
        STOP_SIGNALS.load(Ordering::Acquire)
    }

    /// Whether a `SIGHUP` arrived since the last call, clearing it. Allocation-free,
    /// lock-free.
    pub fn take_rescan(&self) -> bool {
        RESCAN.swap(false, Ordering::AcqRel)
    }
}
