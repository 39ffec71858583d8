//! The MIT Mini Cheetah motor protocol ("MIT mode", as its motor-controller firmware speaks it):
//! command and reply frames, special frames, fixed-point conversion.
//!
//! Conversions follow `math_ops.c` of the reference firmware exactly, in `f32`:
//! `to_uint(x) = (int)((x − lo) · (2^bits − 1) / (hi − lo))` after clamping `x` to `[lo, hi]`
//! (truncation, not rounding), `to_float(u) = u · (hi − lo) / (2^bits − 1) + lo`.
//!
//! # Never bit-identical to a special frame
//!
//! A command with position, velocity, kp and kd all at full scale and a torque code of
//! 0xFFC–0xFFE packs to exactly the enter / exit / set-zero frames (`FF FF FF FF FF FF FF FC..FE`).
//! [`pack_command`] packs per the reference and then, only if the result equals a special frame,
//! lowers the kp code by one LSB (0xFFF → 0xFFE, −0.12 N·m/rad on a 0..500 range): the frame is
//! then a command again, a hair softer — the safe direction — and every other command, including
//! the reference vectors' all-maximum `FF…FF`, is packed unchanged.

use super::CanError;
use serde::{Deserialize, Serialize};

/// A value's range on the wire: codes 0 and full scale map to `min` and `max`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MitRange {
    /// Value of code 0.
    pub min: f64,
    /// Value of the full-scale code.
    pub max: f64,
}

impl MitRange {
    /// The range `min..max`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// One code step for `bits`-bit codes.
    pub fn resolution(&self, bits: u32) -> f64 {
        (self.max - self.min) / f64::from((1u32 << bits) - 1)
    }
}

/// The ranges a motor's firmware is configured with (they must match the firmware).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MitRanges {
    /// Position, rad (16-bit codes).
    pub position_rad: MitRange,
    /// Velocity, rad/s (12-bit codes).
    pub velocity_rad_s: MitRange,
    /// Position gain, N·m/rad (12-bit codes).
    pub kp_nm_rad: MitRange,
    /// Velocity gain, N·m·s/rad (12-bit codes).
    pub kd_nm_s_rad: MitRange,
    /// Feed-forward and reply torque, N·m (12-bit codes).
    pub torque_nm: MitRange,
}

impl MitRanges {
    /// P ±12.5 rad, V ±65 rad/s, KP 0..500, KD 0..5, T ±18 N·m: the reference firmware's
    /// position/velocity/gain defaults with the Mini Cheetah ±18 N·m torque range (the ranges of
    /// the reference test vectors).
    pub const MINI_CHEETAH: Self = Self {
        position_rad: MitRange::new(-12.5, 12.5),
        velocity_rad_s: MitRange::new(-65.0, 65.0),
        kp_nm_rad: MitRange::new(0.0, 500.0),
        kd_nm_s_rad: MitRange::new(0.0, 5.0),
        torque_nm: MitRange::new(-18.0, 18.0),
    };

    /// CubeMars AK80-6 firmware V2.0 (DFKI driver table).
    pub const AK80_6_V2: Self = Self {
        position_rad: MitRange::new(-12.5, 12.5),
        velocity_rad_s: MitRange::new(-76.0, 76.0),
        kp_nm_rad: MitRange::new(0.0, 500.0),
        kd_nm_s_rad: MitRange::new(0.0, 5.0),
        torque_nm: MitRange::new(-12.0, 12.0),
    };

    /// Every range is finite with `min < max`.
    pub fn is_valid(&self) -> bool {
        [
            self.position_rad,
            self.velocity_rad_s,
            self.kp_nm_rad,
            self.kd_nm_s_rad,
            self.torque_nm,
        ]
        .iter()
        .all(|r| r.min.is_finite() && r.max.is_finite() && r.min < r.max)
    }
}

/// Clamp `x` to the range and convert to a `bits`-bit code, truncating (`math_ops.c`).
pub fn float_to_uint(x: f64, range: MitRange, bits: u32) -> u16 {
    let (lo, hi) = (range.min as f32, range.max as f32);
    let x = (x as f32).max(lo).min(hi);
    let span = hi - lo;
    let full = ((1u32 << bits) - 1) as f32;
    (((x - lo) * full / span) as u32).min((1 << bits) - 1) as u16
}

/// A `bits`-bit code back to a value (`math_ops.c`).
pub fn uint_to_float(code: u16, range: MitRange, bits: u32) -> f64 {
    let (lo, hi) = (range.min as f32, range.max as f32);
    let full = ((1u32 << bits) - 1) as f32;
    f64::from(f32::from(code) * (hi - lo) / full + lo)
}

/// A motor-side command (after direction, zero offset and gear ratio are applied).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MitCommand {
    /// Position target, rad.
    pub position_rad: f64,
    /// Velocity target, rad/s.
    pub velocity_rad_s: f64,
    /// Position gain, N·m/rad.
    pub kp_nm_rad: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd_nm_s_rad: f64,
    /// Feed-forward torque, N·m.
    pub torque_ff_nm: f64,
}

/// The three special frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpecialFrame {
    /// Enter closed-loop motor mode.
    EnterMotorMode,
    /// Exit motor mode (gate driver off, setpoints zeroed).
    ExitMotorMode,
    /// Make the current position the zero (firmware acts on it only outside motor mode).
    SetZero,
}

impl SpecialFrame {
    /// The frame's 8 data bytes.
    pub const fn bytes(self) -> [u8; 8] {
        let last = match self {
            SpecialFrame::EnterMotorMode => 0xFC,
            SpecialFrame::ExitMotorMode => 0xFD,
            SpecialFrame::SetZero => 0xFE,
        };
        [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, last]
    }

    /// Which special frame `data` is, if any.
    pub fn from_bytes(data: &[u8]) -> Option<Self> {
        [Self::EnterMotorMode, Self::ExitMotorMode, Self::SetZero]
            .into_iter()
            .find(|s| data == s.bytes())
    }
}

/// Pack a command into the 8 data bytes of the firmware's command frame. Values are clamped to
/// the ranges; a non-finite value is an error naming the field. Never returns a special frame
/// (see the module docs).
pub fn pack_command(command: &MitCommand, ranges: &MitRanges) -> Result<[u8; 8], CanError> {
    let fields = [
        ("position_rad", command.position_rad),
        ("velocity_rad_s", command.velocity_rad_s),
        ("kp_nm_rad", command.kp_nm_rad),
        ("kd_nm_s_rad", command.kd_nm_s_rad),
        ("torque_ff_nm", command.torque_ff_nm),
    ];
    if let Some((field, _)) = fields.iter().find(|(_, v)| !v.is_finite()) {
        return Err(CanError::NonFinite { field });
    }
    let p = float_to_uint(command.position_rad, ranges.position_rad, 16);
    let v = float_to_uint(command.velocity_rad_s, ranges.velocity_rad_s, 12);
    let mut kp = float_to_uint(command.kp_nm_rad, ranges.kp_nm_rad, 12);
    let kd = float_to_uint(command.kd_nm_s_rad, ranges.kd_nm_s_rad, 12);
    let t = float_to_uint(command.torque_ff_nm, ranges.torque_nm, 12);
    let pack = |kp: u16| {
        [
            (p >> 8) as u8,
            p as u8,
            (v >> 4) as u8,
            (((v & 0xF) << 4) | (kp >> 8)) as u8,
            kp as u8,
            (kd >> 4) as u8,
            (((kd & 0xF) << 4) | (t >> 8)) as u8,
            t as u8,
        ]
    };
    let mut data = pack(kp);
    if SpecialFrame::from_bytes(&data).is_some() {
        kp -= 1;
        data = pack(kp);
    }
    Ok(data)
}

/// Unpack a command as the firmware does (`unpack_cmd`): the simulated controllers' side.
pub fn unpack_command(data: &[u8; 8], ranges: &MitRanges) -> MitCommand {
    let d = data.map(u16::from);
    let p = (d[0] << 8) | d[1];
    let v = (d[2] << 4) | (d[3] >> 4);
    let kp = ((d[3] & 0xF) << 8) | d[4];
    let kd = (d[5] << 4) | (d[6] >> 4);
    let t = ((d[6] & 0xF) << 8) | d[7];
    MitCommand {
        position_rad: uint_to_float(p, ranges.position_rad, 16),
        velocity_rad_s: uint_to_float(v, ranges.velocity_rad_s, 12),
        kp_nm_rad: uint_to_float(kp, ranges.kp_nm_rad, 12),
        kd_nm_s_rad: uint_to_float(kd, ranges.kd_nm_s_rad, 12),
        torque_ff_nm: uint_to_float(t, ranges.torque_nm, 12),
    }
}

/// What the reply's bytes after the torque carry, by data length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReplyExtra {
    /// DLC 6: classic Mini Cheetah firmware and most AK motors.
    None,
    /// DLC 7: the STM32 reference firmware's bus voltage (8 bits over 0..40 V), V.
    BusVoltage(f64),
    /// DLC 8: CubeMars V1.0.8 firmware's temperature and error code, raw bytes.
    TemperatureAndError {
        /// Temperature byte as sent.
        temperature_raw: u8,
        /// Error code as sent (0 = no error).
        error_code: u8,
    },
}

/// A decoded status reply (motor side units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MitReply {
    /// The replying motor's CAN id (byte 0).
    pub motor_id: u8,
    /// Position, rad.
    pub position_rad: f64,
    /// Velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Torque estimate (q-axis current × KT × GR), N·m.
    pub torque_nm: f64,
    /// Firmware-specific trailing bytes.
    pub extra: ReplyExtra,
}

/// Bus voltage range of the DLC-7 reply byte, V.
pub const BUS_VOLTAGE_RANGE_V: MitRange = MitRange::new(0.0, 40.0);

/// Decode a reply of 6, 7 or 8 bytes (the firmware's status reply).
pub fn unpack_reply(data: &[u8], ranges: &MitRanges) -> Result<MitReply, CanError> {
    if !(6..=8).contains(&data.len()) {
        return Err(CanError::ReplyLength { len: data.len() });
    }
    let d: [u16; 6] = core::array::from_fn(|i| u16::from(data[i]));
    let p = (d[1] << 8) | d[2];
    let v = (d[3] << 4) | (d[4] >> 4);
    let t = ((d[4] & 0xF) << 8) | d[5];
    let extra = match data.len() {
        6 => ReplyExtra::None,
        7 => ReplyExtra::BusVoltage(uint_to_float(u16::from(data[6]), BUS_VOLTAGE_RANGE_V, 8)),
        _ => ReplyExtra::TemperatureAndError {
            temperature_raw: data[6],
            error_code: data[7],
        },
    };
    Ok(MitReply {
        motor_id: data[0],
        position_rad: uint_to_float(p, ranges.position_rad, 16),
        velocity_rad_s: uint_to_float(v, ranges.velocity_rad_s, 12),
        torque_nm: uint_to_float(t, ranges.torque_nm, 12),
        extra,
    })
}

/// Encode a reply as the firmware does (`pack_reply`); returns the bytes and their count
/// (6, 7 or 8 according to `extra`). The simulated controllers' side.
pub fn pack_reply(reply: &MitReply, ranges: &MitRanges) -> ([u8; 8], usize) {
    let p = float_to_uint(reply.position_rad, ranges.position_rad, 16);
    let v = float_to_uint(reply.velocity_rad_s, ranges.velocity_rad_s, 12);
    let t = float_to_uint(reply.torque_nm, ranges.torque_nm, 12);
    let mut data = [
        reply.motor_id,
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
        0,
        0,
    ];
    let len = match reply.extra {
        ReplyExtra::None => 6,
        ReplyExtra::BusVoltage(volts) => {
            data[6] = float_to_uint(volts, BUS_VOLTAGE_RANGE_V, 8) as u8;
            7
        }
        ReplyExtra::TemperatureAndError {
            temperature_raw,
            error_code,
        } => {
            data[6] = temperature_raw;
            data[7] = error_code;
            8
        }
    };
    (data, len)
}
