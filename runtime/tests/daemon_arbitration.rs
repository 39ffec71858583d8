//! A scripted high level switching skills every 100 ms through the daemon: the switch lands at
//! skill boundaries, the gains ramp linearly over `supervisor.gain_ramp_ns`, and the commanded
//! torque never steps by more than the ramp allows.
//!
//! The fixture actor's observation is its gait clock's phase twice, `[g − 0.25, −(g − 0.25)]`,
//! and its logits are that frame (argmax). Its clock runs at 5 Hz at the actor's 10 Hz, so
//! the phase after each step alternates 0.5, 0.0, 0.5, ...: logits (0.25, −0.25) pick skill 0
//! (`soft`, kp 20 / kd 0.5), logits (−0.25, 0.25) pick skill 1 (`stiff`, kp 40 / kd 1.0). The
//! start-up measurement resets the clock, and the actor steps from the first high-level
//! release that sees StandUp (0.6 s), so the release at `h` ms picks `soft` when `h / 100` is
//! even. Both skills hold the default pose (action 0), so only the gains change.

mod fixtures;

use dribble_bench::run_sim;
use dribble_hal::JOINT_COUNT;
use dribble_hal::robot::GO2;
use dribble_runtime::supervisor::Mode;
use dribble_runtime::telemetry::read_log_file;
use fixtures::{HighLevel, IO_NS, LowLevel, RUNNING, Term};

/// The configured ramp: 60 ms, shorter than the 100 ms between switches so every ramp
/// completes and the values at known ticks are exact.
const RAMP_NS: u64 = 60_000_000;
const SOFT: (f64, f64) = (20.0, 0.5);
const STIFF: (f64, f64) = (40.0, 1.0);

fn scripted_actor() -> HighLevel {
    HighLevel {
        skills: vec!["soft", "stiff"],
        terms: vec![
            Term::new("gait_timing_index", 1, "offset = 0.25"),
            Term::new("gait_timing_index", 1, "offset = 0.25\nscale = -1.0"),
        ],
        clock: Some((5.0, [0.0; 4])),
    }
}

/// The gains the ramp gives `elapsed_ns` after a switch from `from` to `to`, computed as the
/// supervisor's `GainRamp::at` does.
fn ramp(from: (f64, f64), to: (f64, f64), elapsed_ns: u64) -> (f64, f64) {
    if elapsed_ns >= RAMP_NS {
        return to;
    }
    let s = elapsed_ns as f64 / RAMP_NS as f64;
    (from.0 + (to.0 - from.0) * s, from.1 + (to.1 - from.1) * s)
}

#[test]
fn switching_every_100_ms_ramps_gains_and_bounds_torque_steps() {
    let dir = fixtures::scratch("arbitration");
    let packages = fixtures::write_packages(
        &dir,
        &scripted_actor(),
        &[
            LowLevel::hold("soft", SOFT.0, SOFT.1),
            LowLevel::hold("stiff", STIFF.0, STIFF.1),
        ],
    );
    let log_path = dir.join("switch.tlm");
    let mut config = fixtures::config(packages, 5, 3.5, log_path.clone());
    config.supervisor.gain_ramp_ns = RAMP_NS;
    let summary = run_sim(config).unwrap();
    assert_eq!(summary.mode_at_stop, Mode::Running, "{summary:#?}");

    // Switches at the skill releases 2.6, 2.7, ..., 3.4 s (the decision of the high-level
    // release at h is visible at h + 100 ms, a skill boundary); 2.52 s entered `soft` (the
    // decision of 2.4 s).
    let switches: Vec<(u64, &str, &str)> = summary
        .switch_log
        .iter()
        .map(|s| {
            (
                (s.time_s * 1e3).round() as u64,
                s.from.as_str(),
                s.to.as_str(),
            )
        })
        .collect();
    let expected: Vec<(u64, &str, &str)> = (0..9u64)
        .map(|m| {
            let at = 2600 + 100 * m;
            if m.is_multiple_of(2) {
                (at, "soft", "stiff")
            } else {
                (at, "stiff", "soft")
            }
        })
        .collect();
    assert_eq!(switches, expected);
    assert_eq!(summary.skill_switches, 9);
    // 49 skill jobs in Running (2.52 ..= 3.48 s): soft runs 2.52–2.58 (4 jobs), then five
    // jobs per 100 ms alternately.
    let usage: Vec<u64> = summary.skill_usage.iter().map(|u| u.invocations).collect();
    assert_eq!(usage, [4 + 5 * 4, 5 * 5]);

    let log = read_log_file(&log_path).unwrap();
    let records = &log.records;
    let idx = |t_ms: u64| (t_ms * 1_000_000 / IO_NS) as usize;

    // Exact gains at every IO period from the first switch on: the targets of the skill job
    // at s are visible at s + 20 ms, where the supervisor starts ramping from the settled old
    // gains; the ramp ends 60 ms later.
    let mut checked = 0;
    // Up to the end of the duration (3.5 s); the stop sequence follows.
    for r in &records[idx(2620)..idx(3500)] {
        let t_ms = r.stamp_ns / 1_000_000;
        let m = (t_ms - 2620) / 100;
        let switch_ns = (2620 + 100 * m) * 1_000_000;
        let (from, to) = if m.is_multiple_of(2) {
            (SOFT, STIFF)
        } else {
            (STIFF, SOFT)
        };
        let (kp, kd) = ramp(from, to, r.stamp_ns - switch_ns);
        assert_eq!(r.mode, RUNNING);
        assert_eq!(r.command.kp_nm_rad, [kp; JOINT_COUNT], "kp at {t_ms} ms");
        assert_eq!(r.command.kd_nm_s_rad, [kd; JOINT_COUNT], "kd at {t_ms} ms");
        checked += 1;
    }
    assert_eq!(checked, 440);
    // Spot values: halfway through the first ramp up, and the last period of a ramp down.
    assert_eq!(records[idx(2650)].command.kp_nm_rad[0], 30.0);
    assert_eq!(records[idx(2650)].command.kd_nm_s_rad[0], 0.75);
    assert_eq!(records[idx(2680)].command.kp_nm_rad[0], 40.0);
    assert_eq!(
        records[idx(2778)].command.kp_nm_rad[0],
        40.0 + (20.0 - 40.0) * (58.0 / 60.0)
    );

    // Torque steps. With q_des fixed at the default pose (both skills hold it; the bound
    // never acts: no velocity target, no feed-forward), the commanded torque is
    // τ = kp·(q_des − q) − kd·dq, and between consecutive IO periods
    //   Δτ = [Δkp·e' − Δkd·dq']  +  [kp·Δe − kd·Δdq],   e = q_des − q,
    // a gain part and the part a fixed-gain PD has anyway. The ramp moves kp by at most
    // |40 − 20|·2 ms / 60 ms = 2/3 N·m/rad and kd by 0.5·2/60 = 1/60 N·m·s/rad per period, so
    // the gain part is bounded by (2/3)·|e'| + (1/60)·|dq'|; an unramped switch would step it
    // by 20·|e'| + 0.5·|dq'|.
    let dkp_max = (STIFF.0 - SOFT.0) * IO_NS as f64 / RAMP_NS as f64;
    let dkd_max = (STIFF.1 - SOFT.1) * IO_NS as f64 / RAMP_NS as f64;
    let mut worst_gain_part = 0.0f64;
    let mut worst_unramped = 0.0f64;
    let mut worst_step = 0.0f64;
    for pair in records[idx(2540)..idx(3500)].windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        for j in 0..JOINT_COUNT {
            assert_eq!(b.command.position_rad[j], GO2.default_position_rad[j]);
            assert_eq!(b.command.velocity_rad_s[j], 0.0);
            assert_eq!(b.command.torque_ff_nm[j], 0.0);
            let (ea, eb) = (
                a.command.position_rad[j] - a.state.joint_position_rad[j],
                b.command.position_rad[j] - b.state.joint_position_rad[j],
            );
            let (dqa, dqb) = (
                a.state.joint_velocity_rad_s[j],
                b.state.joint_velocity_rad_s[j],
            );
            let tau_a = fixtures::commanded_torque(a)[j];
            let tau_b = fixtures::commanded_torque(b)[j];
            let dkp = b.command.kp_nm_rad[j] - a.command.kp_nm_rad[j];
            let dkd = b.command.kd_nm_s_rad[j] - a.command.kd_nm_s_rad[j];
            assert!(
                dkp.abs() <= dkp_max * (1.0 + 1e-12),
                "Δkp {dkp} at {}",
                b.stamp_ns
            );
            assert!(
                dkd.abs() <= dkd_max * (1.0 + 1e-12),
                "Δkd {dkd} at {}",
                b.stamp_ns
            );
            let fixed_gain_part =
                a.command.kp_nm_rad[j] * (eb - ea) - a.command.kd_nm_s_rad[j] * (dqb - dqa);
            let gain_part = (tau_b - tau_a) - fixed_gain_part;
            let bound = dkp_max * eb.abs() + dkd_max * dqb.abs();
            assert!(
                gain_part.abs() <= bound + 1e-9,
                "joint {j} at {} ns: gain part of the torque step {gain_part} > {bound}",
                b.stamp_ns
            );
            worst_gain_part = worst_gain_part.max(gain_part.abs());
            worst_unramped =
                worst_unramped.max((STIFF.0 - SOFT.0) * eb.abs() + (STIFF.1 - SOFT.1) * dqb.abs());
            worst_step = worst_step.max((tau_b - tau_a).abs());
        }
    }
    eprintln!(
        "largest gain-induced torque step {worst_gain_part:.4} N·m (an unramped switch: up to \
         {worst_unramped:.4} N·m); largest total torque step {worst_step:.4} N·m"
    );
    assert!(worst_gain_part > 0.0 && worst_gain_part * 20.0 < worst_unramped);
}
