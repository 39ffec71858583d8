//! The backend against the emulator on the MuJoCo Go2 over loopback DDS, in real time: the
//! robot stands up on the backend's commands, the decoded state follows the simulator's, a
//! silent emulator freezes the state's stamp; and garbage on the DDS ports (random datagrams,
//! truncated RTPS messages, wrong-CRC and NaN LowState_ samples from a rogue writer) panics
//! nothing, is counted, and never becomes the state. The emulated motion switcher's sport
//! mode is released before the backend takes the motors, or refuses it.

use dribble_hal::clock::monotonic_ns;
use dribble_hal::robot::GO2;
use dribble_hal::{LowCommand, LowState, RobotIo, SimulatedRobot};
use dribble_hal_sim::{BallPlacement, SimConfig, SimRobot};
use dribble_hal_unitree::convert::state_to_lowstate;
use dribble_hal_unitree::dds::{LOWSTATE_TOPIC, UnitreeAdapter, participant, topic, writer_qos};
use dribble_hal_unitree::messages::LowState as RawState;
use dribble_hal_unitree::motion_switcher::MotionSwitcherClient;
use dribble_hal_unitree::{
    DdsConfig, Emulator, MotionSwitch, UnitreeError, UnitreeHal, UnitreeHalConfig,
};
use std::net::{IpAddr, Ipv4Addr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

fn dds(domain_id: u16) -> DdsConfig {
    DdsConfig {
        domain_id,
        interface: Some(IpAddr::V4(Ipv4Addr::LOCALHOST)),
    }
}

fn config(domain_id: u16) -> UnitreeHalConfig {
    UnitreeHalConfig {
        dds: dds(domain_id),
        discovery_wait_s: 0.5,
        ..UnitreeHalConfig::default()
    }
}

fn sim() -> SimRobot {
    SimRobot::new(SimConfig {
        ball_placement: BallPlacement::At([5.0, 5.0]),
        ..SimConfig::default()
    })
    .unwrap()
}

/// Count panics on every thread (rustdds' included).
fn count_panics() -> Arc<AtomicU64> {
    let panics = Arc::new(AtomicU64::new(0));
    let p = Arc::clone(&panics);
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        p.fetch_add(1, Ordering::Relaxed);
        previous(info);
    }));
    panics
}

/// Drive the HAL at 500 Hz for `s` seconds toward `target`, ramping from the first state.
fn stand(hal: &mut UnitreeHal, s: f64) -> Option<LowState> {
    let start = Instant::now();
    let mut from = None;
    let mut last = None;
    while start.elapsed().as_secs_f64() < s {
        if let Ok(state) = hal.read_state() {
            let from = *from.get_or_insert(state.joint_position_rad);
            let a = (start.elapsed().as_secs_f64() / 1.0).min(1.0);
            let q = core::array::from_fn(|j| from[j] + a * (GO2.default_position_rad[j] - from[j]));
            hal.write_command(&LowCommand::hold(q, 40.0, 1.0)).unwrap();
            last = Some(state);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    last
}

#[test]
fn the_go2_stands_up_through_the_emulator_and_a_silent_link_freezes_the_stamp() {
    let domain = 92;
    let emulator = Emulator::new(sim(), &dds(domain)).unwrap().spawn().unwrap();
    let mut hal = UnitreeHal::connect(&GO2, &config(domain)).unwrap();
    let last = stand(&mut hal, 3.0).expect("states from the emulator");
    let stats = hal.stats();
    emulator.set_publishing(false);
    std::thread::sleep(Duration::from_millis(50));
    let frozen = hal.read_state().unwrap().stamp_ns;
    std::thread::sleep(Duration::from_millis(100));
    let silent_ns = monotonic_ns() - hal.read_state().unwrap().stamp_ns;
    let emulator = emulator.stop().expect("emulator thread");
    let robot = emulator.robot();
    eprintln!(
        "emulator: {:?}; backend: {stats:?}; base height {:.3} m",
        emulator.stats(),
        robot.base_height_m()
    );
    assert!(robot.base_height_m() > 0.22, "{}", robot.base_height_m());
    assert!(stats.states > 1000, "{stats:?}");
    assert_eq!(
        (stats.crc_errors, stats.invalid, stats.malformed),
        (0, 0, 0)
    );
    // Most commands arrive (3 s at up to 500 Hz: 1,100–1,500 sent, fewer on a loaded host).
    let received = emulator.stats().commands;
    assert!(
        received > 500 && 4 * received >= 3 * stats.commands_sent,
        "{received} of {} commands received",
        stats.commands_sent
    );
    assert_eq!(emulator.stats().crc_errors, 0);
    // The decoded state is the simulator's, to f32 precision.
    let truth = robot.state();
    let max =
        |a: &[f64; 12], b: &[f64; 12]| (0..12).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max);
    let lag = max(&last.joint_position_rad, &truth.joint_position_rad);
    let pose = max(&last.joint_position_rad, &GO2.default_position_rad);
    eprintln!("state vs simulator {lag:.4} rad, vs the default pose {pose:.3} rad");
    assert!(lag < 0.01, "{lag}");
    // PD at kp 40 sags under the robot's weight.
    assert!(pose < 0.25, "{pose}");
    assert_eq!(last.foot_contact, Some([true; 4]));
    assert_eq!(hal.read_state().unwrap().stamp_ns, frozen);
    assert!(silent_ns >= 100_000_000, "{silent_ns}");
}

/// Random datagrams, and RTPS headers followed by junk or cut short, at every well-known port
/// of the domain.
fn blast(domain: u16, seed: u64, datagrams: usize) {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut x = seed;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let base = 7400 + 250 * domain;
    for k in 0..datagrams {
        let len = (next() % 600) as usize;
        let mut d: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        if k % 2 == 0 && d.len() >= 20 {
            // RTPS 2.3 header, vendor 0x0110, then junk submessages (or a truncated one).
            d[..8].copy_from_slice(b"RTPS\x02\x03\x01\x10");
            if d.len() >= 24 {
                d[20] = [0x15, 0x09, 0x07, 0x0e][k % 4];
                d[21] = 0x01;
                d[22..24].copy_from_slice(&(next() as u16).to_le_bytes());
            }
        }
        let port = base + (next() % 40) as u16;
        let _ = socket.send_to(&d, ("127.0.0.1", port));
    }
}

#[test]
fn garbage_on_the_dds_ports_is_counted_and_ignored() {
    let panics = count_panics();
    let domain = 93;
    let emulator = Emulator::new(sim(), &dds(domain)).unwrap().spawn().unwrap();
    let mut hal = UnitreeHal::connect(&GO2, &config(domain)).unwrap();
    stand(&mut hal, 1.0).expect("states");
    let before = hal.stats();

    // A rogue writer of rt/lowstate: wrong CRCs and NaN fields, with a marker joint value.
    let rogue = participant(&dds(domain)).unwrap();
    let rogue_topic = topic::<RawState>(&rogue, LOWSTATE_TOPIC).unwrap();
    let writer = rogue
        .create_publisher(&writer_qos())
        .unwrap()
        .create_datawriter_no_key::<RawState, UnitreeAdapter<RawState>>(&rogue_topic, None)
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let mut marked = LowState::zeroed(0);
    marked.joint_position_rad[0] = 9.0;
    let mut accepted_marker = false;
    for k in 0..200u64 {
        let mut raw = state_to_lowstate(&marked, [0; 4], &[0; 40], k as u32);
        if k % 2 == 0 {
            raw.crc ^= 1;
        } else {
            raw.motor_state[(k % 12) as usize].dq = f32::NAN;
            raw.crc = dribble_hal_unitree::Message::compute_crc(&raw);
        }
        let _ = writer.write(raw, None);
        blast(domain, k + 1, 10);
        std::thread::sleep(Duration::from_millis(3));
        let s = stand_once(&mut hal);
        accepted_marker |= s.is_some_and(|s| s.joint_position_rad[0] == 9.0);
    }
    // The link still works after the flood.
    let after_flood = stand(&mut hal, 0.5).expect("states after the flood");
    let stats = hal.stats();
    let robot_height = emulator.stop().unwrap().robot().base_height_m();
    eprintln!("garbage: before {before:?}, after {stats:?}; base height {robot_height:.3} m");
    assert_eq!(panics.load(Ordering::Relaxed), 0, "a thread panicked");
    assert!(!accepted_marker);
    assert!(stats.crc_errors >= 50, "{stats:?}");
    assert!(stats.invalid >= 50, "{stats:?}");
    assert!(stats.states > before.states + 200, "{stats:?}");
    assert!(after_flood.joint_position_rad[0] != 9.0);
    assert!(robot_height > 0.22);
}

/// One command toward the default pose; the state read.
fn stand_once(hal: &mut UnitreeHal) -> Option<LowState> {
    let s = hal.read_state().ok();
    hal.write_command(&LowCommand::hold(GO2.default_position_rad, 40.0, 1.0))
        .unwrap();
    s
}

#[test]
fn a_foreign_lowcmd_writer_means_a_motion_service_and_is_refused() {
    let domain = 94;
    let other = participant(&dds(domain)).unwrap();
    let t =
        topic::<dribble_hal_unitree::LowCmd>(&other, dribble_hal_unitree::LOWCMD_TOPIC).unwrap();
    let _writer = other
        .create_publisher(&writer_qos())
        .unwrap()
        .create_datawriter_no_key::<dribble_hal_unitree::LowCmd, UnitreeAdapter<_>>(&t, None)
        .unwrap();
    let err = match UnitreeHal::connect(&GO2, &config(domain)) {
        Err(e) => e,
        Ok(_) => panic!("connected beside another LowCmd_ writer"),
    };
    assert!(
        matches!(err, UnitreeError::MotionServiceActive { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("rt/lowcmd"), "{err}");
}

#[test]
fn sport_mode_is_released_through_the_motion_switcher_before_the_backend_drives_the_motors() {
    let domain = 95;
    let mut emulator = Emulator::new(sim(), &dds(domain)).unwrap();
    emulator.select_motion_service(Some("normal"));
    let emulator = emulator.spawn().unwrap();
    // Not allowed to release: refused, naming the service, which stays active.
    let keep = UnitreeHalConfig {
        release_motion_service: false,
        ..config(domain)
    };
    match UnitreeHal::connect(&GO2, &keep) {
        Err(UnitreeError::ServiceActive { name }) => assert_eq!(name, "normal"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("took the motors from an active motion service"),
    }
    // Allowed: released first, then the robot stands on the backend's commands.
    let mut hal = UnitreeHal::connect(&GO2, &config(domain)).unwrap();
    assert_eq!(
        hal.motion_switch(),
        &MotionSwitch::Released("normal".to_string())
    );
    stand(&mut hal, 2.0).expect("states from the emulator");
    let emulator = emulator.stop().expect("emulator thread");
    assert_eq!(emulator.motion_service(), None);
    assert_eq!(emulator.stats().while_service_active, 0);
    assert!(emulator.stats().commands > 300, "{:?}", emulator.stats());
    assert!(emulator.robot().base_height_m() > 0.22);
}

#[test]
fn while_a_motion_service_owns_the_motors_the_emulator_applies_no_lowcmd() {
    let domain = 96;
    let emulator = Emulator::new(sim(), &dds(domain)).unwrap().spawn().unwrap();
    let mut hal = UnitreeHal::connect(&GO2, &config(domain)).unwrap();
    assert_eq!(hal.motion_switch(), &MotionSwitch::NoneActive);
    // Someone starts sport mode again (the app, a second client): our commands stop counting.
    let other = participant(&dds(domain)).unwrap();
    let mut client = MotionSwitcherClient::new(&other).unwrap();
    client
        .call(
            dribble_hal_unitree::motion_switcher::API_SELECT_MODE,
            r#"{"name": "ai"}"#,
            Duration::from_secs(5),
        )
        .unwrap();
    let mode = client.check_mode(Duration::from_secs(5)).unwrap();
    assert_eq!(mode.name, "ai");
    stand(&mut hal, 0.5).expect("states from the emulator");
    let emulator = emulator.stop().expect("emulator thread");
    let stats = emulator.stats();
    assert_eq!(stats.commands, 0, "{stats:?}");
    assert!(stats.while_service_active > 50, "{stats:?}");
    // The model never started: not one physics step.
    assert_eq!(emulator.robot().stats().physics_steps, 0);
}
