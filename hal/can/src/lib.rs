//! The CAN backend: twelve third-party actuators speaking the MIT Mini Cheetah protocol
//! ("MIT mode") on SocketCAN buses.
//!
//! * [`mit`]: command / reply / special frames and the fixed-point conversion, exactly as the
//!   reference firmware; a command is never bit-identical to a special frame (see [`mit`]).
//! * [`config`]: per-motor bus, id, direction, zero offset, gear ratio and MIT ranges.
//! * [`transport`]: the [`CanTransport`] seam (send, try-receive, error and bus-off events) and an
//!   in-memory link; `SocketCanTransport` (feature `socketcan`) is the Linux implementation.
//! * [`sim`]: simulated motor controllers with the firmware's behaviour, backed by a
//!   [`SimulatedRobot`](dribble_hal::SimulatedRobot), so the same [`CanHal`] code runs in tests.
//! * [`CanHal`]: the [`RobotIo`](dribble_hal::RobotIo) over all of it.
//!
//! # IMU source
//!
//! MIT-mode actuators carry no IMU, so [`CanHal`] takes any [`ImuSource`]. The deployment
//! default is [`LcmImuSource`]: the IMU as `state_estimator_lcmt` on `state_estimator_data`,
//! published by an IMU driver process on the robot computer (the same message walk-these-ways'
//! bridge publishes, so existing tools and logs apply), stamped with its receive time. The
//! project already speaks LCM, and an IMU driver (serial, SPI, vendor SDK) stays out of the
//! real-time process. [`LatestImuSource`] is the in-process alternative, a wait-free hand-over
//! fed by a driver thread or the simulator (the tests use it). Either way the IMU stamp enters
//! the state's stamp, so a silent IMU trips the same staleness check as a silent motor.
//!
//! Note: a Unitree Go2's own joint motors do not speak MIT mode to user code (they sit behind
//! the robot's motion controller); this backend is for robots built from CAN actuators.

pub mod config;
mod hal;
mod imu;
pub mod mit;
pub mod sim;
#[cfg(feature = "socketcan")]
mod socketcan;
pub mod transport;

pub use config::{Direction, MotorConfig};
pub use hal::{CanHal, CanHalConfig, CanHealth};
pub use imu::{ImuSource, LatestImuSource, LcmImuSource, latest_imu};
pub use mit::{MitCommand, MitRange, MitRanges, MitReply, ReplyExtra, SpecialFrame};
#[cfg(feature = "socketcan")]
pub use socketcan::SocketCanTransport;
pub use transport::{CanEvent, CanFrame, CanTransport, MemoryCanPort, memory_link};

/// What can go wrong on the CAN side.
#[derive(Debug, thiserror::Error)]
pub enum CanError {
    /// A command value is NaN or infinite.
    #[error("MIT command field {field} is not finite")]
    NonFinite {
        /// The offending field.
        field: &'static str,
    },
    /// A reply frame of an impossible length.
    #[error("MIT reply has {len} data bytes, expected 6, 7 or 8")]
    ReplyLength {
        /// Its length.
        len: usize,
    },
    /// The motor table is unusable.
    #[error("CAN motor config, joint {joint}: {reason}")]
    Config {
        /// The joint (SDK order) concerned.
        joint: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// A frame id that is not a standard 11-bit id.
    #[error("CAN id {id:#x} is not a standard id")]
    FrameId {
        /// The id.
        id: u16,
    },
    /// The interface's transmit queue is full.
    #[error("CAN transmit queue full")]
    TxQueueFull,
    /// A bus index with no transport.
    #[error("no CAN bus {bus}")]
    NoSuchBus {
        /// The index.
        bus: usize,
    },
    /// A socket error.
    #[error("CAN I/O: {0}")]
    Io(#[from] std::io::Error),
}
