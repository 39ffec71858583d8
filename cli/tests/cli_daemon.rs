//! `dribble-rt run` and `dribble-rt replay` as processes: a sim run replays byte for byte (and a
//! tampered log is caught); SIGTERM damps, flushes the log and exits 0; the control socket
//! (mode 0600) survives malformed and unknown requests, a 1 MiB line, abrupt disconnects and
//! 100 connections at once while the daemon keeps its rate (0 misses in virtual time), and its
//! e-stop reaches Damping.

use dribble_runtime::telemetry::{RECORD_SIZE, read_log_file};
use dribble_test_support::scratch;
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn binary() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dribble-rt"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    c
}

#[test]
fn a_sim_run_replays_byte_for_byte_and_a_tampered_log_is_caught() {
    let dir = scratch("replay");
    let log = dir.join("run.tlm");
    let out = binary()
        .args([
            "run",
            "--terrain",
            "flat",
            "--duration",
            "3",
            "--seed",
            "3",
            "--force",
        ])
        .arg("--telemetry")
        .arg(&log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replay = binary().arg("replay").arg(&log).output().unwrap();
    let stdout = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    assert!(stdout.contains("logs are byte-identical"), "{stdout}");
    // 3 s of IO periods, 0.5 s of the stop sequence's damping, its one passive period.
    assert!(stdout.contains("1751 records"), "{stdout}");

    // One bit of one joint position in record 1000, as a corrupted or edited log would have.
    let mut bytes = std::fs::read(&log).unwrap();
    let header_len = bytes.len() - 1751 * RECORD_SIZE;
    let at = header_len + 1000 * RECORD_SIZE + 40 + 3 * 8;
    bytes[at] ^= 1;
    let tampered = dir.join("tampered.tlm");
    std::fs::write(&tampered, &bytes).unwrap();
    let replay = binary().arg("replay").arg(&tampered).output().unwrap();
    let stdout = String::from_utf8_lossy(&replay.stdout);
    assert_eq!(replay.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("record 1000 differs first in state.joint_position_rad[3]"),
        "{stdout}"
    );
}

/// Wait until the daemon answers `status` on `socket`: the socket is bound before the start-up
/// measurement ends, and on a loaded host that measurement can outlast one request's timeout.
fn wait_until_served(socket: &Path, limit: Duration) {
    let started = Instant::now();
    loop {
        if socket.exists()
            && ask(socket, b"{\"cmd\":\"status\"}\n").is_some_and(|r| r["ok"] == true)
        {
            return;
        }
        assert!(
            started.elapsed() < limit,
            "{} never answered",
            socket.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn finish(child: Child) -> (i32, Value, String) {
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let summary = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}{stderr}", String::from_utf8_lossy(&out.stdout)));
    (out.status.code().unwrap_or(-1), summary, stderr)
}

#[test]
fn sigterm_damps_flushes_the_log_and_exits_zero() {
    let dir = scratch("sigterm");
    let (log, socket) = (dir.join("run.tlm"), dir.join("ctl.sock"));
    let child = binary()
        .args([
            "run",
            "--terrain",
            "flat",
            "--duration",
            "1000",
            "--force",
            "--json",
        ])
        .arg("--telemetry")
        .arg(&log)
        .arg("--control-socket")
        .arg(&socket)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // In virtual time (so no host stall can damp the robot first): the socket appears when the
    // loop is about to start; 2 s of wall time later the robot has long been standing.
    wait_until_served(&socket, Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(2));
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let (code, summary, stderr) = finish(child);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(summary["final_mode"], "Passive", "{summary:#}");
    let transitions = summary["transitions"].as_array().unwrap();
    let [damped, passive] = &transitions[transitions.len() - 2..] else {
        unreachable!()
    };
    assert_eq!(damped["to"], "Damping");
    assert_eq!(damped["cause"], serde_json::json!({ "operator": "signal" }));
    assert_eq!(passive["to"], "Passive");
    assert_eq!(
        passive["cause"],
        serde_json::json!({ "operator": "signal" })
    );
    // Damping for exactly stop_damping_s (0.5 s) after the signal, one passive period, then
    // the end, long before the 1000 s the run was given.
    let simulated_s = summary["simulated_s"].as_f64().unwrap();
    let damped_at = damped["time_s"].as_f64().unwrap();
    assert!(damped_at > 3.0, "{summary:#}");
    let passive_at = passive["time_s"].as_f64().unwrap();
    assert!((passive_at - damped_at - 0.5).abs() < 1e-9, "{summary:#}");
    assert!(
        (simulated_s - passive_at - 0.002).abs() < 1e-9,
        "{summary:#}"
    );
    assert!(simulated_s < 1000.0, "{simulated_s}");
    // The log is complete: every record written, none dropped, Passive at the end.
    let written = summary["telemetry_records_written"].as_u64().unwrap();
    assert_eq!(summary["telemetry_records_dropped"], 0);
    let records = read_log_file(&log).unwrap().records;
    assert_eq!(records.len() as u64, written);
    assert_eq!(records.last().unwrap().mode, 0);
    assert!(!socket.exists(), "the socket is removed at exit");
}

/// One request on a fresh connection; the reply, or `None` if the daemon closed it.
fn ask(socket: &Path, line: &[u8]) -> Option<Value> {
    let mut stream = UnixStream::connect(socket).ok()?;
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let _ = stream.write_all(line);
    let mut reply = String::new();
    BufReader::new(stream).read_line(&mut reply).ok()?;
    serde_json::from_str(&reply).ok()
}

/// Malformed and unknown requests, a 1 MiB line, 20 abrupt disconnects and 100 connections at
/// once: each gets an error line or a clean close, and the socket answers afterwards.
fn abuse(socket: &Path) {
    let socket = socket.to_path_buf();
    let status = ask(&socket, b"{\"cmd\":\"status\"}\n").expect("status");
    assert_eq!(status["ok"], true, "{status}");
    let malformed = ask(&socket, b"{\"cmd\": \"status\"\n").expect("reply");
    assert_eq!(malformed["ok"], false);
    assert!(
        malformed["error"].as_str().unwrap().contains("line 1"),
        "{malformed}"
    );
    let unknown = ask(&socket, b"{\"cmd\":\"fly\"}\n").expect("reply");
    assert!(
        unknown["error"].as_str().unwrap().contains("fly"),
        "{unknown}"
    );
    // A 1 MiB line: an error, then the connection is closed.
    let mut stream = UnixStream::connect(&socket).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let _ = stream.write_all(&vec![b'x'; 1 << 20]);
    let mut rest = Vec::new();
    let _ = stream.read_to_end(&mut rest);
    let text = String::from_utf8_lossy(&rest);
    assert!(text.contains("\"ok\":false"), "{text}");
    // Abrupt disconnects mid-line.
    for _ in 0..20 {
        let mut s = UnixStream::connect(&socket).unwrap();
        let _ = s.write_all(b"{\"cmd\":\"sta");
    }
    // 100 connections at once: each gets a reply (served or refused) or a clean close.
    let storm: Vec<_> = (0..100)
        .map(|_| {
            let socket = socket.clone();
            std::thread::spawn(move || ask(&socket, b"{\"cmd\":\"status\"}\n"))
        })
        .collect();
    let replies: Vec<Option<Value>> = storm.into_iter().map(|t| t.join().unwrap()).collect();
    let served = replies
        .iter()
        .filter(|r| r.as_ref().is_some_and(|v| v["ok"] == true))
        .count();
    let refusals: Vec<&Value> = replies
        .iter()
        .flatten()
        .filter(|v| v["ok"] == false)
        .collect();
    let refused = refusals.len();
    eprintln!(
        "storm: {served} served, {refused} refused, {} closed",
        100 - served - refused
    );
    // How many are served depends on scheduling: a worker still finishing one of the abrupt
    // disconnects holds its slot for a moment (the exact limit is control_socket.rs's test).
    // Here: the storm is served, and every refusal is the slots-full one.
    assert!(served >= 1, "{served}");
    for refusal in refusals {
        assert!(
            refusal["error"]
                .as_str()
                .is_some_and(|e| e.contains("too many connections")),
            "{refusal}"
        );
    }
    let status = ask(&socket, b"{\"cmd\":\"status\"}\n").expect("status after the storm");
    assert_eq!(status["ok"], true);
}

#[test]
fn the_control_socket_survives_abuse_while_the_daemon_keeps_its_rate_and_estops() {
    let dir = scratch("socket");
    let socket = dir.join("ctl.sock");
    let config = dir.join("daemon.toml");
    std::fs::write(
        &config,
        format!(
            "hal = \"sim\"\nskills_dir = \"skills/placeholders\"\nduration_s = 400.0\nforce = true\nwatch_skills = false\ncontrol_socket = \"{}\"\n[sim]\nterrain = \"flat\"\nseed = 6\n",
            socket.display()
        ),
    )
    .unwrap();
    let child = binary()
        .arg("run")
        .arg("--config")
        .arg(&config)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_until_served(&socket, Duration::from_secs(60));
    let meta = std::fs::metadata(&socket).unwrap();
    assert!(meta.file_type().is_socket());
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);

    abuse(&socket);
    let estop = ask(&socket, b"{\"cmd\":\"estop\"}\n").expect("estop reply");
    assert_eq!(estop["ok"], true, "{estop}");
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let (code, summary, stderr) = finish(child);
    assert_eq!(code, 0, "{stderr}");
    let estop = summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["to"] == "Damping")
        .unwrap_or_else(|| panic!("{summary:#}"))
        .clone();
    assert_eq!(
        estop["cause"],
        serde_json::json!({ "operator": "control_socket" }),
        "{summary:#}"
    );
    for task in summary["deadline_misses"].as_array().unwrap() {
        assert_eq!(task["misses"], 0, "{task}");
    }
}

fn realtime_config(dir: &Path, name: &str, socket: Option<&Path>) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let socket = socket.map_or(String::new(), |s| {
        format!("control_socket = \"{}\"\n", s.display())
    });
    std::fs::write(
        &path,
        format!(
            "hal = \"sim\"\nskills_dir = \"skills/placeholders\"\nduration_s = 16.0\nrealtime = true\nforce = true\nwatch_skills = false\n{socket}[sim]\nterrain = \"flat\"\nseed = 8\n"
        ),
    )
    .unwrap();
    path
}

/// Two wall-clock daemons at once on the same host (so both see the same host noise): one takes
/// 100 swaps of its active skill over its control socket at 10 Hz and then the socket abuse of
/// the virtual-time test, the other nothing.
#[test]
fn wall_clock_swaps_and_socket_abuse_cost_no_more_misses_than_nothing_side_by_side() {
    let dir = scratch("wall-swaps");
    let v1 =
        dribble_skills::bundled::write_go2_package_versions(&dir.join("v1"), 1, Some("loco_rough"))
            .unwrap()
            .remove(0);
    let v0 =
        dribble_skills::bundled::write_go2_package_versions(&dir.join("v0"), 0, Some("loco_rough"))
            .unwrap()
            .remove(0);
    let socket = dir.join("ctl.sock");
    let spawn = |config: PathBuf| {
        binary()
            .arg("run")
            .arg("--config")
            .arg(config)
            .arg("--json")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let with_swaps = spawn(realtime_config(&dir, "swaps", Some(&socket)));
    let without = spawn(realtime_config(&dir, "plain", None));
    wait_until_served(&socket, Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(1));
    let mut replies = 0;
    for k in 0..100 {
        let package = if k % 2 == 0 { &v1 } else { &v0 };
        let line = format!(
            "{{\"cmd\":\"swap\",\"skill\":\"loco_rough\",\"path\":\"{}\"}}\n",
            package.display()
        );
        let reply = ask(&socket, line.as_bytes()).expect("swap reply");
        assert_eq!(reply["ok"], true, "{reply}");
        replies += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    abuse(&socket);
    let (code, swapped, stderr) = finish(with_swaps);
    assert_eq!(code, 0, "{stderr}");
    let (code, plain, stderr) = finish(without);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(replies, 100);
    assert_eq!(swapped["swaps_activated"], 100, "{:#}", swapped["swaps"]);
    let misses = |s: &Value| -> u64 {
        s["deadline_misses"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["misses"].as_u64().unwrap())
            .sum()
    };
    let mut delays_ms: Vec<f64> = swapped["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (r["activated_ns"].as_u64().unwrap() - r["requested_ns"].as_u64().unwrap()) as f64 / 1e6
        })
        .collect();
    delays_ms.sort_by(f64::total_cmp);
    eprintln!(
        "misses with 100 swaps and the socket abuse: {}, undisturbed: {}; request to active (last {}): median {:.1} ms, max {:.1} ms",
        misses(&swapped),
        misses(&plain),
        delays_ms.len(),
        delays_ms[delays_ms.len() / 2],
        delays_ms[delays_ms.len() - 1]
    );
    assert!(delays_ms[delays_ms.len() - 1] <= 100.0, "{delays_ms:?}");
    // Host stalls hit both runs alike but not identically, and on two cores the swapping
    // daemon's own loader thread competes with both loops (CI measured 168 against 127). A swap
    // that cost its loop time would miss periods on every one of the 100 swaps: at 5 misses a
    // swap that is 500 more, far beyond this margin.
    assert!(
        misses(&swapped) <= 2 * misses(&plain) + 50,
        "with swaps {}, without {}",
        misses(&swapped),
        misses(&plain)
    );
}
