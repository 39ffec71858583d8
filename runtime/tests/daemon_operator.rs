//! The shipped hardware configuration waits for the operator: `runtime/config/lcm.toml`, with
//! only the bridge swapped for the project's emulator (loopback) and the files moved to a
//! scratch folder, stays Passive for 10 s of wall time without an operator — no stand-up, no
//! exit — and stands the robot up when the operator asks over the control socket. Its own
//! test binary: the bridge and the daemon run in real time.

use dribble_bench::run;
use dribble_runtime::config::{BridgeKind, RunLength, StandUpTrigger};
use dribble_runtime::daemon::{DaemonConfig, RunControl};
use dribble_runtime::supervisor::{Cause, Mode, OperatorSource};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// One JSON request on a fresh connection, and its reply line.
fn request(socket: &std::path::Path, line: &str) -> String {
    let mut stream = UnixStream::connect(socket).unwrap();
    stream.write_all(line.as_bytes()).unwrap();
    stream.write_all(b"\n").unwrap();
    let mut reply = String::new();
    BufReader::new(stream).read_line(&mut reply).unwrap();
    reply
}

/// Sets the stop flag when dropped (also while unwinding from a failed assertion).
struct StopOnDrop<'a>(&'a AtomicBool);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

#[test]
fn lcm_toml_stays_passive_until_the_operator_stands_it_up() {
    let dir = dribble_test_support::scratch("operator");
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/lcm.toml");
    let mut config = DaemonConfig::load(&shipped).unwrap();
    assert_eq!(config.run_length(), RunLength::UntilStopped);
    assert_eq!(config.stand_up(), StandUpTrigger::Operator);
    config.skills_dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders");
    config.lcm.bridge = BridgeKind::Emulated;
    config.telemetry_path = Some(dir.join("lcm.tlm"));
    let socket = dir.join("control.sock");
    config.control_socket = Some(socket.clone());
    config.measure_calls = 50;
    // Shared host: a preemption during the start-up measurement must not refuse the run.
    config.force = true;

    let stop = AtomicBool::new(false);
    let latest = Mutex::new(None::<(u64, Mode)>);
    let summary = std::thread::scope(|scope| {
        let daemon = scope.spawn(|| {
            let stop_requested = || stop.load(Ordering::Relaxed);
            let mut status = |s: &dribble_runtime::control::StatusSnapshot| {
                *latest.lock().unwrap() = Some((s.time_ns, s.mode));
            };
            run(
                &config,
                RunControl {
                    stop_requested: Some(&stop_requested),
                    status: Some(&mut status),
                    ..RunControl::default()
                },
            )
        });
        // A failed assertion below must still stop the daemon, or the scope never joins.
        let _stop_on_exit = StopOnDrop(&stop);
        let started = Instant::now();
        while !socket.exists() && started.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(20));
        }
        // Ten seconds of the loop's own clock, watched every 100 ms: never out of Passive.
        loop {
            std::thread::sleep(Duration::from_millis(100));
            assert!(!daemon.is_finished(), "the daemon exited by itself");
            match *latest.lock().unwrap() {
                Some((t, mode)) => {
                    assert_eq!(
                        mode,
                        Mode::Passive,
                        "left Passive at {t} ns without an operator"
                    );
                    if t >= 10_000_000_000 {
                        break;
                    }
                }
                None => assert!(started.elapsed() < Duration::from_secs(60), "no status"),
            }
        }
        let reply = request(&socket, r#"{"cmd":"mode","mode":"stand_up"}"#);
        assert!(reply.contains("\"applied\":true"), "{reply}");
        let asked = Instant::now();
        while latest
            .lock()
            .unwrap()
            .is_none_or(|(_, m)| m != Mode::Running)
        {
            // A liveness bound, not a timing claim: the 2 s stand-up on a shared, loaded host
            // took longer than 10 s of wall time once.
            assert!(
                asked.elapsed() < Duration::from_secs(60),
                "never Running; last status {:?}",
                *latest.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        stop.store(true, Ordering::Relaxed);
        daemon.join().unwrap().unwrap()
    });
    let path: Vec<(Mode, Cause)> = summary
        .transitions
        .iter()
        .map(|t| (t.to, t.cause))
        .collect();
    let operator = |source| Cause::Operator(source);
    assert_eq!(
        path[0],
        (Mode::StandUp, operator(OperatorSource::ControlSocket)),
        "{path:?}"
    );
    assert!(summary.transitions[0].time_s >= 10.0, "{path:?}");
    assert_eq!(
        path[1],
        (Mode::Running, operator(OperatorSource::Runtime)),
        "{path:?}"
    );
    assert_eq!(summary.mode_at_stop, Mode::Running);
    assert_eq!(summary.final_mode, Mode::Passive);
    // The way out on the wire: Damping (kp 0, kd 2) for the 0.5 s of stop_damping_s, then the
    // last command limp (kp = kd = 0), never the running gains.
    let records = dribble_runtime::telemetry::read_log_file(&dir.join("lcm.tlm"))
        .unwrap()
        .records;
    let (last, before) = records.split_last().unwrap();
    assert_eq!(last.mode, Mode::Passive as u8);
    assert_eq!(last.command.kp_nm_rad, [0.0; 12]);
    assert_eq!(last.command.kd_nm_s_rad, [0.0; 12]);
    // Counted in the loop's clock, not in records: on a loaded host the wall clock skips
    // periods, which write no record.
    let damped_at_ns = (summary.transitions[2].time_s * 1e9).round() as u64;
    assert_eq!(path[2].0, Mode::Damping, "{path:?}");
    let damping: Vec<_> = before
        .iter()
        .filter(|r| r.stamp_ns >= damped_at_ns)
        .collect();
    let span_ns = last.stamp_ns - damping[0].stamp_ns;
    assert!(span_ns >= 500_000_000, "damping for {span_ns} ns");
    for r in damping {
        assert_eq!(r.mode, Mode::Damping as u8, "record at {} ns", r.stamp_ns);
        assert_eq!(r.command.kp_nm_rad, [0.0; 12]);
        assert_eq!(r.command.kd_nm_s_rad, [2.0; 12]);
    }
    eprintln!(
        "stand-up requested at {:.3} s, Running at {:.3} s",
        summary.transitions[0].time_s, summary.transitions[1].time_s
    );
}
