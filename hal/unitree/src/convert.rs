//! Between the robot-neutral HAL types and the Unitree messages.
//!
//! Motor slot `i` of the 20-element arrays is joint `i` in SDK order (FR, FL, RR, RL; hip,
//! thigh, calf) for `i < 12`; slots 12..19 are unused on the Go2 and sent as unitree_sdk2's
//! `InitLowCmd` leaves them (servo mode, `PosStopF` / `VelStopF`, zero gains).

use crate::messages::{
    HEAD, LEVEL_LOW, LowCmd, LowState as RawState, MODE_SERVO, Message, REMOTE_LEN,
};
use dribble_hal::{ImuSample, JOINT_COUNT, LowCommand, LowState, RemoteInput};

/// A `LowState_` that cannot be used as the robot's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InvalidState {
    /// A field that must be finite is not.
    #[error("LowState_: `{field}` is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// The quaternion is far from unit length (norm outside 0.9..1.1).
    #[error("LowState_: imu_state.quaternion is not a rotation (norm {norm_milli} / 1000)")]
    Quaternion {
        /// Its norm × 1000.
        norm_milli: u32,
    },
}

/// `command` as a `LowCmd_` with the CRC filled in.
pub fn command_to_lowcmd(command: &LowCommand) -> LowCmd {
    let mut cmd = LowCmd::INIT;
    for (j, m) in cmd.motor_cmd.iter_mut().take(JOINT_COUNT).enumerate() {
        m.mode = MODE_SERVO;
        m.q = command.position_rad[j] as f32;
        m.dq = command.velocity_rad_s[j] as f32;
        m.tau = command.torque_ff_nm[j] as f32;
        m.kp = command.kp_nm_rad[j] as f32;
        m.kd = command.kd_nm_s_rad[j] as f32;
    }
    cmd.crc = cmd.compute_crc();
    cmd
}

/// The command a `LowCmd_` carries for the 12 joints (what the motors will apply).
pub fn lowcmd_to_command(cmd: &LowCmd) -> LowCommand {
    let m = &cmd.motor_cmd;
    let servo = |j: usize| m[j].mode == MODE_SERVO;
    LowCommand {
        position_rad: core::array::from_fn(|j| f64::from(m[j].q)),
        velocity_rad_s: core::array::from_fn(|j| f64::from(m[j].dq)),
        kp_nm_rad: core::array::from_fn(|j| if servo(j) { f64::from(m[j].kp) } else { 0.0 }),
        kd_nm_s_rad: core::array::from_fn(|j| if servo(j) { f64::from(m[j].kd) } else { 0.0 }),
        torque_ff_nm: core::array::from_fn(|j| if servo(j) { f64::from(m[j].tau) } else { 0.0 }),
    }
}

fn finite(field: &'static str, values: &[f32]) -> Result<(), InvalidState> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(InvalidState::NonFinite { field })
    }
}

/// The robot state in a `LowState_`, stamped `stamp_ns`; a foot is in contact when its
/// `foot_force` exceeds `contact_threshold`.
pub fn lowstate_to_state(
    raw: &RawState,
    contact_threshold: i16,
    stamp_ns: u64,
) -> Result<LowState, InvalidState> {
    let m = &raw.motor_state[..JOINT_COUNT];
    for (field, get) in [
        (
            "motor_state.q",
            (|s| s.q) as fn(&crate::messages::MotorState) -> f32,
        ),
        ("motor_state.dq", |s| s.dq),
        ("motor_state.tau_est", |s| s.tau_est),
    ] {
        if !m.iter().all(|s| get(s).is_finite()) {
            return Err(InvalidState::NonFinite { field });
        }
    }
    let imu = &raw.imu_state;
    finite("imu_state.quaternion", &imu.quaternion)?;
    finite("imu_state.gyroscope", &imu.gyroscope)?;
    finite("imu_state.accelerometer", &imu.accelerometer)?;
    let norm = imu.quaternion.iter().map(|q| q * q).sum::<f32>().sqrt();
    if !(0.9..=1.1).contains(&norm) {
        return Err(InvalidState::Quaternion {
            norm_milli: (norm * 1000.0) as u32,
        });
    }
    let q = imu.quaternion.map(|x| f64::from(x / norm));
    Ok(LowState {
        stamp_ns,
        joint_position_rad: core::array::from_fn(|j| f64::from(m[j].q)),
        joint_velocity_rad_s: core::array::from_fn(|j| f64::from(m[j].dq)),
        joint_torque_estimate_nm: core::array::from_fn(|j| f64::from(m[j].tau_est)),
        imu: ImuSample {
            quaternion_wxyz: q,
            gyro_rad_s: imu.gyroscope.map(f64::from),
            accel_m_s2: imu.accelerometer.map(f64::from),
        },
        foot_contact: Some(raw.foot_force.map(|f| f > contact_threshold)),
    })
}

/// A `LowState_` carrying `state` (what a robot or the emulator publishes), CRC filled in.
/// `foot_force` is given per foot; `remote` is the 40-byte remote block.
pub fn state_to_lowstate(
    state: &LowState,
    foot_force: [i16; 4],
    remote: &[u8; REMOTE_LEN],
    tick_ms: u32,
) -> RawState {
    let mut raw = <RawState as Message>::ZERO;
    raw.head = HEAD;
    raw.level_flag = LEVEL_LOW;
    for j in 0..JOINT_COUNT {
        let m = &mut raw.motor_state[j];
        m.mode = MODE_SERVO;
        m.q = state.joint_position_rad[j] as f32;
        m.dq = state.joint_velocity_rad_s[j] as f32;
        m.tau_est = state.joint_torque_estimate_nm[j] as f32;
        m.q_raw = m.q;
        m.dq_raw = m.dq;
    }
    let imu = &state.imu;
    raw.imu_state.quaternion = imu.quaternion_wxyz.map(|x| x as f32);
    raw.imu_state.gyroscope = imu.gyro_rad_s.map(|x| x as f32);
    raw.imu_state.accelerometer = imu.accel_m_s2.map(|x| x as f32);
    raw.imu_state.rpy = imu.roll_pitch_yaw().map(|x| x as f32);
    raw.foot_force = foot_force;
    raw.tick = tick_ms;
    raw.wireless_remote = *remote;
    raw.crc = raw.compute_crc();
    raw
}

/// The remote controller in a 40-byte `wireless_remote` block (`xRockerBtnDataStruct`: buttons
/// u16 at 2, then lx, rx, ry, L2, ly as f32 at 4, 8, 12, 16, 20), stamped `stamp_ns`; `None`
/// when a stick value is not finite.
pub fn remote_from_block(block: &[u8; REMOTE_LEN], stamp_ns: u64) -> Option<RemoteInput> {
    let f =
        |at: usize| f32::from_le_bytes([block[at], block[at + 1], block[at + 2], block[at + 3]]);
    let [lx, rx, ry, ly] = [f(4), f(8), f(12), f(20)];
    if ![lx, rx, ry, ly].iter().all(|v| v.is_finite()) {
        return None;
    }
    let stick = |v: f32| f64::from(v.clamp(-1.0, 1.0));
    Some(RemoteInput {
        stamp_ns,
        left_stick: [stick(lx), stick(ly)],
        right_stick: [stick(rx), stick(ry)],
        buttons: u16::from_le_bytes([block[2], block[3]]),
    })
}

/// The 40-byte block of `remote` (head and trigger zero).
pub fn remote_to_block(remote: &RemoteInput) -> [u8; REMOTE_LEN] {
    let mut block = [0u8; REMOTE_LEN];
    block[2..4].copy_from_slice(&remote.buttons.to_le_bytes());
    let sticks = [
        (4, remote.left_stick[0]),
        (8, remote.right_stick[0]),
        (12, remote.right_stick[1]),
        (20, remote.left_stick[1]),
    ];
    for (at, v) in sticks {
        block[at..at + 4].copy_from_slice(&(v as f32).to_le_bytes());
    }
    block
}

#[cfg(test)]
mod tests {
    use super::*;
    use dribble_hal::types::button;

    #[test]
    fn remote_round_trips() {
        let remote = RemoteInput {
            stamp_ns: 5,
            left_stick: [0.25, -0.5],
            right_stick: [1.0, -1.0],
            buttons: button::L2 | button::A,
        };
        let back = remote_from_block(&remote_to_block(&remote), 5).unwrap();
        assert_eq!(back, remote);
        let mut bad = remote_to_block(&remote);
        bad[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(remote_from_block(&bad, 0), None);
    }

    #[test]
    fn a_nan_joint_is_refused_by_name() {
        let mut state = LowState::zeroed(0);
        state.joint_position_rad[3] = 0.5;
        let mut raw = state_to_lowstate(&state, [0; 4], &[0; REMOTE_LEN], 0);
        assert_eq!(
            lowstate_to_state(&raw, 20, 1).unwrap().joint_position_rad[3],
            0.5
        );
        raw.motor_state[5].dq = f32::NAN;
        assert_eq!(
            lowstate_to_state(&raw, 20, 1),
            Err(InvalidState::NonFinite {
                field: "motor_state.dq"
            })
        );
    }
}
