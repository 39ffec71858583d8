//! Interoperability with Cyclone DDS, the Go2's middleware: a peer written with the PyPI
//! `cyclonedds` package (`tests/peer/`, the `unitree_go` types declared in Python, its own C
//! layout and CRC) on the loopback interface with multicast off. The peer reads the LowCmd_
//! the backend writes (fields and CRC checked on its side) and publishes LowState_ samples the
//! backend must decode exactly; one with a wrong CRC and one with a NaN are counted and ignored.
//! The motion switcher both ways: our client releases sport mode on a Cyclone service, and a
//! Cyclone client releases the emulated one (`tests/peer/switcher_peer.py`).

use dribble_hal::robot::GO2;
use dribble_hal::types::button;
use dribble_hal::{LowCommand, LowState, RemoteSource, RobotIo};
use dribble_hal_unitree::motion_switcher::{
    API_CHECK_MODE, API_RELEASE_MODE, MotionSwitcherClient, MotionSwitcherService,
};
use dribble_hal_unitree::{DdsConfig, UnitreeHal, UnitreeHalConfig};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Write};
use std::net::{IpAddr, Ipv4Addr};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Cyclone DDS pinned to 127.0.0.1, no multicast, unicast discovery of peers on 127.0.0.1.
const CYCLONE_LOOPBACK: &str = "<CycloneDDS><Domain id=\"any\"><General>\
    <Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>\
    <AllowMulticast>false</AllowMulticast></General><Discovery>\
    <ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>\
    <Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>";

fn python() -> String {
    std::env::var("DRIBBLE_PYTHON").unwrap_or_else(|_| {
        panic!("DRIBBLE_PYTHON is not set: run `make setup` (it installs cyclonedds into .venv)")
    })
}

/// A state with values exact in f32, so the decode can be compared bit for bit.
fn state_spec(tick: u32, crc: &str, q0: Value) -> Value {
    let motors: Vec<Value> = (0..12)
        .map(|j| {
            let q = if j == 0 {
                q0.clone()
            } else {
                json!(f64::from(j) / 16.0 - 0.5)
            };
            json!({"q": q, "dq": f64::from(j) / 32.0, "tau_est": -f64::from(j) / 8.0})
        })
        .collect();
    let mut remote = vec![0u8; 40];
    remote[2..4].copy_from_slice(&(button::L2 | button::A).to_le_bytes());
    remote[4..8].copy_from_slice(&0.25f32.to_le_bytes());
    remote[20..24].copy_from_slice(&(-0.5f32).to_le_bytes());
    json!({
        "motors": motors,
        "quaternion": [0.6, 0.0, 0.0, 0.8],
        "gyroscope": [0.125, -0.25, 0.5],
        "accelerometer": [0.0, 0.5, 9.75],
        "foot_force": [300, 5, 300, -1],
        "tick": tick,
        "wireless_remote": remote,
        "crc": crc,
    })
}

fn check_state(s: &LowState) {
    for j in 0..12 {
        let q = if j == 0 { 0.75 } else { j as f64 / 16.0 - 0.5 };
        assert_eq!(s.joint_position_rad[j], q, "joint {j}");
        assert_eq!(s.joint_velocity_rad_s[j], j as f64 / 32.0);
        assert_eq!(s.joint_torque_estimate_nm[j], -(j as f64) / 8.0);
    }
    let q = s.imu.quaternion_wxyz;
    let expect = [0.6f32, 0.0, 0.0, 0.8];
    for k in 0..4 {
        assert!((q[k] - f64::from(expect[k])).abs() < 1e-6, "{q:?}");
    }
    assert_eq!(s.imu.gyro_rad_s, [0.125, -0.25, 0.5]);
    assert_eq!(s.imu.accel_m_s2, [0.0, 0.5, 9.75]);
    assert_eq!(s.foot_contact, Some([true, false, true, false]));
}

#[test]
fn cyclone_peer_reads_our_lowcmd_and_we_decode_its_lowstate() {
    let domain = 91;
    let period_s = 0.01;
    let mut states: Vec<Value> = (0..10).map(|k| state_spec(k, "bad", json!(9.0))).collect();
    states.extend((0..10).map(|k| state_spec(100 + k, "good", json!("nan"))));
    states.extend((0..40).map(|k| state_spec(200 + k, "good", json!(0.75))));
    let request = json!({"commands": 50, "states": states, "period_s": period_s});
    let (mut peer, mut lines) = start_peer("cyclone_peer.py", &[domain.to_string()], &request);

    let config = UnitreeHalConfig {
        dds: DdsConfig {
            domain_id: domain,
            interface: Some(IpAddr::V4(Ipv4Addr::LOCALHOST)),
        },
        discovery_wait_s: 0.5,
        ..UnitreeHalConfig::default()
    };
    let mut hal = UnitreeHal::connect(&GO2, &config).expect("no motion service on the peer");
    let q: [f64; 12] = core::array::from_fn(|j| j as f64 / 8.0 - 0.75);
    let mut command = LowCommand::hold(q, 20.0, 0.5);
    command.torque_ff_nm[5] = 1.5;
    command.velocity_rad_s[11] = -2.0;

    let start = Instant::now();
    let mut good = None;
    let mut saw_marker = false;
    let mut remote = None;
    while start.elapsed() < Duration::from_secs(25) {
        hal.write_command(&command).unwrap();
        if let Ok(s) = hal.read_state() {
            saw_marker |= s.joint_position_rad[0] == 9.0 || s.joint_position_rad[0].is_nan();
            if s.joint_position_rad[0] == 0.75 {
                good = Some(s);
            }
        }
        remote = hal.poll_remote().or(remote);
        if good.is_some() && hal.stats().states >= 20 {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let result: Value = serde_json::from_str(&lines.next().expect("peer result").unwrap()).unwrap();
    assert!(peer.wait().unwrap().success());
    let stats = hal.stats();
    eprintln!(
        "unitree backend vs Cyclone DDS: {stats:?}, peer took {} commands",
        result["count"]
    );

    // Our LowCmd as Cyclone decoded it.
    assert!(result["count"].as_u64().unwrap() >= 50, "{result}");
    for c in result["commands"].as_array().unwrap() {
        assert_eq!(c["crc_ok"], true, "{c}");
        assert_eq!(c["head"], json!([0xFE, 0xEF]));
        assert_eq!(c["level_flag"], 0xFF);
        let motors = c["motors"].as_array().unwrap();
        for (j, m) in motors.iter().enumerate() {
            assert_eq!(m["mode"], 1);
            if j < 12 {
                assert_eq!(m["q"].as_f64().unwrap(), f64::from(q[j] as f32), "{m}");
                assert_eq!(m["kp"].as_f64().unwrap(), 20.0);
                assert_eq!(m["kd"].as_f64().unwrap(), 0.5);
                let tau = if j == 5 { 1.5 } else { 0.0 };
                assert_eq!(m["tau"].as_f64().unwrap(), tau);
                let dq = if j == 11 { -2.0 } else { 0.0 };
                assert_eq!(m["dq"].as_f64().unwrap(), dq);
            } else {
                assert_eq!(m["q"].as_f64().unwrap(), f64::from(2.146e9f32));
                assert_eq!(m["dq"].as_f64().unwrap(), 16000.0);
                assert_eq!(m["kp"].as_f64().unwrap(), 0.0);
            }
        }
    }
    // Their LowState as we decoded it; the wrong-CRC and NaN samples never became the state.
    check_state(&good.expect("a LowState_ from the Cyclone peer"));
    assert!(!saw_marker, "a wrong-CRC or NaN state was accepted");
    assert!(stats.crc_errors >= 5, "{stats:?}");
    assert!(stats.invalid >= 5, "{stats:?}");
    assert_eq!(stats.malformed, 0, "{stats:?}");
    let remote = remote.expect("the wireless remote");
    assert_eq!(remote.buttons, button::L2 | button::A);
    assert_eq!(remote.left_stick, [0.25, -0.5]);
}

/// The peer's output lines.
type PeerLines = std::io::Lines<BufReader<std::process::ChildStdout>>;

/// Start `tests/peer/<script>` with `args` on loopback Cyclone DDS, `stdin` written to it; its
/// output lines after the ready line.
fn start_peer(script: &str, args: &[String], stdin: &Value) -> (std::process::Child, PeerLines) {
    let peer_dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peer");
    let mut peer = Command::new(python())
        .arg(format!("{peer_dir}/{script}"))
        .args(args)
        .env("CYCLONEDDS_URI", CYCLONE_LOOPBACK)
        .env("PYTHONPATH", peer_dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the Cyclone DDS peer");
    peer.stdin
        .take()
        .unwrap()
        .write_all(stdin.to_string().as_bytes())
        .unwrap();
    let mut lines = BufReader::new(peer.stdout.take().unwrap()).lines();
    let ready: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert_eq!(ready["ready"], true);
    (peer, lines)
}

/// The switcher peer's arguments: the domain and its role.
fn switcher_args(domain: u16, role: &str) -> [String; 2] {
    [domain.to_string(), role.to_string()]
}

fn loopback(domain_id: u16) -> DdsConfig {
    DdsConfig {
        domain_id,
        interface: Some(IpAddr::V4(Ipv4Addr::LOCALHOST)),
    }
}

#[test]
fn our_client_releases_sport_mode_on_a_cyclone_motion_switcher() {
    let domain = 93;
    let (mut peer, mut lines) = start_peer(
        "switcher_peer.py",
        &switcher_args(domain, "service"),
        &json!({"active": "normal", "requests": 3}),
    );
    let participant = dribble_hal_unitree::dds::participant(&loopback(domain)).unwrap();
    let mut client = MotionSwitcherClient::new(&participant).unwrap();
    let released = client
        .release_active(Duration::from_secs(10), 3, Duration::from_millis(100))
        .expect("the Cyclone service answers");
    assert_eq!(released.as_deref(), Some("normal"));
    let result: Value = serde_json::from_str(&lines.next().expect("peer result").unwrap()).unwrap();
    assert!(peer.wait().unwrap().success());
    // What Cyclone decoded from our requests: CheckMode, ReleaseMode, CheckMode, each field.
    let requests = result["requests"].as_array().unwrap();
    let api_ids: Vec<i64> = requests
        .iter()
        .map(|r| r["api_id"].as_i64().unwrap())
        .collect();
    assert_eq!(api_ids, [API_CHECK_MODE, API_RELEASE_MODE, API_CHECK_MODE]);
    let ids: Vec<i64> = requests.iter().map(|r| r["id"].as_i64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[1] == w[0] + 1), "{ids:?}");
    for r in requests {
        assert_eq!(r["lease_id"], 0, "{r}");
        assert_eq!(r["priority"], 0, "{r}");
        assert_eq!(r["noreply"], false, "{r}");
        assert_eq!(r["parameter"], "", "{r}");
        assert_eq!(r["binary"], json!([]), "{r}");
    }
}

#[test]
fn a_cyclone_client_releases_the_emulated_motion_switcher() {
    let domain = 99;
    let robot = dribble_hal_unitree::dds::participant(&loopback(domain)).unwrap();
    let mut service = MotionSwitcherService::new(&robot, Some("normal".to_string())).unwrap();
    let (mut peer, mut lines) = start_peer(
        "switcher_peer.py",
        &switcher_args(domain, "client"),
        &json!({}),
    );
    let start = Instant::now();
    let mut result = None;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(lines.next().map(|l| l.unwrap()));
    });
    while start.elapsed() < Duration::from_secs(20) {
        service.serve();
        if let Ok(line) = rx.try_recv() {
            result = line;
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(peer.wait().unwrap().success());
    let result: Value = serde_json::from_str(&result.expect("peer result")).unwrap();
    // What Cyclone decoded from our responses: the identities echoed, the codes, the JSON.
    let responses = result["responses"].as_array().unwrap();
    let expect = [
        (1001, r#"{"form":"0","name":"normal"}"#),
        (1003, ""),
        (1001, r#"{"form":"0","name":""}"#),
    ];
    for (k, (r, (api_id, data))) in responses.iter().zip(expect).enumerate() {
        assert_eq!(r["id"].as_i64(), Some((1i64 << 40) + k as i64 + 1), "{r}");
        assert_eq!(r["api_id"].as_i64(), Some(api_id), "{r}");
        assert_eq!(r["code"], 0, "{r}");
        assert_eq!(r["data"], data, "{r}");
        assert_eq!(r["binary"], json!([]), "{r}");
    }
    assert_eq!(service.active(), None);
}
