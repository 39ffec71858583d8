//! The daemon end to end with `hal = "lcm"` through the bridge emulator over loopback UDP, on
//! the wall clock (its own test binary, so no other test competes for the two cores while the
//! bridge and the daemon run in real time): it stands the Go2 up, runs the bundled skills, is
//! compared joint by joint with the `hal = "sim"` run of the same seed, and then the bridge
//! stops publishing and the watchdog's delay to Damping is measured in the daemon's clock.
//! The run records its LCM traffic, which the reference `lcm.EventLog` reads back.

mod support;

use dribble_bench::run;
use dribble_runtime::config::HalKind;
use dribble_runtime::daemon::RunControl;
use dribble_runtime::supervisor::{Cause, Fault, Mode};
use dribble_runtime::telemetry::read_log_file;
use dribble_test_support::reference_lcm;
use support::{config, max_joint_difference, modes, scratch};

#[test]
fn lcm_through_the_bridge_emulator_matches_the_sim_run_and_its_watchdog_damps() {
    let dir = scratch("lcm");
    run(
        &config(HalKind::Sim, 4.0, &dir.join("sim.tlm")),
        RunControl::default(),
    )
    .unwrap();
    let mut cfg = config(HalKind::Lcm, 4.5, &dir.join("lcm.tlm"));
    cfg.bench.bridge_stops_at_s = Some(4.0);
    let traffic = dir.join("traffic.lcmlog");
    cfg.lcm.traffic_log = Some(traffic.clone());
    // Wall clock on a shared VM: a host stall of more than 20 ms starves the bridge thread,
    // and the watchdog rightly damps before the injected stop. Such an attempt is reported and
    // retried (at most 5 attempts); the one that runs undisturbed is checked in full.
    let mut attempts = 0;
    let lcm = loop {
        attempts += 1;
        let lcm = run(&cfg, RunControl::default()).unwrap();
        let early = lcm
            .transitions
            .iter()
            .find(|t| t.to == Mode::Damping && t.time_s < 4.0);
        match early {
            Some(t) if attempts < 5 => {
                eprintln!("attempt {attempts} disturbed by the host: {t:?}; retrying");
            }
            _ => break lcm,
        }
    };
    eprintln!(
        "{}",
        serde_json::to_string_pretty(&lcm.deadline_misses).unwrap()
    );
    assert!(!lcm.virtual_time);
    let modes = modes(&lcm);
    assert_eq!(modes[0], (Mode::Passive, Mode::StandUp), "{lcm:#?}");
    assert_eq!(modes[1], (Mode::StandUp, Mode::Running), "{lcm:#?}");
    let truth = lcm.ground_truth.as_ref().expect("bridge's sim");
    assert!(truth.final_base_height_m > 0.1, "{truth:?}");
    let damping = lcm
        .transitions
        .iter()
        .find(|t| t.to == Mode::Damping)
        .unwrap_or_else(|| panic!("{lcm:#?}"));
    assert!(
        matches!(damping.cause, Cause::Fault(Fault::StaleState { .. })),
        "{damping:?}"
    );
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
    // The datagram counters: in the summary, and in every record, never decreasing. The bridge
    // publishes three messages per 2 ms tick for 4 s, all from the configured peer.
    let link = lcm.link.expect("LCM counters in the summary");
    eprintln!("LCM link: {link:?}");
    assert!(link.received >= 5_000, "{link:?}");
    assert_eq!((link.malformed, link.foreign), (0, 0), "{link:?}");
    let last = b.records.last().unwrap().link;
    assert!(
        last.received > 4_000 && last.received <= link.received,
        "{last:?}"
    );
    assert!(
        b.records
            .windows(2)
            .all(|w| w[0].link.received <= w[1].link.received)
    );
    assert!(a.records.iter().all(|r| r.link == Default::default()));
    // The traffic log: every message received from the bridge (one datagram each), and one
    // command per IO period, each decoding with its lcm-gen type, in time order.
    let got = reference_lcm::read_event_log(&traffic, &dir);
    eprintln!("LCM traffic log: {}", got["counts"]);
    assert_eq!(
        (&got["numbered"], &got["in_time_order"]),
        (&true.into(), &true.into())
    );
    let count = |channel: &str| got["counts"][channel].as_u64().unwrap_or(0);
    let received = count("leg_control_data") + count("state_estimator_data") + count("rc_command");
    assert_eq!(received, link.received, "{}", got["counts"]);
    let commands = count("pd_plustau_targets");
    let periods = b.records.len() as u64;
    assert!(
        commands + 2 >= periods && commands <= periods + 2,
        "{commands} commands recorded in {periods} IO periods"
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
}
