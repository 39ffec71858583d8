//! Robot-neutral, fixed-size state and command types.
//!
//! All arrays are in the robot's SDK joint order (FR, FL, RR, RL; hip, thigh, calf). Units are in
//! the field names. Nothing here allocates, so the types can cross real-time threads by copy.

use serde::{Deserialize, Serialize};

/// Number of actuated joints of the quadrupeds this runtime drives.
pub const JOINT_COUNT: usize = 12;

/// One value per joint, in SDK order.
pub type JointArray = [f64; JOINT_COUNT];

/// Inertial measurement, in the body frame (x forward, y left, z up).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Orientation of the body in the world frame, (w, x, y, z), unit norm.
    pub quaternion_wxyz: [f64; 4],
    /// Angular velocity, rad/s.
    pub gyro_rad_s: [f64; 3],
    /// Specific force (gravity included, +9.81 on z when level and at rest), m/s².
    pub accel_m_s2: [f64; 3],
}

impl ImuSample {
    /// A level, motionless IMU.
    pub const LEVEL: Self = Self {
        quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
        gyro_rad_s: [0.0; 3],
        accel_m_s2: [0.0, 0.0, 9.81],
    };

    /// Gravity direction expressed in the body frame (unit vector, (0, 0, −1) when level), the
    /// "projected gravity" every legged_gym policy observes.
    pub fn projected_gravity(&self) -> [f64; 3] {
        let [w, x, y, z] = self.quaternion_wxyz;
        // R^T * (0, 0, -1): the third row of R, negated.
        [
            -2.0 * (x * z - w * y),
            -2.0 * (y * z + w * x),
            -(1.0 - 2.0 * (x * x + y * y)),
        ]
    }

    /// Roll, pitch, yaw (rad), ZYX convention.
    pub fn roll_pitch_yaw(&self) -> [f64; 3] {
        roll_pitch_yaw_rad(self.quaternion_wxyz)
    }
}

/// Roll, pitch, yaw (rad, ZYX convention) of the unit quaternion `q` (w, x, y, z).
pub fn roll_pitch_yaw_rad(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// The robot's state at one instant.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LowState {
    /// When the state was measured, in the backend's clock (ns).
    pub stamp_ns: u64,
    /// Joint positions, rad.
    pub joint_position_rad: JointArray,
    /// Joint velocities, rad/s.
    pub joint_velocity_rad_s: JointArray,
    /// Joint torques as estimated by the motor drivers, N·m.
    pub joint_torque_estimate_nm: JointArray,
    /// The body IMU.
    pub imu: ImuSample,
    /// Foot contacts (FR, FL, RR, RL) where the robot reports them.
    pub foot_contact: Option<[bool; 4]>,
}

impl LowState {
    /// A state with every joint at zero and a level IMU, stamped `stamp_ns`.
    pub const fn zeroed(stamp_ns: u64) -> Self {
        Self {
            stamp_ns,
            joint_position_rad: [0.0; JOINT_COUNT],
            joint_velocity_rad_s: [0.0; JOINT_COUNT],
            joint_torque_estimate_nm: [0.0; JOINT_COUNT],
            imu: ImuSample::LEVEL,
            foot_contact: None,
        }
    }

    /// The first field holding a NaN or an infinity, in declaration order, or `None` when the
    /// whole state is finite. A backend can deliver such a value (a decoding fault, a sensor
    /// glitch); no controller may act on it, so the supervisor faults on it by name.
    pub fn first_non_finite(&self) -> Option<StateField> {
        let first = |values: &[f64], field: fn(u8) -> StateField| {
            values
                .iter()
                .position(|v| !v.is_finite())
                .map(|i| field(i as u8))
        };
        first(&self.joint_position_rad, StateField::JointPosition)
            .or_else(|| first(&self.joint_velocity_rad_s, StateField::JointVelocity))
            .or_else(|| first(&self.joint_torque_estimate_nm, StateField::JointTorque))
            .or_else(|| first(&self.imu.quaternion_wxyz, StateField::ImuQuaternion))
            .or_else(|| first(&self.imu.gyro_rad_s, StateField::ImuGyro))
            .or_else(|| first(&self.imu.accel_m_s2, StateField::ImuAccel))
    }
}

/// One numeric field of a [`LowState`], with its index, as faults and telemetry name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "field", content = "index")]
pub enum StateField {
    /// `joint_position_rad[i]`.
    JointPosition(u8),
    /// `joint_velocity_rad_s[i]`.
    JointVelocity(u8),
    /// `joint_torque_estimate_nm[i]`.
    JointTorque(u8),
    /// `imu.quaternion_wxyz[i]`.
    ImuQuaternion(u8),
    /// `imu.gyro_rad_s[i]`.
    ImuGyro(u8),
    /// `imu.accel_m_s2[i]`.
    ImuAccel(u8),
}

impl core::fmt::Display for StateField {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let (name, i) = match *self {
            StateField::JointPosition(i) => ("joint_position_rad", i),
            StateField::JointVelocity(i) => ("joint_velocity_rad_s", i),
            StateField::JointTorque(i) => ("joint_torque_estimate_nm", i),
            StateField::ImuQuaternion(i) => ("imu.quaternion_wxyz", i),
            StateField::ImuGyro(i) => ("imu.gyro_rad_s", i),
            StateField::ImuAccel(i) => ("imu.accel_m_s2", i),
        };
        write!(f, "{name}[{i}]")
    }
}

/// A command to every motor. The motor law, as on the robot's drivers:
/// `tau = torque_ff + kp (position − q) + kd (velocity − dq)`, clamped to the actuator's limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LowCommand {
    /// Position targets, rad.
    pub position_rad: JointArray,
    /// Velocity targets, rad/s.
    pub velocity_rad_s: JointArray,
    /// Position gains, N·m/rad.
    pub kp_nm_rad: JointArray,
    /// Velocity gains, N·m·s/rad.
    pub kd_nm_s_rad: JointArray,
    /// Feed-forward torques, N·m.
    pub torque_ff_nm: JointArray,
}

impl LowCommand {
    /// Whether every field of every joint is finite (what may go on the wire).
    pub fn is_finite(&self) -> bool {
        [
            &self.position_rad,
            &self.velocity_rad_s,
            &self.kp_nm_rad,
            &self.kd_nm_s_rad,
            &self.torque_ff_nm,
        ]
        .iter()
        .all(|field| field.iter().all(|v| v.is_finite()))
    }

    /// Zero torque on every joint (kp = kd = 0): the motors go limp.
    pub const PASSIVE: Self = Self {
        position_rad: [0.0; JOINT_COUNT],
        velocity_rad_s: [0.0; JOINT_COUNT],
        kp_nm_rad: [0.0; JOINT_COUNT],
        kd_nm_s_rad: [0.0; JOINT_COUNT],
        torque_ff_nm: [0.0; JOINT_COUNT],
    };

    /// PD to `position_rad` with the same gains on every joint, zero velocity and feed-forward.
    pub fn hold(position_rad: JointArray, kp_nm_rad: f64, kd_nm_s_rad: f64) -> Self {
        Self {
            position_rad,
            velocity_rad_s: [0.0; JOINT_COUNT],
            kp_nm_rad: [kp_nm_rad; JOINT_COUNT],
            kd_nm_s_rad: [kd_nm_s_rad; JOINT_COUNT],
            torque_ff_nm: [0.0; JOINT_COUNT],
        }
    }

    /// The torque each motor would apply at the measured `state`, before actuator limits.
    pub fn torque_at(&self, position_rad: &JointArray, velocity_rad_s: &JointArray) -> JointArray {
        core::array::from_fn(|i| {
            self.torque_ff_nm[i]
                + self.kp_nm_rad[i] * (self.position_rad[i] - position_rad[i])
                + self.kd_nm_s_rad[i] * (self.velocity_rad_s[i] - velocity_rad_s[i])
        })
    }
}

/// Which camera a detection came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraId {
    /// The forward-looking head camera.
    Front = 0,
    /// The downward 240° fisheye on the head.
    Bottom = 1,
}

impl CameraId {
    /// Every camera, in id order.
    pub const ALL: [CameraId; 2] = [CameraId::Front, CameraId::Bottom];

    /// The camera with wire id `id`, if any.
    pub fn from_index(id: u8) -> Option<Self> {
        match id {
            0 => Some(Self::Front),
            1 => Some(Self::Bottom),
            _ => None,
        }
    }
}

/// A ball detection from a camera image: what a detector (YOLO on the GPU, or the simulated
/// camera) reports for one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BallDetection {
    /// When the image was captured, in the backend's clock (ns). Detections arrive later than
    /// this (exposure, transfer, inference); the estimator applies them at this time.
    pub capture_stamp_ns: u64,
    /// The camera that saw the ball.
    pub camera: CameraId,
    /// Centre of the ball's image, pixels (u right, v down, origin at the top-left corner).
    pub center_px: [f64; 2],
    /// Apparent diameter of the ball's image, pixels.
    pub diameter_px: f64,
    /// Detector confidence in [0, 1].
    pub confidence: f64,
}

/// Bits of [`RemoteInput::buttons`], the Unitree wireless-remote layout (LSB first).
pub mod button {
    /// R1 shoulder button.
    pub const R1: u16 = 1 << 0;
    /// L1 shoulder button.
    pub const L1: u16 = 1 << 1;
    /// Start.
    pub const START: u16 = 1 << 2;
    /// Select.
    pub const SELECT: u16 = 1 << 3;
    /// R2 trigger (digital).
    pub const R2: u16 = 1 << 4;
    /// L2 trigger (digital).
    pub const L2: u16 = 1 << 5;
    /// A.
    pub const A: u16 = 1 << 8;
    /// B.
    pub const B: u16 = 1 << 9;
    /// X.
    pub const X: u16 = 1 << 10;
    /// Y.
    pub const Y: u16 = 1 << 11;
    /// D-pad up.
    pub const UP: u16 = 1 << 12;
    /// D-pad right.
    pub const RIGHT: u16 = 1 << 13;
    /// D-pad down.
    pub const DOWN: u16 = 1 << 14;
    /// D-pad left.
    pub const LEFT: u16 = 1 << 15;
}

/// Remote-controller input: two sticks in [−1, 1] and the button bitfield ([`button`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RemoteInput {
    /// When the input was received, in the backend's clock (ns).
    pub stamp_ns: u64,
    /// Left stick (x right, y up).
    pub left_stick: [f64; 2],
    /// Right stick (x right, y up).
    pub right_stick: [f64; 2],
    /// Pressed buttons, [`button`] bits.
    pub buttons: u16,
}

/// Why the link to the robot failed. Fixed-size, with no heap: the IO task reports it on the
/// real-time path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LinkFault {
    /// A CAN bus is off.
    #[error("CAN bus-off (bus mask {bus_mask:#x})")]
    CanBusOff {
        /// One bit per bus index.
        bus_mask: u32,
    },
    /// A command field cannot be sent to a joint's motor.
    #[error("{joint}: MIT command field {field} is not finite")]
    CommandNotFinite {
        /// The joint (its SDK name).
        joint: &'static str,
        /// The field.
        field: &'static str,
    },
    /// Some CAN command frames were not sent.
    #[error("{failed} of {JOINT_COUNT} CAN command frames not sent")]
    CanFramesNotSent {
        /// How many.
        failed: usize,
    },
    /// The command could not be published on LCM.
    #[error("publishing the command on LCM: {kind}")]
    LcmPublish {
        /// The socket's error (invalid data: the message did not encode).
        kind: std::io::ErrorKind,
    },
}

/// What can go wrong talking to a robot.
#[derive(Debug, thiserror::Error)]
pub enum HalError {
    /// No state has arrived yet.
    #[error("no robot state received yet")]
    NoState,
    /// The link to the robot failed (socket, bus).
    #[error("robot link failed: {0}")]
    Link(LinkFault),
    /// A model, configuration or description file is unusable.
    #[error("{path}: {message}")]
    File {
        /// The file concerned.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// The simulator reported an error.
    #[error("simulator: {0}")]
    Simulator(String),
}

#[cfg(test)]
mod tests {
    use super::roll_pitch_yaw_rad;

    #[test]
    fn each_axis_of_a_known_rotation_comes_out_alone() {
        let (c, s) = (0.15f64.cos(), 0.15f64.sin());
        for (axis, q) in [[c, s, 0.0, 0.0], [c, 0.0, s, 0.0], [c, 0.0, 0.0, s]]
            .into_iter()
            .enumerate()
        {
            let rpy = roll_pitch_yaw_rad(q);
            for (k, angle) in rpy.iter().enumerate() {
                let want = if k == axis { 0.3 } else { 0.0 };
                assert!((angle - want).abs() < 1e-12, "axis {axis}: {rpy:?}");
            }
        }
    }
}
