//! The daemon end to end on the robot backends, each backed by the MuJoCo sim: `hal = "can"`
//! on in-memory buses with simulated MIT-mode controllers (virtual time) and `hal = "lcm"`
//! through the bridge emulator over loopback UDP (wall clock). Each stands the Go2 up, runs the
//! bundled skills, and is compared joint by joint with the `hal = "sim"` run of the same seed;
//! the watchdog tests stop the link and measure, in the daemon's clock, how long Damping took.

use dribble_runtime::config::{
    BridgeKind, CanTransportKind, DaemonConfig, HalKind, UnresponsiveMotor,
};
use dribble_runtime::daemon::{RunControl, RunSummary, run};
use dribble_runtime::telemetry::{TelemetryLog, read_log_file};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dribble-backends-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn config(hal: HalKind, duration_s: f64, log: &Path) -> DaemonConfig {
    let mut config = DaemonConfig::default();
    config.hal = hal;
    config.skills_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/packages");
    config.telemetry_path = Some(log.to_path_buf());
    config.duration_s = Some(duration_s);
    config.sim.seed = 4;
    config.measure_calls = 50;
    // Shared host: a preemption during start-up measurement must not refuse the run.
    config.force = true;
    config.lcm.bridge = BridgeKind::Emulated;
    config.can.transport = CanTransportKind::Simulated;
    config
}

fn modes(summary: &RunSummary) -> Vec<(String, String)> {
    summary
        .transitions
        .iter()
        .map(|t| (t.from.clone(), t.to.clone()))
        .collect()
}

fn stood_and_ran(summary: &RunSummary) {
    assert_eq!(
        modes(summary),
        [
            ("Passive".to_string(), "StandUp".to_string()),
            ("StandUp".to_string(), "Running".to_string())
        ],
        "{summary:#?}"
    );
    let invocations: u64 = summary.skill_usage.iter().map(|u| u.invocations).sum();
    assert!(invocations > 50, "{:?}", summary.skill_usage);
    assert_eq!(summary.step_errors, 0);
    let truth = summary.ground_truth.as_ref().expect("sim behind the backend");
    assert!(
        (0.2..0.4).contains(&truth.final_base_height_m),
        "standing: {truth:?}"
    );
}

/// Largest joint-position difference between two logs at the same daemon times in
/// `[from_s, to_s)`, rad, with the joint and time where it occurs.
fn max_joint_difference(a: &TelemetryLog, b: &TelemetryLog, from_s: f64, to_s: f64) -> (f64, usize, f64) {
    let mut worst = (0.0, 0, 0.0);
    for ra in &a.records {
        let t = ra.stamp_ns as f64 / 1e9;
        if t < from_s || t >= to_s {
            continue;
        }
        let Some(rb) = b.records.iter().find(|r| r.stamp_ns == ra.stamp_ns) else {
            continue;
        };
        for j in 0..12 {
            let d = (ra.state.joint_position_rad[j] - rb.state.joint_position_rad[j]).abs();
            if d > worst.0 {
                worst = (d, j, t);
            }
        }
    }
    worst
}

#[test]
fn can_on_the_simulated_bus_matches_the_sim_run() {
    let dir = scratch("can");
    let sim = run(
        &config(HalKind::Sim, 5.0, &dir.join("sim.tlm")),
        None,
        RunControl::default(),
    )
    .unwrap();
    let can = run(
        &config(HalKind::Can, 5.0, &dir.join("can.tlm")),
        None,
        RunControl::default(),
    )
    .unwrap();
    stood_and_ran(&sim);
    stood_and_ran(&can);
    assert!(can.virtual_time);
    for task in &can.deadline_misses {
        assert_eq!(task.misses, 0, "{task:?}");
    }
    let (a, b) = (
        read_log_file(&dir.join("sim.tlm")).unwrap(),
        read_log_file(&dir.join("can.tlm")).unwrap(),
    );
    // The CAN path quantises positions to 16-bit codes over 25 rad (0.4 mrad), commands to
    // 12-bit gains and torques, and its replies carry the state of the previous period (2 ms
    // older than the sim backend's read), so the trajectories agree to a tolerance, not bits.
    // From the first period on (the CAN state exists once the motors answered the first frame).
    let (stand_up, j, t) = max_joint_difference(&a, &b, 0.01, 2.5);
    eprintln!("stand-up: max joint difference {stand_up:.4} rad (joint {j} at {t:.3} s)");
    assert!(stand_up < 0.05, "stand-up: {stand_up} rad, joint {j} at {t} s");
    let (running, j, t) = max_joint_difference(&a, &b, 2.5, 5.0);
    eprintln!("running: max joint difference {running:.4} rad (joint {j} at {t:.3} s)");
    assert!(running < 0.02, "running: {running} rad, joint {j} at {t} s");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn can_watchdog_damps_within_the_stale_age_plus_one_period() {
    let dir = scratch("can-watchdog");
    let mut cfg = config(HalKind::Can, 4.5, &dir.join("can.tlm"));
    cfg.can.unresponsive_motor = Some(UnresponsiveMotor {
        joint: 4,
        at_s: 4.0,
    });
    let summary = run(&cfg, None, RunControl::default()).unwrap();
    let damping = summary
        .transitions
        .iter()
        .find(|t| t.to == "Damping")
        .unwrap_or_else(|| panic!("{summary:#?}"));
    assert!(damping.cause.contains("state"), "{damping:?}");
    // The motor's last reply answers the command of the 3.998 s period; from 4.0 s it is
    // silent. Stale age 20 ms + one 2 ms IO period, on the daemon's (virtual) clock.
    let delay_s = damping.time_s - 4.0;
    eprintln!("CAN watchdog: Damping {:.1} ms after the motor went silent ({})", delay_s * 1e3, damping.cause);
    assert!(delay_s > 0.018 && delay_s <= 0.022 + 1e-9, "{delay_s} s");
    assert_eq!(summary.final_mode, "Damping");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn lcm_through_the_bridge_emulator_matches_the_sim_run_and_its_watchdog_damps() {
    let dir = scratch("lcm");
    run(
        &config(HalKind::Sim, 4.0, &dir.join("sim.tlm")),
        None,
        RunControl::default(),
    )
    .unwrap();
    let mut cfg = config(HalKind::Lcm, 4.5, &dir.join("lcm.tlm"));
    cfg.lcm.bridge_stops_at_s = Some(4.0);
    let lcm = run(&cfg, None, RunControl::default()).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&lcm.deadline_misses).unwrap());
    assert!(!lcm.virtual_time);
    let modes = modes(&lcm);
    assert_eq!(modes[0], ("Passive".to_string(), "StandUp".to_string()), "{lcm:#?}");
    assert_eq!(modes[1], ("StandUp".to_string(), "Running".to_string()), "{lcm:#?}");
    let truth = lcm.ground_truth.as_ref().expect("bridge's sim");
    assert!(truth.final_base_height_m > 0.1, "{truth:?}");
    let damping = lcm
        .transitions
        .iter()
        .find(|t| t.to == "Damping")
        .unwrap_or_else(|| panic!("{lcm:#?}"));
    assert!(damping.cause.contains("state"), "{damping:?}");
    let delay_s = damping.time_s - 4.0;
    eprintln!(
        "LCM watchdog: Damping {:.1} ms after the bridge stopped ({})",
        delay_s * 1e3,
        damping.cause
    );
    assert!(delay_s > 0.0 && delay_s <= 0.022 + 1e-9, "{delay_s} s");

    let (a, b) = (
        read_log_file(&dir.join("sim.tlm")).unwrap(),
        read_log_file(&dir.join("lcm.tlm")).unwrap(),
    );
    // LCM carries f32 and runs on the wall clock: the bridge's 500 Hz ticks are not aligned
    // with the daemon's, so a state is up to one period older, and the start of the stand-up
    // depends on when the first state arrived. The posture after the stand-up agrees to a
    // tolerance.
    let (stand, j, t) = max_joint_difference(&a, &b, 2.4, 2.5);
    eprintln!("LCM end of stand-up: max joint difference {stand:.4} rad (joint {j} at {t:.3} s)");
    assert!(stand < 0.03, "{stand} rad, joint {j} at {t} s");
    let (running, j, t) = max_joint_difference(&a, &b, 2.5, 4.0);
    eprintln!("LCM running: max joint difference {running:.4} rad (joint {j} at {t:.3} s)");
    assert!(running < 0.05, "{running} rad, joint {j} at {t} s");
    std::fs::remove_dir_all(&dir).unwrap();
}
