//! `dribble-rt teleop` against a running daemon: keys piped in become user commands and an
//! e-stop on the control socket; the daemon's log and summary show both. And `run --status`
//! prints the live status line once per second.

use dribble_runtime::telemetry::read_log_file;
use dribble_test_support::scratch;
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn binary() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dribble-rt"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    c
}

/// The daemon's mode from a `status` request.
fn mode(socket: &Path) -> String {
    let Ok(mut stream) = UnixStream::connect(socket) else {
        return String::new();
    };
    let _ = stream.write_all(b"{\"cmd\":\"status\"}\n");
    let mut reply = String::new();
    let _ = BufReader::new(stream).read_line(&mut reply);
    let reply: Value = serde_json::from_str(&reply).unwrap_or_default();
    reply["status"]["mode"]
        .as_str()
        .unwrap_or_default()
        .to_string()
}

#[test]
fn teleop_keys_drive_the_daemon_and_space_is_the_e_stop() {
    let dir = scratch("keys");
    let (socket, log) = (dir.join("control.sock"), dir.join("run.tlm"));
    let daemon = binary()
        .args([
            "run",
            "--terrain",
            "flat",
            "--duration",
            "6",
            "--realtime",
            "--force",
            "--json",
            "--status",
        ])
        .arg("--control-socket")
        .arg(&socket)
        .arg("--telemetry")
        .arg(&log)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !socket.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no control socket"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // Let the stand-up end first: Running, or Damping when a loaded host made the wall-clock
    // loop miss five deadlines in a row.
    while !matches!(mode(&socket).as_str(), "running" | "damping") {
        assert!(start.elapsed() < Duration::from_secs(30), "never Running");
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut teleop = binary()
        .arg("teleop")
        .arg("--control-socket")
        .arg(&socket)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    teleop
        .stdin
        .take()
        .unwrap()
        .write_all(b"wwwdq\ni x")
        .unwrap();
    let teleop = teleop.wait_with_output().unwrap();
    let keys = String::from_utf8_lossy(&teleop.stdout);
    assert!(teleop.status.success(), "{keys}");
    let lines: Vec<&str> = keys.lines().collect();
    assert!(lines[0].starts_with("w/s: vx +/-"), "{keys}");
    assert_eq!(
        lines
            .iter()
            .filter(|l| l.ends_with("user_command queued"))
            .count(),
        5,
        "{keys}"
    );
    assert!(
        keys.contains("vx +0.30 vy -0.10 yaw +0.20  user_command queued"),
        "{keys}"
    );
    assert!(keys.contains("status: t "), "{keys}");
    assert!(keys.contains("mode \"damping\" applied: true"), "{keys}");

    let out = daemon.wait_with_output().unwrap();
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    // The e-stop (or the fault before it) left the robot damping; once stopped it is limp.
    let damped = summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t["to"] == "Damping");
    assert!(damped, "{}", summary["transitions"]);
    // The log recorded every period up to the stop.
    assert!(read_log_file(&log).unwrap().records.len() > 1000);
    // The live status: a line per wall second, with the sim's speed and ball distance.
    let stderr = String::from_utf8_lossy(&out.stderr);
    let status: Vec<&str> = stderr.lines().filter(|l| l.contains("misses")).collect();
    assert!((4..=9).contains(&status.len()), "{stderr}");
    assert!(
        status.iter().all(|l| l.contains("  skill ")
            && l.contains(" m/s  ball ")
            && l.contains(" command vx ")),
        "{stderr}"
    );
    assert!(status.iter().any(|l| l.contains("] Damping ")), "{stderr}");
}
