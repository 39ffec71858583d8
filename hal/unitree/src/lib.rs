//! The Unitree Go2's native low-level interface for dribble-rt: `LowCmd_` on `rt/lowcmd` and
//! `LowState_` on `rt/lowstate` (the `unitree_go` message types of unitree_sdk2) over DDS.
//!
//! * [`messages`]: the two messages and their sub-structs, field by field, with their C layout
//!   (812 / 1180 bytes, what the CRC covers) and their DDS payloads (XCDR1 / XCDR2, [`wire`]);
//! * [`crc`]: Unitree's CRC32 over the C layout;
//! * [`convert`]: to and from the HAL's types (motor slot `i` = SDK joint `i` for `i < 12`, the
//!   IMU, foot forces as contacts, the wireless remote as [`dribble_hal::RemoteInput`]);
//! * [`dds`]: the rustdds participant, topics, QoS and adapters, set up to meet Cyclone DDS (the
//!   robot's middleware);
//! * [`motion_switcher`]: the robot's motion-switcher service (`Request_` / `Response_` of
//!   unitree_api), its client (releasing sport mode) and its emulated side;
//! * [`UnitreeHal`]: the backend, with its receive and send threads, CRC and validity checks,
//!   the staleness stamp, releasing the motion service and refusing to run beside another;
//! * [`Emulator`]: the robot side over the same topics, for any
//!   [`dribble_hal::SimulatedRobot`] (the bench puts the MuJoCo robot behind it).
//!
//! # Why rustdds
//!
//! It is the maintained pure-Rust DDS/RTPS implementation (Atostek, Apache-2.0, regular
//! releases), so the onboard build needs no C DDS library cross-compiled for the Jetson; it
//! interoperates with Cyclone DDS at the RTPS level (tested here against the PyPI `cyclonedds`
//! package). Built without default features: no mio 0.6 and no security (OpenSSL). rustdds
//! allocates inside `write` and `take`, which is why only this crate's own threads call it.

pub mod convert;
pub mod crc;
pub mod dds;
mod emulator;
mod hal;
pub mod messages;
pub mod motion_switcher;
pub mod wire;

pub use dds::{DdsConfig, LOWCMD_TOPIC, LOWSTATE_TOPIC, MOTION_SERVICE_TOPICS};
pub use emulator::{CONTACT_FOOT_FORCE, EMULATOR_RATE_HZ, Emulator, EmulatorHandle, EmulatorStats};
pub use hal::{MotionSwitch, UnitreeError, UnitreeHal, UnitreeHalConfig, UnitreeStats};
pub use messages::{LowCmd, LowState, Message};
