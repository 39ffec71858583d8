//! The MuJoCo simulated robot: the hardware-in-the-loop bench.
//!
//! [`SimRobot`] implements [`RobotIo`] and [`DetectionSource`] over a MuJoCo scene generated
//! from the robot specification (or a user's MJCF with the same joint names), a terrain from the paper's Table I, and the
//! ball. Like the robot's motor drivers, the backend computes PD torques at physics rate from the
//! last command (`tau = tau_ff + kp (q* − q) + kd (dq* − dq)`, clamped to the actuator peak) and
//! keeps applying the last command until another arrives. Time is virtual: it advances only in
//! [`SimRobot::step_to`], in whole physics steps, so a seeded run is bit-reproducible.
//!
//! Sensor noise, detection noise, dropouts and fault draws come from independent seeded streams
//! ([`noise::Stream`]).

pub mod actuation;
pub mod ball;
pub mod cameras;
pub mod faults;
pub mod mjcf;
pub mod noise;
#[cfg(feature = "render")]
pub mod render;
pub mod terrain;

use actuation::{Actuation, Actuator};
use ball::BallParams;
use cameras::{CameraSimParams, CameraStats, SimCameras};
use dribble_hal::camera::CameraModel;
use dribble_hal::robot::{RobotKind, RobotSpec};
use dribble_hal::types::{
    BallDetection, HalError, ImuSample, JOINT_COUNT, JointArray, LowCommand, LowState,
};
use dribble_hal::{DetectionSource, RobotIo, SimulatedRobot};
use faults::{FaultPlan, SensorNoise};
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use noise::{NoiseSource, Stream};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;
use terrain::{Terrain, TerrainKind, TerrainParams};

/// [`BallPlacement::WithinTwoMetres`]: distance from the robot's start, m (the paper's protocol
/// places the ball within 2 m; nearer than 0.5 m it would start under the robot).
pub const BALL_PLACEMENT_DISTANCE_M: [f64; 2] = [0.5, 2.0];
/// [`BallPlacement::WithinTwoMetres`]: largest bearing off the robot's heading, rad (45°).
pub const BALL_PLACEMENT_BEARING_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Where the ball starts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BallPlacement {
    /// Seeded, within 2 m of the robot: 0.5–2 m ahead, up to ±45° off its heading.
    WithinTwoMetres,
    /// At (x, y) in the world, m, resting on the ground.
    At([f64; 2]),
    /// At a distance (m) and a bearing off the robot's start heading (rad) from its start,
    /// resting on the ground (training draws these per episode).
    Around {
        /// Distance from the robot's start, m.
        distance_m: f64,
        /// Bearing off the start heading, rad (positive to the left).
        bearing_rad: f64,
    },
}

/// Everything that defines a simulated run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Which robot. Not part of the serialised form: whoever holds a simulator's settings in a
    /// file names the robot once, beside them (the daemon's top-level `robot`).
    #[serde(skip)]
    pub robot: RobotKind,
    /// A user MJCF scene to use instead of the generated one. It must contain the robot's 12
    /// joints by name and a floating base (a body named `base`, or else the first free body that
    /// is not `ball`); a body named `ball` is used as the ball if present. The user's scene
    /// brings its own ground: `terrain` is then only used for height queries.
    pub mjcf: Option<PathBuf>,
    /// The user MJCF's foot geoms in leg order (FR, FL, RR, RL), for foot contact; `None`:
    /// found by name ([`FOOT_GEOM_PATTERNS`]: the generated `FR_foot`, MuJoCo Menagerie's
    /// `FR`, ...). Named geoms that do not exist are an error.
    pub foot_geoms: Option<[String; 4]>,
    /// Which terrain.
    pub terrain: TerrainKind,
    /// Terrain parameters.
    pub terrain_params: TerrainParams,
    /// Ball parameters.
    pub ball: BallParams,
    /// Where the ball starts.
    pub ball_placement: BallPlacement,
    /// Physics step, s. Must divide the 2 ms IO period. The default 2 ms runs the motor PD at
    /// 500 Hz, the command rate and 2.5× finer than the 200 Hz PD legged_gym policies are
    /// trained with, and keeps the bench above 50× real time on one core; 1 ms is available
    /// for fidelity checks (identical standing heights to the millimetre, half the speed).
    pub physics_dt_s: f64,
    /// Seed of every random stream.
    pub seed: u64,
    /// Sensor noise.
    pub sensor_noise: SensorNoise,
    /// Camera models (front, bottom).
    pub cameras: [CameraModel; 2],
    /// Detection pipeline.
    pub detections: CameraSimParams,
    /// Scheduled faults.
    pub faults: FaultPlan,
    /// Robot start offset from the terrain's start point (the tile centre; on the course, the
    /// apron 1 m before the first tile), (x, y) in m.
    pub start_offset_m: [f64; 2],
    /// Robot heading at the start, rad from +x (counter-clockwise).
    pub start_yaw_rad: f64,
    /// The motor model and the action delay.
    pub actuation: Actuation,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            robot: RobotKind::Go2,
            mjcf: None,
            foot_geoms: None,
            terrain: TerrainKind::Flat,
            terrain_params: TerrainParams::default(),
            ball: BallParams::default(),
            ball_placement: BallPlacement::WithinTwoMetres,
            physics_dt_s: 0.002,
            seed: 0,
            sensor_noise: SensorNoise::default(),
            cameras: CameraModel::head_cameras(),
            detections: CameraSimParams::default(),
            faults: FaultPlan::default(),
            start_offset_m: [0.0, 0.0],
            start_yaw_rad: 0.0,
            actuation: Actuation::default(),
        }
    }
}

/// Ground-truth pose and velocity of a free body, world frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BodyState {
    /// Position, m.
    pub position_m: [f64; 3],
    /// Orientation (w, x, y, z).
    pub quaternion_wxyz: [f64; 4],
    /// Linear velocity, m/s (world frame).
    pub linear_velocity_m_s: [f64; 3],
    /// Angular velocity, rad/s (body frame, as MuJoCo stores free joints).
    pub angular_velocity_rad_s: [f64; 3],
}

/// Clean state samples kept for delayed delivery: 256 physics steps (512 ms at the default
/// 2 ms step).
const HISTORY: usize = 256;

/// Counters of what the simulator did, for tests and reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SimStats {
    /// Physics steps taken.
    pub physics_steps: u64,
    /// Commands accepted.
    pub commands_applied: u64,
    /// Commands dropped by fault injection.
    pub commands_dropped: u64,
    /// Camera counters.
    pub cameras: CameraStats,
}

/// Addresses of one free joint in `qpos` / `qvel`.
#[derive(Clone, Copy, Debug)]
struct FreeBody {
    body: usize,
    qpos: usize,
    qvel: usize,
}

/// The simulated robot.
pub struct SimRobot {
    config: SimConfig,
    spec: &'static RobotSpec,
    terrain: Terrain,
    data: MjData<Arc<MjModel>>,
    joint_qpos: [usize; JOINT_COUNT],
    joint_qvel: [usize; JOINT_COUNT],
    base: FreeBody,
    ball: Option<FreeBody>,
    ball_start_m: Option<[f64; 3]>,
    ball_geom: Option<usize>,
    foot_geoms: [Option<usize>; 4],
    dt_ns: u64,
    time_ns: u64,
    actuator: Actuator,
    applied_torque_nm: JointArray,
    previous_base_velocity_m_s: [f64; 3],
    history: heapless::Deque<LowState, HISTORY>,
    frozen_state: Option<LowState>,
    cameras: SimCameras,
    sensor_noise: NoiseSource,
    fault_noise: NoiseSource,
    stats: SimStats,
}

fn file_error(path: &str, message: impl Into<String>) -> HalError {
    HalError::File {
        path: path.to_string(),
        message: message.into(),
    }
}

/// The scene `config` generates, as MJCF, with the robot and the ball at their start: what
/// [`SimRobot::new`] loads when `config.mjcf` is `None` (and what `dribble-rt sim
/// --export-mjcf` writes for `python -m mujoco.viewer`).
pub fn generated_scene(config: &SimConfig) -> String {
    let spec = config.robot.spec();
    let terrain = Terrain::build(config.terrain, config.terrain_params);
    let [x0, y0] = start_xy_m(config, &terrain);
    let start_z =
        terrain.max_height_around_m(x0, y0, FOOTPRINT_RADIUS_M) + standing_height_m(spec) + 0.01;
    mjcf::scene(
        spec,
        &terrain,
        &config.ball,
        config.physics_dt_s,
        [x0, y0, start_z],
        ball_start_m(config, &terrain),
    )
}

impl SimRobot {
    /// Build the scene and place the robot (default pose) and the ball.
    pub fn new(config: SimConfig) -> Result<Self, HalError> {
        let spec = config.robot.spec();
        let dt_ns = (config.physics_dt_s * 1e9).round() as u64;
        if dt_ns == 0 || 2_000_000 % dt_ns != 0 {
            return Err(HalError::Simulator(format!(
                "physics_dt_s = {} must divide the 2 ms IO period",
                config.physics_dt_s
            )));
        }
        let terrain = Terrain::build(config.terrain, config.terrain_params);
        let [x0, y0] = start_xy_m(&config, &terrain);
        let start_z = terrain.max_height_around_m(x0, y0, FOOTPRINT_RADIUS_M)
            + standing_height_m(spec)
            + 0.01;
        let base_start = [x0, y0, start_z];
        let base_yaw = yaw_quaternion(config.start_yaw_rad);
        let ball_start = ball_start_m(&config, &terrain);
        let (model, origin) = match &config.mjcf {
            None => {
                let xml = generated_scene(&config);
                let model = MjModel::from_xml_string(&xml).map_err(|e| {
                    HalError::Simulator(format!("generated scene failed to load: {e:?}"))
                })?;
                (model, "generated scene".to_string())
            }
            Some(path) => {
                let shown = path.display().to_string();
                if !path.is_file() {
                    return Err(file_error(&shown, "MJCF file not found"));
                }
                let model = MjModel::from_xml(path)
                    .map_err(|e| file_error(&shown, format!("MJCF failed to load: {e:?}")))?;
                (model, shown)
            }
        };
        let model = Arc::new(model);
        let mut joint_qpos = [0; JOINT_COUNT];
        let mut joint_qvel = [0; JOINT_COUNT];
        let mut missing = Vec::new();
        for (i, name) in spec.joint_names.iter().enumerate() {
            match model.name_to_id(MjtObjBase::mjOBJ_JOINT, name) {
                Some(id) => {
                    joint_qpos[i] = model.jnt_qposadr()[id] as usize;
                    joint_qvel[i] = model.jnt_dofadr()[id] as usize;
                }
                None => missing.push(*name),
            }
        }
        if !missing.is_empty() {
            return Err(file_error(
                &origin,
                format!("missing joints: {}", missing.join(", ")),
            ));
        }
        let free_of_body = |body: usize| -> Option<FreeBody> {
            let joint = (0..model.ffi().njnt as usize).find(|&j| {
                model.jnt_bodyid()[j] as usize == body
                    && model.jnt_type()[j] == mujoco_rs::prelude::MjtJoint::mjJNT_FREE
            })?;
            Some(FreeBody {
                body,
                qpos: model.jnt_qposadr()[joint] as usize,
                qvel: model.jnt_dofadr()[joint] as usize,
            })
        };
        let ball_body = model.name_to_id(MjtObjBase::mjOBJ_BODY, mjcf::BALL_BODY);
        let ball = ball_body.and_then(free_of_body);
        let base = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, mjcf::BASE_BODY)
            .and_then(free_of_body)
            .or_else(|| {
                (1..model.ffi().nbody as usize)
                    .filter(|&b| Some(b) != ball_body)
                    .find_map(free_of_body)
            })
            .ok_or_else(|| {
                file_error(
                    &origin,
                    "no floating base: need a body named 'base' with a free joint",
                )
            })?;
        let ball_geom = ball.and_then(|b| {
            (0..model.ffi().ngeom as usize).find(|&g| model.geom_bodyid()[g] as usize == b.body)
        });
        let foot_geoms = find_foot_geoms(&model, config.foot_geoms.as_ref())
            .map_err(|message| file_error(&origin, message))?;
        if config.mjcf.is_some() && foot_geoms.iter().all(Option::is_none) {
            eprintln!(
                "dribble-rt: warning: {origin}: no foot geoms found (tried {}; name them with \
                 sim.foot_geoms): foot contact will not be reported",
                FOOT_GEOM_PATTERNS.join(", ")
            );
        }
        let mut data = MjData::new(model.clone());
        // Start in the default pose, at rest.
        {
            let qpos = data.qpos_mut();
            qpos[base.qpos..base.qpos + 3].copy_from_slice(&base_start);
            qpos[base.qpos + 3..base.qpos + 7].copy_from_slice(&base_yaw);
            if config.mjcf.is_some()
                && let Some(b) = ball
            {
                qpos[b.qpos..b.qpos + 3].copy_from_slice(&ball_start);
            }
            for i in 0..JOINT_COUNT {
                qpos[joint_qpos[i]] = spec.default_position_rad[i];
            }
        }
        if config.mjcf.is_some() {
            // User models may carry their own actuators; this backend drives joints with
            // generalised forces, so theirs are switched off.
            // SAFETY: writing a plain option flag of a model this struct owns before any step.
            unsafe {
                let m = Arc::as_ptr(&model) as *mut MjModel;
                (*m).ffi_mut().opt.disableflags |=
                    mujoco_rs::mujoco_c::mjtDisableBit::mjDSBL_ACTUATION as i32;
                (*m).ffi_mut().opt.timestep = config.physics_dt_s;
            }
        }
        data.forward();
        let cameras = SimCameras::new(config.cameras, config.detections, config.seed);
        let mut robot = Self {
            spec,
            terrain,
            joint_qpos,
            joint_qvel,
            base,
            ball,
            ball_start_m: None,
            ball_geom,
            foot_geoms,
            dt_ns,
            time_ns: 0,
            actuator: Actuator::new(&config.actuation, dt_ns)?,
            applied_torque_nm: [0.0; JOINT_COUNT],
            previous_base_velocity_m_s: [0.0; 3],
            history: heapless::Deque::new(),
            frozen_state: None,
            cameras,
            sensor_noise: NoiseSource::new(config.seed, Stream::Sensors),
            fault_noise: NoiseSource::new(config.seed, Stream::Faults),
            stats: SimStats::default(),
            data,
            config,
        };
        robot.record_state();
        robot.ball_start_m = robot.ball_state().map(|b| b.position_m);
        Ok(robot)
    }

    /// The configuration this run was built from.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// Simulated time, ns: what states and detections are stamped with.
    pub fn now_ns(&self) -> u64 {
        self.time_ns
    }

    /// Physics step, ns.
    pub fn physics_dt_ns(&self) -> u64 {
        self.dt_ns
    }

    /// Counters so far.
    pub fn stats(&self) -> SimStats {
        SimStats {
            cameras: self.cameras.stats(),
            ..self.stats
        }
    }

    /// Advance physics to `t_ns` (whole steps; a time already passed is a no-op).
    pub fn step_to(&mut self, t_ns: u64) {
        while self.time_ns + self.dt_ns <= t_ns {
            self.physics_step();
        }
    }

    fn physics_step(&mut self) {
        let t_s = self.time_ns as f64 * 1e-9;
        let q: JointArray = core::array::from_fn(|i| self.data.qpos()[self.joint_qpos[i]]);
        let dq: JointArray = core::array::from_fn(|i| self.data.qvel()[self.joint_qvel[i]]);
        let raw = self.actuator.torque(self.time_ns, &q, &dq);
        let peak = &self.spec.actuator_peak_torque_nm;
        self.applied_torque_nm = core::array::from_fn(|i| raw[i].clamp(-peak[i], peak[i]));
        let ball_force = self.ball.map(|b| {
            let v = &self.data.qvel()[b.qvel..b.qvel + 3];
            self.config
                .ball
                .resistance_force_n([v[0], v[1], v[2]], self.ball_touches_ground())
        });
        {
            let qfrc = self.data.qfrc_applied_mut();
            for i in 0..JOINT_COUNT {
                qfrc[self.joint_qvel[i]] = self.applied_torque_nm[i];
            }
        }
        let push = self.config.faults.push_force_n(t_s);
        let base_body = self.base.body;
        let ball_body = self.ball.map(|b| b.body);
        {
            let xfrc = self.data.xfrc_applied_mut();
            xfrc[base_body] = [push[0], push[1], push[2], 0.0, 0.0, 0.0];
            if let (Some(body), Some(f)) = (ball_body, ball_force) {
                xfrc[body] = [f[0], f[1], f[2], 0.0, 0.0, 0.0];
            }
        }
        let v = &self.data.qvel()[self.base.qvel..self.base.qvel + 3];
        self.previous_base_velocity_m_s = [v[0], v[1], v[2]];
        self.data.step();
        self.time_ns += self.dt_ns;
        self.stats.physics_steps += 1;
        if let Some(ball) = self.ball_state() {
            let in_base = self.world_to_base(ball.position_m);
            self.cameras
                .capture(self.time_ns, in_base, self.config.ball.radius_m);
        }
        self.record_state();
    }

    fn ball_touches_ground(&self) -> bool {
        let Some(ball_geom) = self.ball_geom else {
            return false;
        };
        self.data.contact().iter().any(|c| {
            let other = if c.geom[0] as usize == ball_geom {
                c.geom[1]
            } else if c.geom[1] as usize == ball_geom {
                c.geom[0]
            } else {
                return false;
            };
            // Terrain geoms belong to the world body.
            other >= 0 && self.data.model().geom_bodyid()[other as usize] == 0
        })
    }

    fn foot_contacts(&self) -> Option<[bool; 4]> {
        if self.foot_geoms.iter().any(Option::is_none) {
            return None;
        }
        let mut touching = [false; 4];
        for c in self.data.contact() {
            for (leg, foot) in self.foot_geoms.iter().enumerate() {
                if foot.is_some_and(|f| c.geom[0] as usize == f || c.geom[1] as usize == f) {
                    touching[leg] = true;
                }
            }
        }
        Some(touching)
    }

    /// Sample the clean state after a step into the history.
    fn record_state(&mut self) {
        let base = self.base_state();
        let dt_s = self.dt_ns as f64 * 1e-9;
        let accel_world: [f64; 3] = core::array::from_fn(|k| {
            (base.linear_velocity_m_s[k] - self.previous_base_velocity_m_s[k]) / dt_s
                + if k == 2 { 9.81 } else { 0.0 }
        });
        let imu = ImuSample {
            quaternion_wxyz: base.quaternion_wxyz,
            gyro_rad_s: base.angular_velocity_rad_s,
            accel_m_s2: rotate_inverse(base.quaternion_wxyz, accel_world),
        };
        let state = LowState {
            stamp_ns: self.time_ns,
            joint_position_rad: core::array::from_fn(|i| self.data.qpos()[self.joint_qpos[i]]),
            joint_velocity_rad_s: core::array::from_fn(|i| self.data.qvel()[self.joint_qvel[i]]),
            joint_torque_estimate_nm: self.applied_torque_nm,
            imu,
            foot_contact: self.foot_contacts(),
        };
        if self.history.is_full() {
            self.history.pop_front();
        }
        let _ = self.history.push_back(state);
    }

    /// The generalised coordinates of the whole scene (what a renderer of it needs).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Ground truth of the robot's base.
    pub fn base_state(&self) -> BodyState {
        self.body_state(self.base)
    }

    /// Where the ball was placed at the start (world), m.
    pub fn ball_start_m(&self) -> Option<[f64; 3]> {
        self.ball_start_m
    }

    /// Ground truth of the ball, if the scene has one.
    pub fn ball_state(&self) -> Option<BodyState> {
        self.ball.map(|b| self.body_state(b))
    }

    fn body_state(&self, body: FreeBody) -> BodyState {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let p = body.qpos;
        let v = body.qvel;
        BodyState {
            position_m: [qpos[p], qpos[p + 1], qpos[p + 2]],
            quaternion_wxyz: [qpos[p + 3], qpos[p + 4], qpos[p + 5], qpos[p + 6]],
            linear_velocity_m_s: [qvel[v], qvel[v + 1], qvel[v + 2]],
            angular_velocity_rad_s: [qvel[v + 3], qvel[v + 4], qvel[v + 5]],
        }
    }

    /// A world point in the robot's base frame.
    pub fn world_to_base(&self, p_world: [f64; 3]) -> [f64; 3] {
        let base = self.base_state();
        let d = core::array::from_fn(|k| p_world[k] - base.position_m[k]);
        rotate_inverse(base.quaternion_wxyz, d)
    }

    /// Height of the base above the terrain beneath it, m.
    pub fn base_height_m(&self) -> f64 {
        let p = self.base_state().position_m;
        p[2] - self.terrain.height_at(p[0], p[1])
    }

    /// Put the ball at `position_m` (world) with `velocity_m_s`, rolling without slipping.
    pub fn set_ball(&mut self, position_m: [f64; 3], velocity_m_s: [f64; 3]) {
        let Some(b) = self.ball else { return };
        let r = self.config.ball.radius_m;
        {
            let qpos = self.data.qpos_mut();
            qpos[b.qpos..b.qpos + 3].copy_from_slice(&position_m);
            qpos[b.qpos + 3..b.qpos + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        }
        let qvel = self.data.qvel_mut();
        qvel[b.qvel..b.qvel + 3].copy_from_slice(&velocity_m_s);
        // Rolling on the ground: omega = z × v / r.
        qvel[b.qvel + 3..b.qvel + 6].copy_from_slice(&[
            -velocity_m_s[1] / r,
            velocity_m_s[0] / r,
            0.0,
        ]);
        self.data.forward();
    }

    /// Add `mass_kg` to the base body (a payload; training randomises it per episode). The
    /// model belongs to this robot alone, so the change lasts for its lifetime.
    pub fn add_base_mass_kg(&mut self, mass_kg: f64) {
        let model = self.data.model() as *const MjModel as *mut MjModel;
        // SAFETY: the model is owned by this robot (its data holds the only other handle) and
        // no step is running; body_mass has nbody entries and base.body is one of them.
        unsafe {
            let m = (*model).ffi_mut();
            *m.body_mass.add(self.base.body) += mass_kg;
        }
    }

    /// Start from `joint_position_rad` (clamped to the joint limits) at rest in the joints,
    /// the base moving at `base_velocity_m_s` (world frame) and `base_angular_velocity_rad_s`
    /// (base frame): a randomised episode start, as legged_gym's resets draw one. The base is
    /// raised or lowered so the lowest foot is 1 cm above the ground, as in the default start;
    /// without it a straighter leg would start inside the ground.
    pub fn set_start_state(
        &mut self,
        joint_position_rad: &JointArray,
        base_velocity_m_s: [f64; 3],
        base_angular_velocity_rad_s: [f64; 3],
    ) -> Result<(), HalError> {
        if self.foot_geoms.iter().any(Option::is_none) {
            return Err(HalError::Simulator(
                "a randomised start needs the four foot geoms (sim.foot_geoms)".into(),
            ));
        }
        let q = self.spec.clamp_position(joint_position_rad);
        for (i, &q_rad) in q.iter().enumerate() {
            self.data.qpos_mut()[self.joint_qpos[i]] = q_rad;
            self.data.qvel_mut()[self.joint_qvel[i]] = 0.0;
        }
        self.data.forward();
        let radius_m = self.spec.foot_radius_m;
        let clearance_m = self
            .foot_geoms
            .iter()
            .flatten()
            .map(|&g| {
                let p = self.data.geom_xpos()[g];
                p[2] - radius_m - self.terrain.height_at(p[0], p[1])
            })
            .fold(f64::INFINITY, f64::min);
        let base = self.base;
        self.data.qpos_mut()[base.qpos + 2] += 0.01 - clearance_m;
        let qvel = self.data.qvel_mut();
        qvel[base.qvel..base.qvel + 3].copy_from_slice(&base_velocity_m_s);
        qvel[base.qvel + 3..base.qvel + 6].copy_from_slice(&base_angular_velocity_rad_s);
        self.data.forward();
        self.previous_base_velocity_m_s = base_velocity_m_s;
        self.history.clear();
        self.record_state();
        Ok(())
    }

    /// The ray-cast height of the collision surface under (x, y), m: the geometry as MuJoCo
    /// sees it, used to check the built terrain.
    pub fn ray_height_m(&mut self, x_m: f64, y_m: f64) -> Option<f64> {
        let top = 10.0;
        // Terrain geoms are in group 1 (see `mjcf`): the ray sees nothing else.
        let mut groups = [0u8; mujoco_rs::mujoco_c::mjNGROUP as usize];
        groups[mjcf::TERRAIN_GROUP] = 1;
        let (geom, distance) = self.data.ray(
            &[x_m, y_m, top],
            &[0.0, 0.0, -1.0],
            Some(&groups),
            true,
            None,
            None,
        );
        geom.map(|_| top - distance)
    }

    fn noisy(&mut self, mut state: LowState) -> LowState {
        let n = self.config.sensor_noise;
        for i in 0..JOINT_COUNT {
            state.joint_position_rad[i] += self.sensor_noise.gaussian(n.joint_position_rad);
            state.joint_velocity_rad_s[i] += self.sensor_noise.gaussian(n.joint_velocity_rad_s);
        }
        let small = [
            self.sensor_noise.gaussian(n.attitude_rad),
            self.sensor_noise.gaussian(n.attitude_rad),
            self.sensor_noise.gaussian(n.attitude_rad),
        ];
        state.imu.quaternion_wxyz = perturb(state.imu.quaternion_wxyz, small);
        for k in 0..3 {
            state.imu.gyro_rad_s[k] += self.sensor_noise.gaussian(n.gyro_rad_s);
            state.imu.accel_m_s2[k] += self.sensor_noise.gaussian(n.accel_m_s2);
        }
        state
    }
}

/// How foot geoms are named, `{leg}` standing for FR, FL, RR, RL: the generated models'
/// `FR_foot`, MuJoCo Menagerie's Go2/Go1 `FR`, and lower-case variants.
pub const FOOT_GEOM_PATTERNS: [&str; 4] =
    ["{leg}_foot", "{leg}", "{leg_lower}_foot", "{leg_lower}"];

/// The foot geom of each leg: the configured names (each must exist), or the first name of
/// [`FOOT_GEOM_PATTERNS`] the model has.
fn find_foot_geoms(
    model: &MjModel,
    configured: Option<&[String; 4]>,
) -> Result<[Option<usize>; 4], String> {
    let id = |name: &str| model.name_to_id(MjtObjBase::mjOBJ_GEOM, name);
    if let Some(names) = configured {
        let mut found = [None; 4];
        for (leg, name) in names.iter().enumerate() {
            found[leg] =
                Some(id(name).ok_or_else(|| format!("sim.foot_geoms: no geom named '{name}'"))?);
        }
        return Ok(found);
    }
    Ok(core::array::from_fn(|leg| {
        let upper = dribble_hal::robot::LEG_NAMES[leg];
        let lower = upper.to_lowercase();
        FOOT_GEOM_PATTERNS.iter().find_map(|pattern| {
            id(&pattern
                .replace("{leg_lower}", &lower)
                .replace("{leg}", upper))
        })
    }))
}

/// Base height at which the default pose's lowest foot touches flat ground.
fn standing_height_m(spec: &RobotSpec) -> f64 {
    (0..4)
        .map(|leg| {
            let thigh = spec.default_position_rad[leg * 3 + 1];
            let calf = spec.default_position_rad[leg * 3 + 2];
            spec.thigh_length_m * thigh.cos() + spec.calf_length_m * (thigh + calf).cos()
        })
        .fold(0.0, f64::max)
        + spec.foot_radius_m
}

/// Half the size of a standing robot's footprint: it is placed above the highest ground there.
const FOOTPRINT_RADIUS_M: f64 = 0.35;

/// The robot's start (x, y): the terrain's start point plus the configured offset, m.
fn start_xy_m(config: &SimConfig, terrain: &Terrain) -> [f64; 2] {
    let [x, y] = terrain.start_xy_m();
    [x + config.start_offset_m[0], y + config.start_offset_m[1]]
}

/// The unit quaternion (w, x, y, z) of a rotation by `yaw_rad` about +z.
pub fn yaw_quaternion(yaw_rad: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw_rad).sin_cos();
    [c, 0.0, 0.0, s]
}

fn ball_start_m(config: &SimConfig, terrain: &Terrain) -> [f64; 3] {
    let around = |distance: f64, bearing: f64| {
        let [x0, y0] = start_xy_m(config, terrain);
        let heading = config.start_yaw_rad + bearing;
        [x0 + distance * heading.cos(), y0 + distance * heading.sin()]
    };
    let [x, y] = match config.ball_placement {
        BallPlacement::At(xy) => xy,
        BallPlacement::Around {
            distance_m,
            bearing_rad,
        } => around(distance_m, bearing_rad),
        BallPlacement::WithinTwoMetres => {
            let mut placement = NoiseSource::new(config.seed, Stream::Placement);
            let [near, far] = BALL_PLACEMENT_DISTANCE_M;
            let distance = placement.uniform_in(near, far);
            let bearing =
                placement.uniform_in(-BALL_PLACEMENT_BEARING_RAD, BALL_PLACEMENT_BEARING_RAD);
            around(distance, bearing)
        }
    };
    // Dropped from just above the highest the ground can be there, so it never starts inside it.
    let clearance = if terrain
        .tile_at(x, y)
        .is_some_and(|t| t.kind == TerrainKind::Rough)
    {
        terrain.params.rough_elevation_range_m
    } else {
        0.0
    };
    [
        x,
        y,
        terrain.height_at(x, y) + config.ball.radius_m + clearance + 0.002,
    ]
}

/// v rotated by the inverse of unit quaternion q (world → body).
pub fn rotate_inverse(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    rotate([q[0], -q[1], -q[2], -q[3]], v)
}

/// v rotated by unit quaternion q (body → world).
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    // t = 2 q_vec × v; v' = v + w t + q_vec × t
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// q rotated by the small rotation vector `delta` (body frame), renormalised.
fn perturb(q: [f64; 4], delta: [f64; 3]) -> [f64; 4] {
    let d = [1.0, 0.5 * delta[0], 0.5 * delta[1], 0.5 * delta[2]];
    let [w1, x1, y1, z1] = q;
    let [w2, x2, y2, z2] = d;
    let r = [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ];
    let n = r.iter().map(|c| c * c).sum::<f64>().sqrt();
    r.map(|c| c / n)
}

impl RobotIo for SimRobot {
    fn spec(&self) -> &RobotSpec {
        self.spec
    }

    fn read_state(&mut self) -> Result<LowState, HalError> {
        let t_s = self.time_ns as f64 * 1e-9;
        let delay_ns = (self.config.faults.state_delay_s * 1e9).round() as u64;
        let wanted_ns = self.time_ns.saturating_sub(delay_ns);
        let sample = self
            .history
            .iter()
            .rev()
            .find(|s| s.stamp_ns <= wanted_ns)
            .or(self.history.front())
            .copied()
            .ok_or(HalError::NoState)?;
        let in_loss = self
            .config
            .faults
            .state_loss
            .is_some_and(|w| w.contains(t_s));
        let mut clean = if in_loss {
            *self.frozen_state.get_or_insert(sample)
        } else {
            self.frozen_state = None;
            sample
        };
        self.config.faults.bias_joint_sensors(
            t_s,
            &mut clean.joint_position_rad,
            &mut clean.joint_torque_estimate_nm,
        );
        Ok(self.noisy(clean))
    }

    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        let t_s = self.time_ns as f64 * 1e-9;
        let faults = &self.config.faults;
        let dropped = faults.command_loss.is_some_and(|w| w.contains(t_s))
            || (faults.command_loss_probability > 0.0
                && self.fault_noise.bernoulli(faults.command_loss_probability));
        if dropped {
            self.stats.commands_dropped += 1;
        } else {
            self.actuator.receive(self.time_ns, command);
            self.stats.commands_applied += 1;
        }
        Ok(())
    }
}

impl DetectionSource for SimRobot {
    fn poll_detection(&mut self) -> Option<BallDetection> {
        self.cameras.poll(self.time_ns)
    }
}

/// The protocol emulators (the LCM bridge, the simulated CAN motor controllers) drive the
/// MuJoCo robot through this seam. They see the clean measured state (the emulated robot's
/// own sensors add no noise) and their commands pass through the same fault injection as
/// [`RobotIo::write_command`].
impl SimulatedRobot for SimRobot {
    fn state(&self) -> LowState {
        self.history
            .back()
            .copied()
            .unwrap_or(LowState::zeroed(self.time_ns))
    }

    fn apply(&mut self, command: &LowCommand) {
        // The sim's write path cannot fail.
        let _ = self.write_command(command);
    }

    fn step_to(&mut self, t_ns: u64) {
        SimRobot::step_to(self, t_ns);
    }
}
