//! MCAP with JSON messages under Foxglove's well-known schemas, so Foxglove's 3D, plot and log
//! panels show a run without configuration:
//!
//! | topic | schema | messages |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransform` (`world` → `base`) | one per record with ground truth |
//! | `/base_pose` | `foxglove.PoseInFrame` (frame `world`) | one per record with ground truth |
//! | `/joint_states` | `sensor_msgs/msg/JointState` (its fields, as JSON) | one per record |
//! | `/ball` | `foxglove.SceneUpdate`: the true ball (`world`), the estimate (`base`) | one per record |
//! | `/period` | `dribble.Period`: mode, skill, user command, base velocity, ball distance and speed, deadline misses | one per record |
//! | `/events` | `foxglove.Log`: mode and skill changes | one per change (the first record's mode and skill count as changes) |
//!
//! Log and publish times are the records' time since the run started.

use super::mcap_writer::McapWriter;
use super::{RunInfo, mode_name, time_s};
use super::{ball_estimate, true_ball, truth_of};
use crate::telemetry::{TelemetryLog, TelemetryRecord, TruthRecord};
use dribble_hal::robot::SDK_JOINT_NAMES;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// Why an MCAP export failed.
#[derive(Debug, thiserror::Error)]
pub enum McapExportError {
    /// Writing failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// A message did not serialise.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
}

/// Messages written per topic.
pub type TopicCounts = BTreeMap<&'static str, u64>;

/// Topic and schema name of every channel.
pub const TOPICS: [(&str, &str); 6] = [
    ("/tf", "foxglove.FrameTransform"),
    ("/base_pose", "foxglove.PoseInFrame"),
    ("/joint_states", "sensor_msgs/msg/JointState"),
    ("/ball", "foxglove.SceneUpdate"),
    ("/period", "dribble.Period"),
    ("/events", "foxglove.Log"),
];

fn object(properties: Value) -> Value {
    json!({"type": "object", "properties": properties})
}

fn number() -> Value {
    json!({"type": "number"})
}

fn vector3() -> Value {
    object(json!({"x": number(), "y": number(), "z": number()}))
}

fn quaternion() -> Value {
    object(json!({"x": number(), "y": number(), "z": number(), "w": number()}))
}

fn time() -> Value {
    object(json!({"sec": {"type": "integer"}, "nsec": {"type": "integer"}}))
}

fn pose() -> Value {
    object(json!({"position": vector3(), "orientation": quaternion()}))
}

fn string() -> Value {
    json!({"type": "string"})
}

fn numbers() -> Value {
    json!({"type": "array", "items": number()})
}

/// The JSON Schema of each channel (the fields Foxglove's schemas define).
fn schema(name: &str) -> Value {
    let mut s = match name {
        "foxglove.FrameTransform" => object(json!({
            "timestamp": time(), "parent_frame_id": string(), "child_frame_id": string(),
            "translation": vector3(), "rotation": quaternion()})),
        "foxglove.PoseInFrame" => {
            object(json!({"timestamp": time(), "frame_id": string(), "pose": pose()}))
        }
        "sensor_msgs/msg/JointState" => object(json!({
            "header": object(json!({"stamp": time(), "frame_id": string()})),
            "name": {"type": "array", "items": string()},
            "position": numbers(), "velocity": numbers(), "effort": numbers()})),
        "foxglove.SceneUpdate" => object(json!({
            "deletions": {"type": "array", "items": object(json!({}))},
            "entities": {"type": "array", "items": object(json!({
                "timestamp": time(), "frame_id": string(), "id": string(), "lifetime": time(),
                "frame_locked": {"type": "boolean"},
                "spheres": {"type": "array", "items": object(json!({
                    "pose": pose(), "size": vector3(),
                    "color": object(json!({"r": number(), "g": number(), "b": number(), "a": number()}))}))}}))}})),
        "foxglove.Log" => object(json!({
            "timestamp": time(), "level": {"type": "integer"}, "message": string(),
            "name": string(), "file": string(), "line": {"type": "integer"}})),
        _ => object(json!({
            "time_s": number(), "mode": string(), "skill": string(),
            "high_level_command": numbers(),
            "base_velocity_m_s": vector3(), "ball_distance_m": number(),
            "ball_speed_m_s": number(), "ball_seen": {"type": "boolean"},
            "deadline_misses": {"type": "integer"}, "fault": {"type": "integer"}})),
    };
    s["title"] = json!(name);
    s
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn xyz(v: [f64; 3]) -> Value {
    json!({"x": v[0], "y": v[1], "z": v[2]})
}

/// Foxglove quaternions are (x, y, z, w).
fn xyzw(q: [f64; 4]) -> Value {
    json!({"x": q[1], "y": q[2], "z": q[3], "w": q[0]})
}

fn sphere(center_m: [f64; 3], diameter_m: f64, rgba: [f64; 4]) -> Value {
    json!({
        "pose": {"position": xyz(center_m), "orientation": xyzw([1.0, 0.0, 0.0, 0.0])},
        "size": xyz([diameter_m; 3]),
        "color": {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]},
    })
}

fn entity(ns: u64, frame: &str, id: &str, sphere: Value) -> Value {
    json!({
        "timestamp": stamp(ns), "frame_id": frame, "id": id, "lifetime": stamp(0),
        "frame_locked": frame != "world", "metadata": [], "arrows": [], "cubes": [],
        "spheres": [sphere], "cylinders": [], "lines": [], "triangles": [], "texts": [],
        "models": [],
    })
}

/// Ball diameter drawn, m (the simulator's size-5 football).
const BALL_DIAMETER_M: f64 = 0.2;

fn ball_scene(r: &TelemetryRecord) -> Value {
    let (seen, position_m, _) = ball_estimate(r);
    let mut entities = vec![entity(
        r.stamp_ns,
        "base",
        "ball_estimate",
        sphere(
            position_m,
            BALL_DIAMETER_M,
            [0.1, 0.4, 1.0, if seen { 0.6 } else { 0.2 }],
        ),
    )];
    if let Some((ball_m, _)) = true_ball(r) {
        entities.push(entity(
            r.stamp_ns,
            "world",
            "ball",
            sphere(ball_m, BALL_DIAMETER_M, [1.0, 0.5, 0.0, 1.0]),
        ));
    }
    json!({"deletions": [], "entities": entities})
}

fn joint_states(r: &TelemetryRecord) -> Value {
    let s = &r.state;
    json!({
        "header": {"stamp": stamp(r.stamp_ns), "frame_id": "base"},
        "name": SDK_JOINT_NAMES,
        "position": s.joint_position_rad,
        "velocity": s.joint_velocity_rad_s,
        "effort": s.joint_torque_estimate_nm,
    })
}

fn period(r: &TelemetryRecord, info: &RunInfo) -> Value {
    let (seen, ball, v) = ball_estimate(r);
    json!({
        "time_s": time_s(r.stamp_ns),
        "mode": mode_name(r.mode),
        "skill": info.skill_name(r.skill),
        "high_level_command": r.estimate.high_level_command,
        "base_velocity_m_s": truth_of(r).map_or(Value::Null, |t| xyz(t.base_linear_velocity_m_s)),
        "ball_distance_m": ball[0].hypot(ball[1]),
        "ball_speed_m_s": v[0].hypot(v[1]),
        "ball_seen": seen,
        "deadline_misses": r.timing.deadline_misses,
        "fault": r.fault,
    })
}

fn frame_transform(ns: u64, t: &TruthRecord) -> Value {
    json!({
        "timestamp": stamp(ns), "parent_frame_id": "world", "child_frame_id": "base",
        "translation": xyz(t.base_position_m), "rotation": xyzw(t.base_quaternion_wxyz),
    })
}

fn base_pose(ns: u64, t: &TruthRecord) -> Value {
    json!({
        "timestamp": stamp(ns), "frame_id": "world",
        "pose": {"position": xyz(t.base_position_m), "orientation": xyzw(t.base_quaternion_wxyz)},
    })
}

/// `foxglove.Log` level INFO.
const LOG_INFO: u8 = 2;

fn event(ns: u64, name: &str, message: String) -> Value {
    json!({"timestamp": stamp(ns), "level": LOG_INFO, "message": message, "name": name,
           "file": "", "line": 0})
}

/// The mode and skill changes at `r` against the record before it.
fn events(r: &TelemetryRecord, before: Option<&TelemetryRecord>, info: &RunInfo) -> Vec<Value> {
    let mut out = Vec::new();
    if before.is_none_or(|b| b.mode != r.mode) {
        let from = before.map_or("start", |b| mode_name(b.mode));
        let text = format!("mode {from} -> {}", mode_name(r.mode));
        out.push(event(r.stamp_ns, "mode", text));
    }
    if before.is_none_or(|b| b.skill != r.skill) {
        let from = before.map_or("start".into(), |b| info.skill_name(b.skill));
        let text = format!("skill {from} -> {}", info.skill_name(r.skill));
        out.push(event(r.stamp_ns, "skill", text));
    }
    out
}

/// The writer and its channel ids by topic.
struct Channels<W: Write + Seek> {
    writer: McapWriter<W>,
    ids: BTreeMap<&'static str, u16>,
}

impl<W: Write + Seek> Channels<W> {
    fn new(out: W) -> Result<Self, McapExportError> {
        let mut writer = McapWriter::new(out, "dribble-rt")?;
        let mut ids = BTreeMap::new();
        for (topic, schema_name) in TOPICS {
            let data = serde_json::to_vec(&schema(schema_name))?;
            let schema_id = writer.add_schema(schema_name, "jsonschema", &data)?;
            ids.insert(topic, writer.add_channel(schema_id, topic, "json")?);
        }
        Ok(Self { writer, ids })
    }

    fn write(&mut self, topic: &str, ns: u64, message: &Value) -> Result<(), McapExportError> {
        let id = self.ids[topic];
        self.writer.write(id, ns, &serde_json::to_vec(message)?)?;
        Ok(())
    }
}

/// Write `log` as MCAP to `out`; returns the messages written per topic.
pub fn write_mcap<W: Write + Seek>(
    log: &TelemetryLog,
    info: &RunInfo,
    out: W,
) -> Result<TopicCounts, McapExportError> {
    let mut c = Channels::new(out)?;
    let mut before = None;
    for r in &log.records {
        let ns = r.stamp_ns;
        if let Some(t) = truth_of(r) {
            c.write("/tf", ns, &frame_transform(ns, t))?;
            c.write("/base_pose", ns, &base_pose(ns, t))?;
        }
        c.write("/joint_states", ns, &joint_states(r))?;
        c.write("/ball", ns, &ball_scene(r))?;
        c.write("/period", ns, &period(r, info))?;
        for e in events(r, before, info) {
            c.write("/events", ns, &e)?;
        }
        before = Some(r);
    }
    let by_id = c.writer.counts();
    c.writer.finish()?;
    Ok(c.ids
        .iter()
        .map(|(&topic, id)| (topic, by_id[id]))
        .collect())
}
