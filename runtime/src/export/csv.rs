//! CSV: a header naming every column, then one row per IO period. Columns follow the record
//! layout ([`FIELDS`]) element by element, with joint, axis and quaternion names; `time_s`,
//! `mode_name` and `skill_name` are added for reading by eye.

use super::{RunInfo, mode_name};
use crate::telemetry::{FIELDS, Field, RECORD_SIZE, TelemetryLog, encode_record};
use dribble_hal::JOINT_COUNT;
use dribble_hal::robot::SDK_JOINT_NAMES;
use std::io::{self, Write};

/// Fields stored as 8-byte unsigned integers (every other 8-byte field is an f64).
const U64_FIELDS: [&str; 10] = [
    "tick",
    "stamp_ns",
    "drops_before",
    "state.stamp_ns",
    "timing.wake_lateness_ns",
    "timing.io_execution_ns",
    "link.received",
    "link.dropped",
    "link.malformed",
    "link.foreign",
];

/// Fields stored as 4-byte floats (every other 4-byte field is a u32).
const F32_FIELDS: [&str; 4] = [
    "observation",
    "estimate.ball_position_base_m",
    "estimate.ball_velocity_base_m_s",
    "estimate.high_level_command",
];

/// Element names of a field: joints by their SDK names, vectors by axis.
fn element_names(field: &Field) -> Vec<String> {
    let suffixes: Vec<String> = match (field.name, field.count) {
        (_, 1) => return vec![field.name.to_string()],
        (name, 4) if name.contains("quaternion") => ["w", "x", "y", "z"].map(String::from).into(),
        (_, 3) => ["x", "y", "z"].map(String::from).into(),
        (_, JOINT_COUNT) => SDK_JOINT_NAMES.map(String::from).into(),
        (_, n) => (0..n).map(|i| i.to_string()).collect(),
    };
    suffixes
        .iter()
        .map(|s| format!("{}.{s}", field.name))
        .collect()
}

/// Every column name, in order.
pub fn header() -> Vec<String> {
    let mut names = vec![
        "time_s".to_string(),
        "mode_name".into(),
        "skill_name".into(),
    ];
    for field in FIELDS.iter().filter(|f| f.count > 0) {
        names.extend(element_names(field));
    }
    names
}

/// One element of `field` in an encoded record, as CSV text.
fn element_text(field: &Field, buf: &[u8; RECORD_SIZE], element: usize) -> String {
    let at = field.offset + element * field.element_size;
    let b = &buf[at..at + field.element_size];
    let array = |n: usize| -> [u8; 8] {
        let mut out = [0u8; 8];
        out[..n].copy_from_slice(&b[..n]);
        out
    };
    match field.element_size {
        8 if U64_FIELDS.contains(&field.name) => u64::from_le_bytes(array(8)).to_string(),
        8 => f64::from_le_bytes(array(8)).to_string(),
        4 if F32_FIELDS.contains(&field.name) => {
            f32::from_le_bytes(b.try_into().unwrap_or_default()).to_string()
        }
        _ => u64::from_le_bytes(array(field.element_size)).to_string(),
    }
}

/// Write `log` as CSV to `out`; returns the number of data rows.
pub fn write_csv<W: Write>(log: &TelemetryLog, info: &RunInfo, out: W) -> io::Result<u64> {
    let mut out = io::BufWriter::new(out);
    writeln!(out, "{}", header().join(","))?;
    let mut buf = [0u8; RECORD_SIZE];
    let mut row = Vec::new();
    for record in &log.records {
        encode_record(record, &mut buf);
        row.clear();
        row.push(super::time_s(record.stamp_ns).to_string());
        row.push(mode_name(record.mode).to_string());
        row.push(info.skill_name(record.skill));
        for field in FIELDS.iter().filter(|f| f.count > 0) {
            row.extend((0..field.count).map(|i| element_text(field, &buf, i)));
        }
        writeln!(out, "{}", row.join(","))?;
    }
    out.flush()?;
    Ok(log.records.len() as u64)
}
