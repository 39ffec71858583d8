//! Simulated MIT-mode motor controllers on in-memory buses, driving a [`SimulatedRobot`].
//!
//! The controllers behave like the Mini Cheetah motor-controller firmware: every frame
//! addressed to a motor gets exactly one status reply; enter / exit motor mode and set-zero are
//! honoured (set-zero only outside motor mode); outside motor mode the motor is limp; in motor
//! mode, when no command has arrived for the command timeout (25 ms), the setpoints are zeroed
//! (kp = kd = torque = 0). Faults can be injected: a motor that stops replying, error frames,
//! bus-off.

use super::CanError;
use super::config::MotorConfig;
use super::mit::{MitCommand, MitReply, ReplyExtra, SpecialFrame, pack_reply, unpack_command};
use super::transport::{CanEvent, CanFrame, CanTransport, MemoryCanPort, memory_link};
use dribble_hal::SimulatedRobot;
use dribble_hal::types::{JOINT_COUNT, LowCommand};

/// The reference firmware's command timeout (1000 loop ticks of 25 µs).
pub const FIRMWARE_COMMAND_TIMEOUT_NS: u64 = 25_000_000;
/// CAN id the simulated controllers reply to (the reference firmware's `CAN_MASTER`).
pub const HOST_CAN_ID: u16 = 0;

#[derive(Clone, Copy, Debug)]
struct Controller {
    motor_mode: bool,
    setpoint: MitCommand,
    last_command_ns: u64,
    responsive: bool,
    zero_shift_rad: f64,
}

/// The firmware reply variant the simulated controllers send.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SimulatedFirmware {
    /// 6-byte replies (classic Mini Cheetah firmware, most AK motors).
    Classic,
    /// 7-byte replies with this bus voltage, V (the STM32 reference firmware).
    BusVoltage(f64),
    /// 8-byte replies with temperature and error bytes (CubeMars V1.0.8).
    CubeMars {
        /// Temperature byte.
        temperature_raw: u8,
    },
}

/// Twelve simulated controllers on `bus_count` in-memory buses, moving a robot model.
pub struct SimulatedMotorBench<R> {
    robot: R,
    ports: Vec<MemoryCanPort>,
    motors: [MotorConfig; JOINT_COUNT],
    controllers: [Controller; JOINT_COUNT],
    firmware: SimulatedFirmware,
    now_ns: u64,
    replies_sent: u64,
}

impl<R: SimulatedRobot> SimulatedMotorBench<R> {
    /// Controllers wired as `motors` describes (the physical truth: normally the same table the
    /// host uses). Returns the bench and the host ends of its buses, in bus order.
    pub fn new(
        robot: R,
        motors: [MotorConfig; JOINT_COUNT],
        firmware: SimulatedFirmware,
    ) -> (Self, Vec<MemoryCanPort>) {
        let bus_count = motors.iter().map(|m| m.bus + 1).max().unwrap_or(1);
        let (host, device): (Vec<_>, Vec<_>) = (0..bus_count).map(|_| memory_link()).unzip();
        let idle = Controller {
            motor_mode: false,
            setpoint: MitCommand::default(),
            last_command_ns: 0,
            responsive: true,
            zero_shift_rad: 0.0,
        };
        (
            Self {
                robot,
                ports: device,
                motors,
                controllers: [idle; JOINT_COUNT],
                firmware,
                now_ns: 0,
                replies_sent: 0,
            },
            host,
        )
    }

    /// The robot model.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// Whether the motor of `joint` is in motor mode.
    pub fn in_motor_mode(&self, joint: usize) -> bool {
        self.controllers[joint].motor_mode
    }

    /// The setpoint the motor of `joint` is applying (motor side).
    pub fn setpoint(&self, joint: usize) -> MitCommand {
        self.controllers[joint].setpoint
    }

    /// Replies sent so far.
    pub fn replies_sent(&self) -> u64 {
        self.replies_sent
    }

    /// Make the motor of `joint` stop (or resume) answering and obeying: an unplugged motor.
    pub fn set_responsive(&mut self, joint: usize, responsive: bool) {
        self.controllers[joint].responsive = responsive;
    }

    /// Deliver an error frame or bus-off event to the host on `bus`.
    pub fn inject(&mut self, bus: usize, event: CanEvent) -> Result<(), CanError> {
        self.ports
            .get_mut(bus)
            .ok_or(CanError::NoSuchBus { bus })?
            .inject(event)
    }

    /// Advance to `t_ns`: answer every frame received since the last call (with the state at
    /// the time of reception), apply the firmware timeout, then move the robot to `t_ns` under
    /// the motors' setpoints.
    pub fn step_to(&mut self, t_ns: u64) {
        for bus in 0..self.ports.len() {
            while let Ok(Some(event)) = self.ports[bus].try_receive() {
                if let CanEvent::Frame(frame) = event {
                    self.handle(bus, &frame);
                }
            }
        }
        self.now_ns = t_ns;
        for c in &mut self.controllers {
            if c.motor_mode && t_ns.saturating_sub(c.last_command_ns) > FIRMWARE_COMMAND_TIMEOUT_NS
            {
                c.setpoint = MitCommand {
                    kp_nm_rad: 0.0,
                    kd_nm_s_rad: 0.0,
                    torque_ff_nm: 0.0,
                    ..c.setpoint
                };
            }
        }
        let command = self.joint_command();
        self.robot.apply(&command);
        self.robot.step_to(t_ns);
    }

    fn joint_command(&self) -> LowCommand {
        let mut command = LowCommand::PASSIVE;
        for (joint, (m, c)) in self.motors.iter().zip(&self.controllers).enumerate() {
            if !c.motor_mode {
                continue;
            }
            let shifted = MitCommand {
                position_rad: c.setpoint.position_rad + c.zero_shift_rad,
                ..c.setpoint
            };
            let [q, dq, kp, kd, tau] = m.to_joint_command(&shifted);
            command.position_rad[joint] = q;
            command.velocity_rad_s[joint] = dq;
            command.kp_nm_rad[joint] = kp;
            command.kd_nm_s_rad[joint] = kd;
            command.torque_ff_nm[joint] = tau;
        }
        command
    }

    fn handle(&mut self, bus: usize, frame: &CanFrame) {
        let Some(joint) = self
            .motors
            .iter()
            .position(|m| m.bus == bus && m.can_id == frame.id)
        else {
            return;
        };
        let controller = &mut self.controllers[joint];
        if !controller.responsive || frame.len != 8 {
            return;
        }
        let state = self.robot.state();
        let motor = &self.motors[joint];
        let (raw_q, dq, tau) = motor.to_motor_state(
            state.joint_position_rad[joint],
            state.joint_velocity_rad_s[joint],
            state.joint_torque_estimate_nm[joint],
        );
        match SpecialFrame::from_bytes(frame.data()) {
            Some(SpecialFrame::EnterMotorMode) => {
                controller.motor_mode = true;
                controller.last_command_ns = self.now_ns;
            }
            Some(SpecialFrame::ExitMotorMode) => {
                controller.motor_mode = false;
                controller.setpoint = MitCommand::default();
            }
            Some(SpecialFrame::SetZero) => {
                if !controller.motor_mode {
                    controller.zero_shift_rad = raw_q;
                }
            }
            None => {
                if controller.motor_mode {
                    controller.setpoint = unpack_command(&frame.bytes, &motor.ranges);
                    controller.last_command_ns = self.now_ns;
                }
            }
        }
        let extra = match self.firmware {
            SimulatedFirmware::Classic => ReplyExtra::None,
            SimulatedFirmware::BusVoltage(volts) => ReplyExtra::BusVoltage(volts),
            SimulatedFirmware::CubeMars { temperature_raw } => ReplyExtra::TemperatureAndError {
                temperature_raw,
                error_code: 0,
            },
        };
        let reply = MitReply {
            motor_id: motor.can_id as u8,
            position_rad: raw_q - controller.zero_shift_rad,
            velocity_rad_s: dq,
            torque_nm: tau,
            extra,
        };
        let (data, len) = pack_reply(&reply, &motor.ranges);
        if let Some(frame) = CanFrame::new(HOST_CAN_ID, &data[..len])
            && self.ports[bus].send(&frame).is_ok()
        {
            self.replies_sent += 1;
        }
    }
}
