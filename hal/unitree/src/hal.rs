//! [`UnitreeHal`]: the runtime's side of the Go2's `rt/lowcmd` / `rt/lowstate`.
//!
//! Two threads own the DDS entities; the real-time calls only touch wait-free hand-overs
//! (`dribble_hal::handoff`) and never lock, wait or allocate:
//!
//! * the **receive** thread polls the `LowState_` reader (mio), checks each sample's CRC over its
//!   C layout (a mismatch is counted and the sample ignored), refuses a state with a non-finite
//!   or impossible field (counted), and publishes the latest [`LowState`] stamped with the
//!   receive time in the HAL clock (`CLOCK_MONOTONIC`), and the remote block as
//!   [`RemoteInput`]. When the robot goes silent the stamp stops advancing and the supervisor's
//!   staleness check trips, as on the other backends;
//! * the **send** thread is woken by `write_command` (an unpark: one futex call, no
//!   allocation), converts the latest command to a `LowCmd_` with the CRC filled in and writes
//!   it. Commands that arrive faster than it sends are coalesced: the newest wins.
//!
//! # Taking control
//!
//! Before it returns, [`UnitreeHal::connect`] asks the robot's motion switcher
//! ([`crate::motion_switcher`]) which motion service is active and, with
//! [`UnitreeHalConfig::release_motion_service`], releases it (`ReleaseMode` until `CheckMode`
//! names none, as unitree_sdk2's low-level examples do); without it an active service is a
//! refusal. It then listens to DDS discovery for [`UnitreeHalConfig::discovery_wait_s`] and
//! refuses to run when another participant writes `rt/lowcmd` (two writers of motor commands
//! fight), or, when no motion switcher answered (older firmware, another simulator), the sport
//! service's `rt/sportmodestate` ([`MOTION_SERVICE_TOPICS`]). See the README's "On the real
//! Go2".

use crate::convert::{command_to_lowcmd, lowstate_to_state, remote_from_block};
use crate::dds::{
    DdsConfig, LOWCMD_TOPIC, LOWSTATE_TOPIC, LowCmdWriter, LowStateReader, MOTION_SERVICE_TOPICS,
    UnitreeAdapter, participant, reader_qos, topic, writer_qos,
};
use crate::messages::{LowCmd, LowState as RawState, Message};
use crate::motion_switcher::{MotionSwitcherClient, SwitcherError};
use dribble_hal::clock::monotonic_ns;
use dribble_hal::handoff::{LatestReader, LatestWriter, latest};
use dribble_hal::{HalError, LowCommand, LowState, RemoteInput, RemoteSource, RobotIo, RobotSpec};
use rustdds::mio1::{Events, Interest, Poll, Token};
use rustdds::{DomainParticipant, RTPSEntity};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How the backend reaches the robot.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnitreeHalConfig {
    /// Domain and network interface.
    pub dds: DdsConfig,
    /// A foot is in contact when its raw `foot_force` exceeds this. The Go2's sensor scale is
    /// not documented: calibrate by reading `foot_force` with the feet in the air and standing.
    pub contact_force_threshold: i16,
    /// How long to listen to discovery for another commander before taking control, s.
    pub discovery_wait_s: f64,
    /// Release the robot's active motion service (sport mode) through the motion switcher
    /// before taking control. The robot goes limp when it is released: lay it down first.
    /// `false`: refuse to run while one is active.
    pub release_motion_service: bool,
    /// How long to wait for each motion-switcher answer, s.
    pub motion_switcher_timeout_s: f64,
}

impl Default for UnitreeHalConfig {
    fn default() -> Self {
        Self {
            dds: DdsConfig::default(),
            contact_force_threshold: 20,
            discovery_wait_s: 1.0,
            release_motion_service: true,
            motion_switcher_timeout_s: 1.0,
        }
    }
}

/// Why the backend could not start.
#[derive(Debug, thiserror::Error)]
pub enum UnitreeError {
    /// rustdds refused to create an entity.
    #[error("DDS: {0}")]
    Dds(String),
    /// Another participant commands the robot (or, with no motion switcher, the sport service
    /// runs).
    #[error(
        "another controller is active: participant {participant} writes `{topic}` ({type_name}); \
         stop it (or release sport mode) before taking low-level control"
    )]
    MotionServiceActive {
        /// The topic.
        topic: String,
        /// Its type.
        type_name: String,
        /// The writer's participant GUID prefix.
        participant: String,
    },
    /// The motion switcher names an active service and releasing it is not allowed.
    #[error(
        "motion service \"{name}\" is active and release_motion_service = false; release it \
         (app, remote, or release_motion_service = true with the robot lying down)"
    )]
    ServiceActive {
        /// The active service.
        name: String,
    },
    /// Releasing the active service failed.
    #[error("{0}")]
    Switcher(#[from] SwitcherError),
    /// A thread or poller could not be created.
    #[error("unitree backend I/O: {0}")]
    Io(#[from] std::io::Error),
}

fn dds_error(what: &'static str) -> impl Fn(rustdds::dds::CreateError) -> UnitreeError {
    move |e| UnitreeError::Dds(format!("{what}: {e}"))
}

/// What the motion switcher said when the backend connected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MotionSwitch {
    /// No motion switcher answered (the sport service's state topic was checked instead).
    NoSwitcher,
    /// No motion service was active.
    NoneActive,
    /// This service was active and was released.
    Released(String),
}

/// Ask the motion switcher and release the active service per `config`.
fn take_over_motors(
    participant: &DomainParticipant,
    config: &UnitreeHalConfig,
) -> Result<MotionSwitch, UnitreeError> {
    let timeout = Duration::from_secs_f64(config.motion_switcher_timeout_s.max(0.0));
    let mut client = MotionSwitcherClient::new(participant)?;
    let active = match client.check_mode(timeout) {
        Ok(mode) if mode.name.is_empty() => return Ok(MotionSwitch::NoneActive),
        Ok(mode) => mode.name,
        Err(SwitcherError::NoAnswer { .. }) => return Ok(MotionSwitch::NoSwitcher),
        Err(e) => return Err(e.into()),
    };
    if !config.release_motion_service {
        return Err(UnitreeError::ServiceActive { name: active });
    }
    match client.release_active(timeout, 5, Duration::from_millis(500))? {
        Some(name) => Ok(MotionSwitch::Released(name)),
        None => Ok(MotionSwitch::NoneActive),
    }
}

/// Counters of both threads.
#[derive(Default)]
struct Counters {
    states: AtomicU64,
    crc_errors: AtomicU64,
    malformed: AtomicU64,
    invalid: AtomicU64,
    commands_sent: AtomicU64,
    send_errors: AtomicU64,
}

/// What the backend received, refused and sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UnitreeStats {
    /// `LowState_` samples accepted.
    pub states: u64,
    /// Samples whose CRC did not match (ignored).
    pub crc_errors: u64,
    /// Samples that did not decode (ignored).
    pub malformed: u64,
    /// Samples with a non-finite or impossible field (ignored).
    pub invalid: u64,
    /// `LowCmd_` samples written.
    pub commands_sent: u64,
    /// Writes rustdds refused.
    pub send_errors: u64,
}

/// The Go2 over DDS.
pub struct UnitreeHal {
    spec: &'static RobotSpec,
    state: LatestReader<Option<LowState>>,
    remote: LatestReader<Option<RemoteInput>>,
    command: LatestWriter<Option<LowCommand>>,
    sender: std::thread::Thread,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    motion_switch: MotionSwitch,
    participant: DomainParticipant,
}

impl UnitreeHal {
    /// Join the domain, release (or refuse) an active motion service, refuse beside another
    /// commander, and start both threads.
    pub fn connect(
        spec: &'static RobotSpec,
        config: &UnitreeHalConfig,
    ) -> Result<Self, UnitreeError> {
        let participant = participant(&config.dds).map_err(dds_error("participant"))?;
        let cmd_topic =
            topic::<LowCmd>(&participant, LOWCMD_TOPIC).map_err(dds_error(LOWCMD_TOPIC))?;
        let state_topic =
            topic::<RawState>(&participant, LOWSTATE_TOPIC).map_err(dds_error(LOWSTATE_TOPIC))?;
        let writer: LowCmdWriter = participant
            .create_publisher(&writer_qos())
            .and_then(|p| {
                p.create_datawriter_no_key::<LowCmd, UnitreeAdapter<LowCmd>>(&cmd_topic, None)
            })
            .map_err(dds_error("LowCmd_ writer"))?;
        let reader: LowStateReader = participant
            .create_subscriber(&reader_qos())
            .and_then(|s| {
                s.create_datareader_no_key::<RawState, UnitreeAdapter<RawState>>(&state_topic, None)
            })
            .map_err(dds_error("LowState_ reader"))?;
        let motion_switch = take_over_motors(&participant, config)?;
        let topics: &[&str] = if motion_switch == MotionSwitch::NoSwitcher {
            &MOTION_SERVICE_TOPICS
        } else {
            &[LOWCMD_TOPIC]
        };
        refuse_motion_service(&participant, config.discovery_wait_s, topics)?;

        let (state_w, state) = latest(None);
        let (remote_w, remote) = latest(None);
        let (command, command_r) = latest(None);
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let receiver = Receiver {
            reader,
            state: state_w,
            remote: remote_w,
            contact_force_threshold: config.contact_force_threshold,
            counters: Arc::clone(&counters),
            stop: Arc::clone(&stop),
        };
        let rx = std::thread::Builder::new()
            .name("unitree-receive".into())
            .spawn(move || receiver.run())?;
        let (c, s) = (Arc::clone(&counters), Arc::clone(&stop));
        let tx = std::thread::Builder::new()
            .name("unitree-send".into())
            .spawn(move || send_loop(writer, command_r, &c, &s))?;
        Ok(Self {
            spec,
            state,
            remote,
            command,
            sender: tx.thread().clone(),
            counters,
            stop,
            threads: vec![rx, tx],
            motion_switch,
            participant,
        })
    }

    /// What was received, refused and sent so far.
    pub fn stats(&self) -> UnitreeStats {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let c = &self.counters;
        UnitreeStats {
            states: get(&c.states),
            crc_errors: get(&c.crc_errors),
            malformed: get(&c.malformed),
            invalid: get(&c.invalid),
            commands_sent: get(&c.commands_sent),
            send_errors: get(&c.send_errors),
        }
    }

    /// What the motion switcher said when the backend connected.
    pub fn motion_switch(&self) -> &MotionSwitch {
        &self.motion_switch
    }

    /// The DDS participant (its GUID, discovered peers).
    pub fn participant(&self) -> &DomainParticipant {
        &self.participant
    }
}

impl Drop for UnitreeHal {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.sender.unpark();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Wait `wait_s` for discovery, then fail if a remote participant writes one of `topics`.
fn refuse_motion_service(
    participant: &DomainParticipant,
    wait_s: f64,
    topics: &[&str],
) -> Result<(), UnitreeError> {
    std::thread::sleep(Duration::from_secs_f64(wait_s.max(0.0)));
    let own = participant.guid().prefix;
    let foreign = participant.discovered_writers().into_iter().find(|w| {
        w.writer_proxy.remote_writer_guid.prefix != own
            && topics.contains(&w.publication_topic_data.topic_name.as_str())
    });
    match foreign {
        Some(w) => Err(UnitreeError::MotionServiceActive {
            topic: w.publication_topic_data.topic_name.clone(),
            type_name: w.publication_topic_data.type_name.clone(),
            participant: format!("{:?}", w.writer_proxy.remote_writer_guid.prefix),
        }),
        None => Ok(()),
    }
}

impl RobotIo for UnitreeHal {
    fn spec(&self) -> &RobotSpec {
        self.spec
    }

    fn read_state(&mut self) -> Result<LowState, HalError> {
        self.state.read().0.ok_or(HalError::NoState)
    }

    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        self.command.publish(Some(*command));
        self.sender.unpark();
        Ok(())
    }
}

impl RemoteSource for UnitreeHal {
    fn poll_remote(&mut self) -> Option<RemoteInput> {
        self.remote.fresh()
    }
}

/// The receive thread's state.
struct Receiver {
    reader: LowStateReader,
    state: LatestWriter<Option<LowState>>,
    remote: LatestWriter<Option<RemoteInput>>,
    contact_force_threshold: i16,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
}

/// Samples taken per wake-up at most, so a flood cannot starve the stop flag.
const MAX_SAMPLES_PER_WAKE: usize = 256;

impl Receiver {
    fn run(mut self) {
        let Ok(mut poll) = Poll::new() else { return };
        if poll
            .registry()
            .register(&mut self.reader, Token(0), Interest::READABLE)
            .is_err()
        {
            return;
        }
        let mut events = Events::with_capacity(4);
        while !self.stop.load(Ordering::Relaxed) {
            let _ = poll.poll(&mut events, Some(Duration::from_millis(20)));
            for _ in 0..MAX_SAMPLES_PER_WAKE {
                match self.reader.take_next_sample() {
                    Ok(Some(sample)) => self.accept(&sample.into_value(), monotonic_ns()),
                    Ok(None) => break,
                    Err(_) => bump(&self.counters.malformed),
                }
            }
        }
    }

    fn accept(&mut self, raw: &RawState, received_ns: u64) {
        if !raw.crc_ok() {
            bump(&self.counters.crc_errors);
            return;
        }
        match lowstate_to_state(raw, self.contact_force_threshold, received_ns) {
            Ok(state) => {
                bump(&self.counters.states);
                self.state.publish(Some(state));
                if let Some(remote) = remote_from_block(&raw.wireless_remote, received_ns) {
                    self.remote.publish(Some(remote));
                }
            }
            Err(_) => bump(&self.counters.invalid),
        }
    }
}

fn bump(a: &AtomicU64) {
    a.fetch_add(1, Ordering::Relaxed);
}

/// The send thread: write each new command, park in between.
fn send_loop(
    writer: LowCmdWriter,
    mut command: LatestReader<Option<LowCommand>>,
    counters: &Counters,
    stop: &AtomicBool,
) {
    while !stop.load(Ordering::Relaxed) {
        std::thread::park_timeout(Duration::from_millis(100));
        if let Some(c) = command.fresh() {
            match writer.write(command_to_lowcmd(&c), None) {
                Ok(()) => bump(&counters.commands_sent),
                Err(_) => bump(&counters.send_errors),
            }
        }
    }
}
