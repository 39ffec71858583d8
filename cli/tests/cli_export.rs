//! `dribble-rt export` and `dribble-rt plot` on a real sim run, read back by the reference
//! readers: the Python `mcap` package (channels, schemas, message counts and contents), Python
//! `lcm.EventLog` with lcm-gen types (every event decodes), and the CSV by its header.

use dribble_runtime::export::{RunInfo, mode_name};
use dribble_runtime::telemetry::{TelemetryLog, read_log_file};

use dribble_test_support::reference_lcm::{self, run_python};
use dribble_test_support::scratch;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn dribble_rt(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .current_dir(root())
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "dribble-rt {args:?}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A 3 s sim run on flat ground, logged once for all tests of this file (in cargo's per-target
/// temporary directory: a static is never dropped, so a scratch guard would never clean up).
fn run_log() -> &'static (PathBuf, TelemetryLog) {
    static LOG: OnceLock<(PathBuf, TelemetryLog)> = OnceLock::new();
    LOG.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli-export");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("run.tlm");
        let path = log.to_str().unwrap();
        dribble_rt(&[
            "run",
            "--terrain",
            "flat",
            "--duration",
            "3",
            "--seed",
            "3",
            "--force",
            "--telemetry",
            path,
        ]);
        let decoded = read_log_file(&log).unwrap();
        // 3 s, then the stop sequence (damping, a passive period).
        assert!(decoded.records.len() > 1500, "{}", decoded.records.len());
        (log, decoded)
    })
}

fn output(name: &str) -> PathBuf {
    run_log().0.with_file_name(name)
}

const MCAP_SCRIPT: &str = r#"
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    s = reader.get_summary()
    out = {
        "schemas": {c.topic: [s.schemas[c.schema_id].name, s.schemas[c.schema_id].encoding,
                              json.loads(s.schemas[c.schema_id].data)["title"]]
                    for c in s.channels.values()},
        "encodings": {c.topic: c.message_encoding for c in s.channels.values()},
        "statistics": {s.channels[k].topic: v for k, v in s.statistics.channel_message_counts.items()},
        "read": {}, "first": {}, "events": [],
    }
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        out["read"][channel.topic] = out["read"].get(channel.topic, 0) + 1
        body = json.loads(message.data)
        out["first"].setdefault(channel.topic, body)
        if channel.topic == "/events":
            out["events"].append([message.log_time, body["name"], body["message"]])
json.dump(out, sys.stdout)
"#;

/// The mode and skill changes of `log`, as the export words them.
fn expected_events(log: &TelemetryLog, info: &RunInfo) -> Vec<(u64, String, String)> {
    let mut out = Vec::new();
    let mut before: Option<&dribble_runtime::telemetry::TelemetryRecord> = None;
    for r in &log.records {
        if before.is_none_or(|b| b.mode != r.mode) {
            let from = before.map_or("start", |b| mode_name(b.mode));
            out.push((
                r.stamp_ns,
                "mode".into(),
                format!("mode {from} -> {}", mode_name(r.mode)),
            ));
        }
        if before.is_none_or(|b| b.skill != r.skill) {
            let from = before.map_or("start".into(), |b| info.skill_name(b.skill));
            out.push((
                r.stamp_ns,
                "skill".into(),
                format!("skill {from} -> {}", info.skill_name(r.skill)),
            ));
        }
        before = Some(r);
    }
    out
}

/// A JSON number equal to `expected` up to the last bit (serde_json's default float parser may
/// be one unit in the last place off after Python re-serialised the value).
fn close(got: &Value, expected: f64) {
    let got = got
        .as_f64()
        .unwrap_or_else(|| panic!("{got} is not a number"));
    assert!(
        (got - expected).abs() <= 1e-15 * expected.abs().max(1.0),
        "{got} != {expected}"
    );
}

#[test]
fn mcap_export_reads_back_in_the_reference_reader_with_every_message() {
    let (log_path, log) = run_log();
    let mcap = output("run.mcap");
    let stdout = dribble_rt(&[
        "export",
        log_path.to_str().unwrap(),
        "--format",
        "mcap",
        "--out",
        mcap.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains(&format!("{} records", log.records.len())),
        "{stdout}"
    );
    let got = run_python(MCAP_SCRIPT, &[mcap.as_os_str()]);

    let records = log.records.len() as u64;
    let with_truth = log.records.iter().filter(|r| r.truth.known).count() as u64;
    assert_eq!(
        with_truth, records,
        "a sim log carries ground truth in every record"
    );
    let info = RunInfo::of(log, &root());
    assert_eq!(
        info.skills,
        ["dribble_1", "dribble_2", "loco_fast", "loco_rough"]
    );
    let events = expected_events(log, &info);
    assert!(events.len() >= 4, "{events:?}");
    let expected = [
        ("/tf", "foxglove.FrameTransform", with_truth),
        ("/base_pose", "foxglove.PoseInFrame", with_truth),
        ("/joint_states", "sensor_msgs/msg/JointState", records),
        ("/ball", "foxglove.SceneUpdate", records),
        ("/period", "dribble.Period", records),
        ("/events", "foxglove.Log", events.len() as u64),
    ];
    assert_eq!(
        got["schemas"].as_object().unwrap().len(),
        expected.len(),
        "{}",
        got["schemas"]
    );
    for (topic, schema, count) in expected {
        assert_eq!(
            got["schemas"][topic],
            serde_json::json!([schema, "jsonschema", schema]),
            "{topic}"
        );
        assert_eq!(got["encodings"][topic], "json", "{topic}");
        assert_eq!(
            got["statistics"][topic].as_u64(),
            Some(count),
            "{topic} statistics"
        );
        assert_eq!(
            got["read"][topic].as_u64(),
            Some(count),
            "{topic} messages read"
        );
    }

    let first = &log.records[0];
    let truth = first.truth;
    let tf = &got["first"]["/tf"];
    close(&tf["translation"]["z"], truth.base_position_m[2]);
    close(&tf["rotation"]["w"], truth.base_quaternion_wxyz[0]);
    assert_eq!(
        (
            tf["parent_frame_id"].as_str(),
            tf["child_frame_id"].as_str()
        ),
        (Some("world"), Some("base"))
    );
    let joints = &got["first"]["/joint_states"];
    assert_eq!(joints["name"][0], "FR_hip_joint");
    for j in 0..12 {
        close(&joints["position"][j], first.state.joint_position_rad[j]);
    }
    let ball = &got["first"]["/ball"]["entities"];
    assert!(truth.has_ball, "the scene has a ball");
    let true_ball = truth.ball_position_m;
    assert_eq!(ball[1]["id"], "ball");
    close(
        &ball[1]["spheres"][0]["pose"]["position"]["x"],
        true_ball[0],
    );
    let read_events: Vec<(u64, String, String)> = got["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e[0].as_u64().unwrap(),
                e[1].as_str().unwrap().into(),
                e[2].as_str().unwrap().into(),
            )
        })
        .collect();
    assert_eq!(read_events, events);
    assert!(
        events.iter().any(|e| e.2 == "mode StandUp -> Running"),
        "{events:?}"
    );
}

#[test]
fn csv_export_names_every_column_and_has_a_row_per_period() {
    let (log_path, log) = run_log();
    let csv = output("run.csv");
    dribble_rt(&[
        "export",
        log_path.to_str().unwrap(),
        "--format",
        "csv",
        "--out",
        csv.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), log.records.len());
    assert!(header.iter().all(|h| !h.is_empty()), "{header:?}");
    let unique: std::collections::BTreeSet<&&str> = header.iter().collect();
    assert_eq!(unique.len(), header.len(), "duplicate column names");
    // 3 added columns + every element of the record layout.
    let elements: usize = dribble_runtime::telemetry::FIELDS
        .iter()
        .map(|f| f.count)
        .sum();
    assert_eq!(header.len(), 3 + elements);
    assert!(rows.iter().all(|r| r.len() == header.len()));
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name} in {header:?}"))
    };
    let q = column("state.joint_position_rad.RL_calf_joint");
    let z = column("truth.base_position_m.z");
    let ball_x = column("estimate.ball_position_base_m.x");
    let mode = column("mode_name");
    for k in [0, 700, 1499] {
        let r = &log.records[k];
        assert_eq!(
            rows[k][q].parse::<f64>().unwrap(),
            r.state.joint_position_rad[11]
        );
        assert_eq!(
            rows[k][z].parse::<f64>().unwrap(),
            r.truth.base_position_m[2]
        );
        assert_eq!(
            rows[k][ball_x].parse::<f32>().unwrap(),
            r.estimate.ball_position_base_m[0]
        );
        assert_eq!(rows[k][mode], mode_name(r.mode));
    }
}

#[test]
fn lcm_export_decodes_in_lcm_event_log_with_lcm_gen_types() {
    let (log_path, log) = run_log();
    let lcm = output("run.lcmlog");
    dribble_rt(&[
        "export",
        log_path.to_str().unwrap(),
        "--format",
        "lcm",
        "--out",
        lcm.to_str().unwrap(),
    ]);
    let got = reference_lcm::read_event_log(&lcm, run_log().0.parent().unwrap());
    assert_eq!(got["numbered"], true);
    let n = log.records.len() as u64;
    assert_eq!(got["events"].as_u64(), Some(3 * n));
    for channel in [
        "leg_control_data",
        "state_estimator_data",
        "pd_plustau_targets",
    ] {
        assert_eq!(got["counts"][channel].as_u64(), Some(n), "{channel}");
    }
    let first = &log.records[0];
    let legs = &got["first"]["leg_control_data"];
    assert_eq!(legs["timestamp"].as_u64(), Some(first.stamp_ns / 1000));
    for j in 0..12 {
        let q = legs["values"][j].as_f64().unwrap();
        assert_eq!(
            q as f32, first.state.joint_position_rad[j] as f32,
            "joint {j}"
        );
    }
    let p = got["first"]["state_estimator_data"]["values"][2]
        .as_f64()
        .unwrap();
    assert_eq!(p as f32, first.truth.base_position_m[2] as f32);
    let kp = got["first"]["pd_plustau_targets"]["values"][0]
        .as_f64()
        .unwrap();
    assert_eq!(kp, first.command.kp_nm_rad[0]);
}

/// Pixels of `colour` in the rows `y0..y1` of an RGB(A) image.
fn count_colour(
    image: &(Vec<u8>, u32, usize),
    rows: std::ops::Range<u32>,
    colour: [u8; 3],
) -> usize {
    let (data, width, channels) = image;
    rows.flat_map(|y| (0..*width).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let at = (y as usize * *width as usize + x as usize) * channels;
            data[at..at + 3] == colour
        })
        .count()
}

#[test]
fn plot_draws_every_panel_of_the_run() {
    use dribble_bench::plot::{PANELS, PLOT_SIZE, TITLE_HEIGHT};
    let (log_path, log) = run_log();
    let n = log.records.len();
    let png = output("run.png");
    let stdout = dribble_rt(&[
        "plot",
        log_path.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains(&format!(
            "{n} records, {:.1} s ({n} with ground truth)",
            n as f64 * 0.002
        )),
        "{stdout}"
    );
    assert!(
        stdout.contains("placeholder skills"),
        "the bundled skills are placeholders: {stdout}"
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut data = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut data).unwrap();
    assert_eq!((info.width, info.height), PLOT_SIZE);
    let image = (data, info.width, info.color_type.samples());
    let panel_h = (PLOT_SIZE.1 - TITLE_HEIGHT) / PANELS.len() as u32;
    let panel = |k: u32| TITLE_HEIGHT + k * panel_h..TITLE_HEIGHT + (k + 1) * panel_h;
    let (red, blue) = ([214, 39, 40], [31, 119, 180]);
    // Commanded (red) and measured (blue) velocity; the true ball distance and speed (blue);
    // the skill and mode dots (blue); the misses line (red).
    for (k, colour, what) in [
        (0, red, "commanded velocity"),
        (0, blue, "measured velocity"),
        (1, blue, "ball distance"),
        (2, blue, "ball speed"),
        (3, blue, "skill"),
        (4, blue, "mode"),
        (5, red, "deadline misses"),
    ] {
        let n = count_colour(&image, panel(k), colour);
        assert!(n > 200, "{what}: {n} pixels in panel {k}");
    }
}

const MJCF_SCRIPT: &str = r#"
import json, sys, mujoco
m = mujoco.MjModel.from_xml_path(sys.argv[1])
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
names = lambda kind, n: [mujoco.mj_id2name(m, kind, i) for i in range(n)]
json.dump({"timestep": m.opt.timestep, "joints": names(mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
           "bodies": names(mujoco.mjtObj.mjOBJ_BODY, m.nbody), "nq": m.nq}, sys.stdout)
"#;

#[test]
fn sim_export_mjcf_writes_a_scene_the_mujoco_python_package_loads() {
    let dir = scratch("mjcf");
    let xml = dir.join("course.xml");
    let stdout = dribble_rt(&[
        "sim",
        "--terrain",
        "course",
        "--export-mjcf",
        xml.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains("python -m mujoco.viewer --mjcf"),
        "{stdout}"
    );
    let got = run_python(MJCF_SCRIPT, &[xml.as_os_str()]);
    assert_eq!(got["timestep"].as_f64(), Some(0.002));
    let joints: Vec<&str> = got["joints"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|j| j.as_str())
        .collect();
    for name in dribble_hal::robot::SDK_JOINT_NAMES {
        assert!(joints.contains(&name), "{name} in {joints:?}");
    }
    // Two free joints (base and ball) of 7 coordinates, 12 hinges.
    assert_eq!(got["nq"].as_u64(), Some(7 + 7 + 12));
    // The same file drives the Rust simulator.
    let stdout = dribble_rt(&["sim", "--mjcf", xml.to_str().unwrap(), "--duration", "0.2"]);
    assert!(stdout.contains("0.2 s simulated"), "{stdout}");
}
