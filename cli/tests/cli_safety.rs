//! `dribble-rt run` as a process, on the ways a run can hurt the robot or another run: a second
//! instance with the same log and socket is refused having touched nothing of the first's, and
//! SIGTERM is honoured at once even in the longest start-up the configuration allows.

use dribble_runtime::telemetry::read_log_file;
use dribble_test_support::scratch;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn binary() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dribble-rt"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    c
}

fn wait_for(path: &Path) {
    let started = Instant::now();
    while !path.exists() {
        assert!(started.elapsed() < Duration::from_secs(60), "{path:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn sigterm(child: &std::process::Child) {
    // SAFETY: kill(2) on the child's pid.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
}

#[test]
fn a_second_instance_is_refused_and_leaves_the_first_log_whole() {
    let dir = scratch("second");
    let (log, socket) = (dir.join("run.tlm"), dir.join("ctl.sock"));
    let run = |json: bool| {
        let mut c = binary();
        c.args(["run", "--terrain", "flat", "--duration", "1000", "--force"])
            .arg("--telemetry")
            .arg(&log)
            .arg("--control-socket")
            .arg(&socket)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if json {
            c.arg("--json");
        }
        c
    };
    let first = run(true).spawn().unwrap();
    wait_for(&socket);
    std::thread::sleep(Duration::from_millis(500));
    let second = run(false).output().unwrap();
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("run.tlm.lock: another dribble-rt instance is using"),
        "{stderr}"
    );
    assert!(
        socket.exists(),
        "the first instance's socket is still there"
    );
    std::thread::sleep(Duration::from_millis(500));
    sigterm(&first);
    let out = first.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Every record the first instance wrote reads back, in order, from tick 0: nothing was
    // truncated under it (a truncation leaves a hole of zeros and a short header).
    let records = read_log_file(&log).unwrap().records;
    assert_eq!(
        records.len() as u64,
        summary["telemetry_records_written"].as_u64().unwrap()
    );
    for (k, r) in records.iter().enumerate() {
        assert_eq!(r.tick, k as u64);
    }
    eprintln!("first instance: {} records, whole", records.len());
}

#[test]
fn sigterm_in_the_longest_start_up_is_honoured_at_once() {
    let dir = scratch("startup");
    let config = dir.join("slow.toml");
    // The most timed calls the configuration allows: start-up takes many seconds here.
    std::fs::write(
        &config,
        "hal = \"sim\"\nskills_dir = \"skills/placeholders\"\nmeasure_calls = 100000\nforce = true\nwatch_skills = false\n[sim]\nterrain = \"flat\"\nphysics_dt_s = 0.0001\n",
    )
    .unwrap();
    let child = binary()
        .args(["run", "--config"])
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let sent = Instant::now();
    sigterm(&child);
    let out = child.wait_with_output().unwrap();
    let latency = sent.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("SIGTERM during start-up: exited after {latency:?}");
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stopped during start-up"), "{stderr}");
    assert!(latency < Duration::from_millis(100), "{latency:?}");
}
