//! The daemon's configuration: one TOML file (`dribble-rt run --config FILE`) that says which
//! robot backend to drive and everything else the daemon needs.
//!
//! The file is the serialisation of [`DaemonConfig`]: every field has a default, unknown keys
//! are errors (named with line and column), and the same structure, written as JSON into the
//! telemetry log's header, is what `dribble-rt replay` re-runs. Examples, one per backend, are
//! in `runtime/config/` (`sim.toml`, `lcm.toml`, `can.toml`).
//!
//! ```toml
//! robot = "go2"               # "go2" | "go1"
//! hal = "sim"                 # "sim" | "lcm" | "can" | "unitree"
//! skills_dir = "skills/go2"
//! telemetry_path = "out/telemetry.log"
//! duration_s = 30.0           # or "until_stopped"
//! passive_s = 0.5             # or "operator"
//! [sim]
//! terrain = "course"
//! seed = 1
//! ```
//!
//! # How long, and when to stand up
//!
//! `duration_s` is a number of seconds or `"until_stopped"` (SIGINT / SIGTERM, the control
//! socket); `passive_s` is the time in Passive before the daemon itself requests the stand-up,
//! or `"operator"`: wait for the remote controller, the control socket or a test harness.
//! Omitted, they take the backend's default: on the simulator 30 s and 0.5 s (a bench run
//! ends by itself), on the hardware backends (`lcm`, `can`) `"until_stopped"` and
//! `"operator"` — a robot never stands up, and never stops, on a default. Whatever ends a run
//! (the duration, a signal) starts the same stop sequence: Damping for `stop_damping_s`, then
//! one period of Passive (zero gains) as the last command, then the logs are flushed.
//!
//! # The robot, and builds without the simulator
//!
//! `robot` names the robot once, at the top: its spec (joint order and limits, default pose)
//! for every backend and the robot the skill packages must be built for. The `[sim]` section
//! only exists in builds with the simulator (the `sim` feature); an onboard build (no default
//! features, no MuJoCo linked) refuses it, and refuses the backends that need a simulated robot
//! behind them (`hal = "sim"`, the emulated LCM bridge and Go2, the simulated CAN bus), by name.
//!
//! # Values
//!
//! Every number is checked against an allowed range when the file is read (see
//! [`validate`]); an error names the file, line and column, the field and the range. NaN and
//! infinities are refused anywhere in the file.
//!
//! # Clocks
//!
//! `hal = "sim"` and `hal = "can"` with the simulated bus run in virtual time unless
//! `realtime = true` (the hardware-in-the-loop mode: the wall clock paces the loop and the
//! simulator is advanced to the wall time every period). `hal = "lcm"`, `hal = "unitree"` and
//! `hal = "can"` on SocketCAN always run on the wall clock: the robot (or the emulated bridge
//! or robot on its own thread) moves in real time whatever the daemon does.

use crate::supervisor::SupervisorConfig;
use dribble_estimators::{BallEstimatorConfig, BodyEstimatorConfig};
use dribble_hal::RobotKind;
use dribble_hal_can::MotorConfig;
use dribble_hal_lcm::{DEFAULT_URL, LcmChannels};
#[cfg(feature = "sim")]
use dribble_hal_sim::SimConfig;
use dribble_hal_unitree::{DdsConfig, UnitreeHalConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub mod validate;

pub use validate::Invalid;

/// How long a run lasts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RunLength {
    /// This long on the daemon's clock, s (then the stop sequence).
    Seconds(f64),
    /// Until a signal or the control socket stops it.
    UntilStopped,
}

impl From<f64> for RunLength {
    fn from(seconds: f64) -> Self {
        RunLength::Seconds(seconds)
    }
}

/// When the daemon leaves Passive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StandUpTrigger {
    /// The daemon itself requests the stand-up this long after start, s.
    AfterSeconds(f64),
    /// Only an operator's request (remote controller, control socket) stands the robot up.
    Operator,
}

impl From<f64> for StandUpTrigger {
    fn from(seconds: f64) -> Self {
        StandUpTrigger::AfterSeconds(seconds)
    }
}

impl StandUpTrigger {
    /// The time of the daemon's own stand-up request, s (`None`: the operator's).
    pub fn after_s(self) -> Option<f64> {
        match self {
            StandUpTrigger::AfterSeconds(s) => Some(s),
            StandUpTrigger::Operator => None,
        }
    }
}

/// A number of seconds, or one word: the TOML (and JSON) form of [`RunLength`] and
/// [`StandUpTrigger`].
macro_rules! seconds_or_word {
    ($ty:ident, $seconds:ident, $word_variant:ident, $word:literal) => {
        impl Serialize for $ty {
            fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                match *self {
                    $ty::$seconds(s) => serializer.serialize_f64(s),
                    $ty::$word_variant => serializer.serialize_str($word),
                }
            }
        }

        impl<'de> Deserialize<'de> for $ty {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct Visitor;
                impl serde::de::Visitor<'_> for Visitor {
                    type Value = $ty;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        write!(f, "a number of seconds or \"{}\"", $word)
                    }
                    fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<$ty, E> {
                        Ok($ty::$seconds(v))
                    }
                    fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<$ty, E> {
                        Ok($ty::$seconds(v as f64))
                    }
                    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<$ty, E> {
                        Ok($ty::$seconds(v as f64))
                    }
                    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<$ty, E> {
                        if v == $word {
                            Ok($ty::$word_variant)
                        } else {
                            Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                        }
                    }
                }
                d.deserialize_any(Visitor)
            }
        }
    };
}

seconds_or_word!(RunLength, Seconds, UntilStopped, "until_stopped");
seconds_or_word!(StandUpTrigger, AfterSeconds, Operator, "operator");

/// Which robot backend the daemon drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HalKind {
    /// The MuJoCo simulator in process ([`DaemonConfig::sim`]).
    #[default]
    Sim,
    /// The walk-these-ways LCM bridge ([`DaemonConfig::lcm`]).
    Lcm,
    /// MIT-mode motors on CAN buses ([`DaemonConfig::can`]).
    Can,
    /// The Go2's own low-level DDS topics ([`DaemonConfig::unitree`]).
    Unitree,
}

impl HalKind {
    /// The name used in the file.
    pub fn name(self) -> &'static str {
        match self {
            HalKind::Sim => "sim",
            HalKind::Lcm => "lcm",
            HalKind::Can => "can",
            HalKind::Unitree => "unitree",
        }
    }

    /// Whether this backend drives a robot (even when the robot behind it is emulated): its
    /// defaults wait for the operator and run until stopped.
    pub fn drives_hardware(self) -> bool {
        !matches!(self, HalKind::Sim)
    }
}

/// Which side plays the `lcm_position` bridge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BridgeKind {
    /// The real bridge on the robot, reached at [`LcmSection::url`].
    #[default]
    External,
    /// The project's bridge emulator in this process, backed by the simulator
    /// ([`DaemonConfig::sim`]), over two loopback ports picked at start-up (the url is then
    /// ignored): the end-to-end bench of the LCM backend.
    Emulated,
}

/// `hal = "lcm"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LcmSection {
    /// The LCM provider URL (deployment default: the walk-these-ways multicast group; tests use
    /// `udp://127.0.0.1:PORT?bind=127.0.0.1:PORT`).
    pub url: String,
    /// Channel names (walk-these-ways' by default).
    pub channels: LcmChannels,
    /// Who plays the bridge.
    pub bridge: BridgeKind,
    /// Record the backend's traffic (every message sent and received) into this LCM log file
    /// during the run, for `lcm-logplayer` or `lcm.EventLog`.
    pub traffic_log: Option<PathBuf>,
}

impl Default for LcmSection {
    fn default() -> Self {
        Self {
            url: DEFAULT_URL.to_string(),
            channels: LcmChannels::default(),
            bridge: BridgeKind::External,
            traffic_log: None,
        }
    }
}

/// Who plays the Go2 behind `hal = "unitree"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnitreeRobot {
    /// The real robot, on [`UnitreeSection::interface`] in [`UnitreeSection::domain_id`].
    #[default]
    External,
    /// The project's emulator in this process, backed by the simulator
    /// ([`DaemonConfig::sim`]), in the configured domain on 127.0.0.1 only (the interface is
    /// then ignored): the end-to-end bench of the unitree backend.
    Emulated,
}

/// `hal = "unitree"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnitreeSection {
    /// Who plays the robot.
    pub robot: UnitreeRobot,
    /// The DDS domain (the robot: 0).
    pub domain_id: u16,
    /// Address of the network interface on the robot's network (e.g. `"192.168.123.99"`);
    /// omitted: every interface.
    pub interface: Option<std::net::IpAddr>,
    /// Raw `foot_force` above which a foot counts as in contact.
    pub contact_force_threshold: i16,
    /// How long to listen for another `rt/lowcmd` writer before taking control, s.
    pub discovery_wait_s: f64,
    /// Release the robot's active motion service (sport mode) through its motion switcher at
    /// start-up (the robot goes limp: lay it down first); `false`: refuse to start while one
    /// is active.
    pub release_motion_service: bool,
    /// How long to wait for each motion-switcher answer, s.
    pub motion_switcher_timeout_s: f64,
    /// The body state estimator (base velocity and height for the skills and the ball filter).
    pub body_estimator: BodyEstimatorConfig,
}

impl Default for UnitreeSection {
    fn default() -> Self {
        let hal = UnitreeHalConfig::default();
        Self {
            robot: UnitreeRobot::External,
            domain_id: hal.dds.domain_id,
            interface: hal.dds.interface,
            contact_force_threshold: hal.contact_force_threshold,
            discovery_wait_s: hal.discovery_wait_s,
            release_motion_service: hal.release_motion_service,
            motion_switcher_timeout_s: hal.motion_switcher_timeout_s,
            body_estimator: BodyEstimatorConfig::default(),
        }
    }
}

impl UnitreeSection {
    /// The backend's configuration.
    pub fn hal_config(&self) -> UnitreeHalConfig {
        let interface = match self.robot {
            UnitreeRobot::External => self.interface,
            UnitreeRobot::Emulated => Some(std::net::Ipv4Addr::LOCALHOST.into()),
        };
        UnitreeHalConfig {
            dds: DdsConfig {
                domain_id: self.domain_id,
                interface,
            },
            contact_force_threshold: self.contact_force_threshold,
            discovery_wait_s: self.discovery_wait_s,
            release_motion_service: self.release_motion_service,
            motion_switcher_timeout_s: self.motion_switcher_timeout_s,
        }
    }
}

/// The CAN transport.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CanTransportKind {
    /// SocketCAN interfaces ([`CanSection::interfaces`], one per bus; needs the `socketcan`
    /// feature).
    Socketcan,
    /// In-memory buses with simulated MIT-mode controllers moving the simulator
    /// ([`DaemonConfig::sim`]): the end-to-end bench of the CAN backend.
    #[default]
    Simulated,
}

/// Where the CAN backend's IMU samples come from (MIT-mode motor buses carry no IMU).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "source", deny_unknown_fields)]
pub enum CanImuSource {
    /// `state_estimator_lcmt` messages on an LCM channel (the robot's IMU published by another
    /// process, e.g. the vendor's state publisher), stamped on receipt.
    Lcm {
        /// The LCM URL.
        url: String,
        /// The channel.
        channel: String,
    },
    /// The simulator's IMU (simulated transport only).
    #[default]
    Simulated,
}

/// A simulated motor that stops replying (unplugged) from a time on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnresponsiveMotor {
    /// The joint, SDK order.
    pub joint: usize,
    /// From when, s after start.
    pub at_s: f64,
}

/// `[bench]`: what the bench injects into a run — faults of the task set, scripted hot swaps
/// and faults of the emulated robot sides. None of it has a place on a robot, so an onboard
/// build refuses the section.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BenchSection {
    /// A task that overruns its budget (the supervisor's deadline handling).
    pub stall: Option<TaskStall>,
    /// Swaps requested at set times (virtual time only).
    pub swaps: Vec<ScheduledSwap>,
    /// `lcm.bridge = "emulated"`: the bridge stops publishing at this time, s after start (the
    /// watchdog bench: a bridge that hangs).
    pub bridge_stops_at_s: Option<f64>,
    /// `can.transport = "simulated"`: a motor that stops replying.
    pub unresponsive_motor: Option<UnresponsiveMotor>,
    /// `unitree.robot = "emulated"`: the emulator stops publishing at this time, s after start
    /// (the watchdog bench).
    pub emulator_stops_at_s: Option<f64>,
    /// The IO job panics at this time, s after start (the daemon's panic path: damping, then
    /// Passive, then `DaemonError::Panicked`).
    pub panic_at_s: Option<f64>,
}

/// `hal = "can"`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CanSection {
    /// The transport.
    pub transport: CanTransportKind,
    /// SocketCAN interface per bus (e.g. `["can0", "can1", "can2", "can3"]`).
    pub interfaces: Vec<String>,
    /// The twelve motors in SDK joint order; omitted: [`default_motor_table`].
    pub motors: Option<Vec<MotorConfig>>,
    /// A motor that has not replied this long is reported unresponsive, ns (default 5 ms).
    pub reply_timeout_ns: Option<u64>,
    /// The IMU source.
    pub imu: CanImuSource,
}

/// The motor table used when the file gives none: one bus per leg in SDK leg order (FR, FL,
/// RR, RL), CAN ids 1, 2, 3 for hip, thigh, calf, every motor forward, no zero offset, no
/// external reduction, Mini Cheetah MIT ranges. A real robot's table comes from its wiring.
pub fn default_motor_table() -> [MotorConfig; dribble_hal::JOINT_COUNT] {
    core::array::from_fn(|j| MotorConfig {
        bus: j / 3,
        can_id: (j % 3) as u16 + 1,
        direction: dribble_hal_can::Direction::Forward,
        zero_offset_rad: 0.0,
        gear_ratio: 1.0,
        ranges: dribble_hal_can::MitRanges::MINI_CHEETAH,
    })
}

/// A task stalled once (a hypervisor pause, a page fault storm): the bench for overrun
/// handling. The job of `task` released at or after `at_s` takes `duration_s` longer; with the
/// virtual clock the simulator keeps moving during the stall, as the robot would.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskStall {
    /// The task: `io`, `estimator`, `skill`, `high_level` or `telemetry`.
    pub task: String,
    /// The first release at or after this time stalls, s.
    pub at_s: f64,
    /// How long, s.
    pub duration_s: f64,
}

/// A swap the bench requests at a set time: at the first skill-period boundary at or after
/// `at_s` the daemon asks the stager to replace `skill` by the package in `package_dir` and,
/// in virtual time, waits for the stager's verdict there, so a seeded run with swaps stays
/// bit-reproducible. Wall-clock runs take swaps from the control socket or the directory
/// watcher instead (a scheduled swap there is refused at start-up).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSwap {
    /// When, s of the daemon's clock.
    pub at_s: f64,
    /// The running skill to replace (`dribble_1`, `high_level`, ...).
    pub skill: String,
    /// The new version's package folder.
    pub package_dir: PathBuf,
}

/// Everything a daemon run is configured with (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    /// The robot (see the module docs).
    pub robot: RobotKind,
    /// The robot backend.
    pub hal: HalKind,
    /// Directory of skill packages (the high-level actor and the low-level skills it names).
    pub skills_dir: PathBuf,
    /// Where the telemetry log is written (`None`: records are encoded and discarded, e.g. for
    /// evaluation trials, so the loop does the same work either way).
    pub telemetry_path: Option<PathBuf>,
    /// How long to run (see the module docs); `None`: the backend's default
    /// ([`DaemonConfig::run_length`]).
    pub duration_s: Option<RunLength>,
    /// When to leave Passive (see the module docs); `None`: the backend's default
    /// ([`DaemonConfig::stand_up`]).
    pub passive_s: Option<StandUpTrigger>,
    /// Operator command at start: vx, vy (m/s), yaw rate (rad/s); the paper's terrain protocol
    /// holds (1.0, 0.0). The control socket changes it.
    pub user_command: [f32; 3],
    /// Sim-backed runs only: pace the loop with the wall clock (hardware-in-the-loop mode).
    pub realtime: bool,
    /// On the wall clock, pin the loop thread to this CPU (e.g. an isolated core of the Orin);
    /// `None`: no pinning.
    pub cpu: Option<usize>,
    /// The control socket's path (`None`: no socket).
    pub control_socket: Option<PathBuf>,
    /// A group (name or gid) whose members may use the control socket besides the daemon's own
    /// uid (`None`: the daemon's uid only). The socket is then created `0660` in that group.
    pub control_group: Option<String>,
    /// Start even when the response-time analysis says a deadline can be missed.
    pub force: bool,
    /// Timed calls per task when measuring execution times at start-up.
    pub measure_calls: usize,
    /// Factor applied to the measured execution times before the analysis (1.0: the measured
    /// maxima as they are). A few hundred calls at start-up do not see every cache miss or
    /// interrupt, so an operator may demand headroom, e.g. 2.0.
    pub wcet_margin: f64,
    /// Records the telemetry channel holds before it drops (counted).
    pub telemetry_capacity: usize,
    /// Time the daemon stays in Damping after a stop request before it exits, s.
    pub stop_damping_s: f64,
    /// Supervisor thresholds and timings.
    pub supervisor: SupervisorConfig,
    /// Ball estimator configuration (the defaults match the head cameras).
    pub ball_estimator: BallEstimatorConfig,
    /// The simulated world: terrain, ball, seed (for `hal = "sim"`, and the world behind the
    /// emulated LCM bridge, the emulated Go2 and the simulated CAN bus). Its `robot` is not
    /// read: the run's robot is [`DaemonConfig::robot`] ([`DaemonConfig::sim_config`]).
    #[cfg(feature = "sim")]
    pub sim: SimConfig,
    /// `hal = "lcm"`.
    pub lcm: LcmSection,
    /// `hal = "can"`.
    pub can: CanSection,
    /// `hal = "unitree"`.
    pub unitree: UnitreeSection,
    /// Watch [`DaemonConfig::skills_dir`] and swap in a package whose files change (the
    /// write-then-rename convention of skills/README.md).
    pub watch_skills: bool,
    /// `[bench]`: fault injection and scripted events of the bench (only builds with the
    /// simulator accept the section in a file; on a robot it stays empty).
    pub bench: BenchSection,
    /// Run this one low-level skill with a fixed command instead of the high-level actor (the
    /// directory then needs no high level).
    pub fixed_skill: Option<crate::fixed_skill::FixedSkill>,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            robot: RobotKind::Go2,
            hal: HalKind::Sim,
            skills_dir: PathBuf::from("skills/go2"),
            telemetry_path: None,
            duration_s: None,
            passive_s: None,
            user_command: [1.0, 0.0, 0.0],
            realtime: false,
            cpu: None,
            control_socket: None,
            control_group: None,
            force: false,
            measure_calls: 300,
            wcet_margin: 1.0,
            telemetry_capacity: 8192,
            stop_damping_s: 0.5,
            supervisor: SupervisorConfig::default(),
            ball_estimator: BallEstimatorConfig::default(),
            #[cfg(feature = "sim")]
            sim: SimConfig::default(),
            lcm: LcmSection::default(),
            can: CanSection::default(),
            unitree: UnitreeSection::default(),
            watch_skills: true,
            bench: BenchSection::default(),
            fixed_skill: None,
        }
    }
}

/// Why a configuration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The TOML is malformed, a field is unknown or of the wrong type, or a value is outside
    /// its allowed range.
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
}

impl DaemonConfig {
    /// The simulator's default run length.
    pub const SIM_DURATION_S: f64 = 30.0;
    /// The simulator's default time in Passive before the stand-up.
    pub const SIM_PASSIVE_S: f64 = 0.5;

    /// How long this run lasts: the configured value, or the backend's default (the simulator
    /// [`Self::SIM_DURATION_S`], hardware until stopped).
    pub fn run_length(&self) -> RunLength {
        self.duration_s.unwrap_or(if self.hal.drives_hardware() {
            RunLength::UntilStopped
        } else {
            RunLength::Seconds(Self::SIM_DURATION_S)
        })
    }

    /// Seconds from the start of a run to Running: the timed Passive (none when an operator
    /// triggers the stand-up), then the stand-up. What the bench's trials count from.
    pub fn running_from_s(&self) -> f64 {
        self.stand_up().after_s().unwrap_or(0.0) + self.supervisor.stand_up_duration_ns as f64 / 1e9
    }

    /// When this run leaves Passive: the configured trigger, or the backend's default (the
    /// simulator after [`Self::SIM_PASSIVE_S`], hardware on the operator's request).
    pub fn stand_up(&self) -> StandUpTrigger {
        self.passive_s.unwrap_or(if self.hal.drives_hardware() {
            StandUpTrigger::Operator
        } else {
            StandUpTrigger::AfterSeconds(Self::SIM_PASSIVE_S)
        })
    }

    /// The demo configuration on the simulator (the robot `sim` names): 0.5 s passive, user
    /// command (1.0, 0.0), 300 timed calls per task, an 8192-record telemetry queue (16 s of IO
    /// periods: the writer may stall that long before anything is lost), default supervisor
    /// and estimator.
    #[cfg(feature = "sim")]
    pub fn new(
        sim: SimConfig,
        skills_dir: PathBuf,
        telemetry_path: Option<PathBuf>,
        duration_s: f64,
    ) -> Self {
        Self {
            robot: sim.robot,
            sim,
            skills_dir,
            telemetry_path,
            duration_s: Some(RunLength::Seconds(duration_s)),
            passive_s: Some(StandUpTrigger::AfterSeconds(Self::SIM_PASSIVE_S)),
            ..Self::default()
        }
    }

    /// The simulator's settings for this run's robot.
    #[cfg(feature = "sim")]
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            robot: self.robot,
            ..self.sim.clone()
        }
    }

    /// Read `path` (relative paths inside stay relative to the working directory, like the
    /// command line's).
    pub fn load(path: &Path) -> Result<Self, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parse `text` and check every value's range ([`validate`]); `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, ConfigFileError> {
        let at = |offset: usize, message: String| {
            let (line, column) = dribble_skills::manifest::line_column(text, offset);
            ConfigFileError::Syntax {
                path: path.to_path_buf(),
                line,
                column,
                message: dribble_skills::manifest::escape_control(&message),
            }
        };
        validate::sections_of_this_build(text)
            .map_or(Ok(()), |(offset, message)| Err(at(offset, message)))?;
        let config: Self = toml::from_str(text).map_err(|e| {
            at(
                e.span().map_or(0, |span| span.start),
                e.message().to_string(),
            )
        })?;
        validate::non_finite_literal(text)
            .map_or(Ok(()), |(offset, message)| Err(at(offset, message)))?;
        config.validate().map_err(|invalid| {
            let offset = validate::locate(text, &invalid.field).unwrap_or(0);
            at(offset, invalid.to_string())
        })?;
        Ok(config)
    }

    /// Check every value against its allowed range (see [`validate`]).
    pub fn validate(&self) -> Result<(), Invalid> {
        validate::daemon(self)
    }

    /// The option that puts a simulated robot behind the backend, as (field, value): the
    /// simulator itself, the emulated LCM bridge or Go2, or the simulated CAN bus.
    pub fn simulated_robot_option(&self) -> Option<(&'static str, &'static str)> {
        match self.hal {
            HalKind::Sim => Some(("hal", "sim")),
            HalKind::Lcm => {
                (self.lcm.bridge == BridgeKind::Emulated).then_some(("lcm.bridge", "emulated"))
            }
            HalKind::Can => (self.can.transport == CanTransportKind::Simulated)
                .then_some(("can.transport", "simulated")),
            HalKind::Unitree => (self.unitree.robot == UnitreeRobot::Emulated)
                .then_some(("unitree.robot", "emulated")),
        }
    }

    /// Whether a simulated robot is behind the backend ([`Self::simulated_robot_option`]).
    pub fn simulated_robot(&self) -> bool {
        self.simulated_robot_option().is_some()
    }

    /// Whether this run is paced by the daemon's virtual clock.
    pub fn virtual_time(&self) -> bool {
        let sim_backed = match self.hal {
            HalKind::Sim => true,
            HalKind::Lcm => false,
            HalKind::Can => self.can.transport == CanTransportKind::Simulated,
            HalKind::Unitree => false,
        };
        sim_backed && !self.realtime
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_files_parse_to_their_backends() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        let sim = DaemonConfig::load(&dir.join("sim.toml")).unwrap();
        assert_eq!(sim.hal, HalKind::Sim);
        assert_eq!(
            sim.sim.terrain,
            dribble_hal_sim::terrain::TerrainKind::Course
        );
        assert!(sim.virtual_time());
        let lcm = DaemonConfig::load(&dir.join("lcm.toml")).unwrap();
        assert_eq!(lcm.hal, HalKind::Lcm);
        assert_eq!(lcm.lcm.url, DEFAULT_URL);
        assert!(!lcm.virtual_time());
        let can = DaemonConfig::load(&dir.join("can.toml")).unwrap();
        assert_eq!(can.hal, HalKind::Can);
        assert_eq!(can.can.transport, CanTransportKind::Socketcan);
        assert_eq!(can.can.interfaces, ["can0", "can1", "can2", "can3"]);
        assert_eq!(can.can.motors.as_ref().map(Vec::len), Some(12));
        let emulated = DaemonConfig::load(&dir.join("lcm_emulated.toml")).unwrap();
        assert_eq!(emulated.lcm.bridge, BridgeKind::Emulated);
        let demo = DaemonConfig::load(&dir.join("demo.toml")).unwrap();
        assert_eq!(demo.bench.swaps.len(), 1);
        assert_eq!(demo.bench.swaps[0].skill, "loco_rough");
        assert!(demo.virtual_time());
    }

    #[test]
    fn errors_name_the_file_line_and_column() {
        let path = Path::new("bad.toml");
        let err = DaemonConfig::parse(path, "hal = \"sim\"\nduraton_s = 3\n").unwrap_err();
        let text = err.to_string();
        assert!(text.starts_with("bad.toml:2:1: "), "{text}");
        assert!(text.contains("duraton_s"), "{text}");
        let err = DaemonConfig::parse(path, "hal = \"ros\"\n").unwrap_err();
        assert!(err.to_string().starts_with("bad.toml:1:7: "), "{err}");
    }

    #[test]
    fn the_robot_is_named_once_at_the_top() {
        let path = Path::new("robot.toml");
        let go1 = DaemonConfig::parse(path, "robot = \"go1\"\n[sim]\nseed = 3\n").unwrap();
        assert_eq!(go1.robot, RobotKind::Go1);
        assert_eq!(go1.sim_config().robot, RobotKind::Go1);
        assert_eq!(go1.sim_config().seed, 3);
        let err = DaemonConfig::parse(path, "hal = \"sim\"\n[sim]\nrobot = \"go1\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("robot.toml:3:9: sim.robot: "), "{err}");
        assert!(err.contains("at the top of the file"), "{err}");
        let go1_file = DaemonConfig::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("config/go1_dribblebot.toml"),
        )
        .unwrap();
        assert_eq!(go1_file.sim_config().robot, RobotKind::Go1);
    }

    #[test]
    fn the_json_form_round_trips_exactly() {
        let mut config = DaemonConfig::default();
        config.sim.seed = 7;
        config.sim.physics_dt_s = 0.001;
        config.user_command = [0.3, -0.1, 0.7];
        let json = serde_json::to_string(&config).unwrap();
        let back: DaemonConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, config);
    }
}
