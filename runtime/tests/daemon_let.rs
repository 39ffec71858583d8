//! Logical-execution-time data flow through the daemon, proved with a probe skill.
//!
//! The probe's body is the identity and its observation is the joint positions relative to
//! the default pose, so the joint target it commands encodes the state it read:
//! `q_des[j] = default[j] + f64(0.5_f32 · (f32(q[j]) − f32(default[j])))`, an exact,
//! invertible function of the one observed signal. The telemetry log records, for every IO
//! period, the state the IO task read and the command it wrote, so the offsets can be read
//! off the log.
//!
//! The LET rules of `daemon.rs` (every cell is visible at release + deadline, deadline =
//! period; within a tick the IO job runs before the skill job):
//! - the IO job released at `t − 2 ms` publishes its state snapshot visible at `t`; the IO job
//!   of `t` itself publishes only for `t + 2 ms`, so the skill job released at `t` reads the
//!   state the IO task read at **`t − 2 ms`**;
//! - the skill job of `t` publishes its targets visible at `t + 20 ms` (its deadline), and the
//!   next skill job's replace them at `t + 40 ms`, so the IO periods **`[t + 20 ms, t + 40 ms)`**
//!   (ten of them) command the targets computed at `t`; with a skill's output offset (matched
//!   to its trained delay, `dribble_runtime::let_offset`) the window is `[t + offset, t +
//!   offset + 20 ms)`.

mod fixtures;

use dribble_bench::run_sim;
use dribble_hal::JOINT_COUNT;
use dribble_hal::robot::GO2;
use dribble_runtime::supervisor::Mode;
use dribble_runtime::telemetry::{RECORD_SIZE, TelemetryRecord, read_log_file};
use fixtures::{HighLevel, IO_NS, LowLevel, RUNNING, SKILL_NS, Term};

/// Probe action scale (exact in f32: a power of two).
const PROBE_SCALE: f32 = 0.5;

/// What the probe commands for a state with joint positions `q` (SDK order): the runtime's
/// arithmetic exactly (observation in f32, action scale in f32, target in f64).
fn probe_target(q: &[f64; JOINT_COUNT]) -> [f64; JOINT_COUNT] {
    core::array::from_fn(|j| {
        let default = GO2.default_position_rad[j];
        let observed = q[j] as f32 - default as f32;
        default + f64::from(PROBE_SCALE * observed)
    })
}

fn probe() -> LowLevel {
    LowLevel {
        name: "let_probe",
        terms: vec![Term::new("joint_position", JOINT_COUNT, "")],
        clock: None,
        action_scale: f64::from(PROBE_SCALE),
        action_clip: 100.0,
        // The stand-up gains: no ramp after Running starts, and at kp 40 the torque bound
        // admits |q_des − q| up to ≈ 0.59 rad, far beyond the probe's half-offset targets, so
        // the supervisor passes the targets through unchanged (checked below).
        kp: 40.0,
        kd: 1.0,
    }
}

#[test]
fn the_command_of_period_k_derives_from_the_snapshot_at_its_skill_release() {
    check_let_offset("let", None, SKILL_NS);
}

/// A probe trained without delay (`trained_action_delay_s = 0`): the daemon picks the
/// smallest offset the schedule proves, the next IO period, so the command derived from the
/// state read at a release is applied from the next IO period on; the run stays
/// byte-identical.
#[test]
fn with_a_two_millisecond_output_offset_the_command_applies_from_the_next_io_period() {
    let (log, offset) = check_let_offset("let-2ms", Some(0.0), IO_NS);
    let (again, _) = check_let_offset("let-2ms-again", Some(0.0), IO_NS);
    assert_eq!(offset, IO_NS);
    assert!(log == again, "two seeded runs wrote different records");
}

/// Run the probe (with `trained_action_delay_s`, when given) and check every IO period's
/// command against the state read one IO period before the skill release whose output is
/// visible then, `offset_ns` after it; returns the log's bytes and the offset the daemon chose.
fn check_let_offset(name: &str, trained_delay_s: Option<f64>, offset_ns: u64) -> (Vec<u8>, u64) {
    let dir = fixtures::scratch(name);
    let packages = fixtures::write_packages(&dir, &HighLevel::always("let_probe"), &[probe()]);
    if let Some(delay) = trained_delay_s {
        let manifest = packages.join("let_probe/skill.toml");
        let text = std::fs::read_to_string(&manifest).unwrap();
        let text = text.replacen(
            "rate_hz = 50.0\n",
            &format!("rate_hz = 50.0\ntrained_action_delay_s = {delay:?}\n"),
            1,
        );
        std::fs::write(&manifest, text).unwrap();
    }
    let log_path = dir.join("let.tlm");
    let summary = run_sim(fixtures::config(packages, 11, 3.5, log_path.clone())).unwrap();
    assert_eq!(summary.mode_at_stop, Mode::Running, "{summary:#?}");
    assert_eq!(summary.step_errors, 0);
    let chosen = summary.skill_usage[0].output_offset_ns;
    assert_eq!(chosen, offset_ns, "the daemon's output offset");
    let log = read_log_file(&log_path).unwrap();
    assert_eq!(log.records.len(), 1750 + fixtures::STOP_RECORDS);
    // The records' bytes (the header names the run's own folders).
    let file = std::fs::read(&log_path).unwrap();
    let bytes = file[file.len() - log.records.len() * RECORD_SIZE..].to_vec();
    // The 3.5 s of the duration (the stop sequence runs no skill).
    let records: &[TelemetryRecord] = &log.records[..1750];
    for (k, r) in records.iter().enumerate() {
        assert_eq!(r.stamp_ns, k as u64 * IO_NS);
    }
    let idx = |t_ns: u64| (t_ns / IO_NS) as usize;

    // Running from 2.5 s; the first skill release reading a Running snapshot is 2.52 s (the
    // IO job of 2.5 s, the first in Running, is visible from 2.502 s), so its targets drive
    // the motors from 2.52 s + offset. Before that the placeholder (skill 255) is shown.
    assert_eq!(records[idx(2_500_000_000)].mode, RUNNING);
    assert_eq!(records[idx(2_520_000_000 + offset_ns - IO_NS)].skill, 255);
    assert_eq!(records[idx(2_520_000_000 + offset_ns)].skill, 0);

    let mut checked_periods = 0;
    let mut wrong_offset_matches = 0;
    let mut releases = 0;
    let mut t = 2_520_000_000u64;
    while t + 2 * SKILL_NS <= 3_500_000_000 {
        // The snapshot visible at the release t: the state the IO task read at t − 2 ms.
        let snapshot = &records[idx(t - IO_NS)].state;
        let expected = probe_target(&snapshot.joint_position_rad);
        // The same function of the state read at t (one IO period later: not visible to the
        // skill at t under LET) must differ, or the test could not tell the offsets apart.
        let too_late = probe_target(&records[idx(t)].state.joint_position_rad);
        if too_late == expected {
            wrong_offset_matches += 1;
        }
        let (first, last) = (idx(t + offset_ns), idx(t + offset_ns + SKILL_NS));
        for (k, r) in records.iter().enumerate().take(last).skip(first) {
            assert_eq!(r.mode, RUNNING, "record {k}");
            assert_eq!(r.skill, 0, "record {k}");
            assert_eq!(
                r.command.position_rad,
                expected,
                "IO period {} ns: the command must come from the state read at {} ns",
                r.stamp_ns,
                t - IO_NS
            );
            // The observation summary the IO period shows is the probe's frame at t: the
            // joint offsets of that snapshot, in the policy's (Isaac) order.
            for (p, name) in ["FL", "FR", "RL", "RR"]
                .iter()
                .flat_map(|leg| ["hip", "thigh", "calf"].map(|j| format!("{leg}_{j}_joint")))
                .enumerate()
            {
                let j = GO2.joint_index(&name).unwrap();
                assert_eq!(
                    r.observation[p],
                    snapshot.joint_position_rad[j] as f32 - GO2.default_position_rad[j] as f32,
                    "record {k}, policy joint {p} ({name})"
                );
            }
            // The supervisor passed the targets through unbounded: the gains are the probe's
            // and no velocity target or feed-forward was needed.
            assert_eq!(r.command.kp_nm_rad, [40.0; JOINT_COUNT]);
            assert_eq!(r.command.kd_nm_s_rad, [1.0; JOINT_COUNT]);
            assert_eq!(r.command.velocity_rad_s, [0.0; JOINT_COUNT]);
            assert_eq!(r.command.torque_ff_nm, [0.0; JOINT_COUNT]);
            checked_periods += 1;
        }
        releases += 1;
        t += SKILL_NS;
    }
    // Releases 2.52 s ..= 3.46 s, ten IO periods each.
    assert_eq!(releases, 48);
    assert_eq!(checked_periods, 480);
    assert_eq!(wrong_offset_matches, 0);
    (bytes, chosen)
}
