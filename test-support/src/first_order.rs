//! A trivial first-order robot for the protocol emulators (the LCM bridge, the simulated CAN
//! bus) where MuJoCo would only slow the test down.

use dribble_hal::SimulatedRobot;
use dribble_hal::{ImuSample, JOINT_COUNT, JointArray, LowCommand, LowState};

/// Each joint obeys `b · dq = kp (q_des − q) + kd (dq_des − dq) + tau_ff` (a massless joint
/// with viscous friction `b`), integrated exactly over each step for constant inputs.
pub struct FirstOrderRobot {
    pub t_ns: u64,
    pub q_rad: JointArray,
    pub dq_rad_s: JointArray,
    pub tau_nm: JointArray,
    pub command: LowCommand,
    pub damping_nm_s_rad: f64,
    pub commands_applied: u64,
}

impl FirstOrderRobot {
    pub fn new(q_rad: JointArray) -> Self {
        Self {
            t_ns: 0,
            q_rad,
            dq_rad_s: [0.0; JOINT_COUNT],
            tau_nm: [0.0; JOINT_COUNT],
            command: LowCommand::PASSIVE,
            damping_nm_s_rad: 1.0,
            commands_applied: 0,
        }
    }
}

impl SimulatedRobot for FirstOrderRobot {
    fn state(&self) -> LowState {
        LowState {
            stamp_ns: self.t_ns,
            joint_position_rad: self.q_rad,
            joint_velocity_rad_s: self.dq_rad_s,
            joint_torque_estimate_nm: self.tau_nm,
            imu: ImuSample::LEVEL,
            foot_contact: Some([true, false, true, false]),
        }
    }

    fn apply(&mut self, command: &LowCommand) {
        self.command = *command;
        self.commands_applied += 1;
    }

    fn step_to(&mut self, t_ns: u64) {
        let dt = t_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        self.t_ns = self.t_ns.max(t_ns);
        let c = &self.command;
        for j in 0..JOINT_COUNT {
            // dq = (kp (q_des − q) + kd dq_des + ff) / (b + kd): q relaxes to its equilibrium
            // with rate kp / (b + kd).
            let b = self.damping_nm_s_rad + c.kd_nm_s_rad[j];
            let rate = c.kp_nm_rad[j] / b;
            let drive = (c.kd_nm_s_rad[j] * c.velocity_rad_s[j] + c.torque_ff_nm[j]) / b;
            let q0 = self.q_rad[j];
            if rate > 0.0 {
                let target = c.position_rad[j] + drive / rate;
                self.q_rad[j] = target + (q0 - target) * (-rate * dt).exp();
            } else {
                self.q_rad[j] = q0 + drive * dt;
            }
            self.dq_rad_s[j] = if dt > 0.0 {
                (self.q_rad[j] - q0) / dt
            } else {
                0.0
            };
            self.tau_nm[j] = c.kp_nm_rad[j] * (c.position_rad[j] - self.q_rad[j])
                + c.kd_nm_s_rad[j] * (c.velocity_rad_s[j] - self.dq_rad_s[j])
                + c.torque_ff_nm[j];
        }
    }
}
