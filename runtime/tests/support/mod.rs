//! What the backend end-to-end tests share: the configuration, the checks of a run that stood
//! up and ran, and the joint-by-joint comparison of two telemetry logs.

use dribble_runtime::config::{BridgeKind, CanTransportKind, DaemonConfig, HalKind};
use dribble_runtime::daemon::RunSummary;
use dribble_runtime::supervisor::Mode;
use dribble_runtime::telemetry::TelemetryLog;
pub use dribble_test_support::scratch;
use std::path::Path;

pub fn config(hal: HalKind, duration_s: f64, log: &Path) -> DaemonConfig {
    let mut config = DaemonConfig {
        hal,
        skills_dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders"),
        telemetry_path: Some(log.to_path_buf()),
        duration_s: Some(duration_s.into()),
        // Hardware backends wait for the operator by default; these runs stand up by themselves.
        passive_s: Some(DaemonConfig::SIM_PASSIVE_S.into()),
        // The comparisons end with the duration: no damping after it (the one passive period
        // of the stop sequence still ends every run).
        stop_damping_s: 0.0,
        measure_calls: 50,
        // Shared host: a preemption during start-up measurement must not refuse the run.
        force: true,
        ..DaemonConfig::default()
    };
    config.sim.seed = 4;
    config.lcm.bridge = BridgeKind::Emulated;
    config.can.transport = CanTransportKind::Simulated;
    config
}

pub fn modes(summary: &RunSummary) -> Vec<(Mode, Mode)> {
    summary.transitions.iter().map(|t| (t.from, t.to)).collect()
}

#[allow(dead_code)] // used by daemon_can, not daemon_lcm
pub fn stood_and_ran(summary: &RunSummary) {
    assert_eq!(
        modes(summary),
        [
            (Mode::Passive, Mode::StandUp),
            (Mode::StandUp, Mode::Running),
            // The stop sequence at the end of the duration.
            (Mode::Running, Mode::Damping),
            (Mode::Damping, Mode::Passive)
        ],
        "{summary:#?}"
    );
    let invocations: u64 = summary.skill_usage.iter().map(|u| u.invocations).sum();
    assert!(invocations > 50, "{:?}", summary.skill_usage);
    assert_eq!(summary.step_errors, 0);
    let truth = summary
        .ground_truth
        .as_ref()
        .expect("sim behind the backend");
    assert!(
        (0.2..0.4).contains(&truth.final_base_height_m),
        "standing: {truth:?}"
    );
}

/// Largest joint-position difference between two logs at the same daemon times in
/// `[from_s, to_s)`, rad, with the joint and time where it occurs.
pub fn max_joint_difference(
    a: &TelemetryLog,
    b: &TelemetryLog,
    from_s: f64,
    to_s: f64,
) -> (f64, usize, f64) {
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
