//! An LCM log file (the format of `lcm-logger`, `lcm-logplayer` and `lcm.EventLog`) of the
//! walk-these-ways channels: per IO period the bridge's two state messages and the command the
//! daemon sent, as they would have crossed the wire.
//!
//! Event time stamps are the records' time since the run started, µs. `state_estimator_lcmt`
//! carries the foot contacts as forces (300 N in contact, 0 otherwise: over walk-these-ways'
//! threshold of 200) and, in a sim log, the ground-truth position and world velocity in `p` and
//! `vWorld`, which the real bridge leaves unfilled.

use crate::telemetry::{TelemetryLog, TelemetryRecord};
use dribble_hal_lcm::log::LogWriter;
use dribble_hal_lcm::{LcmChannels, LcmError, LcmMessage, command_to_lcm, state_to_lcm};
use std::io::Write;

/// Foot force written for a foot in contact, N.
pub const CONTACT_FORCE_N: f32 = 300.0;

/// Events per record: leg_control_data, state_estimator_data, pd_plustau_targets.
pub const EVENTS_PER_RECORD: u64 = 3;

/// Encode `message` into `buf` and append it to `log` on `channel`.
fn write_message<M: LcmMessage, W: Write>(
    log: &mut LogWriter<W>,
    buf: &mut [u8],
    timestamp_us: u64,
    channel: &str,
    message: &M,
) -> Result<(), LcmError> {
    let n = message.encode(buf)?;
    log.write_event(timestamp_us, channel, &buf[..n])?;
    Ok(())
}

/// Append the three messages of one period.
fn write_record<W: Write>(
    log: &mut LogWriter<W>,
    channels: &LcmChannels,
    record: &TelemetryRecord,
    buf: &mut [u8],
) -> Result<(), LcmError> {
    let timestamp_us = record.stamp_ns / 1000;
    let stamp = timestamp_us as i64;
    let forces = record.state.foot_contact.map_or([0.0; 4], |c| {
        c.map(|on| if on { CONTACT_FORCE_N } else { 0.0 })
    });
    let (legs, mut imu) = state_to_lcm(&record.state, forces, stamp);
    if let Some(truth) = super::truth_of(record) {
        imu.p_m = truth.base_position_m.map(|v| v as f32);
        imu.v_world_m_s = truth.base_linear_velocity_m_s.map(|v| v as f32);
    }
    write_message(log, buf, timestamp_us, &channels.leg_control, &legs)?;
    write_message(log, buf, timestamp_us, &channels.state_estimator, &imu)?;
    let command = command_to_lcm(&record.command, stamp);
    write_message(log, buf, timestamp_us, &channels.command, &command)
}

/// Write `log` as an LCM log to `out`; returns the number of events.
pub fn write_lcm_log<W: Write>(
    log: &TelemetryLog,
    channels: &LcmChannels,
    out: W,
) -> Result<u64, LcmError> {
    let mut writer = LogWriter::new(std::io::BufWriter::new(out));
    let mut buf = vec![0u8; 1024];
    for record in &log.records {
        write_record(&mut writer, channels, record, &mut buf)?;
    }
    writer.into_inner()?;
    Ok(log.records.len() as u64 * EVENTS_PER_RECORD)
}
