//! Supervisor faults through the daemon with the simulator's fault injection, one test each:
//! stale state (25 ms without a new state), a push that rolls the robot past the tilt limit,
//! a NaN action, 5 consecutive deadline misses, a joint-limit breach and an estimated-torque
//! breach. Each must reach Damping within one IO period of the fault becoming visible to the
//! IO task, with the cause in the run summary and the fault code in the telemetry.
//!
//! The supervisor checks faults in its own IO step and switches mode in that same step, so
//! the command of the detecting period is already the damping command (kp 0, kd 2). For each
//! fault the test derives the first IO period in which the fault is visible from the fault's
//! definition and the default thresholds (`SupervisorConfig::default`: state age > 20 ms,
//! |roll|, |pitch| > 0.8 rad, 5 misses, joint limits ± 0.1 rad, torque > 1.25 × bound), checks
//! the log agrees with that derivation, and that the Damping transition is stamped with
//! that very period (delay 0 ≤ 2 ms).
//!
//! Every run uses the fixture `hold` skill (kp 40 / kd 1, default pose): Running from 2.5 s,
//! faults injected at 3.0 s. Fault windows start half a millisecond before the IO tick they
//! aim at, so the sim's `t_s = time_ns · 1e-9` comparison cannot fall on either side of it.

mod fixtures;

use dribble_bench::{run, run_sim, run_sim_observed};
use dribble_hal::robot::GO2;
use dribble_hal::{ImuSample, JOINT_COUNT};
use dribble_hal_sim::faults::{Push, SensorBias, Window};
use dribble_runtime::config::TaskStall;
use dribble_runtime::control::{OperatorRequest, StatusSnapshot, UserCommand};
use dribble_runtime::daemon::{DaemonConfig, DaemonError, RunControl, RunSummary};
use dribble_runtime::supervisor::{Cause, Mode, OperatorSource, SupervisorConfig};
use dribble_runtime::telemetry::{TelemetryRecord, read_log_file};
use fixtures::{DAMPING, HighLevel, IO_NS, LowLevel, PASSIVE, RUNNING, Term};
use std::cell::Cell;
use std::ops::ControlFlow;
use std::path::PathBuf;

/// The fault injection time, ns.
const FAULT_NS: u64 = 3_000_000_000;

fn hold_packages(dir: &std::path::Path) -> PathBuf {
    fixtures::write_packages(
        dir,
        &HighLevel::always("hold"),
        &[LowLevel::hold("hold", 40.0, 1.0)],
    )
}

fn records(config: &DaemonConfig) -> Vec<TelemetryRecord> {
    read_log_file(config.telemetry_path.as_ref().unwrap())
        .unwrap()
        .records
}

/// Check that the run went Passive → StandUp → Running → Damping with the fault `cause`
/// logged at exactly `detected_ns`, that telemetry shows Running without a fault before and
/// Damping with `code` from that period on, and that the detecting period's command is
/// already the damping command.
fn assert_damped_at(
    summary: &RunSummary,
    records: &[TelemetryRecord],
    detected_ns: u64,
    code: u8,
    cause: &str,
) {
    let path: Vec<(f64, Mode, Cause)> = summary
        .transitions
        .iter()
        .map(|t| (t.time_s, t.to, t.cause))
        .collect();
    let runtime = Cause::Operator(OperatorSource::Runtime);
    // The fault's Damping lasts until the duration runs out; the stop sequence then leaves the
    // motors passive.
    assert_eq!(path.len(), 4, "{path:?}");
    assert_eq!(path[3].1, Mode::Passive, "{path:?}");
    assert_eq!(
        path[3].2,
        Cause::Operator(OperatorSource::Duration),
        "{path:?}"
    );
    assert_eq!(path[0], (0.5, Mode::StandUp, runtime));
    assert_eq!(path[1], (2.5, Mode::Running, runtime));
    assert_eq!(path[2].1, Mode::Damping);
    // The fault by its code (the kind) and as the operator reads it.
    let Cause::Fault(fault) = path[2].2 else {
        panic!("damped by a fault: {path:?}")
    };
    assert_eq!(fault.code(), code, "{fault:?}");
    assert_eq!(path[2].2.to_string(), cause);
    // The transition stamp is the detecting IO release (the loop's origin is 0 in virtual
    // time); compare in ns to avoid float formatting.
    assert_eq!((path[2].0 * 1e9).round() as u64, detected_ns, "{path:?}");
    assert_eq!(summary.final_mode, Mode::Passive);
    let (last, records) = records.split_last().unwrap();
    assert_eq!(last.mode, PASSIVE, "the last command is passive");
    assert_eq!(last.command.kp_nm_rad, [0.0; JOINT_COUNT]);
    assert_eq!(last.command.kd_nm_s_rad, [0.0; JOINT_COUNT]);
    for r in records {
        if r.stamp_ns >= 2_500_000_000 && r.stamp_ns < detected_ns {
            assert_eq!(
                (r.mode, r.fault),
                (RUNNING, 0),
                "record at {} ns",
                r.stamp_ns
            );
        } else if r.stamp_ns >= detected_ns {
            assert_eq!(
                (r.mode, r.fault),
                (DAMPING, code),
                "record at {} ns",
                r.stamp_ns
            );
        }
    }
    let first = fixtures::at(records, detected_ns);
    assert_eq!(first.command.kp_nm_rad, [0.0; JOINT_COUNT]);
    assert_eq!(first.command.kd_nm_s_rad, [2.0; JOINT_COUNT]);
}

#[test]
fn stale_state_for_25_ms_damps_when_the_state_is_older_than_20_ms() {
    let dir = fixtures::scratch("stale");
    let mut config = fixtures::config(hold_packages(&dir), 21, 3.2, dir.join("stale.tlm"));
    // [2.9995 s, 3.0245 s): reads at the ticks 3.000 ..= 3.024 s return the state of their
    // first read (stamp 3.000 s); its age at tick t is t − 3.000 s, first beyond 20 ms at
    // 3.022 s (age 22 ms: ages move in 2 ms steps and 20 ms is allowed).
    config.sim.faults.state_loss = Some(Window {
        start_s: 2.9995,
        end_s: 3.0245,
    });
    let summary = run_sim(config.clone()).unwrap();
    let log = records(&config);
    for t in (FAULT_NS..=FAULT_NS + 20_000_000).step_by(IO_NS as usize) {
        assert_eq!(
            fixtures::at(&log, t).state.stamp_ns,
            FAULT_NS,
            "read at {t} ns"
        );
    }
    let detected = FAULT_NS + 22_000_000;
    assert_eq!(fixtures::at(&log, detected).state.stamp_ns, FAULT_NS);
    assert_damped_at(
        &summary,
        &log,
        detected,
        1,
        "fault: robot state is 22000000 ns old",
    );
}

fn roll_pitch(quaternion_wxyz: [f64; 4]) -> (f64, f64) {
    let [roll, pitch, _] = ImuSample {
        quaternion_wxyz,
        ..ImuSample::LEVEL
    }
    .roll_pitch_yaw();
    (roll, pitch)
}

/// Push the robot sideways with the supervisor's tilt limit at `limit_rad`; check it damps in
/// the first period whose state is beyond the limit and return that period's stamp and the
/// largest true roll (the simulator's ground truth) of the run.
fn push_until_damped(name: &str, limit_rad: f64) -> (u64, f64) {
    let dir = fixtures::scratch(name);
    let mut config = fixtures::config(hold_packages(&dir), 3, 4.0, dir.join("tilt.tlm"));
    config.supervisor.tilt_limit_rad = limit_rad;
    // 400 N along +y for 0.1 s (40 N·s on the 15.2 kg Go2) knocks it over onto its side.
    config.sim.faults.pushes = vec![Push {
        at_s: 3.0,
        duration_s: 0.1,
        force_n: [0.0, 400.0, 0.0],
    }];
    let mut max_true_roll = 0.0f64;
    let summary = run_sim_observed(config.clone(), &mut |view| {
        let (roll, _) = roll_pitch(view.robot.base_state().quaternion_wxyz);
        max_true_roll = max_true_roll.max(roll.abs());
        ControlFlow::Continue(())
    })
    .unwrap();
    let log = records(&config);
    // The fault is visible to the IO task in the first period whose state (IMU, with the
    // seeded attitude noise) is beyond the limit.
    let detected = log
        .iter()
        .find(|r| {
            let (roll, pitch) = roll_pitch(r.state.imu.quaternion_wxyz);
            r.stamp_ns >= FAULT_NS && (roll.abs() > limit_rad || pitch.abs() > limit_rad)
        })
        .expect("the push tilts the robot beyond the limit");
    let (roll, pitch) = roll_pitch(detected.state.imu.quaternion_wxyz);
    eprintln!(
        "limit {limit_rad} rad: first read beyond it at {} ns: roll {roll:.4} rad, pitch \
         {pitch:.4} rad; largest true roll {max_true_roll:.3} rad",
        detected.stamp_ns
    );
    assert_damped_at(
        &summary,
        &log,
        detected.stamp_ns,
        2,
        &format!("fault: body tilt roll {roll:.3} rad, pitch {pitch:.3} rad beyond limit"),
    );
    (detected.stamp_ns, max_true_roll)
}

#[test]
fn a_sideways_push_rolls_the_robot_past_the_tilt_limit_and_damps_at_once() {
    // The default tilt limit is 0.8 rad (≈ 46°), so the 1 rad roll of the acceptance is
    // caught on the way, 220 ms after the push starts; the robot really rolls past 1 rad
    // (it ends on its back, damped).
    assert_eq!(SupervisorConfig::default().tilt_limit_rad, 0.8);
    let (detected_ns, max_true_roll) = push_until_damped("tilt08", 0.8);
    assert_eq!(detected_ns, 3_220_000_000);
    assert!(max_true_roll > 1.0, "largest roll {max_true_roll} rad");
    // With the limit at 1 rad the same push is caught when the IMU reads beyond 1 rad.
    let (detected_ns, _) = push_until_damped("tilt10", 1.0);
    assert_eq!(detected_ns, 3_246_000_000);
}

/// A skill that is non-finite on the robot's first state is refused at start-up with the skill
/// and the output element named, before the loop (and any command) starts.
#[test]
fn a_skill_non_finite_on_the_start_up_input_is_refused_by_name() {
    let dir = fixtures::scratch("nan-start-up");
    // A constant 2 scaled by f32::MAX (each finite, so the manifest loads; no clip) overflows
    // to +inf in f32 whatever the state; the identity body passes it through as action 2.
    let mut value = [0.0f64; JOINT_COUNT];
    value[2] = 2.0;
    let overflowing = LowLevel {
        name: "overflowing",
        terms: vec![Term::new(
            "constant",
            JOINT_COUNT,
            &format!("value = {value:?}\nscale = {:?}", f64::from(f32::MAX)),
        )],
        clock: None,
        action_scale: 0.0,
        action_clip: 1.0,
        kp: 40.0,
        kd: 1.0,
    };
    let packages =
        fixtures::write_packages(&dir, &HighLevel::always("overflowing"), &[overflowing]);
    let config = fixtures::config(packages, 8, 1.0, dir.join("nan.tlm"));
    let err = run(&config, RunControl::default()).unwrap_err().to_string();
    assert_eq!(
        err,
        "skill 'overflowing' fails on the start-up input (the robot's first state): model output \
         element 2 is not finite; nothing was sent to the robot"
    );
    assert!(!dir.join("nan.tlm").exists(), "a log was started");
}

#[test]
fn a_nan_action_damps_in_the_period_it_becomes_visible() {
    let dir = fixtures::scratch("nan");
    // Observation: clamp((user_command.vx + 1) · f32::MAX) (no clip), then eleven zeros. The
    // identity body passes it through as the action. With vx = 0 (the start-up measurement
    // and the run until 3.0 s) it is f32::MAX, clipped to 1 by the action decoder (scale 0:
    // the target is the default pose); with vx = 1 it overflows to +inf and the skill step
    // fails as non-finite.
    let nan_on_command = LowLevel {
        name: "nan_on_command",
        terms: vec![
            Term::new(
                "user_command",
                1,
                &format!(
                    "elements = [0]\noffset = -1.0\nscale = {:?}",
                    f64::from(f32::MAX)
                ),
            ),
            Term::new("constant", 11, &format!("value = {:?}", [0.0f64; 11])),
        ],
        clock: None,
        action_scale: 0.0,
        action_clip: 1.0,
        kp: 40.0,
        kd: 1.0,
    };
    let packages = fixtures::write_packages(
        &dir,
        &HighLevel::always("nan_on_command"),
        &[nan_on_command],
    );
    let mut config = fixtures::config(packages, 8, 3.2, dir.join("nan.tlm"));
    config.user_command = [0.0; 3];
    // The operator sets vx = 1 m/s at the tick of 3.0 s (the status of 2.998 s is the last
    // one seen before): the skill job of 3.0 s reads it, its non-finite output is published
    // for 3.02 s, and the IO job of 3.02 s is the first to see it.
    let now = Cell::new(0u64);
    let sent = Cell::new(false);
    let mut operator = || {
        (now.get() >= FAULT_NS - IO_NS && !sent.replace(true)).then_some(
            OperatorRequest::UserCommand(UserCommand::from_array([1.0, 0.0, 0.0])),
        )
    };
    let mut status = |s: &StatusSnapshot| now.set(s.time_ns);
    let summary = run(
        &config,
        RunControl {
            operator: Some(&mut operator),
            status: Some(&mut status),
            ..RunControl::default()
        },
    )
    .unwrap();
    let log = records(&config);
    let detected = FAULT_NS + 20_000_000;
    assert_damped_at(
        &summary,
        &log,
        detected,
        3,
        "fault: skill output for joint 0 is not finite",
    );
    // Until then the skill held the default pose; the detecting period holds the last finite
    // target (the damping command keeps q_des at the measured q, kp 0).
    let before = fixtures::at(&log, detected - IO_NS);
    assert_eq!(before.command.position_rad, GO2.default_position_rad);
    assert!(
        fixtures::at(&log, detected)
            .command
            .position_rad
            .iter()
            .all(|q| q.is_finite())
    );
    // The skill jobs of 3.00 s and 3.02 s (which still read a Running snapshot, of 2.998 s
    // and 3.018 s) failed; from 3.04 s the skill task sees Damping and does not run.
    assert_eq!(summary.step_errors, 2);
}

fn stall_run(name: &str, stall_ms: u64) -> (RunSummary, Vec<TelemetryRecord>) {
    let dir = fixtures::scratch(name);
    let mut config = fixtures::config(hold_packages(&dir), 2, 3.2, dir.join("stall.tlm"));
    config.bench.stall = Some(TaskStall {
        task: "skill".into(),
        at_s: 3.0,
        duration_s: stall_ms as f64 * 1e-3,
    });
    let summary = run_sim(config.clone()).unwrap();
    let log = records(&config);
    (summary, log)
}

fn misses(summary: &RunSummary, task: &str) -> (u64, u64) {
    let t = summary
        .deadline_misses
        .iter()
        .find(|t| t.task == task)
        .unwrap();
    (t.misses, t.skipped_releases)
}

#[test]
fn five_consecutive_deadline_misses_damp_four_do_not() {
    // The skill job of 3.0 s stalls for 12 ms of virtual time (the simulator moves on). The
    // loop is one thread, so the IO releases of 3.002 ..= 3.010 s pass while it is stalled:
    // the scheduler skips them and counts 5 consecutive IO misses. The skill job itself
    // finishes at 3.012 s, before its 3.02 s deadline, and publishes. The IO job of 3.012 s is
    // the first to see the 5 misses and damps.
    let (summary, log) = stall_run("stall12", 12);
    let detected = FAULT_NS + 12_000_000;
    assert_damped_at(
        &summary,
        &log,
        detected,
        4,
        "fault: 5 consecutive deadline misses of the io task",
    );
    assert_eq!(misses(&summary, "io"), (5, 5));
    assert_eq!(misses(&summary, "skill"), (0, 0));
    assert_eq!(summary.skipped_ticks, 5);
    // The skipped ticks have no records: 3.000 s, then 3.012 s.
    let k = log.iter().position(|r| r.stamp_ns == FAULT_NS).unwrap();
    assert_eq!(log[k + 1].stamp_ns, detected);
    assert_eq!(log[k + 1].timing.deadline_misses, 5);
    assert_eq!(log[k + 1].timing.skipped_ticks, 5);

    // A 10 ms stall skips 4 IO releases: below the limit of 5, the run stays in Running.
    let (summary, log) = stall_run("stall10", 10);
    assert_eq!(
        summary.mode_at_stop,
        Mode::Running,
        "{:?}",
        summary.transitions
    );
    assert_eq!(summary.transitions.len(), 4, "{:?}", summary.transitions);
    assert_eq!(misses(&summary, "io"), (4, 4));
    assert!(log.iter().all(|r| r.fault == 0));
}

#[test]
fn a_joint_position_beyond_its_limit_damps_in_the_first_period_it_is_read() {
    let dir = fixtures::scratch("joint");
    let mut config = fixtures::config(hold_packages(&dir), 13, 3.2, dir.join("joint.tlm"));
    // FR calf (SDK joint 2) reads +1.0 rad from 3.0 s: standing at ≈ −1.67 rad (kp 40 sags
    // under the load) it reads ≈ −0.67 rad, beyond its −0.83776 rad limit + 0.1 rad margin
    // (−0.73776 rad).
    config.sim.faults.sensor_biases = vec![SensorBias {
        joint: 2,
        at_s: 2.9995,
        position_offset_rad: 1.0,
        torque_offset_nm: 0.0,
    }];
    let summary = run_sim(config.clone()).unwrap();
    let log = records(&config);
    let limit = GO2.position_max_rad[2] + 0.1;
    let before = fixtures::at(&log, FAULT_NS - IO_NS)
        .state
        .joint_position_rad[2];
    let read = fixtures::at(&log, FAULT_NS).state.joint_position_rad[2];
    assert!(
        before < limit && read > limit,
        "{before} / {read} vs {limit}"
    );
    assert_damped_at(
        &summary,
        &log,
        FAULT_NS,
        5,
        &format!("fault: joint 2 at {read} rad is beyond its limits"),
    );
}

#[test]
fn an_estimated_torque_beyond_its_bound_damps_in_the_first_period_it_is_read() {
    let dir = fixtures::scratch("torque");
    let mut config = fixtures::config(hold_packages(&dir), 17, 3.2, dir.join("torque.tlm"));
    // RL calf (SDK joint 11): the estimate reads 60 N·m high from 3.0 s, beyond the fault
    // threshold 1.25 × 35.55 = 44.4375 N·m whatever the few N·m the joint really applies.
    config.sim.faults.sensor_biases = vec![SensorBias {
        joint: 11,
        at_s: 2.9995,
        position_offset_rad: 0.0,
        torque_offset_nm: 60.0,
    }];
    let summary = run_sim(config.clone()).unwrap();
    let log = records(&config);
    let threshold = 1.25 * GO2.torque_limit_nm[11];
    assert_eq!(threshold, 44.4375);
    let before = fixtures::at(&log, FAULT_NS - IO_NS)
        .state
        .joint_torque_estimate_nm[11];
    let read = fixtures::at(&log, FAULT_NS).state.joint_torque_estimate_nm[11];
    assert!(
        before.abs() < threshold && read.abs() > threshold,
        "{before} / {read}"
    );
    assert_damped_at(
        &summary,
        &log,
        FAULT_NS,
        6,
        &format!("fault: joint 11 torque estimate {read} N·m is beyond its bound"),
    );
}

#[test]
fn a_panic_in_the_loop_is_caught_reported_and_leaves_the_log_intact() {
    let dir = fixtures::scratch("panic");
    let mut config = fixtures::config(hold_packages(&dir), 2, 5.0, dir.join("panic.tlm"));
    config.bench.panic_at_s = Some(3.0);
    let err = run_sim(config.clone()).expect_err("the injected panic ends the run");
    // The loop's panic is caught: the robot is damped, then left passive, and the caller gets
    // the message (the process goes on: this test is still running).
    assert!(
        matches!(&err, DaemonError::Panicked(m) if m.contains("injected at 3 s")),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains("the robot was damped, then left passive"),
        "{err}"
    );
    // The telemetry before the panic is whole: every period up to the one before 3 s (the
    // records still waiting for the telemetry job included), readable by the log reader.
    let records = records(&config);
    let last = records.last().unwrap();
    assert_eq!(
        last.stamp_ns,
        3_000_000_000 - IO_NS,
        "the last period before the panic"
    );
    assert!(
        records
            .windows(2)
            .all(|w| w[1].stamp_ns == w[0].stamp_ns + IO_NS)
    );
    assert_eq!(last.mode, RUNNING);
}
