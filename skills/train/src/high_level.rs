//! The high level's environment (the paper's §IV–V): in every world the four frozen low-level
//! skills run through the runtime's own [`Skill`] (manifest, observation plan, tract), one of
//! them chosen with a 5-d command at 10 Hz, each decision held for `decision_periods` skill
//! periods (the paper's 5 at 50 Hz). The skills that are not chosen observe every period, as
//! the daemon has them do, so a switch is bumpless. The user command (the target ball velocity,
//! world frame) and the terrain level come from the box-adaptive curriculum
//! ([`crate::box_curriculum`]); the reward is the paper's ([`crate::high_level_reward`]).
//!
//! An action is `[skill, c0 … c4]`: the skill's index (rounded, clamped to the skills) and the
//! command in tanh units, clipped to ±1 and scaled by the manifest's `command_scale`, as the
//! runtime decodes the actor's outputs. The actor observes the high-level manifest's history;
//! the critic its newest frame and [`HIGH_LEVEL_PRIVILEGED_LEN`] values of simulator state.
//!
//! An episode ends on a fall, when the ball is more than `ball_lost_m` from the base, at the
//! terrain's edge or at its time limit. It succeeds for the curriculum when it did not fall and
//! its mean ball-velocity kernel (`exp(−‖v_cmd − v_ball‖² / 2σ)`) reached
//! `success_ball_velocity`.

use crate::body::Body;
use crate::box_curriculum::BoxCurriculum;
use crate::config::{EnvConfig, HighLevelConfig};
use crate::context::CONTEXT_LEN;
use crate::dribbling::BallView;
use crate::env::EnvError;
use crate::high_level_reward::{HIGH_LEVEL_TERMS, HighLevelTerms, HighLevelTruth};
use crate::rollout::{EpisodeStats, Rollout, StepBatch};
use dribble_hal::{RobotIo, RobotKind, SimulatedRobot};
use dribble_hal_sim::rotate_inverse;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_skills::{JointMap, Manifest, ObservationPlan, Skill, SkillKind, SkillOutput};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Privileged critic inputs after the actor's newest frame: body velocity 3, angular velocity
/// 3, base height 1, the ball's position and velocity in the body frame 6, the terrain level as
/// a fraction of the top 1, friction 1.
pub const HIGH_LEVEL_PRIVILEGED_LEN: usize = 15;

/// Values in one high-level action: the skill index and the 5-d command.
pub const HIGH_LEVEL_ACTION_LEN: usize = 6;

/// What the high-level manifest compiles to.
#[derive(Clone, Debug)]
pub struct HighLevelContract {
    /// The high-level manifest.
    pub manifest: Manifest,
    /// The robot.
    pub robot: RobotKind,
    /// Its observation plan (cloned per world).
    pub plan: ObservationPlan,
    /// The skills by index (the manifest's `[high_level] skills`).
    pub skills: Vec<String>,
    /// tanh units to m/s and rad/s, per command dim.
    pub command_scale: [f64; 5],
    /// The kicking point for the ball terms (the front-right shoulder), body frame, m.
    pub kicking_point_m: [f64; 3],
}

impl HighLevelContract {
    /// Compile a high-level manifest.
    pub fn compile(manifest: &Manifest) -> Result<Self, EnvError> {
        let bad = |m: &str| EnvError::Manifest(format!("skill '{}': {m}", manifest.skill.name));
        let robot = RobotKind::from_name(&manifest.skill.robot)
            .ok_or_else(|| bad(&format!("unknown robot '{}'", manifest.skill.robot)))?;
        let high_level = manifest
            .high_level
            .as_ref()
            .ok_or_else(|| bad("a high-level skill needs [high_level]"))?;
        let map = match &manifest.joints {
            Some(j) => Some(JointMap::by_name(&j.policy_order, robot.spec()).map_err(|m| bad(&m))?),
            None => None,
        };
        let plan = ObservationPlan::compile(manifest, map.as_ref()).map_err(|m| bad(&m))?;
        let spec = robot.spec();
        let hip = spec.hip_origin_m[0];
        Ok(Self {
            manifest: manifest.clone(),
            robot,
            plan,
            skills: high_level.skills.clone(),
            command_scale: high_level.command_scale,
            kicking_point_m: [hip[0], hip[1] - spec.thigh_offset_y_m, hip[2]],
        })
    }
}

/// A finished high-level episode.
#[derive(Clone, Debug)]
struct HighLevelEpisode {
    ret: f64,
    decisions: usize,
    seconds: f64,
    terms: [f64; HIGH_LEVEL_TERMS.len()],
    fell: bool,
    success: bool,
    ball_error_m_s: f64,
    ball_distance_m: f64,
    skill_decisions: [usize; 4],
}

/// One world: the body, the frozen skills, the high level's observation and episode state.
struct HighLevelWorld {
    body: Body,
    plan: ObservationPlan,
    skills: Vec<Skill>,
    dribbling: Vec<bool>,
    user_command_m_s: [f64; 2],
    task_bin: usize,
    previous_skill: Option<usize>,
    decisions: usize,
    ret: f64,
    terms: [f64; HIGH_LEVEL_TERMS.len()],
    ball_kernel_sum: f64,
    ball_error_sum_m_s: f64,
    ball_distance_sum_m: f64,
    skill_decisions: [usize; 4],
    /// The frozen context estimator φ, stepped with the high level's own history.
    context: Option<Skill>,
    /// φ's latest estimate (empty without φ).
    z: Vec<f32>,
    critic: Vec<f32>,
    reward: f32,
    done: bool,
    timeout: bool,
    finished: Option<HighLevelEpisode>,
}

/// The batch of high-level worlds.
pub struct HighLevelEnv {
    contract: HighLevelContract,
    config: EnvConfig,
    settings: HighLevelConfig,
    terms: HighLevelTerms,
    curriculum: BoxCurriculum,
    kinds: Vec<TerrainKind>,
    threads: usize,
    worlds: Vec<HighLevelWorld>,
    finished: Vec<HighLevelEpisode>,
    context_len: usize,
}

impl HighLevelEnv {
    /// `worlds` worlds of `contract`'s robot running the skills in `config`'s
    /// `[env.high_level] skills_dirs`, stepped on `threads` threads, seeded by `seed`.
    pub fn new(
        contract: HighLevelContract,
        config: &EnvConfig,
        tracking_sigma: f64,
        worlds: usize,
        threads: usize,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let bad = |m: String| EnvError::Manifest(m);
        let settings = config
            .high_level
            .clone()
            .ok_or_else(|| bad("kind = \"high_level\" needs [env.high_level]".into()))?;
        let dribbling = config
            .dribbling
            .as_ref()
            .ok_or_else(|| bad("the high level needs [env.dribbling] (the ball)".into()))?;
        let kinds: Vec<TerrainKind> = config
            .terrain
            .kinds
            .iter()
            .filter_map(|k| TerrainKind::from_name(k))
            .collect();
        let curriculum = BoxCurriculum::paper(settings.ball_speed_max_m_s, config.terrain.levels);
        let mut built = Vec::with_capacity(worlds);
        for index in 0..worlds {
            let rng = ChaCha8Rng::seed_from_u64(
                seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let view = BallView::new(dribbling.receive_probability, dribbling.ball_noise_m);
            let body = Body::new(rng, kinds[index % kinds.len()], 0, Some(view))?;
            let mut skills = Vec::with_capacity(contract.skills.len());
            for name in &contract.skills {
                let dir = settings
                    .skills_dirs
                    .iter()
                    .map(|d| d.join(name))
                    .find(|d| d.is_dir())
                    .ok_or_else(|| {
                        bad(format!(
                            "skill '{name}' is in none of [env.high_level] skills_dirs {:?}",
                            settings.skills_dirs
                        ))
                    })?;
                let skill =
                    Skill::load(&dir).map_err(|e| bad(format!("{}: {e}", dir.display())))?;
                skills.push(skill);
            }
            let dribbling = skills
                .iter()
                .map(|s| s.kind() == SkillKind::Dribble)
                .collect();
            let context = match &settings.context_dir {
                Some(dir) => Some(load_context(dir, &contract.manifest)?),
                None => None,
            };
            let context_len = context.as_ref().map_or(0, Skill::estimate_len);
            let mut world = HighLevelWorld {
                body,
                plan: contract.plan.clone(),
                skills,
                dribbling,
                user_command_m_s: [0.0; 2],
                task_bin: 0,
                previous_skill: None,
                decisions: 0,
                ret: 0.0,
                terms: [0.0; HIGH_LEVEL_TERMS.len()],
                ball_kernel_sum: 0.0,
                ball_error_sum_m_s: 0.0,
                ball_distance_sum_m: 0.0,
                skill_decisions: [0; 4],
                context,
                z: vec![0.0; context_len],
                critic: vec![0.0; contract.plan.frame_len() + HIGH_LEVEL_PRIVILEGED_LEN],
                reward: 0.0,
                done: false,
                timeout: false,
                finished: None,
            };
            world.reset(&contract, config, &curriculum)?;
            built.push(world);
        }
        let context_len = built.first().map_or(0, |w: &HighLevelWorld| w.z.len());
        Ok(Self {
            context_len,
            contract,
            config: config.clone(),
            settings,
            terms: HighLevelTerms::paper(tracking_sigma),
            curriculum,
            kinds,
            threads: threads.max(1),
            worlds: built,
            finished: Vec::new(),
        })
    }

    /// The compiled contract.
    pub fn contract(&self) -> &HighLevelContract {
        &self.contract
    }

    /// The curriculum (its open region grows as episodes succeed).
    pub fn curriculum(&self) -> &BoxCurriculum {
        &self.curriculum
    }

    /// World `i`'s base and ball positions (world frame, m) and its simulated time (s).
    pub fn world_state(&self, i: usize) -> ([f64; 3], Option<[f64; 3]>, f64) {
        let robot = &self.worlds[i].body.robot;
        (
            robot.base_state().position_m,
            robot.ball_state().map(|b| b.position_m),
            robot.now_ns() as f64 * 1e-9,
        )
    }

    /// The command dims each skill reads, in the skills' order (DSF-PO's groups).
    pub fn command_groups(&self) -> Vec<Vec<usize>> {
        self.worlds.first().map_or_else(Vec::new, |w| {
            w.skills.iter().map(|s| s.command_dims().to_vec()).collect()
        })
    }

    /// The terrain kinds the worlds are spread over.
    pub fn terrain_kinds(&self) -> &[TerrainKind] {
        &self.kinds
    }

    /// Check that the manifest's actor reads what the worlds give it: the history, then φ's
    /// estimate when the actor chains to φ.
    pub fn check_actor_input(&self) -> Result<(), EnvError> {
        let manifest = &self.contract.manifest;
        let last = manifest.model.len().saturating_sub(1);
        let reads = manifest.model_input_len(last);
        let given = self.actor_obs_len();
        if reads == given {
            return Ok(());
        }
        Err(EnvError::Manifest(format!(
            "skill '{}': its actor reads {reads} values, the worlds give {given} (the history \
             and {} of φ's): name the context estimator it chains to in [env.high_level] \
             context_dir",
            manifest.skill.name, self.context_len
        )))
    }

    /// Values of φ's estimate after the history in the actor's input (0 without φ).
    pub fn context_len(&self) -> usize {
        self.context_len
    }

    /// φ's model file, which the exported package carries (none without φ).
    pub fn context_model(&self) -> Option<PathBuf> {
        let dir = self.settings.context_dir.as_ref()?;
        let skill = self.worlds.first()?.context.as_ref()?;
        let file = &skill.manifest().model.first()?.file;
        Some(dir.join(file))
    }

    /// Seconds of simulated time per decision.
    pub fn decision_s(&self) -> f64 {
        let rate_hz = self
            .worlds
            .first()
            .and_then(|w| w.skills.first())
            .map_or(50.0, |s| s.manifest().skill.rate_hz);
        self.settings.decision_periods as f64 / rate_hz
    }

    /// Every world's context ground truth ([`crate::context`]), `CONTEXT_LEN` values each.
    pub fn context_truth(&self, out: &mut [f32]) {
        for (w, o) in self.worlds.iter().zip(out.chunks_mut(CONTEXT_LEN)) {
            crate::context::truth(&w.body, o);
        }
    }

    /// Open every bin of the curriculum (all commands and terrain levels: φ's data).
    pub fn open_whole_curriculum(&mut self) {
        self.curriculum.open_all();
    }
}

/// Load the context estimator in `dir`: a package of kind `estimator` that reads the high
/// level's own observation (the same terms, history and fill, so both histories agree).
fn load_context(dir: &Path, high_level: &Manifest) -> Result<Skill, EnvError> {
    let bad = |m: String| EnvError::Manifest(format!("{}: {m}", dir.display()));
    let skill = Skill::load(dir).map_err(|e| bad(e.to_string()))?;
    if skill.kind() != SkillKind::Estimator {
        return Err(bad(format!(
            "context_dir names a '{}' package; φ is an estimator",
            skill.kind().name()
        )));
    }
    if skill.manifest().observation != high_level.observation {
        return Err(bad(format!(
            "its [observation] differs from the high level's ('{}'): φ must read the same history",
            high_level.skill.name
        )));
    }
    Ok(skill)
}

impl HighLevelWorld {
    /// A new episode: a task from the curriculum (ball command and terrain level), a fresh
    /// world, the skills and the high level's history started over.
    fn reset(
        &mut self,
        contract: &HighLevelContract,
        config: &EnvConfig,
        curriculum: &BoxCurriculum,
    ) -> Result<(), EnvError> {
        let task = curriculum.sample(&mut self.body.rng);
        self.task_bin = task.bin;
        self.user_command_m_s = [task.values[0], task.values[1]];
        self.body.level = task.values[2] as usize;
        self.body.begin_episode(contract.robot, config)?;
        self.previous_skill = None;
        self.decisions = 0;
        self.ret = 0.0;
        self.terms = [0.0; HIGH_LEVEL_TERMS.len()];
        self.ball_kernel_sum = 0.0;
        self.ball_error_sum_m_s = 0.0;
        self.ball_distance_sum_m = 0.0;
        self.skill_decisions = [0; 4];
        for skill in &mut self.skills {
            skill.reset();
        }
        // The first skill's default pose, held until the first decision.
        if let Some(default) = self.skills.first().and_then(|s| s.default_position_sdk()) {
            self.body.action.position_rad = *default;
        }
        let hold = self.body.low_command();
        let _ = self.body.robot.write_command(&hold);
        self.body.clear_signals();
        self.plan.reset();
        self.body.sense()?;
        self.body.signals.user_command = [
            self.user_command_m_s[0] as f32,
            self.user_command_m_s[1] as f32,
            0.0,
        ];
        if let Some(context) = &mut self.context {
            context.reset();
        }
        self.observe();
        self.fill_critic(config);
        Ok(())
    }

    /// Push the newest frame into the history and φ's estimate of it.
    fn observe(&mut self) {
        self.plan.step(&self.body.signals);
        if let Some(context) = &mut self.context {
            // A non-finite estimate keeps the previous one, as a failed skill step does.
            if let Ok(SkillOutput::Estimate(z)) = context.step(&self.body.signals) {
                self.z.copy_from_slice(z);
            }
        }
    }

    /// Run one decision: `skill` with `command` for `periods` skill periods of `period_ns`.
    /// Returns whether the robot fell.
    fn run_decision(
        &mut self,
        skill: usize,
        command: [f32; 5],
        periods: usize,
        period_ns: u64,
        config: &EnvConfig,
    ) -> bool {
        self.body.signals.high_level_command = command;
        for _ in 0..periods {
            for (k, s) in self.skills.iter_mut().enumerate() {
                if k != skill {
                    s.observe(&self.body.signals);
                } else if let Ok(SkillOutput::Action(action)) = s.step(&self.body.signals) {
                    self.body.action = *action;
                }
                // A failed step (non-finite output) holds the previous targets, as the runtime.
            }
            self.body.deliver(period_ns);
            let raw = self.body.action.raw_sdk;
            self.body.signals.push_action(&raw);
            let _ = self.body.sense();
            if fallen(&self.body, config) {
                return true;
            }
        }
        false
    }

    fn step(&mut self, env: &HighLevelShared<'_>, action: &[f32]) {
        let c = env.contract;
        let chosen = (action.first().copied().unwrap_or(0.0).round().max(0.0) as usize)
            .min(self.skills.len() - 1);
        let command: [f32; 5] = core::array::from_fn(|d| {
            let raw = action.get(d + 1).copied().unwrap_or(0.0);
            let raw = if raw.is_finite() {
                raw.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            raw * c.command_scale[d] as f32
        });
        let period_ns = (1e9 / env.skill_rate_hz).round() as u64;
        let fell = self.run_decision(
            chosen,
            command,
            env.settings.decision_periods,
            period_ns,
            env.config,
        );
        self.body.signals.user_command = [
            self.user_command_m_s[0] as f32,
            self.user_command_m_s[1] as f32,
            0.0,
        ];
        self.observe();
        let ball = self
            .body
            .ball_truth(c.kicking_point_m, self.user_command_m_s)
            .unwrap_or_default();
        let clean = SimulatedRobot::state(&self.body.robot);
        let truth = HighLevelTruth {
            ball,
            projected_gravity: clean.imu.projected_gravity(),
            skill: chosen,
            previous_skill: self.previous_skill,
            dribbling_skill: self.dribbling[chosen],
        };
        let dt_s = env.settings.decision_periods as f64 / env.skill_rate_hz;
        let mut contributions = [0.0; HIGH_LEVEL_TERMS.len()];
        let reward = env.terms.evaluate(&truth, dt_s, &mut contributions);
        let values = env.terms.values(&truth);
        self.record(chosen, reward, &contributions, values[7], &ball);
        let base = self.body.robot.base_state().position_m;
        let lost = ((ball.ball_position_m[0] - base[0]).hypot(ball.ball_position_m[1] - base[1]))
            > env.settings.ball_lost_m;
        let out_of_bounds = base[1].abs() > 19.0 || base[0] < -28.0 || base[0] > 68.0;
        let elapsed_s = self.decisions as f64 * dt_s;
        self.timeout = !fell && (elapsed_s >= env.config.episode_s || out_of_bounds || lost);
        self.done = fell || self.timeout;
        if self.done {
            self.finish(fell, dt_s, env.settings.success_ball_velocity);
        }
        self.fill_critic(env.config);
    }

    fn record(
        &mut self,
        chosen: usize,
        reward: f64,
        contributions: &[f64; HIGH_LEVEL_TERMS.len()],
        ball_kernel: f64,
        ball: &crate::dribbling::BallTruth,
    ) {
        self.previous_skill = Some(chosen);
        self.decisions += 1;
        self.ret += reward;
        for (sum, c) in self.terms.iter_mut().zip(contributions) {
            *sum += c;
        }
        self.ball_kernel_sum += ball_kernel;
        self.ball_error_sum_m_s += (ball.command_m_s[0] - ball.ball_velocity_m_s[0])
            .hypot(ball.command_m_s[1] - ball.ball_velocity_m_s[1]);
        self.ball_distance_sum_m += (ball.ball_position_m[0] - ball.base_position_m[0])
            .hypot(ball.ball_position_m[1] - ball.base_position_m[1]);
        if let Some(n) = self.skill_decisions.get_mut(chosen) {
            *n += 1;
        }
        self.reward = reward as f32;
    }

    fn finish(&mut self, fell: bool, dt_s: f64, success_ball_velocity: f64) {
        let n = self.decisions.max(1) as f64;
        self.finished = Some(HighLevelEpisode {
            ret: self.ret,
            decisions: self.decisions,
            seconds: self.decisions as f64 * dt_s,
            terms: self.terms,
            fell,
            success: !fell && self.ball_kernel_sum / n >= success_ball_velocity,
            ball_error_m_s: self.ball_error_sum_m_s / n,
            ball_distance_m: self.ball_distance_sum_m / n,
            skill_decisions: self.skill_decisions,
        });
    }

    fn fill_critic(&mut self, config: &EnvConfig) {
        let frame = self.plan.frame();
        let n = frame.len();
        self.critic[..n].copy_from_slice(frame);
        let robot = &self.body.robot;
        let base = robot.base_state();
        let q = base.quaternion_wxyz;
        let v = rotate_inverse(q, base.linear_velocity_m_s);
        let w = base.angular_velocity_rad_s;
        let (ball_p, ball_v) = robot.ball_state().map_or(([0.0; 3], [0.0; 3]), |b| {
            (
                robot.world_to_base(b.position_m),
                rotate_inverse(q, b.linear_velocity_m_s),
            )
        });
        let level = self.body.level as f64 / config.terrain.levels.max(1) as f64;
        let p = [
            2.0 * v[0],
            2.0 * v[1],
            2.0 * v[2],
            0.25 * w[0],
            0.25 * w[1],
            0.25 * w[2],
            robot.base_height_m(),
            ball_p[0],
            ball_p[1],
            ball_p[2],
            ball_v[0],
            ball_v[1],
            ball_v[2],
            level,
            self.body.draw.friction,
        ];
        for (o, x) in self.critic[n..].iter_mut().zip(p) {
            *o = x as f32;
        }
    }
}

/// A fall as the low-level training defines it: the base below `termination_height_m` or the
/// body tilted beyond `termination_tilt_rad`.
fn fallen(body: &Body, config: &EnvConfig) -> bool {
    let g = SimulatedRobot::state(&body.robot).imu.projected_gravity();
    body.robot.base_height_m() < config.termination_height_m
        || g[2] > -config.termination_tilt_rad.cos()
}

/// What every world's step reads.
struct HighLevelShared<'a> {
    contract: &'a HighLevelContract,
    config: &'a EnvConfig,
    settings: &'a HighLevelConfig,
    terms: &'a HighLevelTerms,
    skill_rate_hz: f64,
}

impl Rollout for HighLevelEnv {
    fn worlds(&self) -> usize {
        self.worlds.len()
    }

    fn actor_obs_len(&self) -> usize {
        self.contract.plan.frame_len() * self.contract.plan.history_len() + self.context_len
    }

    fn critic_obs_len(&self) -> usize {
        self.contract.plan.frame_len() + HIGH_LEVEL_PRIVILEGED_LEN
    }

    fn action_len(&self) -> usize {
        HIGH_LEVEL_ACTION_LEN
    }

    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        let (a, c) = (self.actor_obs_len(), self.critic_obs_len());
        for (i, w) in self.worlds.iter().enumerate() {
            let history = w.plan.history();
            actor[i * a..i * a + history.len()].copy_from_slice(history);
            actor[i * a + history.len()..(i + 1) * a].copy_from_slice(&w.z);
            critic[i * c..(i + 1) * c].copy_from_slice(&w.critic);
        }
    }

    fn step(&mut self, actions: &[f32], out: &mut StepBatch) {
        let per_thread = self.worlds.len().div_ceil(self.threads);
        let skill_rate_hz = self
            .worlds
            .first()
            .and_then(|w| w.skills.first())
            .map_or(50.0, |s| s.manifest().skill.rate_hz);
        let shared = HighLevelShared {
            contract: &self.contract,
            config: &self.config,
            settings: &self.settings,
            terms: &self.terms,
            skill_rate_hz,
        };
        std::thread::scope(|scope| {
            for (chunk, acts) in self
                .worlds
                .chunks_mut(per_thread)
                .zip(actions.chunks(per_thread * HIGH_LEVEL_ACTION_LEN))
            {
                let shared = &shared;
                scope.spawn(move || {
                    for (w, a) in chunk.iter_mut().zip(acts.chunks(HIGH_LEVEL_ACTION_LEN)) {
                        w.step(shared, a);
                    }
                });
            }
        });
        // Episode ends update the curriculum in world order (deterministic), then reset.
        for (i, w) in self.worlds.iter_mut().enumerate() {
            out.rewards[i] = w.reward;
            out.dones[i] = w.done;
            out.timeouts[i] = w.timeout;
            if let Some(e) = w.finished.take() {
                self.curriculum.update(w.task_bin, e.success);
                self.finished.push(e);
            }
        }
        for w in self.worlds.iter_mut().filter(|w| w.done) {
            // A reset failure leaves the old world running; the episode statistics record it.
            let _ = w.reset(&self.contract, &self.config, &self.curriculum);
        }
    }

    fn take_episode_stats(&mut self) -> EpisodeStats {
        let n = self.finished.len();
        let mean = |f: &dyn Fn(&HighLevelEpisode) -> f64| {
            self.finished.iter().map(f).sum::<f64>() / n as f64
        };
        let terms = HIGH_LEVEL_TERMS
            .iter()
            .enumerate()
            .map(|(k, t)| {
                (
                    t.to_string(),
                    mean(&|e: &HighLevelEpisode| e.terms[k] / e.seconds.max(1e-9)),
                )
            })
            .collect();
        let mut extras = vec![
            (
                "fall_fraction".to_string(),
                mean(&|e: &HighLevelEpisode| f64::from(u8::from(e.fell))),
            ),
            (
                "success_fraction".to_string(),
                mean(&|e: &HighLevelEpisode| f64::from(u8::from(e.success))),
            ),
            (
                "ball_velocity_error_m_s".to_string(),
                mean(&|e: &HighLevelEpisode| e.ball_error_m_s),
            ),
            (
                "robot_ball_distance_m".to_string(),
                mean(&|e: &HighLevelEpisode| e.ball_distance_m),
            ),
            (
                "curriculum_open_bins".to_string(),
                self.curriculum.open_bins() as f64,
            ),
        ];
        for (k, name) in self.contract.skills.iter().enumerate().take(4) {
            extras.push((
                format!("skill_share_{name}"),
                mean(&|e: &HighLevelEpisode| {
                    e.skill_decisions[k] as f64 / e.decisions.max(1) as f64
                }),
            ));
        }
        let stats = EpisodeStats {
            count: n,
            mean_return: mean(&|e: &HighLevelEpisode| e.ret),
            mean_length: mean(&|e: &HighLevelEpisode| e.decisions as f64),
            terms,
            extras,
        };
        self.finished.clear();
        stats
    }
}
