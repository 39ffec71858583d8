//! The low-level skills' environment (locomotion and dribbling): many MuJoCo worlds (the
//! bench's [`dribble_hal_sim::SimRobot`] in a `Body`: PD at physics rate, sensor
//! noise, terrains, pushes, the ball) stepped in parallel on worker threads.
//!
//! The actor's observation is built by the `skills` crate's [`ObservationPlan`] compiled from
//! the manifest of the package being trained, from the same [`dribble_skills::Signals`] the runtime fills, and
//! its action is decoded by the same [`ActionDecoder`]: the manifest is the one contract for
//! training and for the robot. The critic sees the actor's newest frame plus privileged sim
//! state (true body velocities, height, contacts, the randomised parameters, the push).

use crate::body::{Body, uniform};
use crate::config::{DribblingConfig, EnvConfig, EnvKind, RewardConfig};
use crate::curriculum::Odometer;
use crate::dribbling::{BallTruth, BallView};
use crate::reward::{StepTruth, TERMS, Terms, desired_stance};
use crate::rollout::{EpisodeStats, Rollout, StepBatch};
use dribble_hal::{JOINT_COUNT, JointArray, RobotIo, RobotKind, SimulatedRobot};
use dribble_hal_sim::rotate_inverse;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_skills::{ActionDecoder, JointMap, Manifest, ObservationPlan};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Privileged critic inputs after the actor's newest frame: body velocity 3, angular velocity
/// 3, gravity 3, height 1, foot contacts 4, the six randomised parameters, push force 3.
pub const PRIVILEGED_LEN: usize = 23;

/// More privileged critic inputs with a ball: its true position and velocity in the body frame.
pub const BALL_PRIVILEGED_LEN: usize = 6;

/// Seconds after a command change excluded from the tracking error (settling).
const SETTLE_S: f64 = 1.0;

/// The gait clock's stance fraction and the width of its smoothed switch (walk-these-ways'
/// trot: half the cycle on the ground, `kappa_gait_probs` 0.07).
const STANCE_DUTY: f64 = 0.5;
const STANCE_KAPPA: f64 = 0.07;

/// Why the environment could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The manifest cannot drive this environment.
    #[error("{0}")]
    Manifest(String),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] dribble_hal::HalError),
}

/// What the manifest compiles to: shared by every world.
#[derive(Clone, Debug)]
pub struct Contract {
    /// The manifest.
    pub manifest: Manifest,
    /// The robot.
    pub robot: RobotKind,
    /// Observation plan (cloned per world).
    pub plan: ObservationPlan,
    /// Action decoder.
    pub decoder: ActionDecoder,
    /// High-level command dims the skill reads: body vx, vy, yaw rate (locomotion) or the
    /// ball's world vx, vy (dribbling).
    pub command_dims: Vec<usize>,
    /// Policy period, s.
    pub period_s: f64,
    /// The SDK foot (FR, FL, RR, RL) of each policy leg (the gait clock's foot order).
    pub sdk_foot_of_policy_leg: [usize; 4],
    /// The dribbling rewards' kicking point, the front-right shoulder (thigh joint origin) in
    /// the body frame, m.
    pub kicking_point_m: [f64; 3],
}

impl Contract {
    /// Compile a low-level skill's manifest.
    pub fn compile(manifest: &Manifest) -> Result<Self, EnvError> {
        let bad = |m: &str| EnvError::Manifest(format!("skill '{}': {m}", manifest.skill.name));
        let robot = RobotKind::from_name(&manifest.skill.robot)
            .ok_or_else(|| bad(&format!("unknown robot '{}'", manifest.skill.robot)))?;
        let (Some(joints), Some(action)) = (&manifest.joints, &manifest.action) else {
            return Err(bad("a trained skill needs [joints] and [action]"));
        };
        let map = JointMap::by_name(&joints.policy_order, robot.spec()).map_err(|m| bad(&m))?;
        let plan = ObservationPlan::compile(manifest, Some(&map)).map_err(|m| bad(&m))?;
        let default_policy: [f64; JOINT_COUNT] = core::array::from_fn(|i| {
            joints
                .default_position_rad
                .get(&joints.policy_order[i])
                .copied()
                .unwrap_or(0.0)
        });
        let decoder = ActionDecoder::new(action, map, &joints.policy_order, &default_policy);
        let command_dims = manifest
            .command
            .as_ref()
            .map_or(Vec::new(), |c| c.dims.clone());
        if !matches!(command_dims.len(), 2 | 3) {
            return Err(bad(
                "[command] dims must name body vx, vy and yaw rate (3 dims, locomotion) or the \
                 ball's vx, vy (2 dims, dribbling)",
            ));
        }
        let spec = robot.spec();
        let hip = spec.hip_origin_m[0];
        Ok(Self {
            manifest: manifest.clone(),
            robot,
            plan,
            decoder,
            command_dims,
            period_s: 1.0 / manifest.skill.rate_hz,
            sdk_foot_of_policy_leg: core::array::from_fn(|leg| map.policy_to_sdk[3 * leg] / 3),
            kicking_point_m: [hip[0], hip[1] - spec.thigh_offset_y_m, hip[2]],
        })
    }

    /// Actor observation length.
    pub fn actor_len(&self) -> usize {
        self.plan.frame_len() * self.plan.history_len()
    }
}

/// A finished episode.
#[derive(Clone, Debug)]
struct Episode {
    ret: f64,
    steps: usize,
    seconds: f64,
    terms: [f64; TERMS.len()],
    /// Mean errors after settling ([`tracking_errors`]).
    tracking: [f64; 2],
    fell: bool,
    level: usize,
}

/// One world: a simulated robot, its observation plan and episode state.
struct World {
    body: Body,
    plan: ObservationPlan,
    command: [f64; 3],
    command_age_s: f64,
    steps: usize,
    previous_policy_action: [f32; JOINT_COUNT],
    previous_dq: JointArray,
    air_time_s: [f64; 4],
    last_contact: [bool; 4],
    odometer: Odometer,
    ret: f64,
    terms: [f64; TERMS.len()],
    tracking: (f64, f64, usize),
    critic: Vec<f32>,
    reward: f32,
    done: bool,
    timeout: bool,
    finished: Option<Episode>,
}

/// The batch of locomotion worlds.
pub struct RobotEnv {
    contract: Contract,
    config: EnvConfig,
    terms: Terms,
    threads: usize,
    worlds: Vec<World>,
    finished: Vec<Episode>,
}

/// What a step's tracking statistics measure: the body's planar velocity error (m/s) and
/// yaw-rate error (rad/s) when walking; with a ball, the ball's velocity error (m/s) and the
/// horizontal distance from the base to the ball (m).
fn tracking_errors(truth: &StepTruth) -> (f64, f64) {
    match &truth.ball {
        Some(b) => (
            (b.command_m_s[0] - b.ball_velocity_m_s[0])
                .hypot(b.command_m_s[1] - b.ball_velocity_m_s[1]),
            (b.ball_position_m[0] - b.base_position_m[0])
                .hypot(b.ball_position_m[1] - b.base_position_m[1]),
        ),
        None => {
            let (c, v) = (truth.command, truth.linear_velocity_m_s);
            (
                (c[0] - v[0]).hypot(c[1] - v[1]),
                (c[2] - truth.angular_velocity_rad_s[2]).abs(),
            )
        }
    }
}

/// A ball-velocity command (world frame): a speed from the range in a uniform world direction,
/// or, with `command_bearing_rad`, in a direction drawn relative to the robot's heading; or zero
/// with the configured probability.
fn draw_ball_command(
    rng: &mut ChaCha8Rng,
    config: &EnvConfig,
    d: &DribblingConfig,
    heading_rad: f64,
) -> [f64; 3] {
    if rng.random_bool(config.command_zero_probability.clamp(0.0, 1.0)) {
        return [0.0; 3];
    }
    let speed = uniform(rng, d.ball_speed_m_s);
    let direction: f64 = match d.command_bearing_rad {
        Some(bearing) => heading_rad + uniform(rng, bearing),
        None => rng.random_range(0.0..std::f64::consts::TAU),
    };
    [speed * direction.cos(), speed * direction.sin(), 0.0]
}

/// The critic's observation length: the actor's newest frame and the privileged state.
fn critic_len(contract: &Contract, config: &EnvConfig) -> usize {
    let ball = if config.dribbling.is_some() {
        BALL_PRIVILEGED_LEN
    } else {
        0
    };
    contract.plan.frame_len() + PRIVILEGED_LEN + ball
}

impl RobotEnv {
    /// `worlds` worlds of `contract`'s robot, stepped on `threads` threads, seeded by `seed`
    /// (world `i`'s streams depend only on `seed` and `i`, not on the thread count).
    pub fn new(
        contract: Contract,
        config: &EnvConfig,
        rewards: &RewardConfig,
        worlds: usize,
        threads: usize,
        seed: u64,
    ) -> Result<Self, EnvError> {
        Self::slice(contract, config, rewards, 0..worlds, threads, seed)
    }

    /// Worlds `indices` of the batch [`RobotEnv::new`] would build (one rollout process's
    /// share): world `i` is the same world in either.
    pub fn slice(
        contract: Contract,
        config: &EnvConfig,
        rewards: &RewardConfig,
        indices: std::ops::Range<usize>,
        threads: usize,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let wanted = if config.kind == EnvKind::Dribbling {
            2
        } else {
            3
        };
        if contract.command_dims.len() != wanted {
            return Err(EnvError::Manifest(format!(
                "skill '{}': a {:?} environment needs {wanted} command dims, [command] names {}",
                contract.manifest.skill.name,
                config.kind,
                contract.command_dims.len()
            )));
        }
        let worlds = indices.len();
        let kinds: Vec<TerrainKind> = config
            .terrain
            .kinds
            .iter()
            .filter_map(|k| TerrainKind::from_name(k))
            .collect();
        let mut built = Vec::with_capacity(worlds);
        for index in indices {
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let level = rng.random_range(0..=config.terrain.start_level);
            let ball_view = config
                .dribbling
                .as_ref()
                .map(|d| BallView::new(d.receive_probability, d.ball_noise_m));
            let body = Body::new(rng, kinds[index % kinds.len()], level, ball_view)?;
            let mut world = World {
                body,
                plan: contract.plan.clone(),
                command: [0.0; 3],
                command_age_s: 0.0,
                steps: 0,
                previous_policy_action: [0.0; JOINT_COUNT],
                previous_dq: [0.0; JOINT_COUNT],
                air_time_s: [0.0; 4],
                last_contact: [true; 4],
                odometer: Odometer::start([0.0; 2]),
                ret: 0.0,
                terms: [0.0; TERMS.len()],
                tracking: (0.0, 0.0, 0),
                critic: vec![0.0; critic_len(&contract, config)],
                reward: 0.0,
                done: false,
                timeout: false,
                finished: None,
            };
            world.reset(&contract, config)?;
            world.fill_critic();
            built.push(world);
        }
        Ok(Self {
            contract,
            config: config.clone(),
            terms: Terms::new(rewards),
            threads: threads.max(1),
            worlds: built,
            finished: Vec::new(),
        })
    }

    /// The compiled contract.
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// Physics steps taken by every world so far.
    pub fn physics_steps(&self) -> u64 {
        self.worlds
            .iter()
            .map(|w| w.body.robot.stats().physics_steps)
            .sum()
    }
}

impl World {
    /// A new episode: a freshly built world with newly drawn terrain and parameters.
    fn reset(&mut self, contract: &Contract, config: &EnvConfig) -> Result<(), EnvError> {
        self.body.begin_episode(contract.robot, config)?;
        let base = self.body.robot.base_state();
        self.odometer = Odometer::start([base.position_m[0], base.position_m[1]]);
        self.steps = 0;
        self.ret = 0.0;
        self.terms = [0.0; TERMS.len()];
        self.tracking = (0.0, 0.0, 0);
        self.air_time_s = [0.0; 4];
        self.last_contact = [true; 4];
        self.previous_policy_action = [0.0; JOINT_COUNT];
        self.previous_dq = [0.0; JOINT_COUNT];
        // The default pose held at the episode's gains until the first action.
        let zero = [0.0f32; JOINT_COUNT];
        let _ = contract.decoder.decode(&zero, &mut self.body.action);
        let hold = self.body.low_command();
        let _ = self.body.robot.write_command(&hold);
        self.draw_command(config);
        self.body.clear_signals();
        self.plan.reset();
        self.observe(contract)?;
        Ok(())
    }

    fn draw_command(&mut self, config: &EnvConfig) {
        if let Some(d) = &config.dribbling {
            let heading_rad = self.body.heading_rad();
            self.command = draw_ball_command(&mut self.body.rng, config, d, heading_rad);
            self.command_age_s = 0.0;
            return;
        }
        let rng = &mut self.body.rng;
        self.command = if rng.random_bool(config.command_zero_probability.clamp(0.0, 1.0)) {
            [0.0; 3]
        } else {
            [
                uniform(rng, config.command_vx_m_s),
                uniform(rng, config.command_vy_m_s),
                uniform(rng, config.command_yaw_rad_s),
            ]
        };
        if self.command[0].hypot(self.command[1]) < 0.2 {
            self.command[0] = 0.0;
            self.command[1] = 0.0;
        }
        self.command_age_s = 0.0;
    }

    /// Read the sensors into the signals and build the observation (the runtime's path).
    fn observe(&mut self, contract: &Contract) -> Result<(), EnvError> {
        self.body.sense()?;
        for (k, &dim) in contract.command_dims.iter().enumerate() {
            self.body.signals.high_level_command[dim] = self.command[k] as f32;
        }
        self.plan.step(&self.body.signals);
        Ok(())
    }

    /// One policy step: decode, deliver after the action delay, step physics, observe,
    /// reward, and reset at the episode's end.
    fn step(&mut self, contract: &Contract, config: &EnvConfig, terms: &Terms, policy: &[f32]) {
        let previous_action = self.previous_policy_action;
        if contract
            .decoder
            .decode(policy, &mut self.body.action)
            .is_err()
        {
            // A non-finite action: hold the previous targets (the runtime does the same).
        }
        self.body.deliver((contract.period_s * 1e9).round() as u64);
        let raw = self.body.action.raw_sdk;
        self.body.signals.push_action(&raw);
        let policy_action: [f32; JOINT_COUNT] =
            core::array::from_fn(|i| policy.get(i).copied().unwrap_or(0.0).clamp(-100.0, 100.0));
        self.previous_policy_action = policy_action;
        let truth = self.truth(contract, config, &previous_action, &policy_action);
        self.record(&truth, terms, contract.period_s);
        let elapsed_s = self.steps as f64 * contract.period_s;
        let base = self.body.robot.base_state();
        let half = 0.5 * 40.0 - 1.0;
        let out_of_bounds = base.position_m[1].abs() > half
            || base.position_m[0] < -28.0
            || base.position_m[0] > 68.0;
        self.timeout = !truth.terminated && (elapsed_s >= config.episode_s || out_of_bounds);
        self.done = truth.terminated || self.timeout;
        if self.done {
            self.finish(config, contract.period_s, truth.terminated);
            // A reset failure leaves the old world running; the episode statistics record it.
            let _ = self.reset(contract, config);
        } else {
            if self.command_age_s >= config.command_resample_s {
                self.draw_command(config);
            }
            let _ = self.observe(contract);
        }
        self.fill_critic();
    }

    /// Score one step: its reward, the episode's sums, tracking errors and odometer.
    fn record(&mut self, truth: &StepTruth, terms: &Terms, period_s: f64) {
        let mut contributions = [0.0; TERMS.len()];
        let reward = terms.evaluate(truth, period_s, &mut contributions);
        self.steps += 1;
        self.command_age_s += period_s;
        if self.command_age_s >= SETTLE_S {
            let (a, b) = tracking_errors(truth);
            self.tracking = (
                self.tracking.0 + a,
                self.tracking.1 + b,
                self.tracking.2 + 1,
            );
        }
        self.ret += reward;
        for (sum, c) in self.terms.iter_mut().zip(contributions) {
            *sum += c;
        }
        self.reward = reward as f32;
        let base = self.body.robot.base_state();
        self.odometer.advance(
            [base.position_m[0], base.position_m[1]],
            self.command[0].hypot(self.command[1]),
            period_s,
        );
    }

    fn finish(&mut self, config: &EnvConfig, period_s: f64, fell: bool) {
        let base = self.body.robot.base_state();
        let c = &config.terrain;
        let judged = self
            .odometer
            .judge([base.position_m[0], base.position_m[1]], fell, c);
        self.body.level = judged.apply(self.body.level, c, &mut self.body.rng);
        let n = self.tracking.2.max(1) as f64;
        self.finished = Some(Episode {
            ret: self.ret,
            steps: self.steps,
            seconds: self.steps as f64 * period_s,
            terms: self.terms,
            tracking: [self.tracking.0 / n, self.tracking.1 / n],
            fell,
            level: self.body.level,
        });
    }

    /// Ground truth for the reward; updates air times and the joint-velocity memory.
    fn truth(
        &mut self,
        contract: &Contract,
        config: &EnvConfig,
        previous_action: &[f32; JOINT_COUNT],
        action: &[f32; JOINT_COUNT],
    ) -> StepTruth {
        let base = self.body.robot.base_state();
        let clean = SimulatedRobot::state(&self.body.robot);
        let gravity = clean.imu.projected_gravity();
        let spec = contract.robot.spec();
        let dq = clean.joint_velocity_rad_s;
        let contact = clean.foot_contact.unwrap_or([true; 4]);
        let mut touchdown = [0.0; 4];
        for foot in 0..4 {
            let filtered = contact[foot] || self.last_contact[foot];
            if self.air_time_s[foot] > 0.0 && filtered {
                touchdown[foot] = self.air_time_s[foot] + contract.period_s;
            }
            self.air_time_s[foot] = if filtered {
                0.0
            } else {
                self.air_time_s[foot] + contract.period_s
            };
            self.last_contact[foot] = contact[foot];
        }
        let default = contract.decoder.default_sdk();
        let desired_stance = self.plan.clock().map(|clock| {
            let mut want = [0.0; 4];
            for (leg, &foot) in contract.sdk_foot_of_policy_leg.iter().enumerate() {
                let phase = clock.phase + clock.foot_offsets[leg];
                want[foot] = desired_stance(phase, STANCE_DUTY, STANCE_KAPPA);
            }
            want
        });
        let truth = StepTruth {
            command: self.command,
            linear_velocity_m_s: rotate_inverse(base.quaternion_wxyz, base.linear_velocity_m_s),
            angular_velocity_rad_s: base.angular_velocity_rad_s,
            projected_gravity: gravity,
            base_height_m: self.body.robot.base_height_m(),
            torque_nm: clean.joint_torque_estimate_nm,
            joint_acceleration_rad_s2: core::array::from_fn(|i| {
                (dq[i] - self.previous_dq[i]) / contract.period_s
            }),
            joint_offset_rad: core::array::from_fn(|i| clean.joint_position_rad[i] - default[i]),
            joint_limit_excess_rad: core::array::from_fn(|i| {
                let (lo, hi) = (spec.position_min_rad[i], spec.position_max_rad[i]);
                let (mid, half) = (0.5 * (lo + hi), 0.45 * (hi - lo));
                let q = clean.joint_position_rad[i];
                (mid - half - q).max(0.0) + (q - mid - half).max(0.0)
            }),
            action_change: core::array::from_fn(|i| f64::from(action[i] - previous_action[i])),
            touchdown_air_time_s: touchdown,
            foot_contact: contact,
            desired_stance,
            ball: self.ball_truth(contract),
            terminated: self.body.robot.base_height_m() < config.termination_height_m
                || gravity[2] > -config.termination_tilt_rad.cos(),
        };
        self.previous_dq = dq;
        truth
    }

    /// The ball's ground truth for the rewards (dribbling only).
    fn ball_truth(&self, contract: &Contract) -> Option<BallTruth> {
        self.body.ball_view?;
        self.body
            .ball_truth(contract.kicking_point_m, [self.command[0], self.command[1]])
    }

    fn fill_critic(&mut self) {
        let frame = self.plan.frame();
        let n = frame.len();
        self.critic[..n].copy_from_slice(frame);
        let base = self.body.robot.base_state();
        let clean = SimulatedRobot::state(&self.body.robot);
        let v = rotate_inverse(base.quaternion_wxyz, base.linear_velocity_m_s);
        let w = base.angular_velocity_rad_s;
        let g = clean.imu.projected_gravity();
        let contact = clean.foot_contact.unwrap_or([true; 4]);
        let d = &self.body.draw;
        let t_s = self.body.robot.now_ns() as f64 * 1e-9;
        let push = self.body.robot.config().faults.push_force_n(t_s);
        let p = [
            2.0 * v[0],
            2.0 * v[1],
            2.0 * v[2],
            0.25 * w[0],
            0.25 * w[1],
            0.25 * w[2],
            g[0],
            g[1],
            g[2],
            self.body.robot.base_height_m(),
            f64::from(u8::from(contact[0])),
            f64::from(u8::from(contact[1])),
            f64::from(u8::from(contact[2])),
            f64::from(u8::from(contact[3])),
            d.friction,
            d.added_mass_kg / 5.0,
            d.motor_strength,
            d.kp_factor,
            d.kd_factor,
            d.delay_ns as f64 * 1e-9 / 0.03,
            push[0] / 50.0,
            push[1] / 50.0,
            self.command_age_s / 5.0,
        ];
        for (o, x) in self.critic[n..].iter_mut().zip(p) {
            *o = x as f32;
        }
        if self.body.ball_view.is_some()
            && let Some(ball) = self.body.robot.ball_state()
        {
            let position = self.body.robot.world_to_base(ball.position_m);
            let velocity = rotate_inverse(base.quaternion_wxyz, ball.linear_velocity_m_s);
            let at = n + PRIVILEGED_LEN;
            for (o, x) in self.critic[at..]
                .iter_mut()
                .zip(position.iter().chain(&velocity))
            {
                *o = *x as f32;
            }
        }
    }
}

impl Rollout for RobotEnv {
    fn worlds(&self) -> usize {
        self.worlds.len()
    }

    fn actor_obs_len(&self) -> usize {
        self.contract.actor_len()
    }

    fn critic_obs_len(&self) -> usize {
        critic_len(&self.contract, &self.config)
    }

    fn action_len(&self) -> usize {
        JOINT_COUNT
    }

    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        let (a, c) = (self.actor_obs_len(), self.critic_obs_len());
        for (i, w) in self.worlds.iter().enumerate() {
            actor[i * a..(i + 1) * a].copy_from_slice(w.plan.history());
            critic[i * c..(i + 1) * c].copy_from_slice(&w.critic);
        }
    }

    fn step(&mut self, actions: &[f32], out: &mut StepBatch) {
        let per_thread = self.worlds.len().div_ceil(self.threads);
        let (contract, config, terms) = (&self.contract, &self.config, &self.terms);
        std::thread::scope(|scope| {
            for (chunk, acts) in self
                .worlds
                .chunks_mut(per_thread)
                .zip(actions.chunks(per_thread * JOINT_COUNT))
            {
                scope.spawn(move || {
                    for (w, a) in chunk.iter_mut().zip(acts.chunks(JOINT_COUNT)) {
                        w.step(contract, config, terms, a);
                    }
                });
            }
        });
        for (i, w) in self.worlds.iter_mut().enumerate() {
            out.rewards[i] = w.reward;
            out.dones[i] = w.done;
            out.timeouts[i] = w.timeout;
            if let Some(e) = w.finished.take() {
                self.finished.push(e);
            }
        }
    }

    fn take_episode_stats(&mut self) -> EpisodeStats {
        let n = self.finished.len();
        // No episode finished: NaN, not zero, so curves show a gap.
        let mean =
            |f: &dyn Fn(&Episode) -> f64| self.finished.iter().map(f).sum::<f64>() / n as f64;
        let terms = TERMS
            .iter()
            .enumerate()
            .map(|(k, t)| {
                (
                    t.to_string(),
                    mean(&|e: &Episode| e.terms[k] / e.seconds.max(1e-9)),
                )
            })
            .collect();
        let names = if self.config.dribbling.is_some() {
            ["ball_velocity_error_m_s", "robot_ball_distance_m"]
        } else {
            ["tracking_error_lin_m_s", "tracking_error_yaw_rad_s"]
        };
        let extras = vec![
            (names[0].to_string(), mean(&|e: &Episode| e.tracking[0])),
            (names[1].to_string(), mean(&|e: &Episode| e.tracking[1])),
            (
                "fall_fraction".to_string(),
                mean(&|e: &Episode| f64::from(u8::from(e.fell))),
            ),
            (
                "terrain_level".to_string(),
                mean(&|e: &Episode| e.level as f64),
            ),
        ];
        let stats = EpisodeStats {
            count: n,
            mean_return: mean(&|e: &Episode| e.ret),
            mean_length: mean(&|e: &Episode| e.steps as f64),
            terms,
            extras,
        };
        self.finished.clear();
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;

    fn dribble_1() -> EnvConfig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/dribble_1.toml");
        let mut env = TrainConfig::load(&path).unwrap().env;
        env.command_zero_probability = 0.0;
        env
    }

    #[test]
    fn a_command_bearing_is_drawn_about_the_robots_heading() {
        let mut config = dribble_1();
        let d = config.dribbling.as_mut().unwrap();
        d.command_bearing_rad = Some([-0.5, 0.5]);
        let d = config.dribbling.clone().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let heading_rad = 2.5;
        let (mut lowest, mut highest) = (f64::MAX, f64::MIN);
        for _ in 0..500 {
            let c = draw_ball_command(&mut rng, &config, &d, heading_rad);
            let speed = c[0].hypot(c[1]);
            assert!(speed >= d.ball_speed_m_s[0] - 1e-12 && speed <= d.ball_speed_m_s[1] + 1e-12);
            let bearing = crate::dribbling::wrap_pi(c[1].atan2(c[0]) - heading_rad);
            lowest = lowest.min(bearing);
            highest = highest.max(bearing);
        }
        assert!(lowest >= -0.5 - 1e-9 && highest <= 0.5 + 1e-9);
        assert!(lowest < -0.45 && highest > 0.45, "{lowest}..{highest}");
    }

    #[test]
    fn without_a_bearing_the_direction_is_uniform_in_the_world_whatever_the_heading() {
        let config = dribble_1();
        let d = config.dribbling.clone().unwrap();
        assert_eq!(d.command_bearing_rad, None);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut quadrants = [0usize; 4];
        for _ in 0..400 {
            let c = draw_ball_command(&mut rng, &config, &d, 2.5);
            quadrants[usize::from(c[0] < 0.0) + 2 * usize::from(c[1] < 0.0)] += 1;
        }
        assert!(quadrants.iter().all(|&n| n > 70), "{quadrants:?}");
    }
}
