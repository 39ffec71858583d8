//! The onboard build is the daemon a robot runs: `dribble-rt` without the `sim` feature, so no
//! MuJoCo is linked. `make onboard` builds it in its own target directory and runs these tests
//! on it (CI does, before `make test`, where they are ignored). It links no libmujoco, and it
//! drives the walk-these-ways bridge emulator, run by this test process with the MuJoCo Go2
//! behind it, over loopback LCM: the Go2 stands up, runs the bundled skills and damps at the
//! end, as on the robot. The same on `hal = "unitree"` against the Go2 emulator over loopback
//! DDS, after releasing the emulator's sport mode.

use dribble_hal::RobotKind;
use dribble_hal_lcm::{BridgeEmulator, LcmChannels, LcmUrl};
use dribble_hal_sim::{SimConfig, SimRobot};
use dribble_runtime::supervisor::Mode;
use dribble_runtime::telemetry::read_log_file;
use dribble_test_support::{free_loopback_ports, scratch};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The onboard binary `make onboard` built (`DRIBBLE_ONBOARD_BIN`).
fn onboard_binary() -> PathBuf {
    let path = std::env::var_os("DRIBBLE_ONBOARD_BIN")
        .map(PathBuf::from)
        .expect("DRIBBLE_ONBOARD_BIN names the onboard build: run this test with `make onboard`");
    assert!(path.is_file(), "{} is missing", path.display());
    path
}

/// One 5 s run of the onboard daemon against a fresh bridge emulator (the MuJoCo Go2 behind
/// it, seed 4), telemetry to `dir/onboard.tlm`: the summary and the bridge after it stopped.
fn run_against_the_bridge(binary: &Path, dir: &Path) -> (Value, BridgeEmulator<SimRobot>) {
    let [daemon_port, bridge_port] = free_loopback_ports();
    let bridge_url: LcmUrl = url(daemon_port, bridge_port).parse().unwrap();
    let robot = SimRobot::new(SimConfig {
        seed: 4,
        ..SimConfig::default()
    })
    .unwrap();
    let bridge = BridgeEmulator::new(robot, &bridge_url, LcmChannels::default())
        .unwrap()
        .spawn()
        .unwrap();
    let config = dir.join("onboard.toml");
    let skills = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders");
    std::fs::write(
        &config,
        format!(
            "robot = \"go2\"\nhal = \"lcm\"\nskills_dir = {skills:?}\nduration_s = 5.0\n\
             passive_s = 0.5\nmeasure_calls = 50\nforce = true\nwatch_skills = false\n\
             telemetry_path = {:?}\n\
             [lcm]\nurl = \"{}\"\n",
            dir.join("onboard.tlm"),
            url(bridge_port, daemon_port)
        ),
    )
    .unwrap();
    let out = Command::new(binary)
        .args(["run", "--config"])
        .arg(&config)
        .args(["--json", "--no-lock-memory"])
        .output()
        .unwrap();
    let bridge = bridge.stop().expect("the bridge thread ends cleanly");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let summary = serde_json::from_slice(&out.stdout).expect("the summary is JSON");
    (summary, bridge)
}

fn url(target: u16, bind: u16) -> String {
    format!("udp://127.0.0.1:{target}?bind=127.0.0.1:{bind}")
}

#[test]
#[ignore = "needs the onboard build: `make onboard` runs it"]
fn the_onboard_daemon_links_no_mujoco_and_stands_the_go2_up_through_the_lcm_bridge() {
    let binary = onboard_binary();
    let ldd = Command::new("ldd").arg(&binary).output().expect("ldd runs");
    let needs = String::from_utf8_lossy(&ldd.stdout);
    assert!(ldd.status.success(), "ldd: {needs}");
    assert!(needs.contains("libc.so"), "ldd read the binary: {needs}");
    assert!(
        !needs.contains("mujoco"),
        "the onboard daemon links MuJoCo: {needs}"
    );

    let dir = scratch("onboard");
    // Wall clock on a shared host: a stall of more than 20 ms starves the bridge thread and
    // the watchdog rightly damps before the end. Such an attempt is reported and retried (at
    // most 3 attempts); the one that runs undisturbed is checked in full.
    let mut attempts = 0;
    let (summary, bridge) = loop {
        attempts += 1;
        let (summary, bridge) = run_against_the_bridge(&binary, &dir);
        let faults: Vec<&Value> = summary["transitions"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|t| t["cause"].get("fault").is_some())
            .collect();
        match faults.first() {
            Some(fault) if attempts < 3 => {
                eprintln!("attempt {attempts} disturbed by the host: {fault}; retrying");
            }
            _ => break (summary, bridge),
        }
    };

    assert_eq!(summary["hal"], "lcm");
    assert_eq!(summary["robot"], "go2");
    assert!(
        summary["terrain"].is_null(),
        "no simulator: {}",
        summary["terrain"]
    );
    assert!(summary["ground_truth"].is_null());
    let modes: Vec<(&str, &str)> = summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| (t["from"].as_str().unwrap(), t["to"].as_str().unwrap()))
        .collect();
    assert_eq!(
        modes,
        [
            ("Passive", "StandUp"),
            ("StandUp", "Running"),
            ("Running", "Damping"),
            ("Damping", "Passive")
        ],
        "{summary:#}"
    );
    let invocations: u64 = summary["skill_usage"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u["invocations"].as_u64().unwrap())
        .sum();
    assert!(invocations > 50, "{}", summary["skill_usage"]);
    assert_eq!(summary["step_errors"], 0);
    // 5 s of a 500 Hz bridge.
    let received = summary["link"]["received"].as_u64().unwrap();
    assert!(received > 2000, "state datagrams received: {received}");
    assert!(
        bridge.commands_received() > 2000,
        "commands received: {}",
        bridge.commands_received()
    );
    assert_last_running_period_upright_in_stance(&dir.join("onboard.tlm"));
}

/// The daemon's own record of the last Running period in `log`: upright, the legs near the
/// stance.
fn assert_last_running_period_upright_in_stance(log: &Path) {
    let log = read_log_file(log).unwrap();
    let running = log
        .records
        .iter()
        .rfind(|r| r.mode == Mode::Running as u8)
        .expect("a Running period in the log");
    let [roll, pitch, _] = running.state.imu.roll_pitch_yaw();
    assert!(
        roll.abs() < 0.3 && pitch.abs() < 0.3,
        "tilted: {roll} {pitch}"
    );
    let stance = RobotKind::Go2.spec().default_position_rad;
    for (j, (q, q0)) in running
        .state
        .joint_position_rad
        .iter()
        .zip(stance)
        .enumerate()
    {
        assert!(
            (q - q0).abs() < 0.5,
            "joint {j} at {q} rad, stance {q0} rad"
        );
    }
}

/// What the onboard build cannot do is refused by name, before anything is sent.
#[test]
#[ignore = "needs the onboard build: `make onboard` runs it"]
fn the_onboard_daemon_refuses_what_needs_the_simulator_by_name() {
    let binary = onboard_binary();
    let dir = scratch("onboard-refusals");
    let refusal = |name: &str, config: Option<&str>| -> String {
        let mut command = Command::new(&binary);
        command.arg("run");
        if let Some(text) = config {
            let path = dir.join(format!("{name}.toml"));
            std::fs::write(&path, text).unwrap();
            command.arg("--config").arg(path);
        }
        let out = command.output().unwrap();
        assert!(!out.status.success(), "{name} was accepted");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let no_config = refusal("none", None);
    assert!(no_config.contains("--config"), "{no_config}");
    let sim_section = refusal(
        "section",
        Some("hal = \"lcm\"\n[sim]\nterrain = \"flat\"\n"),
    );
    assert!(
        sim_section.contains("section.toml:2:")
            && sim_section.contains("built without the simulator"),
        "{sim_section}"
    );
    let bench_section = refusal(
        "bench",
        Some("hal = \"lcm\"\n[bench]\nbridge_stops_at_s = 2.0\n"),
    );
    assert!(
        bench_section.contains("bench.toml:2:")
            && bench_section.contains("bench: this dribble-rt is built without the simulator")
            && bench_section.contains("fault injection"),
        "{bench_section}"
    );
    for (name, text, field) in [
        ("sim", "hal = \"sim\"\n", "hal"),
        (
            "bridge",
            "hal = \"lcm\"\n[lcm]\nbridge = \"emulated\"\n",
            "lcm.bridge",
        ),
        (
            "go2",
            "hal = \"unitree\"\n[unitree]\nrobot = \"emulated\"\n",
            "unitree.robot",
        ),
        (
            "bus",
            "hal = \"can\"\n[can]\ntransport = \"simulated\"\n",
            "can.transport",
        ),
    ] {
        let text = format!("measure_calls = 20\nforce = true\n{text}");
        let why = refusal(name, Some(&text));
        assert!(
            why.contains(&format!("{field}: ")) && why.contains("needs the simulator"),
            "{name}: {why}"
        );
    }
}

/// The onboard daemon on `hal = "unitree"` against the Go2 emulator (the MuJoCo Go2 behind it,
/// run by this test process) over loopback DDS, with the emulator's sport mode active at the
/// start: the daemon releases it through the motion switcher, stands the Go2 up and runs.
#[test]
#[ignore = "needs the onboard build: `make onboard` runs it"]
fn the_onboard_daemon_releases_sport_mode_and_stands_the_go2_up_on_the_unitree_backend() {
    let binary = onboard_binary();
    let dir = scratch("onboard-unitree");
    let domain = 88;
    let dds = dribble_hal_unitree::DdsConfig {
        domain_id: domain,
        interface: Some(std::net::Ipv4Addr::LOCALHOST.into()),
    };
    let robot = SimRobot::new(SimConfig {
        seed: 4,
        ..SimConfig::default()
    })
    .unwrap();
    let mut emulator = dribble_hal_unitree::Emulator::new(robot, &dds).unwrap();
    emulator.select_motion_service(Some("normal"));
    let emulator = emulator.spawn().unwrap();
    let config = dir.join("onboard-unitree.toml");
    let skills = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders");
    std::fs::write(
        &config,
        format!(
            "robot = \"go2\"\nhal = \"unitree\"\nskills_dir = {skills:?}\nduration_s = 5.0\n\
             passive_s = 0.5\nmeasure_calls = 50\nforce = true\nwatch_skills = false\n\
             telemetry_path = {:?}\n\
             [unitree]\nrobot = \"external\"\ndomain_id = {domain}\ninterface = \"127.0.0.1\"\n\
             discovery_wait_s = 0.5\n",
            dir.join("onboard-unitree.tlm")
        ),
    )
    .unwrap();
    let out = Command::new(&binary)
        .args(["run", "--config"])
        .arg(&config)
        .args(["--json", "--no-lock-memory"])
        .output()
        .unwrap();
    let emulator = emulator.stop().expect("the emulator thread ends cleanly");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("released the robot's motion service \"normal\""),
        "{stderr}"
    );
    let summary: Value = serde_json::from_slice(&out.stdout).expect("the summary is JSON");
    assert_eq!(summary["hal"], "unitree");
    let modes: Vec<&str> = summary["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["to"].as_str().unwrap())
        .collect();
    assert_eq!(modes[..2], ["StandUp", "Running"], "{summary:#}");
    assert_eq!(emulator.motion_service(), None);
    assert_eq!(emulator.stats().while_service_active, 0);
    assert!(emulator.stats().commands > 1500, "{:?}", emulator.stats());
    assert_last_running_period_upright_in_stance(&dir.join("onboard-unitree.tlm"));
}
