//! The LCM backend: drive a robot through walk-these-ways' `lcm_position` bridge
//! (LCM's UDP protocol, lcm-gen types, log files), byte-compatible with lcm-gen 1.5.3 and the
//! reference UDP provider.
//!
//! # Own implementation, not the `lcm` crate
//!
//! The `lcm` crate (0.2.0 on crates.io) was evaluated and not used:
//! * it is FFI bindings to the C library (`#[link(name = "lcm")]`), so an onboard build would
//!   need liblcm (and its GLib dependency) cross-compiled for the Jetson;
//! * its licence is LCM's own (`license-file = "../../COPYING"`, LGPL-2.1 for the C library),
//!   against this workspace's MIT/Apache-2.0;
//! * it allocates on every message (`encode_with_hash` builds a `Vec<u8>`, handlers are boxed
//!   closures, subscriptions are `Rc`), which the real-time path forbids, and its `Lcm` is not
//!   `Send`;
//! * the C library only offers multicast (`udpm`), `file` and `memq` providers: no unicast, while
//!   the tests must never send multicast;
//! * it is old (edition 2015, byteorder 0.5) and unmaintained.
//!
//! The protocol is small and fully specified, so it is implemented here: lcm-gen fingerprints as
//! constants ([`fingerprint`]), fixed-size big-endian messages encoded into caller buffers
//! ([`LcmMessage`], [`lcm_message!`](crate::lcm_message)), the `LC02`/`LC03` datagrams
//! ([`datagram`]), bounded-memory reassembly ([`Reassembler`]), log files ([`log`]) and the
//! backend's traffic recorded into one during a run ([`TrafficLog`]), a
//! multicast or unicast transport ([`LcmUrl`], [`LcmSocket`]), the backend ([`LcmHal`]) and a
//! bridge emulator for tests ([`BridgeEmulator`]). Byte compatibility is tested against the
//! reference vectors and, in `tests/lcm_interop.rs`, against the Python `lcm` package itself.
//!
//! # Fuzzing
//!
//! `make fuzz` (`cargo test -p dribble-hal-lcm --release --test lcm_fuzz -- --ignored
//! --nocapture`, and the same for `dribble-hal-can`'s `can_fuzz`) runs the deterministic
//! mutation fuzzers over datagram parsing, reassembly, message decoding, log reading and MIT
//! frame decoding (1,000,000 inputs each, about 8 s in all; `DRIBBLE_FUZZ_ITERATIONS=N` changes
//! the count). The normal test run does a
//! quick 20,000-input pass of each.

mod bridge;
mod codec;
mod convert;
pub mod datagram;
pub mod fingerprint;
mod hal;
pub mod log;
mod messages;
mod reassembly;
mod receiver;
mod traffic;
mod transport;

pub use bridge::{BRIDGE_RATE_HZ, BridgeEmulator, BridgeHandle, HOLD_KD_NM_S_RAD, HOLD_KP_NM_RAD};
pub use codec::{LcmMessage, Reader, WireField, WirePrimitive, Writer};
pub use convert::{
    command_from_lcm, command_to_lcm, detection_from_lcm, detection_to_lcm, remote_from_lcm,
    remote_to_lcm, state_from_lcm, state_to_lcm,
};
pub use fingerprint::{Dim, Member, MemberType, StructDef, base_hash, fingerprint};
pub use hal::{LcmChannels, LcmHal, LcmHalConfig, LcmStats};
pub use log::{LogEvent, LogReader, LogWriter};
pub use messages::{BallDetectionMessage, LegControlData, PdTauTargets, RcCommand, StateEstimator};
pub use reassembly::{Message, RECENTLY_COMPLETED, Reassembler, ReassemblyConfig, ReassemblyStats};
pub use receiver::{LinkCounters, PeerFilter, RECEIVER_STACK_BYTES, ReceiverThread};
pub use traffic::{
    TRAFFIC_MAX_CHANNEL, TRAFFIC_MAX_PAYLOAD, TrafficCounts, TrafficLog, TrafficTap,
};
pub use transport::{DEFAULT_URL, LcmSocket, LcmUrl};

/// Everything that can go wrong encoding, decoding or moving LCM messages. Offsets are bytes
/// from the start of the message, datagram or log file.
#[derive(Debug, thiserror::Error)]
pub enum LcmError {
    /// A message ended before its fixed length.
    #[error("{type_name}: message ends at byte {offset}, expected {expected_len} bytes")]
    Truncated {
        /// The lcm type.
        type_name: &'static str,
        /// Where the data ended.
        offset: usize,
        /// The type's encoded length.
        expected_len: usize,
    },
    /// A message is longer than its fixed length.
    #[error("{type_name}: unexpected bytes from byte {offset} (message is {actual_len} bytes)")]
    TrailingBytes {
        /// The lcm type.
        type_name: &'static str,
        /// The type's encoded length, where the extra bytes start.
        offset: usize,
        /// The message's length.
        actual_len: usize,
    },
    /// A message of another type (or another version of this one).
    #[error(
        "{type_name}: fingerprint at byte {offset} is {found:#018x}, expected {expected:#018x}"
    )]
    Fingerprint {
        /// The lcm type.
        type_name: &'static str,
        /// Always 0.
        offset: usize,
        /// This type's fingerprint.
        expected: u64,
        /// What the message carried.
        found: u64,
    },
    /// A field holds an impossible value (a boolean other than 0 or 1).
    #[error("{type_name}: invalid {lcm_type} at byte {offset}")]
    InvalidValue {
        /// The lcm type.
        type_name: &'static str,
        /// Where the field starts.
        offset: usize,
        /// The field's primitive type.
        lcm_type: &'static str,
    },
    /// The output buffer cannot hold the encoding.
    #[error("{type_name}: needs a {needed}-byte buffer, got {available}")]
    BufferTooSmall {
        /// What was being encoded.
        type_name: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// A datagram is not a well-formed LCM datagram.
    #[error("LCM datagram, byte {offset}: {reason}")]
    Datagram {
        /// Where the problem is.
        offset: usize,
        /// What it is.
        reason: &'static str,
    },
    /// A channel name is empty, too long or contains NUL.
    #[error("invalid LCM channel name ({len} bytes; 1 to 63 allowed, no NUL)")]
    Channel {
        /// The name's length.
        len: usize,
    },
    /// A message too large to send.
    #[error("message of {len} bytes exceeds the maximum of {max}")]
    MessageTooLarge {
        /// Its length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A fragment policy whose datagrams cannot hold a header and the channel name.
    #[error("max_datagram_len {max_datagram_len} is too small for this channel")]
    Policy {
        /// The rejected value.
        max_datagram_len: usize,
    },
    /// A log file is damaged where it cannot be skipped.
    #[error("LCM log, byte {offset}: {reason}")]
    Log {
        /// File offset of the event concerned.
        offset: u64,
        /// What is wrong.
        reason: &'static str,
    },
    /// An unusable provider URL.
    #[error("LCM URL `{url}`: {reason}")]
    Url {
        /// The URL as given.
        url: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The traffic log file could not be created.
    #[error("LCM traffic log {path}: {message}")]
    TrafficLog {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// A socket or file error.
    #[error("LCM I/O: {0}")]
    Io(#[from] std::io::Error),
}

impl From<core::convert::Infallible> for LcmError {
    fn from(never: core::convert::Infallible) -> Self {
        match never {}
    }
}
