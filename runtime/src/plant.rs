//! The robot side of a daemon run: a [`Hal`] backend, the clock that paces the loop against it,
//! and what the daemon learns beyond the HAL (the simulator's ground truth).
//!
//! | `hal` | backend | clock |
//! |---|---|---|
//! | `sim` | [`SimRobot`] in process | virtual (physics stepped in lock-step), or with `realtime` the wall clock, the physics advanced to the wall time every tick |
//! | `lcm`, bridge `external` | [`LcmHal`] to the robot's `lcm_position` | wall |
//! | `lcm`, bridge `emulated` | [`LcmHal`] over loopback to a [`BridgeEmulator`] thread moving the sim in real time | wall |
//! | `can`, transport `simulated` | [`CanHal`] on in-memory buses to [`SimulatedMotorBench`] controllers moving the sim | virtual, or wall with `realtime` |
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

use crate::config::{BridgeKind, CanImuSource, CanTransportKind, DaemonConfig, HalKind};
use crate::control::LinkCounts;
use crate::schedule::{Clock, MonotonicClock, VirtualClock};
use crate::supervisor::Mode;
use dribble_estimators::BallEstimate;
use dribble_hal::can::sim::{ManualClock, SimulatedFirmware, SimulatedMotorBench};
use dribble_hal::can::{
    CanHal, CanHalConfig, CanTransport, HalClock, ImuSource, LatestImuSource, MemoryCanPort,
    MotorConfig, latest_imu,
};
use dribble_hal::emulation::{EmulatorThread, RobotSideEmulator};
use dribble_hal::lcm::handoff::LatestWriter;
use dribble_hal::lcm::{BridgeEmulator, LcmHal, LcmHalConfig, LcmUrl};
use dribble_hal::sim::{SimRobot, rotate_inverse};
use dribble_hal::{
    BallDetection, Hal, HalError, ImuSample, JOINT_COUNT, LowCommand, LowState, RemoteInput,
    RobotSpec, SimulatedRobot,
};
use serde::Serialize;
use std::cell::RefCell;
use std::ops::ControlFlow;
use std::rc::Rc;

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

/// What an observer of a sim run sees after every IO period (the evaluation bench's view of a
/// trial): the daemon's view and the simulator itself (ground truth, read-only).
pub struct PeriodView<'a> {
    /// Virtual time, ns since start.
    pub now_ns: u64,
    /// The supervisor's mode after this period.
    pub mode: Mode,
    /// See [`LoopView::active_skill`].
    pub active_skill: Option<usize>,
    /// The ball estimate visible to the skills at this time.
    pub ball_estimate: &'a BallEstimate,
    /// The simulated robot and world.
    pub robot: &'a SimRobot,
}

/// An observer of a sim run; `Break` ends the run.
pub type Observer<'o> = &'o mut dyn FnMut(&PeriodView<'_>) -> ControlFlow<()>;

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
}

/// A backend as the daemon drives it: the HAL, plus what it knows beyond it.
pub trait Plant: Hal {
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
    Lcm(#[from] dribble_hal::lcm::LcmError),
    /// The CAN set-up failed.
    #[error("can: {0}")]
    Can(#[from] dribble_hal::can::CanError),
    /// The configuration asks for something this build or backend cannot do.
    #[error("{field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// Build the backend `config` names; `observer` sees every IO period of a `sim` run.
pub fn build_backend<'o>(
    config: &DaemonConfig,
    observer: Option<Observer<'o>>,
) -> Result<Backend<'o>, BackendError> {
    let virtual_time = config.virtual_time();
    match config.hal {
        HalKind::Sim => {
            let robot = Rc::new(RefCell::new(SimRobot::new(config.sim.clone())?));
            let clock_robot = Rc::clone(&robot);
            let advance = move |to_ns: u64| clock_robot.borrow_mut().step_to(to_ns);
            Ok(Backend {
                plant: Box::new(SimPlant::new(robot, observer)),
                clock: paced_or_virtual(virtual_time, advance),
                virtual_time,
            })
        }
        HalKind::Lcm => build_lcm(config),
        HalKind::Can => build_can(config),
        HalKind::Unitree => unitree::build_unitree(config),
    }
}

/// A virtual clock stepping `advance`, or the wall clock advancing it to the wall time.
fn paced_or_virtual<'o>(
    virtual_time: bool,
    mut advance: impl FnMut(u64) + 'o,
) -> Box<dyn Clock + 'o> {
    if virtual_time {
        Box::new(VirtualClock::new(0, move |_, to_ns| advance(to_ns)))
    } else {
        Box::new(PacedClock::new(advance))
    }
}

/// The wall clock pacing a simulated world: time is wall time since construction; before each
/// sleep the world is advanced to the deadline, and after a late wake it is advanced to the
/// wall time, so the plant never lags the clock (the hardware-in-the-loop mode). The
/// simulation's cost lands in the loop's timing, as a slow robot link would.
pub struct PacedClock<F: FnMut(u64)> {
    wall: MonotonicClock,
    origin_ns: u64,
    advanced_to_ns: u64,
    advance: F,
}

impl<F: FnMut(u64)> PacedClock<F> {
    /// A clock starting now, advancing its world through `advance(to_ns)`.
    pub fn new(advance: F) -> Self {
        let wall = MonotonicClock;
        Self {
            origin_ns: wall.now_ns(),
            wall,
            advanced_to_ns: 0,
            advance,
        }
    }

    fn advance_to(&mut self, t_ns: u64) {
        if t_ns > self.advanced_to_ns {
            (self.advance)(t_ns);
            self.advanced_to_ns = t_ns;
        }
    }
}

impl<F: FnMut(u64)> Clock for PacedClock<F> {
    fn now_ns(&self) -> u64 {
        self.wall.now_ns() - self.origin_ns
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        self.advance_to(deadline_ns);
        self.wall.sleep_until(self.origin_ns + deadline_ns);
        let now = self.now_ns();
        self.advance_to(now);
    }
}

/// The simulator in process. The clock steps the same robot, so both hold an `Rc`: the clock
/// borrows it only inside `sleep_until`, the plant only for one call, never at the same time
/// (one thread).
struct SimPlant<'o> {
    robot: Rc<RefCell<SimRobot>>,
    observer: Option<Observer<'o>>,
    start_position_m: [f64; 3],
    last_xy_m: [f64; 2],
    path_length_m: f64,
    min_running_height_m: Option<f64>,
}

impl<'o> SimPlant<'o> {
    fn new(robot: Rc<RefCell<SimRobot>>, observer: Option<Observer<'o>>) -> Self {
        let p = robot.borrow().base_state().position_m;
        Self {
            robot,
            observer,
            start_position_m: p,
            last_xy_m: [p[0], p[1]],
            path_length_m: 0.0,
            min_running_height_m: None,
        }
    }
}

/// The sim's ground truth of body velocity (base frame, heading frame) and base height.
fn sim_body_motion(robot: &SimRobot) -> BodyMotion {
    let base = robot.base_state();
    let v = base.linear_velocity_m_s;
    let [_, _, yaw] = ImuSample {
        quaternion_wxyz: base.quaternion_wxyz,
        ..ImuSample::LEVEL
    }
    .roll_pitch_yaw();
    let (s, c) = yaw.sin_cos();
    BodyMotion {
        velocity_base_m_s: rotate_inverse(base.quaternion_wxyz, v),
        velocity_heading_m_s: [c * v[0] + s * v[1], -s * v[0] + c * v[1]],
        base_height_m: Some(robot.base_height_m()),
    }
}

fn ground_truth(
    robot: &SimRobot,
    start_m: [f64; 3],
    path_length_m: f64,
    min_running_height_m: Option<f64>,
) -> GroundTruth {
    let end = robot.base_state().position_m;
    GroundTruth {
        final_base_height_m: robot.base_height_m(),
        min_base_height_running_m: min_running_height_m,
        distance_travelled_m: (end[0] - start_m[0]).hypot(end[1] - start_m[1]),
        path_length_m,
        final_base_position_m: end,
        final_ball_position_m: robot.ball_state().map(|b| b.position_m),
        ball_distance_travelled_m: robot
            .ball_start_m()
            .zip(robot.ball_state())
            .map(|(from, to)| (to.position_m[0] - from[0]).hypot(to.position_m[1] - from[1])),
    }
}

impl Hal for SimPlant<'_> {
    fn spec(&self) -> &RobotSpec {
        // The spec is static data behind the robot kind; borrowing the cell here would tie the
        // reference to a guard.
        self.robot.borrow().spec().kind.spec()
    }
    fn now_ns(&self) -> u64 {
        self.robot.borrow().now_ns()
    }
    fn read_state(&mut self) -> Result<LowState, HalError> {
        self.robot.borrow_mut().read_state()
    }
    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        self.robot.borrow_mut().write_command(command)
    }
    fn poll_detection(&mut self) -> Option<BallDetection> {
        self.robot.borrow_mut().poll_detection()
    }
    fn poll_remote(&mut self) -> Option<RemoteInput> {
        self.robot.borrow_mut().poll_remote()
    }
}

impl Plant for SimPlant<'_> {
    fn body_motion(&mut self) -> BodyMotion {
        sim_body_motion(&self.robot.borrow())
    }

    fn truth(&self) -> crate::telemetry::TruthRecord {
        let robot = self.robot.borrow();
        let base = robot.base_state();
        let ball = robot.ball_state();
        crate::telemetry::TruthRecord {
            known: true,
            has_ball: ball.is_some(),
            base_position_m: base.position_m,
            base_quaternion_wxyz: base.quaternion_wxyz,
            base_linear_velocity_m_s: base.linear_velocity_m_s,
            base_angular_velocity_rad_s: base.angular_velocity_rad_s,
            ball_position_m: ball.map_or([0.0; 3], |b| b.position_m),
            ball_velocity_m_s: ball.map_or([0.0; 3], |b| b.linear_velocity_m_s),
        }
    }

    fn after_period(&mut self, view: &LoopView<'_>) -> ControlFlow<()> {
        let robot = self.robot.borrow();
        let p = robot.base_state().position_m;
        self.path_length_m += (p[0] - self.last_xy_m[0]).hypot(p[1] - self.last_xy_m[1]);
        self.last_xy_m = [p[0], p[1]];
        if view.mode == Mode::Running {
            let h = robot.base_height_m();
            self.min_running_height_m = Some(self.min_running_height_m.map_or(h, |m| m.min(h)));
        }
        match self.observer.as_mut() {
            Some(observer) => observer(&PeriodView {
                now_ns: view.now_ns,
                mode: view.mode,
                active_skill: view.active_skill,
                ball_estimate: view.ball_estimate,
                robot: &robot,
            }),
            None => ControlFlow::Continue(()),
        }
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        Some(ground_truth(
            &self.robot.borrow(),
            self.start_position_m,
            self.path_length_m,
            self.min_running_height_m,
        ))
    }
}

/// A free UDP port on 127.0.0.1 (bound and released: the emulated bridge's two ends).
fn free_loopback_port() -> Result<u16, BackendError> {
    let socket =
        std::net::UdpSocket::bind("127.0.0.1:0").map_err(dribble_hal::lcm::LcmError::from)?;
    Ok(socket
        .local_addr()
        .map_err(dribble_hal::lcm::LcmError::from)?
        .port())
}

fn parse_url(field: &'static str, url: &str) -> Result<LcmUrl, BackendError> {
    url.parse().map_err(|e| BackendError::Config {
        field,
        message: format!("{url:?}: {e}"),
    })
}

/// `Hal` for a plant that wraps a hardware backend in its field `hal`: every call goes to it.
macro_rules! delegate_hal {
    ($plant:ty $(, $param:ident : $bound:path)*) => {
        impl<$($param: $bound),*> Hal for $plant {
            fn spec(&self) -> &RobotSpec {
                self.hal.spec()
            }
            fn now_ns(&self) -> u64 {
                self.hal.now_ns()
            }
            fn read_state(&mut self) -> Result<LowState, HalError> {
                self.hal.read_state()
            }
            fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
                self.hal.write_command(command)
            }
            fn poll_detection(&mut self) -> Option<BallDetection> {
                self.hal.poll_detection()
            }
            fn poll_remote(&mut self) -> Option<RemoteInput> {
                self.hal.poll_remote()
            }
        }
    };
}

/// The simulated robot side behind a hardware backend on the bench: its emulator thread,
/// silenced at a configured time (the dead-link bench), and the ground truth of its model at
/// the end.
struct EmulatedRobotSide<E> {
    thread: Option<EmulatorThread<E>>,
    silent_at_ns: Option<u64>,
}

impl<E: RobotSideEmulator<Robot = SimRobot>> EmulatedRobotSide<E> {
    fn new(thread: Option<EmulatorThread<E>>, silent_at_s: Option<f64>) -> Self {
        Self {
            thread,
            silent_at_ns: silent_at_s.map(|s| (s * 1e9) as u64),
        }
    }

    fn after_period(&mut self, now_ns: u64) {
        if let (Some(thread), Some(at_ns)) = (&self.thread, self.silent_at_ns)
            && now_ns >= at_ns
        {
            thread.set_publishing(false);
            self.silent_at_ns = None;
        }
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        let emulator = self.thread.take()?.stop()?;
        let robot = emulator.robot();
        Some(ground_truth(
            robot,
            robot.base_state().position_m,
            0.0,
            None,
        ))
    }
}

/// The LCM backend, with the emulated bridge when configured.
struct LcmPlant {
    hal: LcmHal,
    bridge: EmulatedRobotSide<BridgeEmulator<SimRobot>>,
}

fn build_lcm<'o>(config: &DaemonConfig) -> Result<Backend<'o>, BackendError> {
    let spec = config.sim.robot.spec();
    let mut hal_config;
    let mut bridge = None;
    match config.lcm.bridge {
        BridgeKind::External => {
            hal_config = LcmHalConfig::new(parse_url("lcm.url", &config.lcm.url)?);
        }
        BridgeKind::Emulated => {
            let (hal_port, bridge_port) = (free_loopback_port()?, free_loopback_port()?);
            let url = |target: u16, bind: u16| {
                parse_url(
                    "lcm.url",
                    &format!("udp://127.0.0.1:{target}?bind=127.0.0.1:{bind}"),
                )
            };
            hal_config = LcmHalConfig::new(url(bridge_port, hal_port)?);
            let robot = SimRobot::new(config.sim.clone())?;
            bridge = Some(
                BridgeEmulator::new(
                    robot,
                    &url(hal_port, bridge_port)?,
                    config.lcm.channels.clone(),
                )?
                .spawn()?,
            );
        }
    }
    hal_config.channels = config.lcm.channels.clone();
    let hal = LcmHal::connect(spec, hal_config)?;
    Ok(Backend {
        plant: Box::new(LcmPlant {
            hal,
            bridge: EmulatedRobotSide::new(bridge, config.lcm.bridge_stops_at_s),
        }),
        clock: Box::new(MonotonicClock),
        virtual_time: false,
    })
}

delegate_hal!(LcmPlant);

impl Plant for LcmPlant {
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
        self.bridge.after_period(view.now_ns);
        ControlFlow::Continue(())
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        self.bridge.finish()
    }
}

/// The CAN backend; with the simulated transport the bench (controllers + sim) is shared with
/// the clock, which steps it.
struct CanPlant<T: CanTransport, I: ImuSource, C: HalClock> {
    hal: CanHal<T, I, C>,
    bench: Option<Rc<RefCell<SimBench>>>,
    unresponsive: Option<(usize, u64)>,
}

/// The simulated bus: controllers, the sim they move, the IMU feed and the HAL's clock.
struct SimBench {
    controllers: SimulatedMotorBench<SimRobot>,
    imu: LatestWriter<Option<(ImuSample, u64)>>,
    clock: ManualClock,
    start_position_m: [f64; 3],
}

impl SimBench {
    fn step_to(&mut self, t_ns: u64) {
        self.controllers.step_to(t_ns);
        self.clock.set_ns(t_ns);
        let imu = self.controllers.robot().state().imu;
        self.imu.publish(Some((imu, t_ns)));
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

fn build_can<'o>(config: &DaemonConfig) -> Result<Backend<'o>, BackendError> {
    let spec = config.sim.robot.spec();
    let motors = motor_table(config)?;
    let mut hal_config = CanHalConfig::new(motors);
    if let Some(ns) = config.can.reply_timeout_ns {
        hal_config.reply_timeout_ns = ns;
    }
    match config.can.transport {
        CanTransportKind::Simulated => {
            if config.can.imu != CanImuSource::Simulated {
                return Err(BackendError::Config {
                    field: "can.imu",
                    message:
                        "the simulated transport takes the simulator's IMU (source = \"simulated\")"
                            .into(),
                });
            }
            let robot = SimRobot::new(config.sim.clone())?;
            let start_position_m = robot.base_state().position_m;
            let (controllers, ports) =
                SimulatedMotorBench::new(robot, motors, SimulatedFirmware::Classic);
            let (imu, source) = latest_imu();
            let clock = ManualClock::new();
            let hal: CanHal<MemoryCanPort, LatestImuSource, ManualClock> =
                CanHal::new(spec, hal_config, ports, source, clock.clone())?;
            let bench = Rc::new(RefCell::new(SimBench {
                controllers,
                imu,
                clock,
                start_position_m,
            }));
            bench.borrow_mut().step_to(0);
            let clock_bench = Rc::clone(&bench);
            let virtual_time = config.virtual_time();
            let mut plant = CanPlant {
                hal,
                bench: Some(bench),
                unresponsive: config
                    .can
                    .unresponsive_motor
                    .map(|m| (m.joint, (m.at_s * 1e9) as u64)),
            };
            plant.hal.enter_motor_mode()?;
            Ok(Backend {
                plant: Box::new(plant),
                clock: paced_or_virtual(virtual_time, move |to_ns| {
                    clock_bench.borrow_mut().step_to(to_ns)
                }),
                virtual_time,
            })
        }
        CanTransportKind::Socketcan => build_socketcan(config, spec, hal_config),
    }
}

#[cfg(feature = "socketcan")]
fn build_socketcan<'o>(
    config: &DaemonConfig,
    spec: &'static RobotSpec,
    hal_config: CanHalConfig,
) -> Result<Backend<'o>, BackendError> {
    use dribble_hal::can::{LcmImuSource, MonotonicClock as HalMonotonic, SocketCanTransport};
    let CanImuSource::Lcm { url, channel } = &config.can.imu else {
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
    let mut plant = CanPlant {
        hal: CanHal::new(spec, hal_config, buses, imu, HalMonotonic)?,
        bench: None,
        unresponsive: None,
    };
    plant.hal.enter_motor_mode()?;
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

delegate_hal!(CanPlant<T, I, C>, T: CanTransport, I: ImuSource, C: HalClock);

impl<T: CanTransport, I: ImuSource, C: HalClock> Plant for CanPlant<T, I, C> {
    fn after_period(&mut self, view: &LoopView<'_>) -> ControlFlow<()> {
        if let (Some(bench), Some((joint, at_ns))) = (&self.bench, self.unresponsive)
            && view.now_ns >= at_ns
        {
            bench.borrow_mut().controllers.set_responsive(joint, false);
            self.unresponsive = None;
        }
        ControlFlow::Continue(())
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        // Best effort: a motor that does not hear it times out to zero torque by itself.
        let _ = self.hal.exit_motor_mode();
        let bench = self.bench.as_ref()?.borrow();
        Some(ground_truth(
            bench.controllers.robot(),
            bench.start_position_m,
            0.0,
            None,
        ))
    }
}
