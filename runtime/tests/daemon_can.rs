//! The daemon end to end with `hal = "can"` on in-memory buses with simulated MIT-mode
//! controllers moving the MuJoCo sim, in virtual time: it stands the Go2 up, runs the bundled
//! skills and is compared joint by joint with the `hal = "sim"` run of the same seed; the
//! watchdog test silences a motor and measures, in the daemon's clock, how long Damping took.

mod support;

use dribble_bench::run;
use dribble_runtime::config::{HalKind, UnresponsiveMotor};
use dribble_runtime::daemon::RunControl;
use dribble_runtime::supervisor::{Cause, Fault, Mode};
use dribble_runtime::telemetry::read_log_file;
use support::{config, max_joint_difference, scratch, stood_and_ran};

#[test]
fn can_on_the_simulated_bus_matches_the_sim_run() {
    let dir = scratch("can");
    let sim = run(
        &config(HalKind::Sim, 5.0, &dir.join("sim.tlm")),
        RunControl::default(),
    )
    .unwrap();
    let can = run(
        &config(HalKind::Can, 5.0, &dir.join("can.tlm")),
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
    assert!(
        stand_up < 0.05,
        "stand-up: {stand_up} rad, joint {j} at {t} s"
    );
    let (running, j, t) = max_joint_difference(&a, &b, 2.5, 5.0);
    eprintln!("running: max joint difference {running:.4} rad (joint {j} at {t:.3} s)");
    assert!(running < 0.02, "running: {running} rad, joint {j} at {t} s");
}

#[test]
fn can_watchdog_damps_within_the_stale_age_plus_one_period() {
    let dir = scratch("can-watchdog");
    let mut cfg = config(HalKind::Can, 4.5, &dir.join("can.tlm"));
    cfg.bench.unresponsive_motor = Some(UnresponsiveMotor {
        joint: 4,
        at_s: 4.0,
    });
    let summary = run(&cfg, RunControl::default()).unwrap();
    let damping = summary
        .transitions
        .iter()
        .find(|t| t.to == Mode::Damping)
        .unwrap_or_else(|| panic!("{summary:#?}"));
    assert!(
        matches!(damping.cause, Cause::Fault(Fault::StaleState { .. })),
        "{damping:?}"
    );
    // The motor's last reply answers the command of the 3.998 s period; from 4.0 s it is
    // silent. Stale age 20 ms + one 2 ms IO period, on the daemon's (virtual) clock.
    let delay_s = damping.time_s - 4.0;
    eprintln!(
        "CAN watchdog: Damping {:.1} ms after the motor went silent ({})",
        delay_s * 1e3,
        damping.cause
    );
    assert!(delay_s > 0.018 && delay_s <= 0.022 + 1e-9, "{delay_s} s");
    assert_eq!(summary.mode_at_stop, Mode::Damping);
    assert_eq!(summary.final_mode, Mode::Passive);
}
