//! SIGINT, SIGTERM and SIGHUP raised in-process reach the daemon's flags (a dedicated test
//! binary: the handlers are process-wide, and without them SIGTERM would kill the harness).

use dribble_runtime::shutdown::ShutdownSignals;

fn raise(signal: libc::c_int) {
    // SAFETY: raise(3) delivers to the calling thread and runs the handler before returning.
    assert_eq!(unsafe { libc::raise(signal) }, 0);
}

#[test]
fn stop_and_rescan_signals_set_their_flags() {
    let signals = ShutdownSignals::install().unwrap();
    assert!(!signals.stop_requested());
    assert_eq!(signals.stop_signal(), None);
    assert!(!signals.take_rescan());

    // SIGHUP: one rescan per take, however many arrived.
    raise(libc::SIGHUP);
    raise(libc::SIGHUP);
    assert!(!signals.stop_requested());
    assert!(signals.take_rescan());
    assert!(!signals.take_rescan());

    // SIGINT requests the stop and is remembered as the first stop signal.
    raise(libc::SIGINT);
    assert!(signals.stop_requested());
    assert_eq!(signals.stop_signal(), Some(libc::SIGINT));
    assert_eq!(signals.stop_signal_count(), 1);

    // A second handle (installing twice) sees the same flags; SIGTERM counts too.
    let again = ShutdownSignals::install().unwrap();
    raise(libc::SIGTERM);
    assert!(again.stop_requested() && signals.stop_requested());
    assert_eq!(again.stop_signal(), Some(libc::SIGINT));
    assert_eq!(signals.stop_signal_count(), 2);
    assert!(!again.take_rescan());
    raise(libc::SIGHUP);
    assert!(again.take_rescan());
    assert!(!signals.take_rescan());
}
