//! The physical side of one training world, shared by the tasks: the simulated robot and its
//! ball, the episode's randomised parameters, command delivery through the action delay, and
//! the sensor reading into the runtime's `Signals`. A task ([`crate::env`]'s low-level skills,
//! the high level) owns one per world and adds its observation, command and reward.

use crate::config::{EnvConfig, Randomisation};
use crate::dribbling::{BallTruth, BallView};
use dribble_hal::{
    HalError, JOINT_COUNT, JointArray, LowCommand, RobotIo, RobotKind, RobotSpec,
    roll_pitch_yaw_rad,
};
use dribble_hal_sim::faults::{FaultPlan, Push, SensorNoise};
use dribble_hal_sim::terrain::{TerrainKind, TerrainParams};
use dribble_hal_sim::{BallPlacement, SimConfig, SimRobot, rotate};
use dribble_skills::{JointAction, Signals};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Physics steps between policy steps are taken in this many-ns increments (2 ms).
pub(crate) const PHYSICS_DT_S: f64 = 0.002;

/// Parameters drawn per episode.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Draw {
    pub(crate) friction: f64,
    pub(crate) added_mass_kg: f64,
    pub(crate) motor_strength: f64,
    pub(crate) kp_factor: f64,
    pub(crate) kd_factor: f64,
    pub(crate) delay_ns: u64,
}

/// One world's robot, ball and episode parameters.
pub(crate) struct Body {
    /// The simulated robot (with the ball).
    pub(crate) robot: SimRobot,
    /// The world's random stream (parameters, commands, the ball view).
    pub(crate) rng: ChaCha8Rng,
    /// This episode's randomised parameters.
    pub(crate) draw: Draw,
    /// The terrain kind of this world.
    pub(crate) kind: TerrainKind,
    /// The terrain level (difficulty) of this episode.
    pub(crate) level: usize,
    /// Commands in flight through the action delay, with their delivery times.
    pending: Vec<(u64, LowCommand)>,
    /// The joint targets and gains being sent.
    pub(crate) action: JointAction,
    /// The runtime's signal table, filled from the sensors.
    pub(crate) signals: Signals,
    /// How the skill sees the ball (tasks with a ball).
    pub(crate) ball_view: Option<BallView>,
}

impl Body {
    /// A world on `kind` at `level`, its robot a placeholder until [`Body::begin_episode`].
    pub(crate) fn new(
        rng: ChaCha8Rng,
        kind: TerrainKind,
        level: usize,
        ball_view: Option<BallView>,
    ) -> Result<Self, HalError> {
        Ok(Self {
            robot: SimRobot::new(SimConfig::default())?,
            rng,
            draw: Draw::default(),
            kind,
            level,
            pending: Vec::with_capacity(4),
            action: JointAction::ZERO,
            signals: Signals::ZERO,
            ball_view,
        })
    }

    /// Draw the episode's parameters and build its world (terrain, friction, pushes, ball,
    /// heading, added mass); nothing is in flight afterwards.
    pub(crate) fn begin_episode(
        &mut self,
        robot: RobotKind,
        config: &EnvConfig,
    ) -> Result<(), HalError> {
        self.draw = draw_parameters(&mut self.rng, &config.randomisation);
        let sim = self.episode_sim_config(robot, config);
        self.robot = SimRobot::new(sim)?;
        self.robot.add_base_mass_kg(self.draw.added_mass_kg);
        self.draw_start_state(robot.spec(), &config.randomisation)?;
        self.pending.clear();
        Ok(())
    }

    /// legged_gym's randomised start: scaled default joint angles and a moving base. The
    /// default start draws nothing, so configurations without it keep their streams.
    fn draw_start_state(&mut self, spec: &RobotSpec, r: &Randomisation) -> Result<(), HalError> {
        let moving = r.start_base_velocity_m_s > 0.0 || r.start_base_angular_velocity_rad_s > 0.0;
        if r.start_joint_scale == [1.0, 1.0] && !moving {
            return Ok(());
        }
        let rng = &mut self.rng;
        let q: JointArray = core::array::from_fn(|i| {
            spec.default_position_rad[i] * uniform(rng, r.start_joint_scale)
        });
        let v = r.start_base_velocity_m_s;
        let w = r.start_base_angular_velocity_rad_s;
        let velocity = core::array::from_fn(|_| uniform(rng, [-v, v]));
        let angular = core::array::from_fn(|_| uniform(rng, [-w, w]));
        self.robot.set_start_state(&q, velocity, angular)
    }

    /// The episode's simulated world: this level's terrain, the drawn friction, a push
    /// schedule, the ball's start and a random heading.
    fn episode_sim_config(&mut self, robot: RobotKind, config: &EnvConfig) -> SimConfig {
        let r = &config.randomisation;
        let rng = &mut self.rng;
        let fraction = (self.level + 1) as f64 / config.terrain.levels as f64;
        let paper = TerrainParams::default();
        let terrain_params = TerrainParams {
            tile_size_m: 40.0,
            apron_m: 30.0,
            ramp_slope: paper.ramp_slope * 1.5 * fraction,
            rough_elevation_range_m: paper.rough_elevation_range_m * 1.5 * fraction,
            rough_seed: rng.random(),
            stair_height_m: paper.stair_height_m * 1.5 * fraction,
            friction: self.draw.friction,
            ..paper
        };
        let pushes = push_schedule(rng, r, config.episode_s);
        SimConfig {
            robot,
            terrain: self.kind,
            terrain_params,
            ball_placement: match &config.dribbling {
                Some(d) => BallPlacement::Around {
                    distance_m: uniform(rng, d.ball_distance_m),
                    bearing_rad: uniform(rng, d.ball_bearing_rad),
                },
                // Out of the way, on the apron.
                None => BallPlacement::At([-25.0, 15.0]),
            },
            seed: rng.random(),
            sensor_noise: if config.sensor_noise {
                SensorNoise::default()
            } else {
                SensorNoise::NONE
            },
            faults: FaultPlan {
                pushes,
                ..FaultPlan::default()
            },
            start_offset_m: [0.0, 0.0],
            start_yaw_rad: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            ..SimConfig::default()
        }
    }

    /// The decoded action as motor commands, with this episode's gain factors.
    pub(crate) fn low_command(&self) -> LowCommand {
        let d = &self.draw;
        LowCommand {
            position_rad: self.action.position_rad,
            velocity_rad_s: [0.0; JOINT_COUNT],
            kp_nm_rad: self
                .action
                .kp_nm_rad
                .map(|k| k * d.kp_factor * d.motor_strength),
            kd_nm_s_rad: self
                .action
                .kd_nm_s_rad
                .map(|k| k * d.kd_factor * d.motor_strength),
            torque_ff_nm: [0.0; JOINT_COUNT],
        }
    }

    /// Send the decoded action, `delay_ns` late, and step the physics through one policy
    /// period of `period_ns` (the motors get each command at the first physics step due).
    pub(crate) fn deliver(&mut self, period_ns: u64) {
        let start_ns = self.robot.now_ns();
        let command = self.low_command();
        self.pending.push((start_ns + self.draw.delay_ns, command));
        let dt_ns = self.robot.physics_dt_ns();
        let mut t = start_ns;
        while t < start_ns + period_ns {
            if let Some(i) = self.pending.iter().rposition(|(at, _)| *at <= t) {
                let (_, due) = self.pending[i];
                let _ = self.robot.write_command(&due);
                self.pending.drain(..=i);
            }
            t += dt_ns;
            self.robot.step_to(t);
        }
    }

    /// Read the sensors into the signals, and the ball as the skill receives it.
    pub(crate) fn sense(&mut self) -> Result<(), HalError> {
        let state = self.robot.read_state()?;
        self.signals.update_from_low_state(&state);
        if let (Some(view), Some(ball)) = (&mut self.ball_view, self.robot.ball_state()) {
            let body = self.robot.world_to_base(ball.position_m);
            self.signals.ball_position_m = view.observe(&mut self.rng, body).map(|x| x as f32);
        }
        Ok(())
    }

    /// The ball's ground truth for the rewards under a world-frame ball-velocity command,
    /// with the kicking point at `kicking_point_m` in the body frame (`None` without a ball).
    pub(crate) fn ball_truth(
        &self,
        kicking_point_m: [f64; 3],
        command_m_s: [f64; 2],
    ) -> Option<BallTruth> {
        let ball = self.robot.ball_state()?;
        let base = self.robot.base_state();
        let q = base.quaternion_wxyz;
        let offset = rotate(q, kicking_point_m);
        let w = base.angular_velocity_rad_s;
        let p = kicking_point_m;
        let spin_body = [
            w[1] * p[2] - w[2] * p[1],
            w[2] * p[0] - w[0] * p[2],
            w[0] * p[1] - w[1] * p[0],
        ];
        let spin = rotate(q, spin_body);
        Some(BallTruth {
            command_m_s,
            ball_position_m: ball.position_m,
            ball_velocity_m_s: ball.linear_velocity_m_s,
            base_position_m: base.position_m,
            base_yaw_rad: roll_pitch_yaw_rad(q)[2],
            shoulder_position_m: core::array::from_fn(|k| base.position_m[k] + offset[k]),
            shoulder_velocity_m_s: core::array::from_fn(|k| base.linear_velocity_m_s[k] + spin[k]),
        })
    }

    /// The base's heading (yaw about world z), rad.
    pub(crate) fn heading_rad(&self) -> f64 {
        roll_pitch_yaw_rad(self.robot.base_state().quaternion_wxyz)[2]
    }

    /// A new episode's signals: all zero, the ball view's first reading received.
    pub(crate) fn clear_signals(&mut self) {
        self.signals = Signals::ZERO;
        if let (Some(view), Some(ball)) = (&mut self.ball_view, self.robot.ball_state()) {
            view.reset(&mut self.rng, self.robot.world_to_base(ball.position_m));
        }
    }
}

/// One episode's randomised parameters.
fn draw_parameters(rng: &mut ChaCha8Rng, r: &Randomisation) -> Draw {
    Draw {
        friction: uniform(rng, r.friction),
        added_mass_kg: uniform(rng, r.added_mass_kg),
        motor_strength: uniform(rng, r.motor_strength),
        kp_factor: uniform(rng, r.kp_factor),
        kd_factor: uniform(rng, r.kd_factor),
        delay_ns: ((uniform(rng, r.action_delay_s) / PHYSICS_DT_S).round() * PHYSICS_DT_S * 1e9)
            as u64,
    }
}

/// Pushes every `push_interval_s` (±25 %, the first after half to one interval) in a random
/// direction, over an episode of `episode_s`.
fn push_schedule(rng: &mut ChaCha8Rng, r: &Randomisation, episode_s: f64) -> Vec<Push> {
    let mut pushes = Vec::new();
    if r.push_interval_s <= 0.0 {
        return pushes;
    }
    let mut t = r.push_interval_s * rng.random_range(0.5..1.0);
    while t < episode_s {
        let heading: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let force = uniform(rng, r.push_force_n);
        pushes.push(Push {
            at_s: t,
            duration_s: r.push_duration_s,
            force_n: [force * heading.cos(), force * heading.sin(), 0.0],
        });
        t += r.push_interval_s * rng.random_range(0.75..1.25);
    }
    pushes
}

pub(crate) fn uniform(rng: &mut ChaCha8Rng, range: [f64; 2]) -> f64 {
    if range[1] > range[0] {
        rng.random_range(range[0]..range[1])
    } else {
        range[0]
    }
}
