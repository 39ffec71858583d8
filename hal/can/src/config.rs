//! Per-motor configuration and the joint ↔ motor mapping.
//!
//! `q_motor = direction · (q_joint − zero_offset) · gear_ratio`, so
//! `dq_motor = direction · dq_joint · gear_ratio`, `tau_motor = direction · tau_joint / gear_ratio`,
//! `kp_motor = kp_joint / gear_ratio²`, `kd_motor = kd_joint / gear_ratio²` (the motor's PD law on
//! its own shaft then produces the joint-space law). `gear_ratio` is any reduction *outside*
//! the actuator (e.g. a knee linkage); an actuator's internal gearbox is already inside the MIT
//! ranges.

use super::CanError;
use super::mit::{MitCommand, MitRanges, MitReply};
use dribble_hal::types::JOINT_COUNT;
use serde::{Deserialize, Serialize};

/// Whether the motor turns with the joint or against it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Positive motor rotation is positive joint rotation.
    Forward,
    /// Positive motor rotation is negative joint rotation.
    Reversed,
}

impl Direction {
    /// +1 or −1.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Forward => 1.0,
            Direction::Reversed => -1.0,
        }
    }
}

/// One motor: where it is on the buses and how it maps to its joint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorConfig {
    /// Index of the bus (transport) it is on.
    pub bus: usize,
    /// Its CAN id (1..=0x7FF; replies carry it in byte 0, so in practice 1..=255).
    pub can_id: u16,
    /// Rotation sense.
    pub direction: Direction,
    /// Joint angle at motor position 0, rad.
    pub zero_offset_rad: f64,
    /// Reduction between the actuator output and the joint (1 for a direct drive).
    pub gear_ratio: f64,
    /// The firmware's MIT ranges.
    pub ranges: MitRanges,
}

impl MotorConfig {
    /// The motor command for joint-space targets.
    pub fn to_motor(
        &self,
        position_rad: f64,
        velocity_rad_s: f64,
        kp_nm_rad: f64,
        kd_nm_s_rad: f64,
        torque_ff_nm: f64,
    ) -> MitCommand {
        let (s, g) = (self.direction.sign(), self.gear_ratio);
        MitCommand {
            position_rad: s * (position_rad - self.zero_offset_rad) * g,
            velocity_rad_s: s * velocity_rad_s * g,
            kp_nm_rad: kp_nm_rad / (g * g),
            kd_nm_s_rad: kd_nm_s_rad / (g * g),
            torque_ff_nm: s * torque_ff_nm / g,
        }
    }

    /// Joint-space targets of a motor command (inverse of [`Self::to_motor`]):
    /// (position, velocity, kp, kd, torque).
    pub fn to_joint_command(&self, c: &MitCommand) -> [f64; 5] {
        let (s, g) = (self.direction.sign(), self.gear_ratio);
        [
            self.zero_offset_rad + s * c.position_rad / g,
            s * c.velocity_rad_s / g,
            c.kp_nm_rad * g * g,
            c.kd_nm_s_rad * g * g,
            s * c.torque_ff_nm * g,
        ]
    }

    /// Joint position, velocity and torque from a reply.
    pub fn to_joint(&self, reply: &MitReply) -> (f64, f64, f64) {
        let (s, g) = (self.direction.sign(), self.gear_ratio);
        (
            self.zero_offset_rad + s * reply.position_rad / g,
            s * reply.velocity_rad_s / g,
            s * reply.torque_nm * g,
        )
    }

    /// Motor position, velocity and torque for a joint's (the simulated firmware's side).
    pub fn to_motor_state(&self, q_rad: f64, dq_rad_s: f64, tau_nm: f64) -> (f64, f64, f64) {
        let (s, g) = (self.direction.sign(), self.gear_ratio);
        (
            s * (q_rad - self.zero_offset_rad) * g,
            s * dq_rad_s * g,
            s * tau_nm / g,
        )
    }
}

/// Check a motor table: one motor per joint, ids unique per bus and below 256, buses that
/// exist, positive finite gear ratios, valid ranges. Errors name the joint.
pub fn validate_motors(
    motors: &[MotorConfig; JOINT_COUNT],
    bus_count: usize,
) -> Result<(), CanError> {
    for (joint, m) in motors.iter().enumerate() {
        let problem = if m.bus >= bus_count {
            Some("bus index beyond the configured buses")
        } else if m.can_id == 0 || m.can_id > 0xFF {
            Some("CAN id must be 1..=255 (replies carry it in one byte)")
        } else if !(m.gear_ratio.is_finite() && m.gear_ratio > 0.0) {
            Some("gear ratio must be positive")
        } else if !m.zero_offset_rad.is_finite() {
            Some("zero offset must be finite")
        } else if !m.ranges.is_valid() {
            Some("MIT ranges must be finite with min < max")
        } else if motors[..joint]
            .iter()
            .any(|o| o.bus == m.bus && o.can_id == m.can_id)
        {
            Some("CAN id used twice on this bus")
        } else {
            None
        };
        if let Some(reason) = problem {
            return Err(CanError::Config { joint, reason });
        }
    }
    Ok(())
}
