//! `LcmHal` drives the MuJoCo robot through the emulated walk-these-ways bridge over unicast
//! loopback (127.0.0.1 only): the same stand command as a direct sim run gives the same posture.

use dribble_hal::clock::monotonic_ns;
use dribble_hal::{LowCommand, RobotIo, RobotKind};
use dribble_hal_lcm::{BridgeEmulator, LcmChannels, LcmHal, LcmHalConfig, LcmUrl};
use dribble_hal_sim::{SimConfig, SimRobot};
use dribble_test_support::free_loopback_ports;
use std::time::{Duration, Instant};

fn url(target: u16, bind: u16) -> LcmUrl {
    format!("udp://127.0.0.1:{target}?bind=127.0.0.1:{bind}")
        .parse()
        .unwrap()
}

#[test]
fn go2_stands_through_the_lcm_bridge_like_the_direct_sim() {
    let spec = RobotKind::Go2.spec();
    let stand = LowCommand::hold(spec.default_position_rad, 20.0, 0.5);
    let config = SimConfig {
        seed: 2,
        ..SimConfig::default()
    };

    // Direct: 2 s of the stand command.
    let mut direct = SimRobot::new(config.clone()).unwrap();
    for k in 1..=1000u64 {
        direct.write_command(&stand).unwrap();
        direct.step_to(k * 2_000_000);
    }
    let direct_q = direct.read_state().unwrap().joint_position_rad;

    // Through LCM: the bridge steps the sim in real time on its own thread.
    let [hal_port, bridge_port] = free_loopback_ports();
    let mut hal = LcmHal::connect(spec, LcmHalConfig::new(url(bridge_port, hal_port))).unwrap();
    let robot = SimRobot::new(config).unwrap();
    let bridge = BridgeEmulator::new(robot, &url(hal_port, bridge_port), LcmChannels::default())
        .unwrap()
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(3);
    while hal.read_state().is_err() {
        assert!(Instant::now() < deadline, "no state from the bridge");
        std::thread::sleep(Duration::from_millis(1));
    }
    let started = Instant::now();
    while started.elapsed() < Duration::from_millis(2500) {
        hal.write_command(&stand).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let via_lcm = hal.read_state().unwrap();
    assert!(
        monotonic_ns() - via_lcm.stamp_ns < 50_000_000,
        "state is fresh"
    );
    let bridge = bridge.stop().unwrap();
    assert!(
        bridge.commands_received() > 500,
        "commands arrived: {}",
        bridge.commands_received()
    );
    let height = bridge.robot().base_height_m();
    assert!(
        (0.22..0.36).contains(&height),
        "stands through LCM: {height} m"
    );
    // LCM carries joint positions as f32, and the two runs differ in command timing (wall clock
    // against lock-step, and the bridge's start-up hold) while the kp-20 stand is still slowly
    // sinking, so the posture agrees to 0.05 rad (measured: at most ~0.025 rad, at the rear
    // hips) and the base height to 1.5 cm.
    for (j, (lcm, direct)) in via_lcm.joint_position_rad.iter().zip(direct_q).enumerate() {
        assert!(
            (lcm - direct).abs() < 0.05,
            "joint {j}: lcm {lcm} vs direct {direct}"
        );
    }
    let direct_height = direct.base_height_m();
    assert!(
        (height - direct_height).abs() < 0.015,
        "base {height} m via LCM vs {direct_height} m direct"
    );
}
