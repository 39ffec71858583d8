//! Fault injection for the simulated robot: the failures the supervisor must catch, on a
//! schedule in virtual time, and sensor noise.

use serde::{Deserialize, Serialize};

/// A time window in simulated seconds, `[start_s, end_s)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
}

impl Window {
    /// Whether `t_s` falls in the window.
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.end_s
    }
}

/// A push on the robot's base.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Push {
    /// When it starts, s.
    pub at_s: f64,
    /// How long it lasts, s.
    pub duration_s: f64,
    /// Force in the world frame, N.
    pub force_n: [f64; 3],
}

/// Scheduled faults.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultPlan {
    /// Every state is delivered this late, s (a slow bus or a stalled bridge).
    pub state_delay_s: f64,
    /// No new state is delivered in this window: reads return the last state before it, with
    /// its old stamp.
    pub state_loss: Option<Window>,
    /// Commands written in this window are dropped: the motors keep the last one.
    pub command_loss: Option<Window>,
    /// Each command is dropped with this probability.
    pub command_loss_probability: f64,
    /// Pushes on the base.
    pub pushes: Vec<Push>,
    /// Biased joint sensors (a slipped encoder, a failing torque estimate).
    pub sensor_biases: Vec<SensorBias>,
}

/// A joint sensor that reads wrong from a time on: what the robot reports, not what it does.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorBias {
    /// The joint, SDK order.
    pub joint: usize,
    /// From when, s.
    pub at_s: f64,
    /// Added to the measured position, rad.
    #[serde(default)]
    pub position_offset_rad: f64,
    /// Added to the estimated torque, N·m.
    #[serde(default)]
    pub torque_offset_nm: f64,
}

impl FaultPlan {
    /// Apply the sensor biases active at `t_s` to `position_rad` and `torque_nm` (SDK order;
    /// joints out of range are ignored).
    pub fn bias_joint_sensors(&self, t_s: f64, position_rad: &mut [f64], torque_nm: &mut [f64]) {
        for b in self.sensor_biases.iter().filter(|b| t_s >= b.at_s) {
            if let (Some(q), Some(tau)) =
                (position_rad.get_mut(b.joint), torque_nm.get_mut(b.joint))
            {
                *q += b.position_offset_rad;
                *tau += b.torque_offset_nm;
            }
        }
    }

    /// The push force acting at `t_s`, N (world frame).
    pub fn push_force_n(&self, t_s: f64) -> [f64; 3] {
        self.pushes
            .iter()
            .filter(|p| t_s >= p.at_s && t_s < p.at_s + p.duration_s)
            .fold([0.0; 3], |acc, p| {
                core::array::from_fn(|k| acc[k] + p.force_n[k])
            })
    }
}

/// Standard deviations of the sensor noise added to every state read.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorNoise {
    /// Joint position, rad (encoder quantisation and backlash).
    pub joint_position_rad: f64,
    /// Joint velocity, rad/s.
    pub joint_velocity_rad_s: f64,
    /// IMU attitude, rad per axis (a small random rotation of the orientation).
    pub attitude_rad: f64,
    /// Gyroscope, rad/s.
    pub gyro_rad_s: f64,
    /// Accelerometer, m/s².
    pub accel_m_s2: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            joint_position_rad: 0.001,
            joint_velocity_rad_s: 0.02,
            attitude_rad: 0.005,
            gyro_rad_s: 0.01,
            accel_m_s2: 0.05,
        }
    }
}

impl SensorNoise {
    /// No noise at all.
    pub const NONE: Self = Self {
        joint_position_rad: 0.0,
        joint_velocity_rad_s: 0.0,
        attitude_rad: 0.0,
        gyro_rad_s: 0.0,
        accel_m_s2: 0.0,
    };
}
