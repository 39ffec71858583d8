//! Telemetry: one fixed-size record per IO period, a bounded channel that drops (and counts)
//! instead of blocking, a writer thread producing a versioned binary log, a reader, and a
//! byte-level comparison for determinism tests (ARCHITECTURE.md §8).
//!
//! # File layout (version 4, all integers and floats little-endian)
//!
//! Header, [`HEADER_SIZE`] = 32 bytes:
//!
//! | offset | type    | field                                   |
//! |-------:|---------|-----------------------------------------|
//! | 0      | [u8; 8] | magic `DRBLTEL\0`                       |
//! | 8      | u32     | format version (4)                      |
//! | 12     | u32     | record size in bytes ([`RECORD_SIZE`])  |
//! | 16     | u32     | observation summary length (16)         |
//! | 20     | u32     | run description length `n`, bytes       |
//! | 24     | u64     | IO period, ns                           |
//!
//! Then the run description: `n` bytes of UTF-8 (the daemon writes its configuration as JSON,
//! which `dribble-rt replay` re-runs), at most [`MAX_DESCRIPTION_LEN`].
//!
//! Then records of [`RECORD_SIZE`] = 1206 bytes each, fields in the order of [`FIELDS`] (name,
//! offset, element size, element count); `foot_contact` is a bitmask FR=1, FL=2, RR=4, RL=8,
//! or 0xFF when the robot does not report contacts; `swap_slot` and `swaps` follow it. The
//! `link.*` counters (version 3) are the backend's datagram counters since start, 0 for
//! backends without a network link. After them (version 4) come what the runtime believed (the
//! ball estimate it fed the skills, the high-level command) and, in the simulator, the ground
//! truth beside it (base pose and velocity, ball position and velocity; `truth.flags` bit 0 set
//! when the backend knows the truth, bit 1 when the scene has a ball), so a bench can score the
//! estimates from the log alone.

use crate::control::LinkCounts;
use dribble_hal::{ImuSample, JOINT_COUNT, LowCommand, LowState};
use dribble_skills::COMMAND_DIMS;
use std::fmt;
use std::io::{self, Write};
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

/// Floats of the observation kept per record (the first ones of the active skill's input).
pub const OBSERVATION_SUMMARY_LEN: usize = 16;
/// The log format version this code writes and reads.
pub const FORMAT_VERSION: u32 = 4;
/// Longest run description a reader accepts, bytes.
pub const MAX_DESCRIPTION_LEN: usize = 1 << 20;
/// File magic.
pub const MAGIC: [u8; 8] = *b"DRBLTEL\0";
/// Header size, bytes.
pub const HEADER_SIZE: usize = 32;
/// Record size, bytes.
pub const RECORD_SIZE: usize = 1206;
/// `swap_slot` before any swap was activated.
pub const NO_SWAP: u8 = 255;
/// `foot_contact` byte when the robot does not report contacts.
const NO_CONTACT_INFO: u8 = 0xFF;

/// Timing of one period.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecordTiming {
    /// How late the loop woke for this tick, ns (0 on the virtual clock).
    pub wake_lateness_ns: u64,
    /// Execution time of the IO job, ns (0 on the virtual clock).
    pub io_execution_ns: u64,
    /// Deadline misses of all tasks so far.
    pub deadline_misses: u32,
    /// Ticks skipped on overrun so far.
    pub skipped_ticks: u32,
}

/// What the runtime believed in one period: the inputs of its skills beside the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EstimateRecord {
    /// The ball estimate had seen the ball.
    pub ball_seen: bool,
    /// Estimated ball position, robot frame, m.
    pub ball_position_base_m: [f32; 3],
    /// Estimated ball velocity, robot frame, m/s.
    pub ball_velocity_base_m_s: [f32; 3],
    /// The high-level command visible in this period (physical units).
    pub high_level_command: [f32; COMMAND_DIMS],
}

/// Simulator ground truth of one period (world frame; angular velocity in the body frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TruthRecord {
    /// The backend knows the truth (the simulator).
    pub known: bool,
    /// The scene has a ball.
    pub has_ball: bool,
    /// Base position, m.
    pub base_position_m: [f64; 3],
    /// Base orientation (w, x, y, z).
    pub base_quaternion_wxyz: [f64; 4],
    /// Base linear velocity, m/s.
    pub base_linear_velocity_m_s: [f64; 3],
    /// Base angular velocity (body frame), rad/s.
    pub base_angular_velocity_rad_s: [f64; 3],
    /// Ball position, m.
    pub ball_position_m: [f64; 3],
    /// Ball linear velocity, m/s.
    pub ball_velocity_m_s: [f64; 3],
}

/// One IO period, fixed-size and `Copy` so it crosses to the writer without allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryRecord {
    /// Tick index since start.
    pub tick: u64,
    /// Logical time of the tick, ns.
    pub stamp_ns: u64,
    /// Supervisor mode (`supervisor::Mode as u8`).
    pub mode: u8,
    /// Fault code of the last fault (`supervisor::Fault::code`), 0 for none.
    pub fault: u8,
    /// Active skill index, 255 for a native skill.
    pub skill: u8,
    /// How many of `observation` are meaningful.
    pub observation_len: u8,
    /// Slot of the most recently activated skill swap (the high-level actor's skill index, or
    /// the number of low-level skills for the actor itself), 255 before any.
    pub swap_slot: u8,
    /// Skill swaps activated so far (saturating).
    pub swaps: u16,
    /// Records dropped before this one (filled in by [`TelemetrySender::record`]).
    pub drops_before: u64,
    /// The state the IO task used.
    pub state: LowState,
    /// The first floats of the active skill's observation.
    pub observation: [f32; OBSERVATION_SUMMARY_LEN],
    /// The command written.
    pub command: LowCommand,
    /// Timing.
    pub timing: RecordTiming,
    /// The backend's datagram counters (all 0 without a network link).
    pub link: LinkCounts,
    /// What the runtime believed.
    pub estimate: EstimateRecord,
    /// The simulator's ground truth (all zero, `known` false, elsewhere).
    pub truth: TruthRecord,
}

impl TelemetryRecord {
    /// An all-zero record at tick `tick` (level IMU, passive command).
    pub const fn empty(tick: u64) -> Self {
        Self {
            tick,
            stamp_ns: 0,
            mode: 0,
            fault: 0,
            skill: 0,
            observation_len: 0,
            swap_slot: NO_SWAP,
            swaps: 0,
            drops_before: 0,
            state: LowState::zeroed(0),
            observation: [0.0; OBSERVATION_SUMMARY_LEN],
            command: LowCommand::PASSIVE,
            timing: RecordTiming {
                wake_lateness_ns: 0,
                io_execution_ns: 0,
                deadline_misses: 0,
                skipped_ticks: 0,
            },
            link: LinkCounts {
                received: 0,
                dropped: 0,
                malformed: 0,
                foreign: 0,
            },
            estimate: EstimateRecord {
                ball_seen: false,
                ball_position_base_m: [0.0; 3],
                ball_velocity_base_m_s: [0.0; 3],
                high_level_command: [0.0; COMMAND_DIMS],
            },
            truth: TruthRecord {
                known: false,
                has_ball: false,
                base_position_m: [0.0; 3],
                base_quaternion_wxyz: [0.0; 4],
                base_linear_velocity_m_s: [0.0; 3],
                base_angular_velocity_rad_s: [0.0; 3],
                ball_position_m: [0.0; 3],
                ball_velocity_m_s: [0.0; 3],
            },
        }
    }
}

/// One field of the record layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// Field name.
    pub name: &'static str,
    /// Offset in the record, bytes.
    pub offset: usize,
    /// Size of one element, bytes.
    pub element_size: usize,
    /// Number of elements.
    pub count: usize,
}

const fn field(name: &'static str, offset: usize, element_size: usize, count: usize) -> Field {
    Field {
        name,
        offset,
        element_size,
        count,
    }
}

/// The record layout, in file order; a test checks it tiles [`RECORD_SIZE`] exactly and that
/// the encoder writes each field where this table says.
pub const FIELDS: [Field; 43] = [
    field("tick", 0, 8, 1),
    field("stamp_ns", 8, 8, 1),
    field("mode", 16, 1, 1),
    field("fault", 17, 1, 1),
    field("skill", 18, 1, 1),
    field("observation_len", 19, 1, 1),
    field("foot_contact", 20, 1, 1),
    field("swap_slot", 21, 1, 1),
    field("swaps", 22, 2, 1),
    field("drops_before", 24, 8, 1),
    field("state.stamp_ns", 32, 8, 1),
    field("state.joint_position_rad", 40, 8, JOINT_COUNT),
    field("state.joint_velocity_rad_s", 136, 8, JOINT_COUNT),
    field("state.joint_torque_estimate_nm", 232, 8, JOINT_COUNT),
    field("state.imu.quaternion_wxyz", 328, 8, 4),
    field("state.imu.gyro_rad_s", 360, 8, 3),
    field("state.imu.accel_m_s2", 384, 8, 3),
    field("observation", 408, 4, OBSERVATION_SUMMARY_LEN),
    field("command.position_rad", 472, 8, JOINT_COUNT),
    field("command.velocity_rad_s", 568, 8, JOINT_COUNT),
    field("command.kp_nm_rad", 664, 8, JOINT_COUNT),
    field("command.kd_nm_s_rad", 760, 8, JOINT_COUNT),
    field("command.torque_ff_nm", 856, 8, JOINT_COUNT),
    field("timing.wake_lateness_ns", 952, 8, 1),
    field("timing.io_execution_ns", 960, 8, 1),
    field("timing.deadline_misses", 968, 4, 1),
    field("timing.skipped_ticks", 972, 4, 1),
    field("link.received", 976, 8, 1),
    field("link.dropped", 984, 8, 1),
    field("link.malformed", 992, 8, 1),
    field("link.foreign", 1000, 8, 1),
    field("truth.flags", 1008, 1, 1),
    field("estimate.ball_seen", 1009, 1, 1),
    field("estimate.ball_position_base_m", 1010, 4, 3),
    field("estimate.ball_velocity_base_m_s", 1022, 4, 3),
    field("estimate.high_level_command", 1034, 4, COMMAND_DIMS),
    field("truth.base_position_m", 1054, 8, 3),
    field("truth.base_quaternion_wxyz", 1078, 8, 4),
    field("truth.base_linear_velocity_m_s", 1110, 8, 3),
    field("truth.base_angular_velocity_rad_s", 1134, 8, 3),
    field("truth.ball_position_m", 1158, 8, 3),
    field("truth.ball_velocity_m_s", 1182, 8, 3),
    field("end", RECORD_SIZE, 0, 0),
];

/// Sequential little-endian writer into one record buffer.
struct Encoder<'a> {
    buf: &'a mut [u8; RECORD_SIZE],
    pos: usize,
}

impl Encoder<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.pos..self.pos + b.len()].copy_from_slice(b);
        self.pos += b.len();
    }
    fn f32s(&mut self, values: &[f32]) {
        for v in values {
            self.bytes(&v.to_le_bytes());
        }
    }
    fn f64s(&mut self, values: &[f64]) {
        for v in values {
            self.bytes(&v.to_le_bytes());
        }
    }
}

/// Sequential little-endian reader of one record buffer.
struct Decoder<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Decoder<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.buf[self.pos..self.pos + N]);
        self.pos += N;
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64s<const N: usize>(&mut self) -> [f64; N] {
        core::array::from_fn(|_| f64::from_le_bytes(self.take()))
    }
    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        core::array::from_fn(|_| f32::from_le_bytes(self.take()))
    }
}

/// Encode `record` into `buf` in the layout of [`FIELDS`]. Allocation-free.
pub fn encode_record(record: &TelemetryRecord, buf: &mut [u8; RECORD_SIZE]) {
    let contact = match record.state.foot_contact {
        None => NO_CONTACT_INFO,
        Some(c) => c
            .iter()
            .enumerate()
            .fold(0u8, |bits, (i, &on)| bits | (u8::from(on) << i)),
    };
    let mut e = Encoder { buf, pos: 0 };
    e.bytes(&record.tick.to_le_bytes());
    e.bytes(&record.stamp_ns.to_le_bytes());
    e.bytes(&[
        record.mode,
        record.fault,
        record.skill,
        record.observation_len,
        contact,
        record.swap_slot,
    ]);
    e.bytes(&record.swaps.to_le_bytes());
    e.bytes(&record.drops_before.to_le_bytes());
    let s = &record.state;
    e.bytes(&s.stamp_ns.to_le_bytes());
    e.f64s(&s.joint_position_rad);
    e.f64s(&s.joint_velocity_rad_s);
    e.f64s(&s.joint_torque_estimate_nm);
    e.f64s(&s.imu.quaternion_wxyz);
    e.f64s(&s.imu.gyro_rad_s);
    e.f64s(&s.imu.accel_m_s2);
    for v in &record.observation {
        e.bytes(&v.to_le_bytes());
    }
    let c = &record.command;
    e.f64s(&c.position_rad);
    e.f64s(&c.velocity_rad_s);
    e.f64s(&c.kp_nm_rad);
    e.f64s(&c.kd_nm_s_rad);
    e.f64s(&c.torque_ff_nm);
    let t = &record.timing;
    e.bytes(&t.wake_lateness_ns.to_le_bytes());
    e.bytes(&t.io_execution_ns.to_le_bytes());
    e.bytes(&t.deadline_misses.to_le_bytes());
    e.bytes(&t.skipped_ticks.to_le_bytes());
    let l = &record.link;
    for v in [l.received, l.dropped, l.malformed, l.foreign] {
        e.bytes(&v.to_le_bytes());
    }
    let (est, truth) = (&record.estimate, &record.truth);
    e.bytes(&[
        u8::from(truth.known) | u8::from(truth.has_ball) << 1,
        u8::from(est.ball_seen),
    ]);
    e.f32s(&est.ball_position_base_m);
    e.f32s(&est.ball_velocity_base_m_s);
    e.f32s(&est.high_level_command);
    e.f64s(&truth.base_position_m);
    e.f64s(&truth.base_quaternion_wxyz);
    e.f64s(&truth.base_linear_velocity_m_s);
    e.f64s(&truth.base_angular_velocity_rad_s);
    e.f64s(&truth.ball_position_m);
    e.f64s(&truth.ball_velocity_m_s);
    debug_assert_eq!(e.pos, RECORD_SIZE);
}

/// Decode one record of exactly [`RECORD_SIZE`] bytes.
fn decode_record(buf: &[u8]) -> TelemetryRecord {
    let mut d = Decoder { buf, pos: 0 };
    let tick = d.u64();
    let stamp_ns = d.u64();
    let [mode, fault, skill, observation_len, contact, swap_slot] = d.take::<6>();
    let swaps = u16::from_le_bytes(d.take());
    let drops_before = d.u64();
    let foot_contact =
        (contact != NO_CONTACT_INFO).then(|| core::array::from_fn(|i| contact & (1 << i) != 0));
    let state = LowState {
        stamp_ns: d.u64(),
        joint_position_rad: d.f64s(),
        joint_velocity_rad_s: d.f64s(),
        joint_torque_estimate_nm: d.f64s(),
        imu: ImuSample {
            quaternion_wxyz: d.f64s(),
            gyro_rad_s: d.f64s(),
            accel_m_s2: d.f64s(),
        },
        foot_contact,
    };
    let observation = core::array::from_fn(|_| f32::from_le_bytes(d.take()));
    let command = LowCommand {
        position_rad: d.f64s(),
        velocity_rad_s: d.f64s(),
        kp_nm_rad: d.f64s(),
        kd_nm_s_rad: d.f64s(),
        torque_ff_nm: d.f64s(),
    };
    let timing = RecordTiming {
        wake_lateness_ns: d.u64(),
        io_execution_ns: d.u64(),
        deadline_misses: d.u32(),
        skipped_ticks: d.u32(),
    };
    let link = LinkCounts {
        received: d.u64(),
        dropped: d.u64(),
        malformed: d.u64(),
        foreign: d.u64(),
    };
    let [flags, seen] = d.take::<2>();
    let estimate = EstimateRecord {
        ball_seen: seen != 0,
        ball_position_base_m: d.f32s(),
        ball_velocity_base_m_s: d.f32s(),
        high_level_command: d.f32s(),
    };
    let truth = TruthRecord {
        known: flags & 1 != 0,
        has_ball: flags & 2 != 0,
        base_position_m: d.f64s(),
        base_quaternion_wxyz: d.f64s(),
        base_linear_velocity_m_s: d.f64s(),
        base_angular_velocity_rad_s: d.f64s(),
        ball_position_m: d.f64s(),
        ball_velocity_m_s: d.f64s(),
    };
    TelemetryRecord {
        tick,
        stamp_ns,
        mode,
        fault,
        skill,
        observation_len,
        swap_slot,
        swaps,
        drops_before,
        state,
        observation,
        command,
        timing,
        link,
        estimate,
        truth,
    }
}

/// The header of a log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LogHeader {
    /// The IO period, ns.
    pub tick_ns: u64,
    /// What was run (the daemon's configuration as JSON); may be empty.
    pub run_description: String,
}

impl LogHeader {
    /// The run description as written: at most [`MAX_DESCRIPTION_LEN`] bytes, cut at a
    /// character boundary.
    fn description_bytes(&self) -> &[u8] {
        let mut end = self.run_description.len().min(MAX_DESCRIPTION_LEN);
        while !self.run_description.is_char_boundary(end) {
            end -= 1;
        }
        &self.run_description.as_bytes()[..end]
    }

    /// The fixed header followed by the run description.
    fn encode(&self) -> Vec<u8> {
        let description = self.description_bytes();
        let mut out = vec![0u8; HEADER_SIZE];
        out[0..8].copy_from_slice(&MAGIC);
        out[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        out[12..16].copy_from_slice(&(RECORD_SIZE as u32).to_le_bytes());
        out[16..20].copy_from_slice(&(OBSERVATION_SUMMARY_LEN as u32).to_le_bytes());
        out[20..24].copy_from_slice(&(description.len() as u32).to_le_bytes());
        out[24..32].copy_from_slice(&self.tick_ns.to_le_bytes());
        out.extend_from_slice(description);
        out
    }

    /// Bytes before the first record.
    pub fn encoded_len(&self) -> usize {
        HEADER_SIZE + self.description_bytes().len()
    }
}

/// What is wrong with a log file.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// Reading or writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: io::Error,
    },
    /// The file is shorter than a header, or ends inside a record.
    #[error("truncated log: {len} bytes, the header or record at byte {offset} is incomplete")]
    Truncated {
        /// Where the incomplete part starts, bytes.
        offset: usize,
        /// File length, bytes.
        len: usize,
    },
    /// Not a dribble-rt telemetry log.
    #[error("bad magic at byte 0: {found:?}")]
    BadMagic {
        /// The first 8 bytes.
        found: [u8; 8],
    },
    /// The run description is too long or not UTF-8.
    #[error("run description at byte {offset}: {message}")]
    Description {
        /// Its offset, bytes.
        offset: usize,
        /// What is wrong.
        message: String,
    },
    /// A header field this reader does not support.
    #[error("header field {field} at byte {offset}: found {found}, expected {expected}")]
    Header {
        /// Field name.
        field: &'static str,
        /// Its offset, bytes.
        offset: usize,
        /// The value found.
        found: u32,
        /// The value this reader needs.
        expected: u32,
    },
}

/// A decoded log.
#[derive(Clone, Debug, PartialEq)]
pub struct TelemetryLog {
    /// The header.
    pub header: LogHeader,
    /// Every record, in order.
    pub records: Vec<TelemetryRecord>,
}

/// Decode a whole log held in memory.
pub fn read_log(bytes: &[u8]) -> Result<TelemetryLog, TelemetryError> {
    if bytes.len() < HEADER_SIZE {
        return Err(TelemetryError::Truncated {
            offset: 0,
            len: bytes.len(),
        });
    }
    let found: [u8; 8] = bytes[0..8].try_into().unwrap_or_default();
    if found != MAGIC {
        return Err(TelemetryError::BadMagic { found });
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap_or_default());
    for (field, offset, expected) in [
        ("version", 8, FORMAT_VERSION),
        ("record_size", 12, RECORD_SIZE as u32),
        ("observation_len", 16, OBSERVATION_SUMMARY_LEN as u32),
    ] {
        let found = u32_at(offset);
        if found != expected {
            return Err(TelemetryError::Header {
                field,
                offset,
                found,
                expected,
            });
        }
    }
    let description_len = u32_at(20) as usize;
    if description_len > MAX_DESCRIPTION_LEN {
        return Err(TelemetryError::Description {
            offset: HEADER_SIZE,
            message: format!(
                "length {description_len} exceeds the {MAX_DESCRIPTION_LEN}-byte limit"
            ),
        });
    }
    let body_at = HEADER_SIZE + description_len;
    if bytes.len() < body_at {
        return Err(TelemetryError::Truncated {
            offset: HEADER_SIZE,
            len: bytes.len(),
        });
    }
    let run_description = std::str::from_utf8(&bytes[HEADER_SIZE..body_at])
        .map_err(|e| TelemetryError::Description {
            offset: HEADER_SIZE + e.valid_up_to(),
            message: "not UTF-8".into(),
        })?
        .to_string();
    let header = LogHeader {
        tick_ns: u64::from_le_bytes(bytes[24..32].try_into().unwrap_or_default()),
        run_description,
    };
    let body = &bytes[body_at..];
    if !body.len().is_multiple_of(RECORD_SIZE) {
        return Err(TelemetryError::Truncated {
            offset: body_at + body.len() / RECORD_SIZE * RECORD_SIZE,
            len: bytes.len(),
        });
    }
    let records = body.chunks_exact(RECORD_SIZE).map(decode_record).collect();
    Ok(TelemetryLog { header, records })
}

/// Decode the log file at `path`.
pub fn read_log_file(path: &Path) -> Result<TelemetryLog, TelemetryError> {
    let bytes = std::fs::read(path).map_err(|source| TelemetryError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read_log(&bytes)
}

/// How two logs compare.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogComparison {
    /// Byte-identical.
    Identical,
    /// The headers differ, first at this byte.
    HeaderDiffers {
        /// First differing byte.
        byte_offset: usize,
    },
    /// A record differs.
    RecordDiffers {
        /// Record index (0 = first record).
        record: usize,
        /// The first differing field ([`FIELDS`] name).
        field: &'static str,
        /// Element index within the field.
        element: usize,
        /// First differing byte in the file.
        byte_offset: usize,
    },
    /// One log is a strict prefix of the other.
    LengthDiffers {
        /// Length of the first, bytes.
        bytes_a: usize,
        /// Length of the second, bytes.
        bytes_b: usize,
    },
}

impl fmt::Display for LogComparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogComparison::Identical => f.write_str("logs are byte-identical"),
            LogComparison::HeaderDiffers { byte_offset } => {
                write!(f, "headers differ at byte {byte_offset}")
            }
            LogComparison::RecordDiffers {
                record,
                field,
                element,
                byte_offset,
            } => write!(
                f,
                "record {record} differs first in {field}[{element}] (byte {byte_offset})"
            ),
            LogComparison::LengthDiffers { bytes_a, bytes_b } => write!(
                f,
                "one log is a prefix of the other: {bytes_a} vs {bytes_b} bytes"
            ),
        }
    }
}

/// Compare two logs byte for byte and name the first difference.
pub fn compare(a: &[u8], b: &[u8]) -> LogComparison {
    let Some(first) = a.iter().zip(b).position(|(x, y)| x != y) else {
        return if a.len() == b.len() {
            LogComparison::Identical
        } else {
            LogComparison::LengthDiffers {
                bytes_a: a.len(),
                bytes_b: b.len(),
            }
        };
    };
    let description_len = |log: &[u8]| {
        log.get(20..24)
            .and_then(|b| b.try_into().ok())
            .map_or(0, |b| u32::from_le_bytes(b) as usize)
    };
    let body_at = HEADER_SIZE + description_len(a);
    if first < body_at || description_len(a) != description_len(b) {
        return LogComparison::HeaderDiffers { byte_offset: first };
    }
    let in_record = (first - body_at) % RECORD_SIZE;
    let field = FIELDS
        .iter()
        .rev()
        .find(|f| f.offset <= in_record)
        .copied()
        .unwrap_or(FIELDS[0]);
    LogComparison::RecordDiffers {
        record: (first - body_at) / RECORD_SIZE,
        field: field.name,
        element: (in_record - field.offset) / field.element_size.max(1),
        byte_offset: first,
    }
}

/// Compare two log files.
pub fn compare_files(a: &Path, b: &Path) -> Result<LogComparison, TelemetryError> {
    let read = |p: &Path| {
        std::fs::read(p).map_err(|source| TelemetryError::Io {
            path: p.display().to_string(),
            source,
        })
    };
    Ok(compare(&read(a)?, &read(b)?))
}

/// The real-time side of the telemetry channel: never blocks, counts what it had to drop.
pub struct TelemetrySender {
    tx: SyncSender<TelemetryRecord>,
    sent: u64,
    dropped: u64,
}

impl TelemetrySender {
    /// Queue `record` for the writer, stamped with the drops so far; when the queue is full
    /// (writer stalled) or the writer is gone, drop it and count. Never blocks, never
    /// allocates. Returns whether the record was queued.
    pub fn record(&mut self, mut record: TelemetryRecord) -> bool {
        record.drops_before = self.dropped;
        match self.tx.try_send(record) {
            Ok(()) => {
                self.sent += 1;
                true
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped += 1;
                false
            }
        }
    }

    /// Records queued so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The writer thread; [`TelemetryWriter::finish`] closes the channel and waits for it.
pub struct TelemetryWriter {
    handle: JoinHandle<io::Result<u64>>,
}

impl TelemetryWriter {
    /// Close `sender`, let the writer drain the queue and flush; returns records written.
    pub fn finish(self, sender: TelemetrySender) -> io::Result<u64> {
        drop(sender);
        self.handle
            .join()
            .map_err(|_| io::Error::other("telemetry writer thread panicked"))?
    }
}

fn write_all_records<W: Write>(
    mut out: W,
    header: LogHeader,
    rx: Receiver<TelemetryRecord>,
) -> io::Result<u64> {
    out.write_all(&header.encode())?;
    let mut buf = [0u8; RECORD_SIZE];
    let mut written = 0u64;
    for record in rx {
        encode_record(&record, &mut buf);
        out.write_all(&buf)?;
        written += 1;
    }
    out.flush()?;
    Ok(written)
}

/// Start a writer thread writing `header` then every record to `out`, behind a queue of
/// `capacity` records (allocated here, once).
pub fn spawn_writer<W: Write + Send + 'static>(
    out: W,
    header: LogHeader,
    capacity: usize,
) -> io::Result<(TelemetrySender, TelemetryWriter)> {
    let (tx, rx) = sync_channel(capacity.max(1));
    let handle = std::thread::Builder::new()
        .name("telemetry-writer".into())
        .spawn(move || write_all_records(out, header, rx))?;
    Ok((
        TelemetrySender {
            tx,
            sent: 0,
            dropped: 0,
        },
        TelemetryWriter { handle },
    ))
}

/// Create the log file at `path` and start its writer (buffered file output).
pub fn create_log(
    path: &Path,
    header: LogHeader,
    capacity: usize,
) -> Result<(TelemetrySender, TelemetryWriter), TelemetryError> {
    let io_err = |source| TelemetryError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io_err)?;
    spawn_writer(io::BufWriter::new(file), header, capacity).map_err(io_err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dribble_test_support::allocations_during;

    fn header(tick_ns: u64) -> LogHeader {
        LogHeader {
            tick_ns,
            run_description: String::new(),
        }
    }
    use std::sync::{Arc, Condvar, Mutex};
    use std::time::{Duration, Instant};

    fn sample(tick: u64) -> TelemetryRecord {
        let mut r = TelemetryRecord::empty(tick);
        r.stamp_ns = tick * 2_000_000;
        r.mode = 2;
        r.skill = 1;
        r.observation_len = 3;
        r.observation[..3].copy_from_slice(&[0.5, -1.25, tick as f32]);
        r.state.joint_position_rad[3] = 0.1 * tick as f64;
        r.state.foot_contact = Some([true, false, true, tick.is_multiple_of(2)]);
        r.command.kp_nm_rad = [20.0; JOINT_COUNT];
        r.timing.deadline_misses = 7;
        r
    }

    /// A sink that blocks every write until opened, recording what it got.
    #[derive(Clone)]
    struct GatedSink {
        gate: Arc<(Mutex<bool>, Condvar)>,
        data: Arc<Mutex<Vec<u8>>>,
    }

    impl Write for GatedSink {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            let (open, cv) = &*self.gate;
            let mut o = open.lock().unwrap();
            while !*o {
                o = cv.wait(o).unwrap();
            }
            self.data.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn layout_tiles_the_record() {
        let mut end = 0;
        for f in &FIELDS {
            assert_eq!(f.offset, end, "{}", f.name);
            end += f.element_size * f.count;
        }
        assert_eq!(end, RECORD_SIZE);
    }

    #[test]
    fn a_stalled_writer_drops_and_counts_without_blocking() {
        let sink = GatedSink {
            gate: Arc::new((Mutex::new(false), Condvar::new())),
            data: Arc::new(Mutex::new(Vec::new())),
        };
        let (mut tx, writer) = spawn_writer(sink.clone(), header(2_000_000), 4).unwrap();
        // The writer is stuck writing the header, so it never takes a record: exactly 4 fit.
        let start = Instant::now();
        let (allocations, queued) = allocations_during(|| {
            (0..100)
                .map(|k| tx.record(sample(k)))
                .filter(|&q| q)
                .count()
        });
        let elapsed = start.elapsed();
        assert_eq!(queued, 4);
        assert_eq!((tx.sent(), tx.dropped()), (4, 96));
        assert_eq!(allocations, 0);
        assert!(elapsed < Duration::from_millis(50), "{elapsed:?}");
        let (open, cv) = &*sink.gate;
        *open.lock().unwrap() = true;
        cv.notify_all();
        assert_eq!(writer.finish(tx).unwrap(), 4);
        let log = read_log(&sink.data.lock().unwrap()).unwrap();
        assert_eq!(
            log.records.iter().map(|r| r.tick).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert!(log.records.iter().all(|r| r.drops_before == 0));
    }

    #[test]
    fn file_round_trip_and_compare() {
        let dir = std::env::temp_dir().join(format!("dribble-telemetry-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let header = LogHeader {
            tick_ns: 2_000_000,
            run_description: "{\"seed\":1}".into(),
        };
        let write = |name: &str, tweak: &dyn Fn(&mut TelemetryRecord)| {
            let path = dir.join(name);
            let (mut tx, writer) = create_log(&path, header.clone(), 64).unwrap();
            for k in 0..50 {
                let mut r = sample(k);
                tweak(&mut r);
                assert!(tx.record(r));
            }
            assert_eq!(writer.finish(tx).unwrap(), 50);
            path
        };
        let a = write("a.tlm", &|_| {});
        let b = write("b.tlm", &|_| {});
        let c = write("c.tlm", &|r| {
            if r.tick >= 17 {
                r.command.position_rad[5] += 1e-9;
            }
        });
        let bytes = std::fs::read(&a).unwrap();
        assert_eq!(bytes.len(), header.encoded_len() + 50 * RECORD_SIZE);
        let log = read_log_file(&a).unwrap();
        assert_eq!(log.header, header);
        let expected: Vec<TelemetryRecord> = (0..50).map(sample).collect();
        assert_eq!(log.records, expected);
        assert_eq!(compare_files(&a, &b).unwrap(), LogComparison::Identical);
        let diff = compare_files(&a, &c).unwrap();
        let byte = header.encoded_len() + 17 * RECORD_SIZE + 472 + 5 * 8;
        match diff {
            LogComparison::RecordDiffers {
                record,
                field,
                element,
                byte_offset,
            } => {
                assert_eq!((record, field, element), (17, "command.position_rad", 5));
                // The low mantissa bytes come first (little-endian); the first differing byte
                // lies within element 5.
                assert!((byte..byte + 8).contains(&byte_offset), "{byte_offset}");
            }
            other => panic!("{other}"),
        }
        assert_eq!(
            compare(&bytes, &bytes[..bytes.len() - RECORD_SIZE]),
            LogComparison::LengthDiffers {
                bytes_a: bytes.len(),
                bytes_b: bytes.len() - RECORD_SIZE
            }
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn compare_names_every_field() {
        let mut a = [0u8; HEADER_SIZE + 2 * RECORD_SIZE];
        a[..HEADER_SIZE].copy_from_slice(&header(1).encode());
        for f in FIELDS.iter().filter(|f| f.count > 0) {
            let mut b = a;
            let at = HEADER_SIZE + RECORD_SIZE + f.offset + (f.count - 1) * f.element_size;
            b[at] = 1;
            assert_eq!(
                compare(&a, &b),
                LogComparison::RecordDiffers {
                    record: 1,
                    field: f.name,
                    element: f.count - 1,
                    byte_offset: at
                }
            );
        }
        let mut b = a;
        b[9] = 7;
        assert_eq!(
            compare(&a, &b),
            LogComparison::HeaderDiffers { byte_offset: 9 }
        );
        assert!(matches!(
            read_log(&b),
            Err(TelemetryError::Header {
                field: "version",
                offset: 8,
                ..
            })
        ));
        assert!(matches!(
            read_log(&a[..HEADER_SIZE + 10]),
            Err(TelemetryError::Truncated {
                offset: HEADER_SIZE,
                ..
            })
        ));
    }

    #[test]
    fn encoder_writes_fields_where_the_table_says() {
        let mut r = TelemetryRecord::empty(0);
        r.command.torque_ff_nm[11] = 1.0;
        let mut buf = [0u8; RECORD_SIZE];
        encode_record(&r, &mut buf);
        let f = FIELDS
            .iter()
            .find(|f| f.name == "command.torque_ff_nm")
            .unwrap();
        let at = f.offset + 11 * 8;
        assert_eq!(&buf[at..at + 8], &1.0f64.to_le_bytes());
        let at = FIELDS
            .iter()
            .find(|f| f.name == "foot_contact")
            .unwrap()
            .offset;
        assert_eq!(buf[at], NO_CONTACT_INFO);
        // The link counters (version 3) at the end, and back.
        r.link.foreign = 7;
        r.link.received = u64::MAX;
        encode_record(&r, &mut buf);
        assert_eq!(&buf[1000..1008], &7u64.to_le_bytes());
        assert_eq!(&buf[976..984], &u64::MAX.to_le_bytes());
        assert_eq!(decode_record(&buf), r);
        // The estimate and the ground truth (version 4) where the table says, and back.
        r.truth.known = true;
        r.truth.ball_velocity_m_s = [0.0, 0.0, -2.5];
        r.estimate.ball_seen = true;
        r.estimate.high_level_command[4] = 0.75;
        encode_record(&r, &mut buf);
        let at = |name: &str| FIELDS.iter().find(|f| f.name == name).unwrap().offset;
        assert_eq!(buf[at("truth.flags")], 1);
        assert_eq!(buf[at("estimate.ball_seen")], 1);
        let command = at("estimate.high_level_command") + 4 * 4;
        assert_eq!(&buf[command..command + 4], &0.75f32.to_le_bytes());
        assert_eq!(&buf[RECORD_SIZE - 8..], &(-2.5f64).to_le_bytes());
        assert_eq!(decode_record(&buf), r);
    }

    /// A toy plant: each joint accelerates with the commanded torque (unit inertia, no
    /// gravity), integrated in 0.5 ms steps by the virtual clock's callback.
    struct Plant {
        state: LowState,
        command: LowCommand,
    }

    impl Plant {
        fn step(&mut self, from_ns: u64, to_ns: u64) {
            let mut t = from_ns;
            while t < to_ns {
                let dt_s = 0.0005;
                let tau = self.command.torque_at(
                    &self.state.joint_position_rad,
                    &self.state.joint_velocity_rad_s,
                );
                let s = &mut self.state;
                for (j, torque) in tau.iter().enumerate() {
                    s.joint_velocity_rad_s[j] += torque * dt_s;
                    s.joint_position_rad[j] += s.joint_velocity_rad_s[j] * dt_s;
                }
                t += 500_000;
            }
            self.state.stamp_ns = to_ns;
        }
    }

    /// The whole IO/skill cycle on the virtual clock, the way the daemon wires it: returns
    /// the telemetry log bytes. `perturb_job` adds 0.01 rad to joint 0 of that skill job.
    fn virtual_run(perturb_job: Option<u64>) -> Vec<u8> {
        use crate::pd::Gains;
        use crate::schedule::{BASE_TICK_NS, JobOutcome, LetCell, Scheduler, dribble_tasks};
        use crate::supervisor::{
            CycleInput, Mode, OperatorSource, SkillOutput, Supervisor, SupervisorConfig,
        };
        use dribble_hal::clock::{Clock, VirtualClock};
        use dribble_hal::robot::GO2;
        use std::cell::RefCell;

        let plant = RefCell::new(Plant {
            state: LowState {
                joint_position_rad: GO2.crouch_position_rad,
                ..LowState::zeroed(0)
            },
            command: LowCommand::PASSIVE,
        });
        let mut clock = VirtualClock::new(0, |from, to| plant.borrow_mut().step(from, to));
        let mut sched = Scheduler::new(&dribble_tasks(0, 0, 0, 0, 0), BASE_TICK_NS).unwrap();
        let (io, skill) = (
            sched.task_index("io").unwrap(),
            sched.task_index("skill").unwrap(),
        );
        let mut sup = Supervisor::new(&GO2, SupervisorConfig::default());
        let mut state_cell = LetCell::new(plant.borrow().state);
        let mut skill_cell = LetCell::new(SkillOutput {
            position_rad: GO2.default_position_rad,
            gains: Gains {
                kp_nm_rad: 20.0,
                kd_nm_s_rad: 0.5,
            },
        });
        let sink = GatedSink {
            gate: Arc::new((Mutex::new(true), Condvar::new())),
            data: Arc::new(Mutex::new(Vec::new())),
        };
        let (mut tx, writer) = spawn_writer(sink.clone(), header(BASE_TICK_NS), 2048).unwrap();
        for _ in 0..1500 {
            let tick = sched.next_tick(&mut clock);
            match tick.index {
                1 => sup
                    .request(tick.tick_ns, Mode::StandUp, OperatorSource::Runtime)
                    .unwrap(),
                1100 => sup
                    .request(tick.tick_ns, Mode::Running, OperatorSource::Runtime)
                    .unwrap(),
                _ => {}
            }
            for r in &tick.releases {
                let started = clock.now_ns();
                if r.task == io {
                    let state = plant.borrow().state;
                    let target = skill_cell.read(r.release_ns);
                    let command = sup.step(&CycleInput {
                        now_ns: r.release_ns,
                        state: Some(&state),
                        skill: &target,
                        misses: crate::supervisor::MissStreak::of(
                            "skill",
                            sched.stats(skill).consecutive_misses,
                        ),
                    });
                    plant.borrow_mut().command = command;
                    if sched.complete(r, started, clock.now_ns()) == JobOutcome::Published {
                        state_cell.publish(r, state);
                    }
                    let mut record = TelemetryRecord::empty(tick.index);
                    record.stamp_ns = tick.tick_ns;
                    record.mode = sup.mode() as u8;
                    record.state = state;
                    record.command = command;
                    assert!(tx.record(record));
                } else if r.task == skill {
                    let state = state_cell.read(r.release_ns);
                    let mut position_rad = GO2.default_position_rad;
                    position_rad[0] += 0.05 * (r.job_index as f64 * 0.3).sin();
                    position_rad[1] += 0.01 * state.joint_velocity_rad_s[1].clamp(-1.0, 1.0);
                    if perturb_job == Some(r.job_index) {
                        position_rad[0] += 0.01;
                    }
                    if sched.complete(r, started, clock.now_ns()) == JobOutcome::Published {
                        skill_cell.publish(
                            r,
                            SkillOutput {
                                position_rad,
                                gains: Gains {
                                    kp_nm_rad: 20.0,
                                    kd_nm_s_rad: 0.5,
                                },
                            },
                        );
                    }
                }
            }
        }
        assert_eq!(sup.mode(), Mode::Running);
        assert_eq!(writer.finish(tx).unwrap(), 1500);
        sink.data.lock().unwrap().clone()
    }

    #[test]
    fn virtual_clock_runs_are_byte_identical_and_a_change_is_located() {
        let a = virtual_run(None);
        let b = virtual_run(None);
        assert_eq!(a.len(), HEADER_SIZE + 1500 * RECORD_SIZE);
        assert_eq!(compare(&a, &b), LogComparison::Identical);
        // Skill job 125 is released at tick 1250 and visible from tick 1260 (LET offset 20 ms):
        // the IO task of tick 1260 is the first to command the changed target.
        let c = virtual_run(Some(125));
        match compare(&a, &c) {
            LogComparison::RecordDiffers {
                record,
                field,
                element,
                ..
            } => {
                assert_eq!((record, field, element), (1260, "command.position_rad", 0));
            }
            other => panic!("{other}"),
        }
    }
}
