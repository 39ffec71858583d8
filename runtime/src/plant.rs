//! The robot side of a daemon run: a HAL backend, the clock that paces the loop against it,
//! and what the daemon learns beyond the HAL (the simulator's ground truth).
//!
//! The simulated robots (the rows that name the sim) come from the caller through
//! [`Simulator`]: `dribble-bench` has them; the daemon links no simulator.
//!
//! | `hal` | backend | clock |
//! |---|---|---|
//! | `sim` | `SimRobot` in process | virtual (physics stepped in lock-step), or with `realtime` the wall clock, the physics advanced to the wall time every tick |
//! | `lcm`, bridge `external` | [`LcmHal`] to the robot's `lcm_position` | wall |
//! | `lcm`, bridge `emulated` | [`LcmHal`] over loopback to a `BridgeEmulator` thread moving the sim in real time | wall |
//! | `can`, transport `simulated` | [`CanHal`] on in-memory buses to `SimulatedMotorBench` controllers moving the sim | virtual, or wall with `realtime` |
//! | `can`, transport `socketcan` | [`CanHal`] on SocketCAN (feature `socketcan`) | wall |
//! | `unitree`, robot `external` | `UnitreeHal` on the Go2's `rt/lowcmd` / `rt/lowstate` (DDS) | wall |
//! | `unitree`, robot `emulated` | `UnitreeHal` over loopback DDS to an emulator thread moving the sim in real time | wall |
//!
//! # Body velocity and base height
//!
//! The ball estimator needs the body's planar velocity and the base height, and skills that
//! observe `base_linear_velocity` need the body velocity. On the robot these come from a state
//! estimator (leg odometry fused with the IMU): the `sim` backend gives the simulator's ground
//! truth; the `unitree` backend runs `dribble_estimators::BodyEstimator` on every state; the
//! `lcm` and `can` backends (and their emulators) give zero velocity and no height (the ball
//! estimator then uses its nominal standing height). The bridge's
//! `state_estimator_lcmt` has velocity fields, but `lcm_position` leaves them unfilled.

use crate::config::{BridgeKind, CanTransportKind, DaemonConfig, HalKind};
use crate::control::LinkCounts;
use crate::supervisor::Mode;
use dribble_estimators::BallEstimate;
use dribble_hal::clock::{Clock, MonotonicClock};
use dribble_hal::{
    DetectionSource, HalError, JOINT_COUNT, LowCommand, LowState, RemoteSource, RobotIo, RobotSpec,
};
use dribble_hal_can::{CanHal, CanHalConfig, CanTransport, ImuSource, MotorConfig};
use dribble_hal_lcm::{LcmHal, LcmHalConfig, LcmUrl};
use dribble_hal_unitree::DdsConfig;
use serde::Serialize;
use std::ops::ControlFlow;

mod unitree;

/// What a state estimator would give the daemon beyond the HAL.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BodyMotion {
    /// Body linear velocity in the base frame, m/s.
    pub velocity_base_m_s: [f64; 3],
    /// Body planar velocity in the heading frame (x forward, y left), m/s.
    pub velocity_heading_m_s: [f64; 2],
    /// Base height above the terrain, m (`None`: unknown).
    pub base_height_m: Option<f64>,
}

/// What the daemon shows the plant after every IO period.
#[derive(Clone, Copy, Debug)]
pub struct LoopView<'a> {
    /// The daemon's time, ns since the loop started.
    pub now_ns: u64,
    /// The supervisor's mode after this period.
    pub mode: Mode,
    /// The low-level skill driving the robot (index in the high-level actor's order), `None`
    /// while a native skill does (passive, stand-up, damping).
    pub active_skill: Option<usize>,
    /// The ball estimate visible to the skills now.
    pub ball_estimate: &'a BallEstimate,
}

/// Where the robot ended up, from the simulator behind the backend.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroundTruth {
    /// Base height above the terrain at the end, m.
    pub final_base_height_m: f64,
    /// Lowest base height above the terrain while Running, m (`None` if never Running or not
    /// tracked by this backend).
    pub min_base_height_running_m: Option<f64>,
    /// Planar distance between the base's start and end positions, m.
    pub distance_travelled_m: f64,
    /// Planar path length of the base, m (0 when not tracked by this backend).
    pub path_length_m: f64,
    /// Final base position (world), m.
    pub final_base_position_m: [f64; 3],
    /// Final ball position (world), m.
    pub final_ball_position_m: Option<[f64; 3]>,
    /// Planar distance between the ball's start and end positions, m.
    pub ball_distance_travelled_m: Option<f64>,
    /// On the cross-terrain course, how many of its tiles the ball has crossed at the end.
    pub ball_course_tiles_crossed: Option<usize>,
    /// The course's tile count (with the field above).
    pub course_tiles: Option<usize>,
}

/// A backend as the daemon drives it: joint IO, the capabilities it has beyond that, and what
/// it knows beyond the HAL.
pub trait Plant: RobotIo {
    /// Its ball detections, when it has a source of them (the simulated cameras, LCM).
    fn detections(&mut self) -> Option<&mut dyn DetectionSource> {
        None
    }

    /// Its remote controller, when it has one (LCM, the Go2's DDS state).
    fn remote(&mut self) -> Option<&mut dyn RemoteSource> {
        None
    }

    /// Body velocity and height (see the module docs).
    fn body_motion(&mut self) -> BodyMotion {
        BodyMotion::default()
    }

    /// The simulator's ground truth for telemetry (`known` false on hardware).
    fn truth(&self) -> crate::telemetry::TruthRecord {
        crate::telemetry::TruthRecord::default()
    }

    /// Called after every IO period; `Break` ends the run.
    fn after_period(&mut self, _view: &LoopView<'_>) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }

    /// The backend's datagram counters since start (`None` without a network link). Called
    /// every IO period: atomic loads only.
    fn link_counts(&self) -> Option<LinkCounts> {
        None
    }

    /// The run is over: leave the hardware safe (motor mode off, bridge stopped) and report the
    /// simulator's ground truth when there is one.
    fn finish(&mut self) -> Option<GroundTruth> {
        None
    }
}

/// The plant and its clock, built from a configuration.
pub struct Backend<'o> {
    /// The robot.
    pub plant: Box<dyn Plant + 'o>,
    /// What paces the loop.
    pub clock: Box<dyn Clock + 'o>,
    /// Whether `clock` is virtual.
    pub virtual_time: bool,
}

/// Why a backend could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The simulator failed.
    #[error(transparent)]
    Hal(#[from] HalError),
    /// An LCM URL or socket failed.
    #[error("lcm: {0}")]
    Lcm(#[from] dribble_hal_lcm::LcmError),
    /// The CAN set-up failed.
    #[error("can: {0}")]
    Can(#[from] dribble_hal_can::CanError),
    /// The configuration asks for something this build or backend cannot do.
    #[error("{field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// The simulated robots a bench build puts behind the backends (`dribble-bench` implements
/// it): the in-process simulator and the robot sides of the hardware backends. The daemon
/// itself links no simulator, so a configuration that names one needs a caller that has it.
pub trait Simulator<'o> {
    /// `hal = "sim"`: the simulated robot in process, with the clock that steps it.
    fn in_process(&mut self, config: &DaemonConfig) -> Result<Backend<'o>, BackendError>;

    /// `lcm.bridge = "emulated"`: the bridge on the simulator, and the HAL's configuration to
    /// reach it (the configured url is not used).
    fn lcm_bridge(
        &mut self,
        config: &DaemonConfig,
    ) -> Result<(LcmHalConfig, Box<dyn BenchSide>), BackendError>;

    /// `unitree.robot = "emulated"`: the Go2 emulator on the simulator in the `dds` domain.
    fn go2(
        &mut self,
        config: &DaemonConfig,
        dds: &DdsConfig,
    ) -> Result<Box<dyn BenchSide>, BackendError>;

    /// `can.transport = "simulated"`: simulated MIT-mode controllers on in-memory buses (build
    /// the plant with [`CanPlant::new`]), with the clock that steps them.
    fn can_bus(
        &mut self,
        config: &DaemonConfig,
        spec: &'static RobotSpec,
        hal_config: CanHalConfig,
        motors: [MotorConfig; JOINT_COUNT],
    ) -> Result<Backend<'o>, BackendError>;
}

/// Build the backend `config` names; `simulator` provides the simulated robots (`None`: a
/// configuration that needs one is refused by name).
pub fn build_backend<'o>(
    config: &DaemonConfig,
    simulator: Option<&mut (dyn Simulator<'o> + 'o)>,
) -> Result<Backend<'o>, BackendError> {
    match config.hal {
        HalKind::Sim => simulator_for(simulator, "hal", "sim")?.in_process(config),
        HalKind::Lcm => build_lcm(config, simulator),
        HalKind::Can => build_can(config, simulator),
        HalKind::Unitree => unitree::build_unitree(config, simulator),
    }
}

/// A configuration naming a simulated robot, run by a caller without one.
fn no_simulator(field: &'static str, value: &str) -> BackendError {
    BackendError::Config {
        field,
        message: format!(
            "\"{value}\" needs a simulated robot; run it through the bench (`dribble-bench`), not the bare daemon"
        ),
    }
}

/// The simulator a configuration option (`field = value`) needs, or the error naming it.
fn simulator_for<'s, 'o>(
    simulator: Option<&'s mut (dyn Simulator<'o> + 'o)>,
    field: &'static str,
    value: &str,
) -> Result<&'s mut (dyn Simulator<'o> + 'o), BackendError> {
    simulator.ok_or_else(|| no_simulator(field, value))
}

/// The simulated robot side the bench puts behind a hardware backend (an emulator thread, the
/// simulated CAN bus): told the daemon's time after every period, asked for the ground truth
/// at the end.
pub trait BenchSide {
    /// Called after every IO period with the daemon's time.
    fn after_period(&mut self, now_ns: u64);
    /// The run is over: stop, and report where the simulated robot ended up.
    fn finish(&mut self) -> Option<GroundTruth>;
}

/// Parse an LCM url of the configuration; errors name `field`.
pub fn parse_url(field: &'static str, url: &str) -> Result<LcmUrl, BackendError> {
    url.parse().map_err(|e| BackendError::Config {
        field,
        message: format!("{url:?}: {e}"),
    })
}

/// `RobotIo` for a plant that wraps a hardware backend in its field `hal`: every call goes to it.
macro_rules! delegate_robot_io {
    ($plant:ty $(, $param:ident : $bound:path)*) => {
        impl<$($param: $bound),*> RobotIo for $plant {
            fn spec(&self) -> &RobotSpec {
                self.hal.spec()
            }
            fn read_state(&mut self) -> Result<LowState, HalError> {
                self.hal.read_state()
            }
            fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
                self.hal.write_command(command)
            }
        }
    };
}

/// The LCM backend, with the emulated bridge when configured.
struct LcmPlant {
    hal: LcmHal,
    bridge: Option<Box<dyn BenchSide>>,
}

fn build_lcm<'o>(
    config: &DaemonConfig,
    simulator: Option<&mut (dyn Simulator<'o> + 'o)>,
) -> Result<Backend<'o>, BackendError> {
    let (mut hal_config, bridge) = match config.lcm.bridge {
        BridgeKind::External => (
            LcmHalConfig::new(parse_url("lcm.url", &config.lcm.url)?),
            None,
        ),
        BridgeKind::Emulated => {
            let simulator = simulator_for(simulator, "lcm.bridge", "emulated")?;
            let (hal_config, bridge) = simulator.lcm_bridge(config)?;
            (hal_config, Some(bridge))
        }
    };
    hal_config.channels = config.lcm.channels.clone();
    hal_config.traffic_log = config.lcm.traffic_log.clone();
    let hal = LcmHal::connect(config.robot.spec(), hal_config)?;
    Ok(Backend {
        plant: Box::new(LcmPlant { hal, bridge }),
        clock: Box::new(MonotonicClock),
        virtual_time: false,
    })
}

delegate_robot_io!(LcmPlant);

impl Plant for LcmPlant {
    fn detections(&mut self) -> Option<&mut dyn DetectionSource> {
        Some(&mut self.hal)
    }

    fn remote(&mut self) -> Option<&mut dyn RemoteSource> {
        Some(&mut self.hal)
    }

    fn link_counts(&self) -> Option<LinkCounts> {
        let s = self.hal.stats();
        Some(LinkCounts {
            received: s.datagrams,
            dropped: s.dropped,
            malformed: s.malformed,
            foreign: s.foreign,
        })
    }

    fn after_period(&mut self, view: &LoopView<'_>) -> ControlFlow<()> {
        if let Some(bridge) = self.bridge.as_mut() {
            bridge.after_period(view.now_ns);
        }
        ControlFlow::Continue(())
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        self.bridge.as_mut()?.finish()
    }
}

/// The CAN backend; with the simulated transport, the bench behind it.
pub struct CanPlant<T: CanTransport, I: ImuSource, C: Clock> {
    hal: CanHal<T, I, C>,
    bench: Option<Box<dyn BenchSide>>,
}

impl<T: CanTransport, I: ImuSource, C: Clock> CanPlant<T, I, C> {
    /// The HAL with its motors put in motor mode (the bench side, if any, already running:
    /// the controllers must answer).
    pub fn new(
        mut hal: CanHal<T, I, C>,
        bench: Option<Box<dyn BenchSide>>,
    ) -> Result<Self, BackendError> {
        hal.enter_motor_mode()?;
        Ok(Self { hal, bench })
    }
}

fn motor_table(config: &DaemonConfig) -> Result<[MotorConfig; JOINT_COUNT], BackendError> {
    match &config.can.motors {
        None => Ok(crate::config::default_motor_table()),
        Some(list) => list
            .as_slice()
            .try_into()
            .map_err(|_| BackendError::Config {
                field: "can.motors",
                message: format!("needs exactly {JOINT_COUNT} motors, got {}", list.len()),
            }),
    }
}

fn build_can<'o>(
    config: &DaemonConfig,
    simulator: Option<&mut (dyn Simulator<'o> + 'o)>,
) -> Result<Backend<'o>, BackendError> {
    let spec = config.robot.spec();
    let motors = motor_table(config)?;
    let mut hal_config = CanHalConfig::new(motors);
    if let Some(ns) = config.can.reply_timeout_ns {
        hal_config.reply_timeout_ns = ns;
    }
    match config.can.transport {
        CanTransportKind::Simulated => simulator_for(simulator, "can.transport", "simulated")?
            .can_bus(config, spec, hal_config, motors),
        CanTransportKind::Socketcan => build_socketcan(config, spec, hal_config),
    }
}

#[cfg(feature = "socketcan")]
fn build_socketcan<'o>(
    config: &DaemonConfig,
    spec: &'static RobotSpec,
    hal_config: CanHalConfig,
) -> Result<Backend<'o>, BackendError> {
    use dribble_hal_can::{LcmImuSource, SocketCanTransport};
    let crate::config::CanImuSource::Lcm { url, channel } = &config.can.imu else {
        return Err(BackendError::Config {
            field: "can.imu",
            message: "SocketCAN needs an IMU source: source = \"lcm\" with url and channel".into(),
        });
    };
    let buses = config
        .can
        .interfaces
        .iter()
        .map(|name| SocketCanTransport::open(name))
        .collect::<Result<Vec<_>, _>>()?;
    let imu = LcmImuSource::subscribe(&parse_url("can.imu.url", url)?, channel)?;
    let plant = CanPlant::new(
        CanHal::new(spec, hal_config, buses, imu, MonotonicClock)?,
        None,
    )?;
    Ok(Backend {
        plant: Box::new(plant),
        clock: Box::new(MonotonicClock),
        virtual_time: false,
    })
}

#[cfg(not(feature = "socketcan"))]
fn build_socketcan<'o>(
    _config: &DaemonConfig,
    _spec: &'static RobotSpec,
    _hal_config: CanHalConfig,
) -> Result<Backend<'o>, BackendError> {
    Err(BackendError::Config {
        field: "can.transport",
        message: "this build has no SocketCAN support (build with --features socketcan)".into(),
    })
}

delegate_robot_io!(CanPlant<T, I, C>, T: CanTransport, I: ImuSource, C: Clock);

impl<T: CanTransport, I: ImuSource, C: Clock> Plant for CanPlant<T, I, C> {
    fn after_period(&mut self, view: &LoopView<'_>) -> ControlFlow<()> {
        if let Some(bench) = self.bench.as_mut() {
            bench.after_period(view.now_ns);
        }
        ControlFlow::Continue(())
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        // Best effort: a motor that does not hear it times out to zero torque by itself.
        let _ = self.hal.exit_motor_mode();
        self.bench.as_mut()?.finish()
    }
}
