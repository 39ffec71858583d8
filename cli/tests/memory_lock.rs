//! Resident memory of the wall-clock daemon with its memory locked: `dribble-rt run --realtime`
//! for 6 s, `/proc/PID/status` sampled every 100 ms. The pages are locked (VmLck > 0) and the
//! peak resident set stays within the 64 MiB budget (locking everything mapped, as
//! `MCL_CURRENT | MCL_FUTURE` alone does, took about 100 MiB). `make bench-memory` measures
//! 60 s runs on the sim and on LCM side by side with unlocked runs.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The resident-memory budget of the locked daemon, KiB.
const BUDGET_KIB: u64 = 64 * 1024;

/// A `kB` field of `/proc/PID/status`.
fn status_kib(pid: u32, field: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[test]
fn the_locked_wall_clock_daemon_stays_within_64_mib() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "run",
            "--terrain",
            "flat",
            "--duration",
            "6",
            "--realtime",
            "--force",
            "--json",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (mut hwm_kib, mut locked_kib) = (0, 0);
    while child.try_wait().unwrap().is_none() {
        hwm_kib = status_kib(pid, "VmHWM:").unwrap_or(hwm_kib);
        locked_kib = status_kib(pid, "VmLck:").unwrap_or(locked_kib);
        std::thread::sleep(Duration::from_millis(100));
    }
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    if stderr.contains("mlockall not applied") {
        eprintln!("memory locking not permitted here: {stderr}");
        return;
    }
    eprintln!(
        "locked daemon: VmHWM {:.1} MiB, VmLck {:.1} MiB",
        hwm_kib as f64 / 1024.0,
        locked_kib as f64 / 1024.0
    );
    assert!(locked_kib > 0, "nothing locked");
    assert!(
        hwm_kib <= BUDGET_KIB,
        "VmHWM {hwm_kib} KiB above the {BUDGET_KIB} KiB budget"
    );
}
