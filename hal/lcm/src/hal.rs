//! [`LcmHal`]: the runtime's side of the walk-these-ways `lcm_position` bridge.
//!
//! A receive thread owns the socket's receive half, reassembles and decodes messages and hands
//! the results to the real-time side through wait-free structures ([`dribble_hal::handoff`]): the
//! latest composed [`LowState`], the latest [`RemoteInput`] and a bounded queue of ball
//! detections. The real-time calls (`read_state`, `write_command`, `poll_*`) never lock, never
//! wait for the thread and never allocate on their normal path.
//!
//! The state is stamped with the receive time in the HAL clock (`CLOCK_MONOTONIC` ns), taking
//! the *older* of the two messages it is composed from (`leg_control_data` and
//! `state_estimator_data`), so if either stream stops the stamp stops advancing and the
//! supervisor's staleness check trips.

use super::LcmError;
use super::LcmMessage;
use super::convert::{command_to_lcm, detection_from_lcm, remote_from_lcm, state_from_lcm};
use super::messages::{
    BallDetectionMessage, LegControlData, PdTauTargets, RcCommand, StateEstimator,
};
use super::reassembly::ReassemblyConfig;
use super::receiver::ReceiverThread;
use super::traffic::{TrafficCounts, TrafficLog, TrafficTap};
use super::transport::{LcmSocket, LcmUrl};
use dribble_hal::clock::monotonic_ns;
use dribble_hal::handoff::{
    LatestReader, LatestWriter, QueueConsumer, QueueProducer, latest, queue,
};
use dribble_hal::types::{
    BallDetection, CameraId, HalError, LinkFault, LowCommand, LowState, RemoteInput,
};
use dribble_hal::{DetectionSource, RemoteSource, RobotIo, RobotSpec};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Detections buffered between the receive thread and the real-time loop.
const DETECTION_QUEUE_LEN: usize = 64;

/// Channel names; the defaults are walk-these-ways'.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LcmChannels {
    /// Commands to the bridge (`pd_plustau_targets`).
    pub command: String,
    /// Joint state from the bridge (`leg_control_data`).
    pub leg_control: String,
    /// IMU and foot forces from the bridge (`state_estimator_data`).
    pub state_estimator: String,
    /// Remote controller from the bridge (`rc_command`).
    pub rc_command: String,
    /// Ball detections from the external detector (`ball_detection`, the project's own).
    pub ball_detection: String,
}

impl Default for LcmChannels {
    fn default() -> Self {
        Self {
            command: "pd_plustau_targets".into(),
            leg_control: "leg_control_data".into(),
            state_estimator: "state_estimator_data".into(),
            rc_command: "rc_command".into(),
            ball_detection: "ball_detection".into(),
        }
    }
}

/// How to reach the bridge.
#[derive(Clone, Debug, PartialEq)]
pub struct LcmHalConfig {
    /// The LCM provider (deployment: [`DEFAULT_URL`](super::DEFAULT_URL)).
    pub url: LcmUrl,
    /// Channel names.
    pub channels: LcmChannels,
    /// Foot force above which a foot counts as in contact (walk-these-ways: 200).
    pub contact_force_threshold: f32,
    /// Limits for fragmented messages.
    pub reassembly: ReassemblyConfig,
    /// Record the traffic (sent and received) into this LCM log file.
    pub traffic_log: Option<PathBuf>,
}

impl LcmHalConfig {
    /// The walk-these-ways channels on `url`.
    pub fn new(url: LcmUrl) -> Self {
        Self {
            url,
            channels: LcmChannels::default(),
            contact_force_threshold: 200.0,
            reassembly: ReassemblyConfig::default(),
            traffic_log: None,
        }
    }
}

/// Counters of the receive side, written by the receive thread.
#[derive(Default)]
struct Counters {
    ignored: AtomicU64,
    leg_control: AtomicU64,
    state_estimator: AtomicU64,
    rc_command: AtomicU64,
    detections: AtomicU64,
    detections_lost: AtomicU64,
}

/// A snapshot of what the LCM backend received and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LcmStats {
    /// Datagrams received from an accepted sender.
    pub datagrams: u64,
    /// Datagrams or messages that did not parse or decode (dropped).
    pub malformed: u64,
    /// Datagrams lost before parsing: kernel receive-queue overflow, oversized fragments,
    /// partial messages evicted or inconsistent.
    pub dropped: u64,
    /// Datagrams from senders other than the configured peers (dropped unread).
    pub foreign: u64,
    /// Messages on channels this backend does not use.
    pub ignored: u64,
    /// `leg_control_data` messages decoded.
    pub leg_control: u64,
    /// `state_estimator_data` messages decoded.
    pub state_estimator: u64,
    /// `rc_command` messages decoded.
    pub rc_command: u64,
    /// Ball detections decoded.
    pub detections: u64,
    /// Detections missing according to the detector's sequence numbers.
    pub detections_lost: u64,
    /// Detections dropped because the real-time side did not poll them in time.
    pub detections_overflowed: u64,
    /// Receive errors of the socket.
    pub socket_errors: u64,
    /// Commands that could not be sent.
    pub send_errors: u64,
    /// The traffic log's counts, when one is recorded.
    pub traffic: Option<TrafficCounts>,
}

/// The robot behind an `lcm_position`-style bridge.
pub struct LcmHal {
    spec: &'static RobotSpec,
    socket: LcmSocket,
    command_channel: String,
    command_buf: [u8; PdTauTargets::ENCODED_LEN],
    state: LatestReader<Option<LowState>>,
    remote: LatestReader<Option<RemoteInput>>,
    detections: QueueConsumer<BallDetection, DETECTION_QUEUE_LEN>,
    counters: Arc<Counters>,
    send_errors: u64,
    receiver: ReceiverThread,
    /// Declared after the receiver, so that it stops (and is recorded) first.
    traffic: Option<(TrafficLog, TrafficTap)>,
}

impl LcmHal {
    /// Open the sockets and start the receive thread.
    pub fn connect(spec: &'static RobotSpec, config: LcmHalConfig) -> Result<Self, LcmError> {
        let socket = LcmSocket::open(&config.url)?;
        let (state_w, state) = latest(None);
        let (remote_w, remote) = latest(None);
        let (detections_w, detections) = queue(BallDetection {
            capture_stamp_ns: 0,
            camera: CameraId::Front,
            center_px: [0.0; 2],
            diameter_px: 0.0,
            confidence: 0.0,
        });
        let counters = Arc::new(Counters::default());
        let mut dispatcher = Dispatcher {
            channels: config.channels.clone(),
            contact_force_threshold: config.contact_force_threshold,
            state: state_w,
            remote: remote_w,
            detections: detections_w,
            counters: Arc::clone(&counters),
            legs: None,
            imu: None,
            last_detection_seq: None,
        };
        let (traffic, mut received_tap) = match &config.traffic_log {
            Some(path) => {
                let (log, sent, received) = TrafficLog::create(path)?;
                (Some((log, sent)), Some(received))
            }
            None => (None, None),
        };
        let receiver = ReceiverThread::spawn(
            "lcm-receive",
            socket.receiver()?,
            socket.peers().clone(),
            config.reassembly,
            move |channel, payload, received_ns| {
                if let Some(tap) = received_tap.as_mut() {
                    tap.record(channel, payload, received_ns);
                }
                dispatcher.dispatch(channel, payload, received_ns)
            },
        )?;
        Ok(Self {
            spec,
            socket,
            command_channel: config.channels.command,
            command_buf: [0; PdTauTargets::ENCODED_LEN],
            state,
            remote,
            detections,
            counters,
            send_errors: 0,
            receiver,
            traffic,
        })
    }

    /// The local address the backend receives on (useful with an ephemeral unicast port).
    pub fn local_addr(&self) -> Result<std::net::SocketAddr, LcmError> {
        self.socket.local_addr()
    }

    /// What was received and dropped so far.
    pub fn stats(&self) -> LcmStats {
        let (c, link) = (&self.counters, self.receiver.counters());
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LcmStats {
            datagrams: get(&link.datagrams),
            malformed: get(&link.malformed),
            dropped: get(&link.dropped),
            foreign: get(&link.foreign),
            ignored: get(&c.ignored),
            leg_control: get(&c.leg_control),
            state_estimator: get(&c.state_estimator),
            rc_command: get(&c.rc_command),
            detections: get(&c.detections),
            detections_lost: get(&c.detections_lost),
            detections_overflowed: self.detections.dropped(),
            socket_errors: get(&link.socket_errors),
            send_errors: self.send_errors,
            traffic: self.traffic.as_ref().map(|(log, _)| log.counts()),
        }
    }
}

impl RobotIo for LcmHal {
    fn spec(&self) -> &RobotSpec {
        self.spec
    }

    fn read_state(&mut self) -> Result<LowState, HalError> {
        self.state.read().0.ok_or(HalError::NoState)
    }

    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        let now_ns = monotonic_ns();
        let message = command_to_lcm(command, (now_ns / 1000) as i64);
        let sent = message.encode(&mut self.command_buf).and_then(|n| {
            self.socket
                .publish(&self.command_channel, &self.command_buf[..n])?;
            if let Some((_, tap)) = self.traffic.as_mut() {
                tap.record(&self.command_channel, &self.command_buf[..n], now_ns);
            }
            Ok(())
        });
        sent.map_err(|e| {
            self.send_errors += 1;
            HalError::Link(LinkFault::LcmPublish {
                kind: match e {
                    LcmError::Io(io) => io.kind(),
                    _ => std::io::ErrorKind::InvalidData,
                },
            })
        })
    }
}

impl DetectionSource for LcmHal {
    fn poll_detection(&mut self) -> Option<BallDetection> {
        self.detections.pop()
    }
}

impl RemoteSource for LcmHal {
    fn poll_remote(&mut self) -> Option<RemoteInput> {
        self.remote.fresh()
    }
}

/// What the receive thread decodes messages into.
struct Dispatcher {
    channels: LcmChannels,
    contact_force_threshold: f32,
    state: LatestWriter<Option<LowState>>,
    remote: LatestWriter<Option<RemoteInput>>,
    detections: QueueProducer<BallDetection, DETECTION_QUEUE_LEN>,
    counters: Arc<Counters>,
    legs: Option<(LegControlData, u64)>,
    imu: Option<(StateEstimator, u64)>,
    last_detection_seq: Option<i64>,
}

impl Dispatcher {
    fn publish_state(&mut self) {
        if let (Some((legs, legs_ns)), Some((imu, imu_ns))) = (&self.legs, &self.imu) {
            let stamp_ns = (*legs_ns).min(*imu_ns);
            let state = state_from_lcm(legs, imu, self.contact_force_threshold, stamp_ns);
            self.state.publish(Some(state));
        }
    }

    /// Decode one message by channel; false when it does not decode.
    fn dispatch(&mut self, channel: &str, payload: &[u8], received_ns: u64) -> bool {
        let bump = |a: &AtomicU64| {
            a.fetch_add(1, Ordering::Relaxed);
        };
        if channel == self.channels.leg_control {
            let Ok(m) = LegControlData::decode(payload) else {
                return false;
            };
            bump(&self.counters.leg_control);
            self.legs = Some((m, received_ns));
            self.publish_state();
        } else if channel == self.channels.state_estimator {
            let Ok(m) = StateEstimator::decode(payload) else {
                return false;
            };
            bump(&self.counters.state_estimator);
            self.imu = Some((m, received_ns));
            self.publish_state();
        } else if channel == self.channels.rc_command {
            let Ok(m) = RcCommand::decode(payload) else {
                return false;
            };
            bump(&self.counters.rc_command);
            self.remote.publish(Some(remote_from_lcm(&m, received_ns)));
        } else if channel == self.channels.ball_detection {
            let Ok(m) = BallDetectionMessage::decode(payload) else {
                return false;
            };
            let Some(detection) = detection_from_lcm(&m) else {
                return false;
            };
            bump(&self.counters.detections);
            if let Some(previous) = self.last_detection_seq {
                let gap = m.sequence.wrapping_sub(previous).wrapping_sub(1);
                if gap > 0 {
                    self.counters
                        .detections_lost
                        .fetch_add(gap as u64, Ordering::Relaxed);
                }
            }
            self.last_detection_seq = Some(m.sequence);
            self.detections.push(detection);
        } else {
            bump(&self.counters.ignored);
        }
        true
    }
}
