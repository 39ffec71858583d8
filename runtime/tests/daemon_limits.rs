//! Joint-target clamping and the per-joint torque bound act on every IO period: a wild skill
//! asking for ±100 rad never gets a command outside the robot's limits.
//!
//! The fixture `wild` skill's frame is twelve copies of its gait clock phase `g`, each
//! `(g − 0.25)·(±400)` with the sign alternating joint by joint; its clock runs at 25 Hz at
//! the skill's 50 Hz, so `g` alternates 0.5, 0.0, ... and the frame alternates
//! `(+100, −100, +100, ...)` and `(−100, +100, ...)` every skill period. The identity body
//! makes that the action, decoded with scale 1 (clip 1000): joint targets `default ± 100 rad`
//! flipping sign every 20 ms, with kp 40 / kd 1.

mod fixtures;

use dribble_bench::run_sim;
use dribble_hal::robot::GO2;
use dribble_hal::{JOINT_COUNT, LowCommand};
use dribble_runtime::telemetry::read_log_file;
use fixtures::{HighLevel, LowLevel, RUNNING, Term};

/// Telemetry mode byte of Passive.
const PASSIVE: u8 = 0;

fn wild() -> LowLevel {
    LowLevel {
        name: "wild",
        terms: (0..JOINT_COUNT)
            .map(|p| {
                let sign = if p.is_multiple_of(2) { 1.0 } else { -1.0 };
                Term::new(
                    "gait_timing_index",
                    1,
                    &format!("offset = 0.25\nscale = {:?}", 400.0 * sign),
                )
            })
            .collect(),
        clock: Some((25.0, [0.0; 4])),
        action_scale: 1.0,
        action_clip: 1000.0,
        kp: 40.0,
        kd: 1.0,
    }
}

#[test]
fn a_wild_action_never_leaves_the_position_limits_or_the_torque_bound() {
    let dir = fixtures::scratch("wild");
    let packages = fixtures::write_packages(&dir, &HighLevel::always("wild"), &[wild()]);
    let log_path = dir.join("wild.tlm");
    let summary = run_sim(fixtures::config(packages, 9, 4.0, log_path.clone())).unwrap();
    eprintln!("transitions {:?}", summary.transitions);
    let log = read_log_file(&log_path).unwrap();
    // 4 s, then the stop sequence (damping, one passive period): all of it within bounds.
    assert_eq!(log.records.len(), 2000 + fixtures::STOP_RECORDS);

    let mut wild_periods = 0;
    let mut passive_periods = 0;
    let mut at_position_limit = 0u64;
    let mut torque_saturated = 0u64;
    let mut velocity_target = 0u64;
    let mut bare_beyond = 0u64;
    let mut worst_ratio = 0.0f64;
    for r in &log.records {
        // What the skill asked for this period (its frame is the action): ±100.
        if r.mode == RUNNING && r.skill == 0 {
            let sign = r.observation[0].signum();
            for p in 0..JOINT_COUNT {
                let expected = if p.is_multiple_of(2) { 100.0 } else { -100.0 } * sign;
                assert_eq!(r.observation[p], expected, "record at {} ns", r.stamp_ns);
            }
            wild_periods += 1;
        }
        let tau = fixtures::commanded_torque(r);
        if r.mode == PASSIVE {
            // Passive: zero gains and feed-forward (no torque), targets at the default pose.
            assert_eq!(
                r.command,
                LowCommand::hold(GO2.default_position_rad, 0.0, 0.0),
                "record at {} ns",
                r.stamp_ns
            );
            passive_periods += 1;
        }
        for (j, &tau_j) in tau.iter().enumerate() {
            let q_des = r.command.position_rad[j];
            let (lo, hi) = (GO2.position_min_rad[j], GO2.position_max_rad[j]);
            assert!(
                (lo..=hi).contains(&q_des),
                "joint {j} at {} ns: target {q_des} outside [{lo}, {hi}]",
                r.stamp_ns
            );
            let limit = GO2.torque_limit_nm[j];
            assert!(
                tau_j.abs() <= limit * (1.0 + 1e-12),
                "joint {j} at {} ns: commanded torque {} beyond ±{limit}",
                r.stamp_ns,
                tau_j
            );
            // Where no velocity target or feed-forward was needed, the motor law is the bare
            // kp·(q_des − q) − kd·dq the acceptance names. Where the position limits leave no
            // target inside the torque interval (a fast joint against its stop), the bare law
            // would exceed the bound and the supervisor adds the velocity target that cancels
            // the excess damping torque.
            let bare = r.command.kp_nm_rad[j] * (q_des - r.state.joint_position_rad[j])
                - r.command.kd_nm_s_rad[j] * r.state.joint_velocity_rad_s[j];
            if r.command.velocity_rad_s[j] == 0.0 && r.command.torque_ff_nm[j] == 0.0 {
                assert!(bare.abs() <= limit * (1.0 + 1e-12));
            } else {
                velocity_target += 1;
                if bare.abs() > limit {
                    bare_beyond += 1;
                }
            }
            if r.mode == RUNNING && r.skill == 0 {
                worst_ratio = worst_ratio.max(tau_j.abs() / limit);
                if q_des == lo || q_des == hi {
                    at_position_limit += 1;
                }
                if (tau_j.abs() - limit).abs() <= limit * 1e-12 {
                    torque_saturated += 1;
                }
            }
        }
    }
    eprintln!(
        "{wild_periods} periods with ±100 rad targets: {at_position_limit} joint-periods \
         clamped to a position limit, {torque_saturated} at the torque bound, {velocity_target} \
         needing a velocity target ({bare_beyond} of them with the bare law beyond the bound); largest |τ|/bound {worst_ratio:.6}"
    );
    assert!(wild_periods > 100, "{summary:#?}");
    // 0.5 s of Passive before the stand-up, and the stop sequence's last period.
    assert_eq!(passive_periods, 251);
    // The bounds really act: targets 100 rad away are cut to the torque interval around q,
    // so the torque sits exactly at the bound.
    assert!(torque_saturated > 0 && worst_ratio > 0.999_999);
}
