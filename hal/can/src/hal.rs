//! [`CanHal`]: twelve MIT-mode motors on one or more CAN buses plus an IMU source.

use super::CanError;
use super::config::{MotorConfig, validate_motors};
use super::imu::ImuSource;
use super::mit::{ReplyExtra, SpecialFrame, pack_command, unpack_reply};
use super::transport::{CanEvent, CanFrame, CanTransport};
use dribble_hal::clock::Clock;
use dribble_hal::types::{HalError, JOINT_COUNT, LinkFault, LowCommand, LowState};
use dribble_hal::{RobotIo, RobotSpec};

/// Motors and timing of a [`CanHal`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanHalConfig {
    /// One motor per joint, SDK order.
    pub motors: [MotorConfig; JOINT_COUNT],
    /// A motor that has not replied this long after a frame was sent to it is reported
    /// unresponsive. Default 5 ms (the reply normally comes within a few hundred µs).
    pub reply_timeout_ns: u64,
}

impl CanHalConfig {
    /// `motors` with the default reply timeout.
    pub fn new(motors: [MotorConfig; JOINT_COUNT]) -> Self {
        Self {
            motors,
            reply_timeout_ns: 5_000_000,
        }
    }
}

/// The health of the buses and motors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CanHealth {
    /// Bit `j` set: the motor of joint `j` did not reply within the timeout.
    pub unresponsive_mask: u16,
    /// Bit `b` set: bus `b` is bus-off.
    pub bus_off_mask: u32,
    /// Error frames received.
    pub error_frames: u64,
    /// Class bits of the last error frame.
    pub last_error_class: u32,
    /// Replies decoded.
    pub replies: u64,
    /// Frames too short to be replies.
    pub malformed_replies: u64,
    /// Replies from ids not in the motor table.
    pub unknown_replies: u64,
    /// Frames the transports refused.
    pub send_errors: u64,
}

#[derive(Clone, Copy, Debug)]
struct MotorStatus {
    q_rad: f64,
    dq_rad_s: f64,
    tau_nm: f64,
    extra: ReplyExtra,
    last_reply_ns: Option<u64>,
    awaiting_since_ns: Option<u64>,
}

/// Twelve MIT-mode motors and an IMU as a [`RobotIo`]: no detection or remote source.
///
/// `write_command` sends one command frame per motor; `read_state` drains the buses, decodes
/// the replies into joint space and composes the state with the IMU. The state's stamp is the
/// *oldest* of the twelve motors' last reply times and the IMU stamp, so a motor that stops
/// replying freezes the stamp (the supervisor's staleness check trips) and is reported in
/// [`CanHal::health`]. A bus-off bus makes `read_state` fail. Nothing allocates on the normal
/// path.
pub struct CanHal<T, I, C> {
    spec: &'static RobotSpec,
    buses: Vec<T>,
    imu: I,
    clock: C,
    config: CanHalConfig,
    joint_of: Vec<[u8; 256]>,
    status: [MotorStatus; JOINT_COUNT],
    health: CanHealth,
}

const NO_JOINT: u8 = u8::MAX;

impl<T: CanTransport, I: ImuSource, C: Clock> CanHal<T, I, C> {
    /// A backend on `buses` (index = [`MotorConfig::bus`]); the motor table is validated.
    pub fn new(
        spec: &'static RobotSpec,
        config: CanHalConfig,
        buses: Vec<T>,
        imu: I,
        clock: C,
    ) -> Result<Self, CanError> {
        validate_motors(&config.motors, buses.len())?;
        if buses.len() > 32 {
            return Err(CanError::Config {
                joint: 0,
                reason: "at most 32 buses",
            });
        }
        let mut joint_of = vec![[NO_JOINT; 256]; buses.len()];
        for (joint, m) in config.motors.iter().enumerate() {
            joint_of[m.bus][usize::from(m.can_id)] = joint as u8;
        }
        Ok(Self {
            spec,
            buses,
            imu,
            clock,
            config,
            joint_of,
            status: [MotorStatus {
                q_rad: 0.0,
                dq_rad_s: 0.0,
                tau_nm: 0.0,
                extra: ReplyExtra::None,
                last_reply_ns: None,
                awaiting_since_ns: None,
            }; JOINT_COUNT],
            health: CanHealth::default(),
        })
    }

    /// Send `frame_data` to the motor of `joint`, recording that a reply is due.
    fn send_to(&mut self, joint: usize, data: &[u8; 8], now_ns: u64) -> Result<(), CanError> {
        let m = &self.config.motors[joint];
        let frame = CanFrame::new(m.can_id, data).ok_or(CanError::Config {
            joint,
            reason: "CAN id out of range",
        })?;
        match self.buses[m.bus].send(&frame) {
            Ok(()) => {
                self.status[joint].awaiting_since_ns.get_or_insert(now_ns);
                Ok(())
            }
            Err(e) => {
                self.health.send_errors += 1;
                Err(e)
            }
        }
    }

    fn send_special_to_all(&mut self, special: SpecialFrame) -> Result<(), CanError> {
        let now = self.clock.now_ns();
        let mut first_error = None;
        for joint in 0..JOINT_COUNT {
            if let Err(e) = self.send_to(joint, &special.bytes(), now) {
                first_error.get_or_insert(e);
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    /// Send "enter motor mode" to every motor (each replies with its state).
    pub fn enter_motor_mode(&mut self) -> Result<(), CanError> {
        self.send_special_to_all(SpecialFrame::EnterMotorMode)
    }

    /// Send "exit motor mode" to every motor: gate drivers off, the robot goes limp.
    pub fn exit_motor_mode(&mut self) -> Result<(), CanError> {
        self.send_special_to_all(SpecialFrame::ExitMotorMode)
    }

    /// Make the current position of `joint`'s motor its zero (the firmware honours this only
    /// outside motor mode). Calibration only.
    pub fn set_zero(&mut self, joint: usize) -> Result<(), CanError> {
        if joint >= JOINT_COUNT {
            return Err(CanError::Config {
                joint,
                reason: "no such joint",
            });
        }
        let now = self.clock.now_ns();
        self.send_to(joint, &SpecialFrame::SetZero.bytes(), now)
    }

    /// Drain every bus and update the motors' states and the health counters.
    pub fn poll(&mut self) {
        let now = self.clock.now_ns();
        for bus in 0..self.buses.len() {
            loop {
                let event = match self.buses[bus].try_receive() {
                    Ok(Some(event)) => event,
                    Ok(None) => break,
                    Err(_) => {
                        self.health.error_frames += 1;
                        break;
                    }
                };
                match event {
                    CanEvent::Frame(frame) => self.take_reply(bus, &frame, now),
                    CanEvent::ErrorFrame { class } => {
                        self.health.error_frames += 1;
                        self.health.last_error_class = class;
                    }
                    CanEvent::BusOff => self.health.bus_off_mask |= 1 << bus,
                    CanEvent::Restarted => self.health.bus_off_mask &= !(1 << bus),
                }
            }
        }
        for (joint, s) in self.status.iter().enumerate() {
            let late = s
                .awaiting_since_ns
                .is_some_and(|t| now.saturating_sub(t) > self.config.reply_timeout_ns);
            if late {
                self.health.unresponsive_mask |= 1 << joint;
            }
        }
    }

    fn take_reply(&mut self, bus: usize, frame: &CanFrame, now_ns: u64) {
        let data = frame.data();
        if data.len() < 6 {
            self.health.malformed_replies += 1;
            return;
        }
        let joint = self.joint_of[bus][usize::from(data[0])];
        if joint == NO_JOINT {
            self.health.unknown_replies += 1;
            return;
        }
        let joint = usize::from(joint);
        let m = &self.config.motors[joint];
        let Ok(reply) = unpack_reply(data, &m.ranges) else {
            self.health.malformed_replies += 1;
            return;
        };
        let (q, dq, tau) = m.to_joint(&reply);
        let s = &mut self.status[joint];
        s.q_rad = q;
        s.dq_rad_s = dq;
        s.tau_nm = tau;
        s.extra = reply.extra;
        s.last_reply_ns = Some(now_ns);
        s.awaiting_since_ns = None;
        self.health.replies += 1;
        self.health.unresponsive_mask &= !(1 << joint);
    }

    /// Buses and motors as of the last [`Self::poll`] (or `read_state`).
    pub fn health(&self) -> CanHealth {
        self.health
    }

    /// The firmware-specific bytes of `joint`'s last reply (bus voltage, temperature, error).
    pub fn reply_extra(&self, joint: usize) -> Option<ReplyExtra> {
        self.status
            .get(joint)
            .filter(|s| s.last_reply_ns.is_some())
            .map(|s| s.extra)
    }

    /// The last decoded reply of `joint` in joint space: (position, velocity, torque).
    pub fn joint_reply(&self, joint: usize) -> Option<(f64, f64, f64)> {
        let s = self.status.get(joint)?;
        s.last_reply_ns.map(|_| (s.q_rad, s.dq_rad_s, s.tau_nm))
    }
}

impl<T: CanTransport, I: ImuSource, C: Clock> RobotIo for CanHal<T, I, C> {
    fn spec(&self) -> &RobotSpec {
        self.spec
    }

    fn read_state(&mut self) -> Result<LowState, HalError> {
        self.poll();
        if self.health.bus_off_mask != 0 {
            return Err(HalError::Link(LinkFault::CanBusOff {
                bus_mask: self.health.bus_off_mask,
            }));
        }
        let (imu, imu_ns) = self.imu.latest().ok_or(HalError::NoState)?;
        let mut state = LowState::zeroed(imu_ns);
        state.imu = imu;
        for (joint, s) in self.status.iter().enumerate() {
            let reply_ns = s.last_reply_ns.ok_or(HalError::NoState)?;
            state.stamp_ns = state.stamp_ns.min(reply_ns);
            state.joint_position_rad[joint] = s.q_rad;
            state.joint_velocity_rad_s[joint] = s.dq_rad_s;
            state.joint_torque_estimate_nm[joint] = s.tau_nm;
        }
        Ok(state)
    }

    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        let mut frames = [[0u8; 8]; JOINT_COUNT];
        for (joint, frame) in frames.iter_mut().enumerate() {
            let motor = self.config.motors[joint].to_motor(
                command.position_rad[joint],
                command.velocity_rad_s[joint],
                command.kp_nm_rad[joint],
                command.kd_nm_s_rad[joint],
                command.torque_ff_nm[joint],
            );
            *frame = pack_command(&motor, &self.config.motors[joint].ranges).map_err(|e| {
                let field = match e {
                    CanError::NonFinite { field } => field,
                    _ => "command",
                };
                HalError::Link(LinkFault::CommandNotFinite {
                    joint: self.spec.joint_names[joint],
                    field,
                })
            })?;
        }
        let now = self.clock.now_ns();
        let mut failed = 0;
        for (joint, frame) in frames.iter().enumerate() {
            if self.send_to(joint, frame, now).is_err() {
                failed += 1;
            }
        }
        if failed > 0 {
            return Err(HalError::Link(LinkFault::CanFramesNotSent { failed }));
        }
        Ok(())
    }
}
