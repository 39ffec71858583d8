//! Real-time hygiene for the wall-clock mode: lock memory, SCHED_FIFO priorities in rate order,
//! CPU pinning (ARCHITECTURE.md §4).
//!
//! Each helper says what it did: on a development machine without `CAP_SYS_NICE` /
//! `CAP_IPC_LOCK` the runtime still runs, so "not permitted" is a warning for the operator,
//! never an error.

use std::fmt;

/// What a hygiene step achieved.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Hygiene {
    /// Applied as asked.
    Applied,
    /// Not applied; the message says what and why (errno text), for a start-up warning.
    Warning(String),
}

impl Hygiene {
    /// Whether the step was applied.
    pub fn applied(&self) -> bool {
        matches!(self, Hygiene::Applied)
    }

    fn from_rc(rc: libc::c_int, what: &str) -> Self {
        if rc == 0 {
            Hygiene::Applied
        } else {
            Hygiene::Warning(format!(
                "{what} not applied: {} (running without it)",
                std::io::Error::last_os_error()
            ))
        }
    }
}

impl fmt::Display for Hygiene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Hygiene::Applied => f.write_str("applied"),
            Hygiene::Warning(message) => f.write_str(message),
        }
    }
}

/// `MCL_ONFAULT` of `<sys/mman.h>` on x86-64 and AArch64 (Linux 4.4+; the libc crate does not
/// define it for glibc targets).
const MCL_ONFAULT: libc::c_int = 4;

/// Stack of the calling (real-time loop) thread faulted in by [`lock_memory`] (256 KiB: the
/// loop's deepest call chain, inference included, uses far less).
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

/// Lock memory for the real-time path: `mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)`
/// locks every page once it is first touched and never lets it be paged out, while address
/// space that is reserved but never used (the rest of thread stacks, malloc arenas, unused
/// parts of shared libraries) stays out of RAM; plain `MCL_CURRENT | MCL_FUTURE` would fault all
/// of it in. The real-time path allocates nothing after start-up and its warm-up touches what
/// it uses, so its pages are resident and locked before the loop starts; the calling thread's
/// stack is faulted in here ([`PREFAULT_STACK_BYTES`]). (Limiting glibc to two malloc arenas
/// was tried and dropped: wall-clock swaps took about twice as long to stage.) Falls back
/// to `MCL_CURRENT | MCL_FUTURE` on kernels without `MCL_ONFAULT`.
pub fn lock_memory() -> Hygiene {
    // SAFETY: mlockall has no memory-safety preconditions.
    let mut rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE | MCL_ONFAULT) };
    if rc != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::EINVAL) {
        // SAFETY: as above.
        rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    }
    if rc == 0 {
        prefault_stack();
    }
    Hygiene::from_rc(rc, "mlockall")
}

/// Touch [`PREFAULT_STACK_BYTES`] of the calling thread's stack so a deeper call later does
/// not fault.
#[inline(never)]
fn prefault_stack() {
    let mut block = [0u8; PREFAULT_STACK_BYTES];
    for page in block.chunks_mut(4096) {
        // Volatile, so the writes are not optimised away.
        // SAFETY: `page` is a valid, exclusively borrowed byte.
        unsafe { std::ptr::write_volatile(page.as_mut_ptr(), 1) };
    }
    std::hint::black_box(&block);
}

/// Highest SCHED_FIFO priority the runtime uses (the IO/safety task). PREEMPT_RT runs threaded
/// interrupt handlers at 50; staying below keeps the NIC and CAN interrupts ahead of the runtime.
pub const TOP_FIFO_PRIORITY: i32 = 49;

/// SCHED_FIFO priority for the task at rate-monotonic `rank` (0 = shortest period): one step
/// down per rank from [`TOP_FIFO_PRIORITY`], never below 1.
pub fn fifo_priority_for_rank(rank: usize) -> i32 {
    (TOP_FIFO_PRIORITY - rank as i32).max(1)
}

/// Put the calling thread under SCHED_FIFO at `priority` (1..=99).
pub fn set_current_thread_fifo(priority: i32) -> Hygiene {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    Hygiene::from_rc(rc, &format!("SCHED_FIFO priority {priority}"))
}

/// Put the calling thread back under the default time-sharing policy (after a wall-clock run
/// on a thread that outlives it, e.g. a test's).
pub fn set_current_thread_time_sharing() -> Hygiene {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    Hygiene::from_rc(rc, "SCHED_OTHER")
}

/// Pin the calling thread to CPU `cpu`.
pub fn pin_current_thread(cpu: usize) -> Hygiene {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Hygiene::Warning(format!("CPU pinning to {cpu} not applied: no such CPU"));
    }
    // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET writes within its bounds (cpu is
    // checked above); pid 0 is the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    Hygiene::from_rc(rc, &format!("CPU pinning to {cpu}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priorities_follow_rate_order() {
        assert_eq!(
            (0..5).map(fifo_priority_for_rank).collect::<Vec<_>>(),
            [49, 48, 47, 46, 45]
        );
        assert_eq!(fifo_priority_for_rank(200), 1);
    }

    #[test]
    fn hygiene_steps_apply_or_warn_without_failing() {
        // In a thread, so a granted SCHED_FIFO or pinning does not leak into other tests.
        std::thread::spawn(|| {
            for outcome in [set_current_thread_fifo(10), pin_current_thread(0)] {
                if let Hygiene::Warning(message) = &outcome {
                    assert!(message.contains("not applied"), "{message}");
                }
            }
            let bad = pin_current_thread(usize::MAX);
            assert_eq!(
                bad,
                Hygiene::Warning(format!(
                    "CPU pinning to {} not applied: no such CPU",
                    usize::MAX
                ))
            );
        })
        .join()
        .unwrap();
    }
}

/// The signal mask a thread had before [`block_operator_signals`].
pub struct SignalMask(libc::sigset_t);

/// Block the operator's signals (SIGINT, SIGTERM, SIGHUP) on the calling thread — the control
/// loop — so the kernel delivers them to one of the process's non-real-time threads (the
/// stager, the telemetry writer, the control server, all started before the loop) instead of
/// interrupting a period. The handlers only set flags, which the loop polls every IO period, so
/// a stop is seen just as fast. Returns the previous mask for [`restore_signal_mask`].
pub fn block_operator_signals() -> (Hygiene, SignalMask) {
    // SAFETY: sigset_t is plain data, initialised by sigemptyset before use; pthread_sigmask
    // only reads `set` and writes `old`.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        let mut old: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&mut set, signal);
        }
        let rc = libc::pthread_sigmask(libc::SIG_BLOCK, &set, &mut old);
        let hygiene = if rc == 0 {
            Hygiene::Applied
        } else {
            Hygiene::Warning(format!(
                "blocking signals on the loop thread not applied: {}",
                std::io::Error::from_raw_os_error(rc)
            ))
        };
        (hygiene, SignalMask(old))
    }
}

/// Put back the mask [`block_operator_signals`] replaced.
pub fn restore_signal_mask(mask: &SignalMask) {
    // SAFETY: `mask.0` was filled by pthread_sigmask.
    unsafe {
        libc::pthread_sigmask(libc::SIG_SETMASK, &mask.0, std::ptr::null_mut());
    }
}

#[cfg(test)]
mod signal_tests {
    use super::*;

    fn blocked(signal: libc::c_int) -> bool {
        // SAFETY: querying the current mask into a zeroed sigset_t.
        unsafe {
            let mut current: libc::sigset_t = std::mem::zeroed();
            libc::pthread_sigmask(libc::SIG_BLOCK, std::ptr::null(), &mut current);
            libc::sigismember(&current, signal) == 1
        }
    }

    #[test]
    fn the_loop_thread_blocks_the_operator_signals_and_restores_its_mask() {
        std::thread::spawn(|| {
            assert!(!blocked(libc::SIGTERM));
            let (hygiene, old) = block_operator_signals();
            assert!(hygiene.applied());
            assert!(blocked(libc::SIGTERM) && blocked(libc::SIGINT) && blocked(libc::SIGHUP));
            restore_signal_mask(&old);
            assert!(!blocked(libc::SIGTERM));
        })
        .join()
        .unwrap();
    }
}
