//! The simulator behind a backend: the in-process simulated robot of `hal = "sim"`, and the
//! robot sides the bench puts behind the hardware backends (the emulated LCM bridge, the
//! emulated Go2, the simulated CAN bus), each moving a MuJoCo robot and reporting its ground
//! truth at the end. [`SimulatedRobots`] hands them to the daemon
//! ([`dribble_runtime::plant::Simulator`]).

use dribble_estimators::BallEstimate;
use dribble_hal::clock::{Clock, ManualClock, MonotonicClock, VirtualClock};
use dribble_hal::emulation::{EmulatorThread, RobotSideEmulator};
use dribble_hal::handoff::LatestWriter;
use dribble_hal::{
    BallDetection, DetectionSource, HalError, ImuSample, JOINT_COUNT, LowCommand, LowState,
    RobotIo, RobotSpec, SimulatedRobot,
};
use dribble_hal_can::sim::{SimulatedFirmware, SimulatedMotorBench};
use dribble_hal_can::{
    CanHal, CanHalConfig, LatestImuSource, MemoryCanPort, MotorConfig, latest_imu,
};
use dribble_hal_lcm::{BridgeEmulator, LcmHalConfig};
use dribble_hal_sim::{SimRobot, rotate_inverse};
use dribble_hal_unitree::{DdsConfig, Emulator};
use dribble_runtime::config::{CanImuSource, DaemonConfig};
use dribble_runtime::plant::{
    Backend, BackendError, BenchSide, BodyMotion, CanPlant, GroundTruth, LoopView, Plant,
    Simulator, parse_url,
};
use dribble_runtime::supervisor::Mode;
use std::cell::RefCell;
use std::ops::ControlFlow;
use std::rc::Rc;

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

/// The bench's simulated robots, each built from the configuration's `[sim]` world; the
/// in-process one shows every period to the observer, if any.
#[derive(Default)]
pub struct SimulatedRobots<'o> {
    observer: Option<Observer<'o>>,
}

impl<'o> SimulatedRobots<'o> {
    /// The robots, the in-process one observed by `observer`.
    pub fn observed(observer: Observer<'o>) -> Self {
        Self {
            observer: Some(observer),
        }
    }
}

impl<'o> Simulator<'o> for SimulatedRobots<'o> {
    fn in_process(&mut self, config: &DaemonConfig) -> Result<Backend<'o>, BackendError> {
        build_sim(config, self.observer.take())
    }

    fn lcm_bridge(
        &mut self,
        config: &DaemonConfig,
    ) -> Result<(LcmHalConfig, Box<dyn BenchSide>), BackendError> {
        emulated_bridge(config)
    }

    fn go2(
        &mut self,
        config: &DaemonConfig,
        dds: &DdsConfig,
    ) -> Result<Box<dyn BenchSide>, BackendError> {
        emulated_go2(config, dds)
    }

    fn can_bus(
        &mut self,
        config: &DaemonConfig,
        spec: &'static RobotSpec,
        hal_config: CanHalConfig,
        motors: [MotorConfig; JOINT_COUNT],
    ) -> Result<Backend<'o>, BackendError> {
        simulated_can(config, spec, hal_config, motors)
    }
}

/// `hal = "sim"`: the simulated robot in process, on the virtual clock or paced by the wall.
fn build_sim<'o>(
    config: &DaemonConfig,
    observer: Option<Observer<'o>>,
) -> Result<Backend<'o>, BackendError> {
    let virtual_time = config.virtual_time();
    let robot = Rc::new(RefCell::new(SimRobot::new(config.sim_config())?));
    let clock_robot = Rc::clone(&robot);
    let advance = move |to_ns: u64| clock_robot.borrow_mut().step_to(to_ns);
    Ok(Backend {
        plant: Box::new(SimPlant::new(robot, observer)),
        clock: paced_or_virtual(virtual_time, advance),
        virtual_time,
    })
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
struct PacedClock<F: FnMut(u64)> {
    wall: MonotonicClock,
    origin_ns: u64,
    advanced_to_ns: u64,
    advance: F,
}

impl<F: FnMut(u64)> PacedClock<F> {
    /// A clock starting now, advancing its world through `advance(to_ns)`.
    fn new(advance: F) -> Self {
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
        ball_course_tiles_crossed: robot
            .ball_state()
            .and_then(|b| robot.terrain().course_tiles_behind(b.position_m[0])),
        course_tiles: (!robot.terrain().is_centred()).then(|| robot.terrain().tiles.len()),
    }
}

impl RobotIo for SimPlant<'_> {
    fn spec(&self) -> &RobotSpec {
        // The spec is static data behind the robot kind; borrowing the cell here would tie the
        // reference to a guard.
        self.robot.borrow().spec().kind.spec()
    }
    fn read_state(&mut self) -> Result<LowState, HalError> {
        self.robot.borrow_mut().read_state()
    }
    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        self.robot.borrow_mut().write_command(command)
    }
}

impl DetectionSource for SimPlant<'_> {
    fn poll_detection(&mut self) -> Option<BallDetection> {
        self.robot.borrow_mut().poll_detection()
    }
}

impl Plant for SimPlant<'_> {
    fn detections(&mut self) -> Option<&mut dyn DetectionSource> {
        Some(self)
    }

    fn body_motion(&mut self) -> BodyMotion {
        sim_body_motion(&self.robot.borrow())
    }

    fn truth(&self) -> dribble_runtime::telemetry::TruthRecord {
        let robot = self.robot.borrow();
        let base = robot.base_state();
        let ball = robot.ball_state();
        dribble_runtime::telemetry::TruthRecord {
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

/// Two free UDP ports on 127.0.0.1 for the emulated bridge's two ends, bound together (so they
/// differ) and released.
fn free_loopback_ports() -> Result<[u16; 2], BackendError> {
    let bound = || -> std::io::Result<(std::net::UdpSocket, u16)> {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let port = socket.local_addr()?.port();
        Ok((socket, port))
    };
    let lcm = |e| BackendError::from(dribble_hal_lcm::LcmError::from(e));
    let ((_first, a), (_second, b)) = (bound().map_err(lcm)?, bound().map_err(lcm)?);
    Ok([a, b])
}

/// The simulated robot side behind a hardware backend on the bench: its emulator thread,
/// silenced at a configured time (the dead-link bench), and the ground truth of its model at
/// the end.
struct EmulatedRobotSide<E> {
    thread: Option<EmulatorThread<E>>,
    silent_at_ns: Option<u64>,
}

impl<E: RobotSideEmulator<Robot = SimRobot>> EmulatedRobotSide<E> {
    fn boxed(thread: EmulatorThread<E>, silent_at_s: Option<f64>) -> Box<dyn BenchSide> {
        Box::new(Self {
            thread: Some(thread),
            silent_at_ns: silent_at_s.map(|s| (s * 1e9) as u64),
        })
    }
}

impl<E: RobotSideEmulator<Robot = SimRobot>> BenchSide for EmulatedRobotSide<E> {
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

/// `lcm.bridge = "emulated"`: the bridge emulator on its own thread, over two loopback ports,
/// and the HAL's configuration to reach it (the configured url is not used).
fn emulated_bridge(
    config: &DaemonConfig,
) -> Result<(LcmHalConfig, Box<dyn BenchSide>), BackendError> {
    let [hal_port, bridge_port] = free_loopback_ports()?;
    let url = |target: u16, bind: u16| {
        parse_url(
            "lcm.url",
            &format!("udp://127.0.0.1:{target}?bind=127.0.0.1:{bind}"),
        )
    };
    let robot = SimRobot::new(config.sim_config())?;
    let bridge = BridgeEmulator::new(
        robot,
        &url(hal_port, bridge_port)?,
        config.lcm.channels.clone(),
    )?
    .spawn()?;
    Ok((
        LcmHalConfig::new(url(bridge_port, hal_port)?),
        EmulatedRobotSide::boxed(bridge, config.bench.bridge_stops_at_s),
    ))
}

/// `unitree.robot = "emulated"`: the Go2 emulator on its own thread in the configured domain.
fn emulated_go2(
    config: &DaemonConfig,
    dds: &DdsConfig,
) -> Result<Box<dyn BenchSide>, BackendError> {
    let robot = SimRobot::new(config.sim_config())?;
    let emulator = Emulator::new(robot, dds)?.spawn()?;
    Ok(EmulatedRobotSide::boxed(
        emulator,
        config.bench.emulator_stops_at_s,
    ))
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

/// The bench behind the CAN HAL (shared with the clock, which steps it), and the motor that
/// stops replying at a configured time.
struct SimulatedBus {
    bench: Rc<RefCell<SimBench>>,
    unresponsive: Option<(usize, u64)>,
}

impl BenchSide for SimulatedBus {
    fn after_period(&mut self, now_ns: u64) {
        if let Some((joint, at_ns)) = self.unresponsive
            && now_ns >= at_ns
        {
            self.bench
                .borrow_mut()
                .controllers
                .set_responsive(joint, false);
            self.unresponsive = None;
        }
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        let bench = self.bench.borrow();
        Some(ground_truth(
            bench.controllers.robot(),
            bench.start_position_m,
            0.0,
            None,
        ))
    }
}

/// `can.transport = "simulated"`: in-memory buses to simulated MIT-mode controllers moving the
/// simulator, on the virtual clock (or paced by the wall with `realtime`).
fn simulated_can<'o>(
    config: &DaemonConfig,
    spec: &'static RobotSpec,
    hal_config: CanHalConfig,
    motors: [MotorConfig; JOINT_COUNT],
) -> Result<Backend<'o>, BackendError> {
    if config.can.imu != CanImuSource::Simulated {
        return Err(BackendError::Config {
            field: "can.imu",
            message: "the simulated transport takes the simulator's IMU (source = \"simulated\")"
                .into(),
        });
    }
    let robot = SimRobot::new(config.sim_config())?;
    let start_position_m = robot.base_state().position_m;
    let (controllers, ports) = SimulatedMotorBench::new(robot, motors, SimulatedFirmware::Classic);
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
    let side = SimulatedBus {
        bench,
        unresponsive: config
            .bench
            .unresponsive_motor
            .map(|m| (m.joint, (m.at_s * 1e9) as u64)),
    };
    let plant = CanPlant::new(hal, Some(Box::new(side)))?;
    Ok(Backend {
        plant: Box::new(plant),
        clock: paced_or_virtual(virtual_time, move |to_ns| {
            clock_bench.borrow_mut().step_to(to_ns)
        }),
        virtual_time,
    })
}
