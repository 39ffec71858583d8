//! The real-time paths allocate nothing: a counting global allocator (per thread, so other
//! threads such as the LCM receive thread and the bridge are not counted) around encode /
//! decode, fragmentation and reassembly, `LcmHal` and `CanHal` calls.

use dribble_hal::clock::ManualClock;
use dribble_hal::robot::GO2;
use dribble_hal::{
    DetectionSource, HalError, ImuSample, LinkFault, LowCommand, RemoteSource, RobotIo,
};
use dribble_hal_can::CanEvent;
use dribble_hal_can::sim::{SimulatedFirmware, SimulatedMotorBench};
use dribble_hal_can::{CanHal, CanHalConfig, Direction, MitRanges, MotorConfig, latest_imu};
use dribble_hal_lcm::datagram::{FragmentPolicy, publish_datagrams};
use dribble_hal_lcm::{
    BridgeEmulator, LcmChannels, LcmHal, LcmHalConfig, LcmMessage, PdTauTargets, Reassembler,
    ReassemblyConfig, StateEstimator,
};
use dribble_test_support::FirstOrderRobot;
use dribble_test_support::{CountingAllocator, allocations_during};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn codec_fragmentation_and_reassembly_do_not_allocate() {
    let mut r = Reassembler::new(ReassemblyConfig::default());
    let mut scratch = vec![0u8; 65_507];
    let mut datagrams = vec![vec![0u8; 200]; 8];
    let mut lens = [0usize; 8];
    let from = SocketAddr::from(([127, 0, 0, 1], 9));
    let (n, ()) = allocations_during(|| {
        let m = PdTauTargets {
            kp_nm_rad: [20.0; 12],
            ..PdTauTargets::default()
        };
        let mut buf = [0u8; PdTauTargets::ENCODED_LEN];
        for seq in 0..100u32 {
            m.encode(&mut buf).unwrap();
            assert_eq!(PdTauTargets::decode(&buf).unwrap(), m);
            assert!(StateEstimator::decode(&buf).is_err());
            let mut k = 0;
            let count = publish_datagrams(
                FragmentPolicy {
                    max_datagram_len: 200,
                },
                seq,
                "pd_plustau_targets",
                &buf,
                &mut scratch,
                |d| {
                    datagrams[k][..d.len()].copy_from_slice(d);
                    lens[k] = d.len();
                    k += 1;
                    Ok::<(), std::io::Error>(())
                },
            )
            .unwrap();
            assert_eq!(count, 4);
            let mut delivered = 0;
            for i in (0..count).rev() {
                if let Some(msg) = r.push(from, &datagrams[i][..lens[i]]).unwrap() {
                    assert_eq!(msg.payload, &buf[..]);
                    delivered += 1;
                }
            }
            assert_eq!(delivered, 1);
        }
    });
    assert_eq!(n, 0, "allocations on the codec path");
}

#[test]
fn lcm_hal_real_time_calls_do_not_allocate() {
    drive_the_bridge_without_allocating(None);
}

#[test]
fn recording_the_traffic_adds_no_allocation_to_the_real_time_calls() {
    let dir = dribble_test_support::scratch("lcm-alloc-traffic");
    let log = dir.join("traffic.lcmlog");
    drive_the_bridge_without_allocating(Some(log.clone()));
    // Every command of the 200 calls reached the file (the writer joins on drop).
    let bytes = std::fs::read(&log).unwrap();
    let mut reader = dribble_hal_lcm::LogReader::new(bytes.as_slice());
    let mut commands = 0;
    while let Some(event) = reader.next_event().unwrap() {
        commands += usize::from(event.channel == "pd_plustau_targets");
    }
    assert_eq!(commands, 200);
}

/// 200 IO periods against the bridge emulator; the backend's real-time calls allocate nothing.
fn drive_the_bridge_without_allocating(traffic_log: Option<std::path::PathBuf>) {
    let ports: Vec<u16> = (0..2)
        .map(|_| {
            UdpSocket::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port()
        })
        .collect();
    let url = |t: u16, b: u16| {
        format!("udp://127.0.0.1:{t}?bind=127.0.0.1:{b}")
            .parse()
            .unwrap()
    };
    let config = LcmHalConfig {
        traffic_log,
        ..LcmHalConfig::new(url(ports[1], ports[0]))
    };
    let mut hal = LcmHal::connect(&GO2, config).unwrap();
    let bridge = BridgeEmulator::new(
        FirstOrderRobot::new(GO2.crouch_position_rad),
        &url(ports[0], ports[1]),
        LcmChannels::default(),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(3);
    while hal.read_state().is_err() {
        assert!(Instant::now() < deadline, "no state from the bridge");
        std::thread::sleep(Duration::from_millis(1));
    }
    let command = LowCommand::hold(GO2.default_position_rad, 20.0, 0.5);
    let mut states = 0;
    let (n, ()) = allocations_during(|| {
        for _ in 0..200 {
            if hal.read_state().is_ok() {
                states += 1;
            }
            hal.write_command(&command).unwrap();
            let _ = hal.poll_remote();
            let _ = hal.poll_detection();
            std::thread::sleep(Duration::from_micros(500));
        }
    });
    assert_eq!(states, 200);
    assert_eq!(n, 0, "allocations in LcmHal's real-time calls");
    drop(bridge);
}

#[test]
fn can_hal_real_time_calls_do_not_allocate() {
    let motors: [MotorConfig; 12] = core::array::from_fn(|j| MotorConfig {
        bus: j / 6,
        can_id: (j % 6) as u16 + 1,
        direction: Direction::Forward,
        zero_offset_rad: 0.0,
        gear_ratio: 1.0,
        ranges: MitRanges::MINI_CHEETAH,
    });
    let (mut bench, ports) = SimulatedMotorBench::new(
        FirstOrderRobot::new(GO2.crouch_position_rad),
        motors,
        SimulatedFirmware::Classic,
    );
    let (mut imu, source) = latest_imu();
    let clock = ManualClock::new();
    let mut hal = CanHal::new(
        &GO2,
        CanHalConfig::new(motors),
        ports,
        source,
        clock.clone(),
    )
    .unwrap();
    hal.enter_motor_mode().unwrap();
    let command = LowCommand::hold(GO2.default_position_rad, 20.0, 0.5);
    let (n, ()) = allocations_during(|| {
        for i in 1..=500u64 {
            clock.set_ns(i * 2_000_000);
            imu.publish(Some((ImuSample::LEVEL, i * 2_000_000)));
            bench.step_to(i * 2_000_000);
            assert!(hal.read_state().is_ok());
            hal.write_command(&command).unwrap();
        }
    });
    assert_eq!(n, 0, "allocations in CanHal or the simulated controllers");

    // A failing link is reported without allocating too: a bus off, a non-finite command.
    bench.inject(1, CanEvent::BusOff).unwrap();
    let mut bad = command;
    bad.position_rad[3] = f64::NAN;
    let (mut read, mut written) = (None, None);
    let (n, ()) = allocations_during(|| {
        bench.step_to(1_002_000_000);
        read = hal.read_state().err();
        written = hal.write_command(&bad).err();
    });
    assert_eq!(n, 0, "allocations reporting a failed link");
    assert!(
        matches!(
            read,
            Some(HalError::Link(LinkFault::CanBusOff { bus_mask: 0x2 }))
        ),
        "{read:?}"
    );
    assert!(
        matches!(
            written,
            Some(HalError::Link(LinkFault::CommandNotFinite {
                joint: "FL_hip_joint",
                field: "position_rad"
            }))
        ),
        "{written:?}"
    );
}
