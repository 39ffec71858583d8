//! `LcmHal` against the bridge emulator over unicast loopback (127.0.0.1 only).

use dribble_hal::clock::monotonic_ns;
use dribble_hal::robot::GO1;
use dribble_hal::types::button;
use dribble_hal::{
    BallDetection, CameraId, DetectionSource, LowCommand, RemoteInput, RemoteSource, RobotIo,
};
use dribble_hal_lcm::datagram::FragmentPolicy;
use dribble_hal_lcm::{
    BridgeEmulator, BridgeHandle, LcmChannels, LcmHal, LcmHalConfig, LcmMessage, LcmSocket, LcmUrl,
    detection_to_lcm,
};
use dribble_test_support::FirstOrderRobot;
use dribble_test_support::free_loopback_ports;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn url(target: u16, bind: u16) -> LcmUrl {
    format!("udp://127.0.0.1:{target}?bind=127.0.0.1:{bind}")
        .parse()
        .unwrap()
}

fn start() -> (LcmHal, BridgeHandle<FirstOrderRobot>, u16) {
    let [hal_port, bridge_port] = free_loopback_ports();
    // The bridge and a detector process on this host (any port of 127.0.0.1).
    let hal_url =
        format!("udp://127.0.0.1:{bridge_port}?bind=127.0.0.1:{hal_port}&peer=127.0.0.1:0")
            .parse()
            .unwrap();
    let hal = LcmHal::connect(&GO1, LcmHalConfig::new(hal_url)).unwrap();
    let robot = FirstOrderRobot::new(GO1.crouch_position_rad);
    let bridge = BridgeEmulator::new(robot, &url(hal_port, bridge_port), LcmChannels::default())
        .unwrap()
        .spawn()
        .unwrap();
    (hal, bridge, hal_port)
}

fn wait_for<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn lcm_hal_drives_the_emulated_bridge_over_loopback() {
    let (mut hal, bridge, hal_port) = start();
    let first = wait_for("a state", || hal.read_state().ok());
    // Before any command the bridge holds the pose it first measured.
    std::thread::sleep(Duration::from_millis(100));
    let held = hal.read_state().unwrap();
    for j in 0..12 {
        let crouch = GO1.crouch_position_rad[j];
        assert!(
            (first.joint_position_rad[j] - crouch).abs() < 1e-6,
            "joint {j}"
        );
        assert!(
            (held.joint_position_rad[j] - crouch).abs() < 1e-6,
            "joint {j}"
        );
    }
    assert!(held.stamp_ns > first.stamp_ns);
    assert!(monotonic_ns() - held.stamp_ns < 50_000_000);
    assert_eq!(held.foot_contact, Some([true, false, true, false]));
    assert_eq!(held.imu.quaternion_wxyz, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(held.imu.accel_m_s2[2], f64::from(9.81f32));

    // Remote input from the bridge.
    let remote = RemoteInput {
        stamp_ns: 0,
        left_stick: [0.5, -0.25],
        right_stick: [0.0, 1.0],
        buttons: button::L1 | button::R2,
    };
    bridge.set_remote(remote);
    let got = wait_for("remote input", || {
        hal.poll_remote().filter(|r| r.buttons != 0)
    });
    assert_eq!(
        (got.left_stick, got.right_stick, got.buttons),
        (remote.left_stick, remote.right_stick, remote.buttons)
    );

    // A ball detection from the detector process, fragmented into 40-byte datagrams, plus a
    // malformed datagram that must be counted and dropped.
    let mut detector = LcmSocket::open(&url(hal_port, 0)).unwrap();
    detector.set_fragment_policy(FragmentPolicy {
        max_datagram_len: 40,
    });
    let detection = BallDetection {
        capture_stamp_ns: monotonic_ns() - 30_000_000,
        camera: CameraId::Bottom,
        center_px: [320.5, 240.25],
        diameter_px: 41.0,
        confidence: 0.875,
    };
    let mut buf = [0u8; 64];
    for seq in [10, 11, 13] {
        let n = detection_to_lcm(&detection, seq).encode(&mut buf).unwrap();
        detector.publish("ball_detection", &buf[..n]).unwrap();
    }
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .send_to(b"LC02junk", ("127.0.0.1", hal_port))
        .unwrap();
    for _ in 0..3 {
        assert_eq!(wait_for("a detection", || hal.poll_detection()), detection);
    }
    wait_for("the malformed count", || {
        (hal.stats().malformed == 1).then_some(())
    });
    assert_eq!(hal.stats().detections, 3);
    assert_eq!(hal.stats().detections_lost, 1);

    // Command the default pose at 500 Hz for 0.8 s; the first-order joints converge.
    let command = LowCommand::hold(GO1.default_position_rad, 20.0, 0.5);
    let t0 = Instant::now();
    let mut sent = 0u64;
    while t0.elapsed() < Duration::from_millis(800) {
        hal.write_command(&command).unwrap();
        sent += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(Duration::from_millis(20));
    let state = hal.read_state().unwrap();
    for j in 0..12 {
        let err = (state.joint_position_rad[j] - GO1.default_position_rad[j]).abs();
        assert!(err < 2e-3, "joint {j}: error {err}");
    }
    let stats = hal.stats();
    assert!(
        stats.leg_control > 300 && stats.state_estimator > 300,
        "{stats:?}"
    );
    assert_eq!(stats.send_errors, 0);
    let bridge = bridge.stop().unwrap();
    assert_eq!(bridge.commands_received(), sent);
    assert_eq!(bridge.active_command(), Some(command));
}

#[test]
fn when_the_bridge_stops_publishing_the_stamp_stops_advancing() {
    let (mut hal, bridge, _) = start();
    wait_for("a state", || hal.read_state().ok());
    bridge.set_publishing(false);
    // Let datagrams already in flight arrive.
    std::thread::sleep(Duration::from_millis(50));
    let frozen = hal.read_state().unwrap().stamp_ns;
    std::thread::sleep(Duration::from_millis(100));
    let later = hal.read_state().unwrap();
    assert_eq!(later.stamp_ns, frozen);
    let age_ns = monotonic_ns() - later.stamp_ns;
    assert!(age_ns >= 100_000_000, "age {age_ns} ns");
    bridge.set_publishing(true);
    wait_for("a fresh state", || {
        hal.read_state().ok().filter(|s| s.stamp_ns > frozen)
    });
    assert!(bridge.ticks() > 50);
}

#[test]
fn urls_parse_and_bad_ones_are_named() {
    assert_eq!(
        dribble_hal_lcm::DEFAULT_URL.parse::<LcmUrl>().unwrap(),
        LcmUrl::Multicast {
            group: [239, 255, 76, 67].into(),
            port: 7667,
            ttl: 0,
            recv_buf_size: None
        }
    );
    assert_eq!(
        "udpm://239.255.76.67:7667?ttl=255&recv_buf_size=2097152"
            .parse::<LcmUrl>()
            .unwrap(),
        LcmUrl::Multicast {
            group: [239, 255, 76, 67].into(),
            port: 7667,
            ttl: 255,
            recv_buf_size: Some(2_097_152)
        }
    );
    assert_eq!(
        "udp://127.0.0.1:5000?bind=127.0.0.1:5001&peer=127.0.0.1:0&peer=[::1]:7"
            .parse::<LcmUrl>()
            .unwrap(),
        LcmUrl::Unicast {
            target: "127.0.0.1:5000".parse().unwrap(),
            bind: "127.0.0.1:5001".parse().unwrap(),
            peers: vec!["127.0.0.1:0".parse().unwrap(), "[::1]:7".parse().unwrap()],
        }
    );
    for (bad, reason) in [
        (
            "udp://127.0.0.1:5000?bind=127.0.0.1:5001&peer=me",
            "peer is not HOST:PORT",
        ),
        ("udpm://10.0.0.1:7667", "group is not a multicast address"),
        ("udp://127.0.0.1:5000", "missing `bind=HOST:PORT`"),
        ("tcpq://127.0.0.1:5000", "scheme must be udpm or udp"),
        ("udpm://239.255.76.67:7667?color=red", "unknown option"),
    ] {
        let err = bad.parse::<LcmUrl>().unwrap_err();
        assert_eq!(err.to_string(), format!("LCM URL `{bad}`: {reason}"));
    }
}

/// Local addresses of this process's UDP sockets (from /proc/self/fd and /proc/net/udp).
fn own_udp_local_addresses() -> Vec<String> {
    let inodes: Vec<String> = std::fs::read_dir("/proc/self/fd")
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|target| {
            let t = target.to_string_lossy().to_string();
            t.strip_prefix("socket:[")?
                .strip_suffix(']')
                .map(str::to_string)
        })
        .collect();
    let table = std::fs::read_to_string("/proc/net/udp").unwrap();
    table
        .lines()
        .skip(1)
        .filter_map(|row| {
            let cols: Vec<&str> = row.split_whitespace().collect();
            inodes
                .contains(&cols[9].to_string())
                .then(|| cols[1].to_string())
        })
        .collect()
}

#[test]
fn unicast_accepts_only_the_peer_and_binds_only_the_configured_address() {
    let [hal_port, bridge_port] = free_loopback_ports();
    let hal = LcmHal::connect(&GO1, LcmHalConfig::new(url(bridge_port, hal_port))).unwrap();
    let bridge = BridgeEmulator::new(
        FirstOrderRobot::new(GO1.crouch_position_rad),
        &url(hal_port, bridge_port),
        LcmChannels::default(),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let mut hal = hal;
    wait_for("a state from the bridge", || hal.read_state().ok());
    // Every UDP socket of this process (HAL, bridge, other tests') is bound to 127.0.0.1
    // (0100007F in /proc/net/udp), none to 0.0.0.0.
    let addresses = own_udp_local_addresses();
    assert!(!addresses.is_empty());
    for a in &addresses {
        assert!(a.starts_with("0100007F:"), "{addresses:?}");
    }
    // An impostor on the same host, another port: valid messages, counted and ignored.
    let mut impostor = LcmSocket::open(&url(hal_port, 0)).unwrap();
    let mut buf = [0u8; 64];
    let detection = BallDetection {
        capture_stamp_ns: 1,
        camera: CameraId::Front,
        center_px: [1.0, 2.0],
        diameter_px: 3.0,
        confidence: 0.5,
    };
    let n = detection_to_lcm(&detection, 1).encode(&mut buf).unwrap();
    for _ in 0..50 {
        impostor.publish("ball_detection", &buf[..n]).unwrap();
    }
    wait_for("the foreign count", || {
        (hal.stats().foreign == 50).then_some(())
    });
    let stats = hal.stats();
    assert_eq!((stats.detections, stats.malformed), (0, 0), "{stats:?}");
    assert!(stats.datagrams > 0 && stats.leg_control > 0, "{stats:?}");
    assert_eq!(hal.poll_detection(), None);
    drop(bridge.stop().unwrap());
}

#[test]
fn datagrams_the_kernel_drops_are_counted_exactly() {
    use dribble_hal_lcm::{PeerFilter, ReassemblyConfig, ReceiverThread};
    use std::os::fd::AsRawFd;
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let small: libc::c_int = 4096;
    // SAFETY: setsockopt with a valid int.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&raw const small).cast(),
            core::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    assert_eq!(rc, 0);
    let port = socket.local_addr().unwrap().port();
    // A slow consumer: 1 ms per message, so a burst overflows the receive queue.
    let receiver = ReceiverThread::spawn(
        "slow",
        socket,
        PeerFilter::any(),
        ReassemblyConfig::default(),
        |_, _, _| {
            std::thread::sleep(Duration::from_millis(1));
            true
        },
    )
    .unwrap();
    let mut sender = LcmSocket::open(&url(port, 0)).unwrap();
    let payload = [7u8; 200];
    let burst = 2000u64;
    for _ in 0..burst {
        sender.publish("burst", &payload).unwrap();
    }
    // The kernel reports its drop count with the next datagram received.
    std::thread::sleep(Duration::from_millis(500));
    sender.publish("burst", &payload).unwrap();
    let counters = receiver.counters();
    let load = |a: &std::sync::atomic::AtomicU64| a.load(std::sync::atomic::Ordering::Relaxed);
    wait_for("every datagram accounted for", || {
        (load(&counters.datagrams) + load(&counters.dropped) == burst + 1).then_some(())
    });
    let dropped = load(&counters.dropped);
    eprintln!("burst of {burst}: {dropped} dropped by the kernel");
    assert!(dropped > 0);
    assert_eq!(load(&counters.malformed), 0);
}
