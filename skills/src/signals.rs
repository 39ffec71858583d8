//! The fixed table of named signals a skill's observation can read.
//!
//! Each signal has a fixed size and lives in a pre-allocated field of [`Signals`], which the
//! runtime fills before a skill steps (joint arrays in the robot's SDK order; the observation
//! plan maps them to the policy's order by joint name). A few signals are not filled by the
//! runtime but computed per skill when its observation is built: the joint positions relative
//! to the skill's default pose, the skill's slice of the high-level command (as given, or turned
//! into the heading frame), its gait clock, and
//! constants written in the manifest. [`SIGNALS`] lists them all, with their source.

use dribble_hal::{JOINT_COUNT, LowState};

/// Dimensions of the high-level actor's command (ball vx, vy for the dribbling skills; body
/// vx, vy, yaw rate for the locomotion skills).
pub const COMMAND_DIMS: usize = 5;

/// Feet of a gait clock (one phase per leg).
pub const FOOT_COUNT: usize = 4;

/// Every signal an observation term can name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SignalId {
    /// Gravity direction in the body frame (unit vector, (0, 0, −1) level).
    ProjectedGravity,
    /// Body angular velocity (gyro), rad/s.
    BaseAngularVelocity,
    /// Estimated body linear velocity, m/s.
    BaseLinearVelocity,
    /// The same velocity at the IMU site (trunk velocity plus ω × the IMU's offset), body frame,
    /// m/s: for policies trained on the IMU's velocity rather than the trunk origin's.
    ImuLinearVelocity,
    /// Joint positions minus the skill's default pose, rad (policy order).
    JointPosition,
    /// Joint velocities, rad/s (policy order).
    JointVelocity,
    /// The most recent action sent (raw policy units, after clipping), policy order.
    LastAction,
    /// The action before it.
    PreviousAction,
    /// Global yaw, rad.
    Yaw,
    /// Ball position in the robot frame, m.
    BallPosition,
    /// Ball velocity in the robot frame, m/s.
    BallVelocity,
    /// The operator's command: target vx, vy (m/s), yaw rate (rad/s).
    UserCommand,
    /// The high-level actor's full command in physical units.
    HighLevelCommand,
    /// This skill's slice of the high-level command (`[command] dims`).
    CommandSlice,
    /// A two-dim slice that is a planar world-frame vector (the dribbling skills' ball
    /// velocity), turned into the heading frame by −yaw: the command as the body sees it, so a
    /// policy need not learn the rotation from a raw, wrapping yaw.
    CommandSliceHeading,
    /// sin(2π · foot phase) per foot, from the skill's gait clock.
    ClockPhases,
    /// The gait clock's phase in [0, 1) (walk-these-ways `gait_indices`).
    GaitTimingIndex,
    /// Values written in the manifest (`value = [...]`).
    Constant,
}

/// Who provides a signal's values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignalSource {
    /// The runtime fills it in [`Signals`] every period.
    Runtime,
    /// Computed by the skill's observation plan from runtime signals and the manifest.
    Skill,
    /// Written in the manifest.
    Manifest,
}

/// One row of the signal table.
#[derive(Clone, Copy, Debug)]
pub struct SignalInfo {
    /// Which signal.
    pub id: SignalId,
    /// The name manifests use.
    pub name: &'static str,
    /// Number of elements; `None` when the manifest decides (constants, command slice).
    pub len: Option<usize>,
    /// Whether the elements are joints (mapped by name to the policy's order).
    pub per_joint: bool,
    /// Who provides it.
    pub source: SignalSource,
    /// Unit of the elements.
    pub unit: &'static str,
}

const fn row(
    id: SignalId,
    name: &'static str,
    len: Option<usize>,
    per_joint: bool,
    source: SignalSource,
    unit: &'static str,
) -> SignalInfo {
    SignalInfo {
        id,
        name,
        len,
        per_joint,
        source,
        unit,
    }
}

/// The signal table.
pub const SIGNALS: [SignalInfo; 18] = {
    use SignalId as S;
    use SignalSource::{Manifest, Runtime, Skill};
    const J: Option<usize> = Some(JOINT_COUNT);
    [
        row(
            S::ProjectedGravity,
            "projected_gravity",
            Some(3),
            false,
            Runtime,
            "1",
        ),
        row(
            S::BaseAngularVelocity,
            "base_angular_velocity",
            Some(3),
            false,
            Runtime,
            "rad/s",
        ),
        row(
            S::BaseLinearVelocity,
            "base_linear_velocity",
            Some(3),
            false,
            Runtime,
            "m/s",
        ),
        row(
            S::ImuLinearVelocity,
            "imu_linear_velocity",
            Some(3),
            false,
            Runtime,
            "m/s",
        ),
        row(S::JointPosition, "joint_position", J, true, Skill, "rad"),
        row(
            S::JointVelocity,
            "joint_velocity",
            J,
            true,
            Runtime,
            "rad/s",
        ),
        row(S::LastAction, "last_action", J, true, Runtime, "action"),
        row(
            S::PreviousAction,
            "previous_action",
            J,
            true,
            Runtime,
            "action",
        ),
        row(S::Yaw, "yaw", Some(1), false, Runtime, "rad"),
        row(
            S::BallPosition,
            "ball_position",
            Some(3),
            false,
            Runtime,
            "m",
        ),
        row(
            S::BallVelocity,
            "ball_velocity",
            Some(3),
            false,
            Runtime,
            "m/s",
        ),
        row(
            S::UserCommand,
            "user_command",
            Some(3),
            false,
            Runtime,
            "m/s, m/s, rad/s",
        ),
        row(
            S::HighLevelCommand,
            "high_level_command",
            Some(COMMAND_DIMS),
            false,
            Runtime,
            "physical",
        ),
        row(
            S::CommandSlice,
            "command_slice",
            None,
            false,
            Skill,
            "physical",
        ),
        row(
            S::CommandSliceHeading,
            "command_slice_heading",
            Some(2),
            false,
            Skill,
            "physical, heading frame",
        ),
        row(
            S::ClockPhases,
            "clock_phases",
            Some(FOOT_COUNT),
            false,
            Skill,
            "1",
        ),
        row(
            S::GaitTimingIndex,
            "gait_timing_index",
            Some(1),
            false,
            Skill,
            "1",
        ),
        row(S::Constant, "constant", None, false, Manifest, "any"),
    ]
};

impl SignalId {
    /// The table row of this signal.
    pub fn info(self) -> &'static SignalInfo {
        // The table holds every variant exactly once (tested).
        SIGNALS
            .iter()
            .find(|s| s.id == self)
            .unwrap_or(&SIGNALS[SIGNALS.len() - 1])
    }

    /// The signal a manifest names `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        SIGNALS.iter().find(|s| s.name == name).map(|s| s.id)
    }

    /// The manifest name.
    pub fn name(self) -> &'static str {
        self.info().name
    }
}

/// The names manifests may use, for error messages.
pub fn signal_names() -> Vec<&'static str> {
    SIGNALS.iter().map(|s| s.name).collect()
}

/// The runtime-filled signal values: fixed-size, pre-allocated, copied by value. Joint arrays
/// are in the robot's SDK order (absolute joint positions; skills subtract their own default
/// pose).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Signals {
    /// Gravity direction in the body frame.
    pub projected_gravity: [f32; 3],
    /// Body angular velocity, rad/s.
    pub base_angular_velocity_rad_s: [f32; 3],
    /// Estimated body linear velocity, m/s.
    pub base_linear_velocity_m_s: [f32; 3],
    /// Body linear velocity at the IMU site, m/s ([`Signals::set_base_velocity`]).
    pub imu_linear_velocity_m_s: [f32; 3],
    /// Joint positions, rad, SDK order.
    pub joint_position_rad: [f32; JOINT_COUNT],
    /// Joint velocities, rad/s, SDK order.
    pub joint_velocity_rad_s: [f32; JOINT_COUNT],
    /// The most recent action sent, raw policy units, SDK order.
    pub last_action: [f32; JOINT_COUNT],
    /// The action before it, SDK order.
    pub previous_action: [f32; JOINT_COUNT],
    /// Global yaw, rad.
    pub yaw_rad: [f32; 1],
    /// Ball position in the robot frame, m.
    pub ball_position_m: [f32; 3],
    /// Ball velocity in the robot frame, m/s.
    pub ball_velocity_m_s: [f32; 3],
    /// Operator command: vx, vy (m/s), yaw rate (rad/s).
    pub user_command: [f32; 3],
    /// High-level command in physical units.
    pub high_level_command: [f32; COMMAND_DIMS],
}

impl Default for Signals {
    fn default() -> Self {
        Self::ZERO
    }
}

impl Signals {
    /// Everything zero except gravity, which points down.
    pub const ZERO: Self = Self {
        projected_gravity: [0.0, 0.0, -1.0],
        base_angular_velocity_rad_s: [0.0; 3],
        base_linear_velocity_m_s: [0.0; 3],
        imu_linear_velocity_m_s: [0.0; 3],
        joint_position_rad: [0.0; JOINT_COUNT],
        joint_velocity_rad_s: [0.0; JOINT_COUNT],
        last_action: [0.0; JOINT_COUNT],
        previous_action: [0.0; JOINT_COUNT],
        yaw_rad: [0.0],
        ball_position_m: [0.0; 3],
        ball_velocity_m_s: [0.0; 3],
        user_command: [0.0; 3],
        high_level_command: [0.0; COMMAND_DIMS],
    };

    /// The values of a runtime-filled signal (absolute joint positions for
    /// [`SignalId::JointPosition`]); empty for the skill- and manifest-provided ones.
    pub fn values(&self, id: SignalId) -> &[f32] {
        match id {
            SignalId::ProjectedGravity => &self.projected_gravity,
            SignalId::BaseAngularVelocity => &self.base_angular_velocity_rad_s,
            SignalId::BaseLinearVelocity => &self.base_linear_velocity_m_s,
            SignalId::ImuLinearVelocity => &self.imu_linear_velocity_m_s,
            SignalId::JointPosition => &self.joint_position_rad,
            SignalId::JointVelocity => &self.joint_velocity_rad_s,
            SignalId::LastAction => &self.last_action,
            SignalId::PreviousAction => &self.previous_action,
            SignalId::Yaw => &self.yaw_rad,
            SignalId::BallPosition => &self.ball_position_m,
            SignalId::BallVelocity => &self.ball_velocity_m_s,
            SignalId::UserCommand => &self.user_command,
            SignalId::HighLevelCommand | SignalId::CommandSlice | SignalId::CommandSliceHeading => {
                &self.high_level_command
            }
            SignalId::ClockPhases | SignalId::GaitTimingIndex | SignalId::Constant => &[],
        }
    }

    /// Fill the proprioceptive signals from a robot state: projected gravity, gyro, joint
    /// positions and velocities, yaw. Allocation-free.
    pub fn update_from_low_state(&mut self, state: &LowState) {
        let gravity = state.imu.projected_gravity();
        self.projected_gravity = gravity.map(|v| v as f32);
        self.base_angular_velocity_rad_s = state.imu.gyro_rad_s.map(|v| v as f32);
        self.joint_position_rad = state.joint_position_rad.map(|v| v as f32);
        self.joint_velocity_rad_s = state.joint_velocity_rad_s.map(|v| v as f32);
        self.yaw_rad = [state.imu.roll_pitch_yaw()[2] as f32];
    }

    /// Set the trunk-origin body velocity `velocity_base_m_s` (body frame) and, from it and
    /// the gyro of the last [`Signals::update_from_low_state`], the velocity at the IMU site
    /// `imu_position_m` (body frame, from the trunk origin): `v + ω × r`.
    pub fn set_base_velocity(&mut self, velocity_base_m_s: [f64; 3], imu_position_m: [f64; 3]) {
        let w = self.base_angular_velocity_rad_s.map(f64::from);
        let r = imu_position_m;
        let w_cross_r = [
            w[1] * r[2] - w[2] * r[1],
            w[2] * r[0] - w[0] * r[2],
            w[0] * r[1] - w[1] * r[0],
        ];
        self.base_linear_velocity_m_s = velocity_base_m_s.map(|v| v as f32);
        self.imu_linear_velocity_m_s =
            core::array::from_fn(|k| (velocity_base_m_s[k] + w_cross_r[k]) as f32);
    }

    /// Record the action just sent (SDK order): it becomes `last_action`, the one before
    /// becomes `previous_action`.
    pub fn push_action(&mut self, raw_sdk: &[f32; JOINT_COUNT]) {
        self.previous_action = self.last_action;
        self.last_action = *raw_sdk;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_names_every_signal_once() {
        let mut names = signal_names();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), SIGNALS.len());
        for info in &SIGNALS {
            assert_eq!(SignalId::from_name(info.name), Some(info.id));
            assert_eq!(info.id.info().name, info.name);
        }
        assert_eq!(SignalId::from_name("ball_pos"), None);
    }

    #[test]
    fn the_imu_site_velocity_adds_the_rotation_about_the_trunk_origin() {
        let mut s = Signals::ZERO;
        // Yawing at 2 rad/s with the IMU 0.1 m ahead of the trunk origin: 0.2 m/s to the left.
        s.base_angular_velocity_rad_s = [0.0, 0.0, 2.0];
        s.set_base_velocity([0.5, 0.0, 0.0], [0.1, 0.0, 0.0]);
        assert_eq!(s.base_linear_velocity_m_s, [0.5, 0.0, 0.0]);
        assert_eq!(s.imu_linear_velocity_m_s, [0.5, 0.2, 0.0]);
    }

    #[test]
    fn push_action_shifts() {
        let mut s = Signals::ZERO;
        s.push_action(&[1.0; JOINT_COUNT]);
        s.push_action(&[2.0; JOINT_COUNT]);
        assert_eq!(s.last_action, [2.0; JOINT_COUNT]);
        assert_eq!(s.previous_action, [1.0; JOINT_COUNT]);
    }
}
