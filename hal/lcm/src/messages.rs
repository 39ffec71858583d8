//! The walk-these-ways LCM types (as its deploy code and `lcm_position` bridge use them) and
//! the project's ball-detection type.
//!
//! Field names and order are those of the `.lcm` files in `hal/lcm/types/`; the fingerprints
//! are computed from these definitions and checked against lcm-gen's in the tests. Arrays are in
//! Unitree SDK joint order (FR, FL, RR, RL; hip, thigh, calf), as the `lcm_position` bridge
//! expects.

use crate::lcm_message;

lcm_message! {
    /// `pd_tau_targets_lcmt`: joint PD targets the policy sends the bridge on
    /// `pd_plustau_targets` (544 bytes).
    pub struct PdTauTargets = "pd_tau_targets_lcmt" {
        /// Position targets, rad.
        pub q_des_rad: [f64; 12] = "q_des",
        /// Velocity targets, rad/s.
        pub qd_des_rad_s: [f64; 12] = "qd_des",
        /// Feed-forward torques, N·m.
        pub tau_ff_nm: [f64; 12] = "tau_ff",
        /// Position gains, N·m/rad.
        pub kp_nm_rad: [f64; 12] = "kp",
        /// Velocity gains, N·m·s/rad.
        pub kd_nm_s_rad: [f64; 12] = "kd",
        /// Sender's time stamp, µs (ignored by the bridge).
        pub timestamp_us: i64 = "timestamp_us",
        /// 0 normally, −1 on a "hard reset" in walk-these-ways (ignored by the bridge).
        pub id: i64 = "id",
        /// Unused.
        pub robot_id: i64 = "robot_id",
        /// Sent as zeros by walk-these-ways; ignored.
        pub se_contact_state: [f64; 4] = "se_contactState",
    }
}

lcm_message! {
    /// `leg_control_data_lcmt`: measured joint state the bridge publishes on `leg_control_data`
    /// at 500 Hz (272 bytes).
    pub struct LegControlData = "leg_control_data_lcmt" {
        /// Joint positions, rad.
        pub q_rad: [f32; 12] = "q",
        /// Joint velocities, rad/s.
        pub qd_rad_s: [f32; 12] = "qd",
        /// Foot positions (not filled by the bridge).
        pub p_m: [f32; 12] = "p",
        /// Foot velocities (not filled by the bridge).
        pub v_m_s: [f32; 12] = "v",
        /// Motor torque estimates, N·m.
        pub tau_est_nm: [f32; 12] = "tau_est",
        /// Not filled by the bridge.
        pub timestamp_us: i64 = "timestamp_us",
        /// Not filled by the bridge.
        pub id: i64 = "id",
        /// Not filled by the bridge.
        pub robot_id: i64 = "robot_id",
    }
}

lcm_message! {
    /// `state_estimator_lcmt`: the IMU and foot forces the bridge publishes on
    /// `state_estimator_data` at 500 Hz (160 bytes).
    pub struct StateEstimator = "state_estimator_lcmt" {
        /// Position (not filled by the bridge).
        pub p_m: [f32; 3] = "p",
        /// World velocity (not filled).
        pub v_world_m_s: [f32; 3] = "vWorld",
        /// Body velocity (not filled).
        pub v_body_m_s: [f32; 3] = "vBody",
        /// Roll, pitch, yaw, rad.
        pub rpy_rad: [f32; 3] = "rpy",
        /// Body angular velocity (gyro), rad/s.
        pub omega_body_rad_s: [f32; 3] = "omegaBody",
        /// World angular velocity (not filled).
        pub omega_world_rad_s: [f32; 3] = "omegaWorld",
        /// Orientation quaternion (w, x, y, z).
        pub quat_wxyz: [f32; 4] = "quat",
        /// Raw foot forces, SDK leg order (walk-these-ways thresholds them at 200).
        pub contact_estimate: [f32; 4] = "contact_estimate",
        /// Body acceleration (accelerometer), m/s².
        pub a_body_m_s2: [f32; 3] = "aBody",
        /// World acceleration (not filled).
        pub a_world_m_s2: [f32; 3] = "aWorld",
        /// Not filled by the bridge.
        pub timestamp_us: i64 = "timestamp_us",
        /// Not filled by the bridge.
        pub id: i64 = "id",
        /// Not filled by the bridge.
        pub robot_id: i64 = "robot_id",
    }
}

lcm_message! {
    /// `rc_command_lcmt`: the wireless remote as the bridge publishes it on `rc_command`
    /// (46 bytes).
    pub struct RcCommand = "rc_command_lcmt" {
        /// Latched last pressed button: A→0, B→1, X→2, Y→3, up→4, right→5, down→6, left→7.
        pub mode: i16 = "mode",
        /// Left stick (x, y) in [−1, 1].
        pub left_stick: [f32; 2] = "left_stick",
        /// Right stick (x, y) in [−1, 1].
        pub right_stick: [f32; 2] = "right_stick",
        /// Not filled by the bridge.
        pub knobs: [f32; 2] = "knobs",
        /// L1.
        pub left_upper_switch: i16 = "left_upper_switch",
        /// L2.
        pub left_lower_left_switch: i16 = "left_lower_left_switch",
        /// Not filled by the bridge.
        pub left_lower_right_switch: i16 = "left_lower_right_switch",
        /// R1.
        pub right_upper_switch: i16 = "right_upper_switch",
        /// Not filled by the bridge.
        pub right_lower_left_switch: i16 = "right_lower_left_switch",
        /// R2.
        pub right_lower_right_switch: i16 = "right_lower_right_switch",
    }
}

lcm_message! {
    /// `ball_detection_lcmt`, the project's own type: one ball detection from the external
    /// detector process, fixed size (57 bytes).
    ///
    /// The capture time is `CLOCK_MONOTONIC` of the robot computer, in ns: the detector runs on
    /// the same computer as the runtime, so the stamp is directly in the HAL's clock and the
    /// estimator can apply the detection at its capture time without any clock translation.
    pub struct BallDetectionMessage = "ball_detection_lcmt" {
        /// When the image was captured, `CLOCK_MONOTONIC` ns.
        pub capture_monotonic_ns: i64 = "capture_monotonic_ns",
        /// Detector's sequence number, +1 per published detection: gaps count lost messages.
        pub sequence: i64 = "sequence",
        /// Camera id: 0 front, 1 bottom fisheye ([`CameraId`](dribble_hal::CameraId)).
        pub camera_id: i8 = "camera_id",
        /// Centre of the ball's image, pixels (u right, v down, origin top-left).
        pub center_px: [f64; 2] = "center_px",
        /// Apparent diameter, pixels.
        pub diameter_px: f64 = "diameter_px",
        /// Detector confidence in [0, 1].
        pub confidence: f64 = "confidence",
    }
}
