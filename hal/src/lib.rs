//! The hardware abstraction layer of dribble-rt.
//!
//! Everything the runtime knows about a robot goes through this crate: the robot-neutral,
//! fixed-size state and command types ([`types`]), the [`Hal`] trait every backend implements,
//! robot specifications as data ([`robot`]), and the camera geometry shared by the simulated
//! cameras and the ball estimator ([`camera`]).
//!
//! Joint order at the HAL is always the robot's SDK order (FR, FL, RR, RL; hip, thigh, calf).
//! Policies trained in another order are mapped by joint name in the `skills` crate, never here.
//!
//! This crate knows nothing of skills, observations or ONNX.

pub mod camera;
pub mod can;
pub mod emulation;
pub mod lcm;
pub mod robot;
pub mod types;

#[cfg(feature = "sim")]
pub mod sim;

pub use robot::{RobotKind, RobotSpec};
pub use types::{
    BallDetection, CameraId, HalError, ImuSample, JOINT_COUNT, JointArray, LinkFault, LowCommand,
    LowState, RemoteInput, StateField,
};

/// A robot as the runtime sees it: read the latest state, write a command, collect ball
/// detections and remote-controller input.
///
/// Every call is non-blocking and allocation-free: the IO task calls it at 500 Hz on a
/// real-time thread. Backends that talk to hardware receive on their own threads and hand the
/// latest value over; `read_state` returns that value, whatever its age, and the supervisor
/// decides from [`LowState::stamp_ns`] whether it is too old.
pub trait Hal {
    /// The specification of the robot behind this backend.
    fn spec(&self) -> &RobotSpec;

    /// The backend's clock, in nanoseconds. For hardware backends this is the monotonic clock;
    /// for the simulator it is virtual time.
    fn now_ns(&self) -> u64;

    /// The latest robot state. `Err` only when no state has ever arrived or the link is broken.
    fn read_state(&mut self) -> Result<LowState, HalError>;

    /// Send one command. The backend applies it until the next one arrives.
    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError>;

    /// The next ball detection that has arrived, oldest first, or `None`.
    fn poll_detection(&mut self) -> Option<BallDetection>;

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
