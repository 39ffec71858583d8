//! A stand-in for walk-these-ways' `lcm_position` bridge, for tests and the bench.
//!
//! Like the real bridge it publishes `leg_control_data`, `state_estimator_data` and
//! `rc_command` every tick (500 Hz), applies the latest `pd_plustau_targets` with no timeout,
//! and until the first command arrives holds the pose it measured first, with kp 20 and kd 0.5.
//! The robot behind it is anything implementing [`SimulatedRobot`].

use super::LcmError;
use super::LcmMessage;
use super::convert::{command_from_lcm, remote_to_lcm, state_to_lcm};
use super::hal::LcmChannels;
use super::messages::{LegControlData, PdTauTargets, RcCommand, StateEstimator};
use super::reassembly::{Reassembler, ReassemblyConfig};
use super::transport::{LcmSocket, LcmUrl};
use dribble_hal::SimulatedRobot;
use dribble_hal::emulation::{EmulatorThread, RobotSideEmulator};
use dribble_hal::types::{LowCommand, RemoteInput};
use std::net::UdpSocket;

/// Gains the bridge holds the start-up pose with (walk-these-ways `lcm_position.cpp`).
pub const HOLD_KP_NM_RAD: f64 = 20.0;
/// See [`HOLD_KP_NM_RAD`].
pub const HOLD_KD_NM_S_RAD: f64 = 0.5;
/// The foot force the emulator reports for a foot in contact (walk-these-ways counts a force
/// above 200 as contact); 0 otherwise.
pub const CONTACT_FOOT_FORCE: f32 = 300.0;
/// The bridge's control rate.
pub const BRIDGE_RATE_HZ: u32 = 500;

/// The bridge: one LCM socket, a robot, the latest command.
pub struct BridgeEmulator<R> {
    robot: R,
    socket: LcmSocket,
    receiver: UdpSocket,
    reassembler: Reassembler,
    channels: LcmChannels,
    recv_buf: Box<[u8]>,
    legs_buf: [u8; LegControlData::ENCODED_LEN],
    imu_buf: [u8; StateEstimator::ENCODED_LEN],
    rc_buf: [u8; RcCommand::ENCODED_LEN],
    command: Option<LowCommand>,
    hold: Option<LowCommand>,
    remote: RemoteInput,
    commands_received: u64,
}

impl<R: SimulatedRobot> BridgeEmulator<R> {
    /// A bridge for `robot` on `url` (unicast in tests) with the given channel names.
    pub fn new(robot: R, url: &LcmUrl, channels: LcmChannels) -> Result<Self, LcmError> {
        let socket = LcmSocket::open(url)?;
        let receiver = socket.receiver()?;
        receiver.set_nonblocking(true)?;
        Ok(Self {
            robot,
            socket,
            receiver,
            reassembler: Reassembler::new(ReassemblyConfig::default()),
            channels,
            recv_buf: vec![0u8; 65_536].into_boxed_slice(),
            legs_buf: [0; LegControlData::ENCODED_LEN],
            imu_buf: [0; StateEstimator::ENCODED_LEN],
            rc_buf: [0; RcCommand::ENCODED_LEN],
            command: None,
            hold: None,
            remote: RemoteInput::default(),
            commands_received: 0,
        })
    }

    /// The robot model.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// The local address the bridge receives commands on.
    pub fn local_addr(&self) -> Result<std::net::SocketAddr, LcmError> {
        self.socket.local_addr()
    }

    /// Commands received so far.
    pub fn commands_received(&self) -> u64 {
        self.commands_received
    }

    /// The command being applied: the latest received, else the start-up hold.
    pub fn active_command(&self) -> Option<LowCommand> {
        self.command.or(self.hold)
    }

    /// Set the remote-controller input published on `rc_command`.
    pub fn set_remote(&mut self, remote: RemoteInput) {
        self.remote = remote;
    }

    /// One control tick at model time `t_ns`: take the latest command, apply it (or hold the
    /// first measured pose), advance the model, and publish the state when `publish` is set.
    pub fn tick(&mut self, t_ns: u64, publish: bool) -> Result<(), LcmError> {
        self.drain_commands();
        let command = match self.command {
            Some(c) => c,
            None => *self.hold.get_or_insert_with(|| {
                LowCommand::hold(
                    self.robot.state().joint_position_rad,
                    HOLD_KP_NM_RAD,
                    HOLD_KD_NM_S_RAD,
                )
            }),
        };
        self.robot.apply(&command);
        self.robot.step_to(t_ns);
        if publish {
            let state = self.robot.state();
            let timestamp_us = (t_ns / 1000) as i64;
            let foot_force = state.foot_contact.map_or([0.0; 4], |c| {
                c.map(|on| if on { CONTACT_FOOT_FORCE } else { 0.0 })
            });
            let (legs, imu) = state_to_lcm(&state, foot_force, timestamp_us);
            let rc = remote_to_lcm(&self.remote, 0);
            let n = legs.encode(&mut self.legs_buf)?;
            self.socket
                .publish(&self.channels.leg_control, &self.legs_buf[..n])?;
            let n = imu.encode(&mut self.imu_buf)?;
            self.socket
                .publish(&self.channels.state_estimator, &self.imu_buf[..n])?;
            let n = rc.encode(&mut self.rc_buf)?;
            self.socket
                .publish(&self.channels.rc_command, &self.rc_buf[..n])?;
        }
        Ok(())
    }

    fn drain_commands(&mut self) {
        while let Ok((len, sender)) = self.receiver.recv_from(&mut self.recv_buf) {
            let Ok(Some(message)) = self.reassembler.push(sender, &self.recv_buf[..len]) else {
                continue;
            };
            if message.channel != self.channels.command {
                continue;
            }
            if let Ok(m) = PdTauTargets::decode(message.payload) {
                self.command = Some(command_from_lcm(&m));
                self.commands_received += 1;
            }
        }
    }
}

/// A bridge running on its own thread at [`BRIDGE_RATE_HZ`], in real time.
pub type BridgeHandle<R> = EmulatorThread<BridgeEmulator<R>>;

impl<R: SimulatedRobot + Send + 'static> RobotSideEmulator for BridgeEmulator<R> {
    type Robot = R;
    fn robot(&self) -> &R {
        BridgeEmulator::robot(self)
    }
    type PublishError = LcmError;
    fn tick(&mut self, t_ns: u64, publish: bool) -> Result<(), LcmError> {
        BridgeEmulator::tick(self, t_ns, publish)
    }
    fn set_remote(&mut self, remote: &RemoteInput) {
        BridgeEmulator::set_remote(self, *remote);
    }
}

impl<R: SimulatedRobot + Send + 'static> BridgeEmulator<R> {
    /// Run the bridge on a thread, ticking every 2 ms with model time = time since start.
    pub fn spawn(self) -> Result<BridgeHandle<R>, LcmError> {
        Ok(EmulatorThread::spawn(self, "lcm-bridge", BRIDGE_RATE_HZ)?)
    }
}
