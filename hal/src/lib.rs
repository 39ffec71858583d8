//! The hardware abstraction layer of dribble-rt.
//!
//! Everything the runtime knows about a robot goes through this crate: the robot-neutral,
//! fixed-size state and command types ([`types`]), one trait per capability a backend may have
//! ([`RobotIo`], which every backend implements, [`DetectionSource`], [`RemoteSource`]), the one
//! [`clock`], robot specifications as data ([`robot`]), and the camera geometry shared by the
//! simulated cameras and the ball estimator ([`camera`]).
//!
//! Joint order at the HAL is always the robot's SDK order (FR, FL, RR, RL; hip, thigh, calf).
//! Policies trained in another order are mapped by joint name in the `skills` crate, never here.
//!
//! The backends are crates of their own beside this one: `dribble-hal-sim` (MuJoCo),
//! `dribble-hal-lcm`, `dribble-hal-can` and `dribble-hal-unitree`. An onboard build links no
//! simulator because nothing here needs one.
//!
//! This crate knows nothing of skills, observations or ONNX.

pub mod camera;
pub mod clock;
pub mod emulation;
pub mod handoff;
pub mod robot;
pub mod types;

pub use robot::{RobotKind, RobotSpec};
pub use types::{
    BallDetection, CameraId, HalError, ImuSample, JOINT_COUNT, JointArray, LinkFault, LowCommand,
    LowState, RemoteInput, StateField, roll_pitch_yaw_rad,
};

/// Joint state in, joint commands out: the one capability every backend has.
///
/// Every call is non-blocking and allocation-free: the IO task calls it at 500 Hz on a
/// real-time thread. Backends that talk to hardware receive on their own threads and hand the
/// latest value over; `read_state` returns that value, whatever its age, and the supervisor
/// decides from [`LowState::stamp_ns`] whether it is too old. States are stamped on the
/// backend's [`clock`].
pub trait RobotIo {
    /// The specification of the robot behind this backend.
    fn spec(&self) -> &RobotSpec;

    /// The latest robot state. `Err` only when no state has ever arrived or the link is broken.
    fn read_state(&mut self) -> Result<LowState, HalError>;

    /// Send one command. The backend applies it until the next one arrives.
    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError>;
}

/// Ball detections from the robot's cameras: the simulated cameras, or a detector publishing
/// over LCM. Non-blocking and allocation-free, like [`RobotIo`].
pub trait DetectionSource {
    /// The next ball detection that has arrived, oldest first, or `None`.
    fn poll_detection(&mut self) -> Option<BallDetection>;
}

/// The handheld remote controller: LCM's `rc_command`, the Go2's `wireless_remote`.
/// Non-blocking and allocation-free, like [`RobotIo`].
pub trait RemoteSource {
    /// The latest remote-controller input, if a new one arrived since the last call.
    fn poll_remote(&mut self) -> Option<RemoteInput>;
}

/// A robot model a bridge or simulated motor controllers can drive: the seam between the
/// protocol emulators and a physics model (the MuJoCo sim, or a trivial model in tests).
pub trait SimulatedRobot {
    /// The current measured state.
    fn state(&self) -> LowState;
    /// Apply `command` from now on (the motor drivers' PD law runs inside the model).
    fn apply(&mut self, command: &LowCommand);
    /// Advance the model to time `t_ns` (monotonic, ns since the model started).
    fn step_to(&mut self, t_ns: u64);
}
