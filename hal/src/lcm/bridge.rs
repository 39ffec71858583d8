//! A stand-in for walk-these-ways' `lcm_position` bridge, for tests and the bench.
//!
//! Like the real bridge it publishes `leg_control_data`, `state_estimator_data` and
//! `rc_command` every tick (500 Hz), applies the latest `pd_plustau_targets` with no timeout,
//! and until the first command arrives holds the pose it measured first, with kp 20 and kd 0.5.
//! The robot behind it is anything implementing [`SimulatedRobot`].

use super::LcmError;
use super::LcmMessage;
use super::convert::{command_from_lcm, monotonic_ns, remote_to_lcm, state_to_lcm};
use super::hal::LcmChannels;
use super::messages::{LegControlData, PdTauTargets, RcCommand, StateEstimator};
use super::reassembly::{Reassembler, ReassemblyConfig};
use super::transport::{LcmSocket, LcmUrl};
use crate::SimulatedRobot;
use crate::types::{LowCommand, RemoteInput};
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

/// Gains the bridge holds the start-up pose with (walk-these-ways `lcm_position.cpp`).
pub const HOLD_KP_NM_RAD: f64 = 20.0;
/// See [`HOLD_KP_NM_RAD`].
pub const HOLD_KD_NM_S_RAD: f64 = 0.5;
/// The foot force the emulator reports for a foot in contact (walk-these-ways counts a force
/// above 200 as contact); 0 otherwise.
pub const CONTACT_FOOT_FORCE: f32 = 300.0;
/// SCHED_FIFO priority of a spawned bridge thread when permitted: above the runtime's tasks
/// (49 and below), as the robot side is never late because of the controller.
pub const BRIDGE_FIFO_PRIORITY: i32 = 60;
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

/// Shared between a running bridge thread and its handle.
struct BridgeControl {
    stop: AtomicBool,
    publishing: AtomicBool,
    ticks: AtomicU64,
    publish_errors: AtomicU64,
    remote: Mutex<Option<RemoteInput>>,
}

/// A bridge running on its own thread at [`BRIDGE_RATE_HZ`], in real time.
pub struct BridgeHandle<R> {
    control: Arc<BridgeControl>,
    thread: Option<JoinHandle<BridgeEmulator<R>>>,
}

impl<R: SimulatedRobot + Send + 'static> BridgeEmulator<R> {
    /// Run the bridge on a thread, ticking every 2 ms with model time = time since start.
    pub fn spawn(self) -> Result<BridgeHandle<R>, LcmError> {
        let control = Arc::new(BridgeControl {
            stop: AtomicBool::new(false),
            publishing: AtomicBool::new(true),
            ticks: AtomicU64::new(0),
            publish_errors: AtomicU64::new(0),
            remote: Mutex::new(None),
        });
        let shared = Arc::clone(&control);
        let mut bridge = self;
        let thread = std::thread::Builder::new()
            .name("lcm-bridge".into())
            .spawn(move || {
                // The robot's bridge is a real-time process; on a bench host the emulator takes
                // SCHED_FIFO when permitted so host load does not stall the emulated robot
                // (without the permission it runs as a normal thread).
                let param = libc::sched_param {
                    sched_priority: BRIDGE_FIFO_PRIORITY,
                };
                // SAFETY: `param` is a valid sched_param; pid 0 is this thread.
                let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
                let period_ns = 1_000_000_000 / u64::from(BRIDGE_RATE_HZ);
                let start = monotonic_ns();
                let mut next = start;
                while !shared.stop.load(Ordering::Relaxed) {
                    if let Some(remote) = shared
                        .remote
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .take()
                    {
                        bridge.set_remote(remote);
                    }
                    let publish = shared.publishing.load(Ordering::Relaxed);
                    if bridge.tick(next - start, publish).is_err() {
                        shared.publish_errors.fetch_add(1, Ordering::Relaxed);
                    }
                    shared.ticks.fetch_add(1, Ordering::Relaxed);
                    next += period_ns;
                    let now = monotonic_ns();
                    if next > now {
                        std::thread::sleep(Duration::from_nanos(next - now));
                    } else {
                        next = now;
                    }
                }
                bridge
            })?;
        Ok(BridgeHandle {
            control,
            thread: Some(thread),
        })
    }
}

impl<R> BridgeHandle<R> {
    /// Stop or resume publishing state (the model keeps running): a dead-link test.
    pub fn set_publishing(&self, on: bool) {
        self.control.publishing.store(on, Ordering::Relaxed);
    }

    /// Publish `remote` on `rc_command` from the next tick on.
    pub fn set_remote(&self, remote: RemoteInput) {
        *self
            .control
            .remote
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(remote);
    }

    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.control.ticks.load(Ordering::Relaxed)
    }

    /// Ticks whose publishing failed (e.g. a full socket buffer); the bridge keeps running.
    pub fn publish_errors(&self) -> u64 {
        self.control.publish_errors.load(Ordering::Relaxed)
    }

    /// Stop the thread and return the bridge (to inspect the robot); an error if the thread
    /// panicked.
    pub fn stop(mut self) -> Result<BridgeEmulator<R>, LcmError> {
        self.control.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(bridge)) => Ok(bridge),
            _ => Err(LcmError::Thread),
        }
    }
}

impl<R> Drop for BridgeHandle<R> {
    fn drop(&mut self) {
        self.control.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
