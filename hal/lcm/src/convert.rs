//! Conversions between the walk-these-ways LCM messages and the HAL's types, shared by
//! [`LcmHal`](super::LcmHal) and the [`BridgeEmulator`](super::BridgeEmulator) so both sides
//! map fields the same way. Joint arrays need no reordering: LCM payloads are in SDK order.

use super::messages::{
    BallDetectionMessage, LegControlData, PdTauTargets, RcCommand, StateEstimator,
};
use dribble_hal::types::{
    BallDetection, CameraId, ImuSample, JOINT_COUNT, LowCommand, LowState, RemoteInput, button,
};

fn widen<const N: usize>(v: &[f32; N]) -> [f64; N] {
    core::array::from_fn(|i| f64::from(v[i]))
}

fn narrow<const N: usize>(v: &[f64; N]) -> [f32; N] {
    core::array::from_fn(|i| v[i] as f32)
}

/// The command as the bridge reads it (`timestamp_us` carries the sender's clock in µs).
pub fn command_to_lcm(command: &LowCommand, timestamp_us: i64) -> PdTauTargets {
    PdTauTargets {
        q_des_rad: command.position_rad,
        qd_des_rad_s: command.velocity_rad_s,
        tau_ff_nm: command.torque_ff_nm,
        kp_nm_rad: command.kp_nm_rad,
        kd_nm_s_rad: command.kd_nm_s_rad,
        timestamp_us,
        id: 0,
        robot_id: 0,
        se_contact_state: [0.0; 4],
    }
}

/// The command the bridge applies from a `pd_tau_targets_lcmt`.
pub fn command_from_lcm(m: &PdTauTargets) -> LowCommand {
    LowCommand {
        position_rad: m.q_des_rad,
        velocity_rad_s: m.qd_des_rad_s,
        kp_nm_rad: m.kp_nm_rad,
        kd_nm_s_rad: m.kd_nm_s_rad,
        torque_ff_nm: m.tau_ff_nm,
    }
}

/// Split a state into the bridge's two messages; `foot_force` fills `contact_estimate` (the
/// bridge sends raw foot forces there).
pub fn state_to_lcm(
    state: &LowState,
    foot_force: [f32; 4],
    timestamp_us: i64,
) -> (LegControlData, StateEstimator) {
    let legs = LegControlData {
        q_rad: narrow(&state.joint_position_rad),
        qd_rad_s: narrow(&state.joint_velocity_rad_s),
        tau_est_nm: narrow(&state.joint_torque_estimate_nm),
        timestamp_us,
        ..LegControlData::default()
    };
    let imu = StateEstimator {
        rpy_rad: narrow(&state.imu.roll_pitch_yaw()),
        omega_body_rad_s: narrow(&state.imu.gyro_rad_s),
        quat_wxyz: narrow(&state.imu.quaternion_wxyz),
        contact_estimate: foot_force,
        a_body_m_s2: narrow(&state.imu.accel_m_s2),
        timestamp_us,
        ..StateEstimator::default()
    };
    (legs, imu)
}

/// Compose a state from the bridge's two messages. Contacts are foot forces above
/// `contact_force_threshold` (walk-these-ways uses 200).
pub fn state_from_lcm(
    legs: &LegControlData,
    imu: &StateEstimator,
    contact_force_threshold: f32,
    stamp_ns: u64,
) -> LowState {
    let q: [f64; JOINT_COUNT] = widen(&legs.q_rad);
    LowState {
        stamp_ns,
        joint_position_rad: q,
        joint_velocity_rad_s: widen(&legs.qd_rad_s),
        joint_torque_estimate_nm: widen(&legs.tau_est_nm),
        imu: ImuSample {
            quaternion_wxyz: widen(&imu.quat_wxyz),
            gyro_rad_s: widen(&imu.omega_body_rad_s),
            accel_m_s2: widen(&imu.a_body_m_s2),
        },
        foot_contact: Some(core::array::from_fn(|i| {
            imu.contact_estimate[i] > contact_force_threshold
        })),
    }
}

const SWITCHES: [(u16, usize); 4] = [
    (button::L1, 0),
    (button::L2, 1),
    (button::R1, 3),
    (button::R2, 5),
];

fn switches(m: &RcCommand) -> [i16; 6] {
    [
        m.left_upper_switch,
        m.left_lower_left_switch,
        m.left_lower_right_switch,
        m.right_upper_switch,
        m.right_lower_left_switch,
        m.right_lower_right_switch,
    ]
}

/// The remote input from `rc_command`: sticks, and the switches the bridge fills (L1, L2, R1,
/// R2) as buttons. `mode` is a latched gait selection, not a held button, and is not mapped.
pub fn remote_from_lcm(m: &RcCommand, stamp_ns: u64) -> RemoteInput {
    let s = switches(m);
    let buttons = SWITCHES
        .iter()
        .filter(|(_, i)| s[*i] != 0)
        .fold(0, |acc, (bit, _)| acc | bit);
    RemoteInput {
        stamp_ns,
        left_stick: widen(&m.left_stick),
        right_stick: widen(&m.right_stick),
        buttons,
    }
}

/// The `rc_command` the bridge would publish for `input` (inverse of [`remote_from_lcm`]).
pub fn remote_to_lcm(input: &RemoteInput, mode: i16) -> RcCommand {
    let on = |bit: u16| i16::from(input.buttons & bit != 0);
    RcCommand {
        mode,
        left_stick: narrow(&input.left_stick),
        right_stick: narrow(&input.right_stick),
        knobs: [0.0; 2],
        left_upper_switch: on(button::L1),
        left_lower_left_switch: on(button::L2),
        left_lower_right_switch: 0,
        right_upper_switch: on(button::R1),
        right_lower_left_switch: 0,
        right_lower_right_switch: on(button::R2),
    }
}

/// The detection a `ball_detection_lcmt` describes; `None` for an unknown camera id or a
/// negative capture time.
pub fn detection_from_lcm(m: &BallDetectionMessage) -> Option<BallDetection> {
    let camera = CameraId::from_index(u8::try_from(m.camera_id).ok()?)?;
    Some(BallDetection {
        capture_stamp_ns: u64::try_from(m.capture_monotonic_ns).ok()?,
        camera,
        center_px: m.center_px,
        diameter_px: m.diameter_px,
        confidence: m.confidence,
    })
}

/// The `ball_detection_lcmt` a detector publishes for `d`.
pub fn detection_to_lcm(d: &BallDetection, sequence: i64) -> BallDetectionMessage {
    BallDetectionMessage {
        capture_monotonic_ns: i64::try_from(d.capture_stamp_ns).unwrap_or(i64::MAX),
        sequence,
        camera_id: d.camera as i8,
        center_px: d.center_px,
        diameter_px: d.diameter_px,
        confidence: d.confidence,
    }
}
