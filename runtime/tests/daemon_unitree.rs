//! The daemon end to end with `hal = "unitree"`: the Go2's DDS topics over loopback to the
//! emulator on the simulator, on the wall clock (its own test binary, so nothing else competes
//! for the two cores): 10 s in which it stands the Go2 up and runs the bundled skills, compared
//! joint by joint with the `hal = "sim"` run of the same seed; then the emulator goes silent and
//! the watchdog's delay to Damping is measured in the daemon's clock.

mod support;

use dribble_bench::run;
use dribble_runtime::config::{HalKind, UnitreeRobot};
use dribble_runtime::daemon::RunControl;
use dribble_runtime::supervisor::{Cause, Fault, Mode};
use dribble_runtime::telemetry::read_log_file;
use support::{config, max_joint_difference, modes, scratch};

const SILENT_AT_S: f64 = 10.0;

#[test]
fn unitree_through_the_emulator_matches_the_sim_run_and_its_watchdog_damps() {
    let dir = scratch("unitree");
    run(
        &config(HalKind::Sim, SILENT_AT_S, &dir.join("sim.tlm")),
        RunControl::default(),
    )
    .unwrap();
    let mut cfg = config(
        HalKind::Unitree,
        SILENT_AT_S + 0.3,
        &dir.join("unitree.tlm"),
    );
    cfg.unitree.robot = UnitreeRobot::Emulated;
    cfg.unitree.domain_id = 95;
    cfg.unitree.discovery_wait_s = 0.3;
    cfg.bench.emulator_stops_at_s = Some(SILENT_AT_S);
    // Wall clock on a shared VM: a host stall of more than 20 ms starves the emulator thread
    // and the watchdog rightly damps early. Such an attempt is reported and retried (at most 5
    // attempts); the one that runs undisturbed is checked in full.
    let mut attempts = 0;
    let unitree = loop {
        attempts += 1;
        let summary = run(&cfg, RunControl::default()).unwrap();
        let early = summary
            .transitions
            .iter()
            .find(|t| t.to == Mode::Damping && t.time_s < SILENT_AT_S);
        match early {
            Some(t) if attempts < 5 => {
                eprintln!("attempt {attempts} disturbed by the host: {t:?}; retrying");
            }
            _ => break summary,
        }
    };
    assert!(!unitree.virtual_time);
    let modes = modes(&unitree);
    assert_eq!(
        modes[..2],
        [
            (Mode::Passive, Mode::StandUp),
            (Mode::StandUp, Mode::Running)
        ],
        "{unitree:#?}"
    );
    let invocations: u64 = unitree.skill_usage.iter().map(|u| u.invocations).sum();
    assert!(invocations > 300, "{:?}", unitree.skill_usage);
    let truth = unitree.ground_truth.as_ref().expect("the emulator's sim");
    assert!(truth.final_base_height_m > 0.1, "{truth:?}");
    let damping = unitree
        .transitions
        .iter()
        .find(|t| t.to == Mode::Damping)
        .unwrap_or_else(|| panic!("{unitree:#?}"));
    assert!(
        matches!(damping.cause, Cause::Fault(Fault::StaleState { .. })),
        "{damping:?}"
    );
    let delay_s = damping.time_s - SILENT_AT_S;
    eprintln!(
        "unitree watchdog: Damping {:.1} ms after the emulator went silent ({})",
        delay_s * 1e3,
        damping.cause
    );
    assert!(delay_s > 0.0 && delay_s <= 0.022 + 1e-9, "{delay_s} s");

    let (a, b) = (
        read_log_file(&dir.join("sim.tlm")).unwrap(),
        read_log_file(&dir.join("unitree.tlm")).unwrap(),
    );
    // The emulator's model starts with the daemon's first command (whatever discovery took);
    // f32 on the wire and the emulator's ticks not aligned with the daemon's leave the posture
    // after the stand-up and the running gait a few milliradians apart (4.7 mrad measured).
    let (stand, j, t) = max_joint_difference(&a, &b, 2.4, 2.5);
    eprintln!(
        "unitree end of stand-up: max joint difference {stand:.4} rad (joint {j} at {t:.3} s)"
    );
    assert!(stand < 0.02, "{stand} rad, joint {j} at {t} s");
    let (running, j, t) = max_joint_difference(&a, &b, 2.5, 4.0);
    eprintln!(
        "unitree running 2.5-4 s: max joint difference {running:.4} rad (joint {j} at {t:.3} s)"
    );
    assert!(running < 0.02, "{running} rad, joint {j} at {t} s");
    let (long, j, t) = max_joint_difference(&a, &b, 2.5, SILENT_AT_S);
    eprintln!(
        "unitree running 2.5-10 s: max joint difference {long:.4} rad (joint {j} at {t:.3} s)"
    );
    assert!(long < 0.05, "{long} rad, joint {j} at {t} s");
}

#[test]
fn the_example_config_names_the_robot_network() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/unitree.toml");
    let cfg = dribble_runtime::config::DaemonConfig::load(&path).unwrap();
    assert_eq!(cfg.hal, HalKind::Unitree);
    assert_eq!(cfg.unitree.robot, UnitreeRobot::External);
    assert_eq!(cfg.unitree.domain_id, 0);
    let hal = cfg.unitree.hal_config();
    assert_eq!(hal.dds.interface, Some("192.168.123.99".parse().unwrap()));
    assert!(!cfg.virtual_time());
}
