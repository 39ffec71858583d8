//! A stand-in for the Go2's motion controller side of `rt/lowcmd` / `rt/lowstate`, for tests
//! and the bench: like the LCM bridge emulator (`dribble_hal_lcm::BridgeEmulator`), for any
//! [`SimulatedRobot`] (the MuJoCo robot in the daemon's bench).
//!
//! Every tick (500 Hz) it takes the newest `LowCmd_` whose CRC matches (others are counted and
//! ignored, as the assumption is that the robot does), applies it with no timeout, advances the
//! robot and publishes a `LowState_` with the CRC filled in. Until the first command the model
//! stands still (its first state is published unchanged) and its time starts with that command,
//! as a robot held by its own controller until the low-level stream starts: the run then begins
//! from the model's initial state however long DDS discovery and the daemon's start-up took, as
//! the in-process simulator's does. Foot contacts are published as a raw
//! `foot_force` of [`CONTACT_FOOT_FORCE`] (0 otherwise), the remote as its 40-byte block.
//!
//! It also serves the motion switcher ([`MotionSwitcherService`]). While a motion service is
//! active ([`Emulator::select_motion_service`]) the robot's own controller owns the motors, so
//! `LowCmd_` samples are counted and not applied.

use crate::convert::{lowcmd_to_command, remote_to_block, state_to_lowstate};
use crate::dds::{
    DdsConfig, LOWCMD_TOPIC, LOWSTATE_TOPIC, LowCmdReader, LowStateWriter, UnitreeAdapter,
    participant, reader_qos, topic, writer_qos,
};
use crate::hal::UnitreeError;
use crate::messages::{LowCmd, LowState as RawState, Message, REMOTE_LEN};
use crate::motion_switcher::MotionSwitcherService;
use dribble_hal::SimulatedRobot;
use dribble_hal::emulation::{EmulatorThread, RobotSideEmulator};
use dribble_hal::{LowCommand, RemoteInput};
use rustdds::DomainParticipant;

/// Raw `foot_force` of a foot in contact.
pub const CONTACT_FOOT_FORCE: i16 = 300;
/// The emulator's tick rate (the SDK examples' 2 ms loop).
pub const EMULATOR_RATE_HZ: u32 = 500;

/// What the emulator received.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Commands applied.
    pub commands: u64,
    /// Commands with a wrong CRC (ignored).
    pub crc_errors: u64,
    /// Samples that did not decode.
    pub malformed: u64,
    /// Commands received while a motion service owned the motors (not applied).
    pub while_service_active: u64,
}

/// The emulated robot side.
pub struct Emulator<R> {
    robot: R,
    reader: LowCmdReader,
    writer: LowStateWriter,
    command: Option<LowCommand>,
    /// Emulator time of the first command: the model's time zero.
    model_start_ns: Option<u64>,
    remote: [u8; REMOTE_LEN],
    last_command: Option<LowCmd>,
    stats: EmulatorStats,
    service: MotionSwitcherService,
    _participant: DomainParticipant,
}

impl<R: SimulatedRobot> Emulator<R> {
    /// An emulator for `robot` in `dds`'s domain.
    pub fn new(robot: R, dds: &DdsConfig) -> Result<Self, UnitreeError> {
        let dds_error = |what: &str| {
            let what = what.to_string();
            move |e: rustdds::dds::CreateError| UnitreeError::Dds(format!("{what}: {e}"))
        };
        let participant = participant(dds).map_err(dds_error("participant"))?;
        let cmd_topic =
            topic::<LowCmd>(&participant, LOWCMD_TOPIC).map_err(dds_error(LOWCMD_TOPIC))?;
        let state_topic =
            topic::<RawState>(&participant, LOWSTATE_TOPIC).map_err(dds_error(LOWSTATE_TOPIC))?;
        let reader = participant
            .create_subscriber(&reader_qos())
            .and_then(|s| {
                s.create_datareader_no_key::<LowCmd, UnitreeAdapter<LowCmd>>(&cmd_topic, None)
            })
            .map_err(dds_error("LowCmd_ reader"))?;
        let writer = participant
            .create_publisher(&writer_qos())
            .and_then(|p| {
                p.create_datawriter_no_key::<RawState, UnitreeAdapter<RawState>>(&state_topic, None)
            })
            .map_err(dds_error("LowState_ writer"))?;
        let service = MotionSwitcherService::new(&participant, None)?;
        Ok(Self {
            robot,
            reader,
            writer,
            command: None,
            model_start_ns: None,
            remote: [0; REMOTE_LEN],
            last_command: None,
            stats: EmulatorStats::default(),
            service,
            _participant: participant,
        })
    }

    /// The robot model.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// What was received so far.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// The last `LowCmd_` applied, as received.
    pub fn last_command(&self) -> Option<LowCmd> {
        self.last_command
    }

    /// Start motion service `name` (as the robot boots into sport mode "normal"), or none.
    pub fn select_motion_service(&mut self, name: Option<&str>) {
        let parameter = name.map_or(String::new(), |n| {
            serde_json::json!({"name": n}).to_string()
        });
        let api_id = if name.is_some() {
            crate::motion_switcher::API_SELECT_MODE
        } else {
            crate::motion_switcher::API_RELEASE_MODE
        };
        self.service.answer(&crate::motion_switcher::ApiRequest {
            api_id,
            parameter,
            ..Default::default()
        });
    }

    /// The active motion service.
    pub fn motion_service(&self) -> Option<&str> {
        self.service.active()
    }

    /// Set the remote-controller input published in `wireless_remote`.
    pub fn set_remote(&mut self, remote: &RemoteInput) {
        self.remote = remote_to_block(remote);
    }

    /// One tick at emulator time `t_ns`: take the newest valid command, apply it and advance the
    /// model (which starts with the first command), and publish the state when `publish` is set.
    pub fn tick(&mut self, t_ns: u64, publish: bool) {
        self.service.serve();
        self.drain_commands();
        if let Some(command) = self.command {
            let start_ns = *self.model_start_ns.get_or_insert(t_ns);
            self.robot.apply(&command);
            self.robot.step_to(t_ns - start_ns);
        }
        if publish {
            let state = self.robot.state();
            let force = state.foot_contact.map_or([0; 4], |c| {
                c.map(|on| if on { CONTACT_FOOT_FORCE } else { 0 })
            });
            let raw = state_to_lowstate(&state, force, &self.remote, (t_ns / 1_000_000) as u32);
            // A full send queue loses this state, as UDP would; the next tick sends another.
            let _ = self.writer.write(raw, None);
        }
    }

    fn drain_commands(&mut self) {
        for _ in 0..256 {
            match self.reader.take_next_sample() {
                Ok(Some(sample)) => {
                    let cmd = sample.into_value();
                    if self.service.active().is_some() {
                        self.stats.while_service_active += 1;
                    } else if cmd.crc_ok() {
                        self.command = Some(lowcmd_to_command(&cmd));
                        self.last_command = Some(cmd);
                        self.stats.commands += 1;
                    } else {
                        self.stats.crc_errors += 1;
                    }
                }
                Ok(None) => break,
                Err(_) => self.stats.malformed += 1,
            }
        }
    }
}

/// An emulator running on its own thread at [`EMULATOR_RATE_HZ`], in real time.
pub type EmulatorHandle<R> = EmulatorThread<Emulator<R>>;

impl<R: SimulatedRobot + Send + 'static> RobotSideEmulator for Emulator<R> {
    type Robot = R;
    fn robot(&self) -> &R {
        Emulator::robot(self)
    }
    /// A full send queue loses a state, as UDP would; nothing to count.
    type PublishError = std::convert::Infallible;
    fn tick(&mut self, t_ns: u64, publish: bool) -> Result<(), Self::PublishError> {
        Emulator::tick(self, t_ns, publish);
        Ok(())
    }
    fn set_remote(&mut self, remote: &RemoteInput) {
        Emulator::set_remote(self, remote);
    }
}

impl<R: SimulatedRobot + Send + 'static> Emulator<R> {
    /// Run on a thread, ticking every 2 ms with emulator time = time since start.
    pub fn spawn(self) -> Result<EmulatorHandle<R>, UnitreeError> {
        Ok(EmulatorThread::spawn(
            self,
            "unitree-emulator",
            EMULATOR_RATE_HZ,
        )?)
    }
}
