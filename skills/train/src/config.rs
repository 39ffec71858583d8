//! The training configuration (TOML): run, package, environment, rewards, PPO and network.
//! Every reward term and weight lives here; nothing about a run is compiled in.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not match the schema.
    #[error("{path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// What the parser said (with line and column).
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: {field}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// A complete training configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Run size, seed, logging and checkpoints.
    pub run: RunConfig,
    /// The package being trained.
    pub package: PackageConfig,
    /// The simulated worlds.
    pub env: EnvConfig,
    /// Reward terms and their weights.
    pub rewards: RewardConfig,
    /// PPO hyperparameters (rsl_rl's defaults when absent).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Network sizes (legged_gym's when absent).
    #[serde(default)]
    pub network: NetworkConfig,
    /// Present: the run trains the context estimator φ supervised on the high-level worlds
    /// ([`crate::context`]) instead of a policy; `[ppo]` and `[network]` are then unused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub context: Option<ContextConfig>,
}

/// The context estimator's network and its supervised update.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContextConfig {
    /// The high level's manifest template whose observation φ reads (relative to the
    /// configuration file); the worlds are built from it, and `[package] manifest` (the
    /// estimator's) must have the same `[observation]`.
    pub high_level_manifest: PathBuf,
    /// Hidden widths of φ's ELU MLP.
    pub hidden: Vec<usize>,
    /// Adam's learning rate (fixed).
    pub learning_rate: f64,
    /// Epochs over each iteration's fresh samples.
    pub epochs: usize,
    /// Minibatches per epoch.
    pub mini_batches: usize,
    /// Gradient-norm clip.
    pub max_grad_norm: f64,
    /// The behaviour that explores the worlds holds each random decision (a uniform skill and
    /// command) for this long on average, s.
    pub decision_hold_s: f64,
}

fn one() -> usize {
    1
}

/// Run size, seed, logging and checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Seed of every random stream (worlds, network initialisation, minibatches).
    pub seed: u64,
    /// Worker threads stepping the worlds (0: all cores), in each rollout process.
    pub threads: usize,
    /// Processes stepping the worlds (1: this one; more: child processes of this binary,
    /// [`crate::worker::ProcessRollout`]); the same seed gives the same run either way.
    #[serde(default = "one")]
    pub processes: usize,
    /// Parallel worlds.
    pub worlds: usize,
    /// Policy steps per world per PPO iteration.
    pub steps_per_iteration: usize,
    /// PPO iterations.
    pub iterations: usize,
    /// Write a checkpoint every this many iterations.
    pub checkpoint_every: usize,
    /// Print a plain progress line every this many iterations when stdout is not a terminal.
    pub log_every: usize,
    /// Stop after this much wall time, s (0: no limit); the last checkpoint and the package are
    /// written either way.
    #[serde(default)]
    pub wall_time_limit_s: f64,
}

/// The package being trained: its manifest template is the observation and action contract.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackageConfig {
    /// A `skill.toml` whose one model (`policy.onnx`) is the actor; its sha256 is filled at
    /// export. Relative paths are relative to the configuration file.
    pub manifest: PathBuf,
    /// The version written into the exported manifest.
    pub version: String,
    /// A trained package with the same observation and action layout whose `policy.onnx`
    /// initialises the actor (the critic and σ start fresh), e.g. a rough-terrain skill started
    /// from the flat one. Relative paths are relative to the configuration file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_start: Option<PathBuf>,
    /// With `warm_start`: the run's first N iterations update the critic alone, the actor and σ
    /// held as the warm start left them. A fresh critic's advantages are noise, and PPO steps
    /// on them undo what the actor knew (dribble_1 run 3's first attempt, from run 1's actor:
    /// the robot–ball term fell from 1.9 to 0.3 per episode in 100 iterations).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub critic_warmup_iterations: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Which environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvKind {
    /// The MuJoCo robot walking to velocity commands.
    Locomotion,
    /// The MuJoCo robot dribbling the bench's ball to ball-velocity commands
    /// ([`crate::dribbling`]; needs `[env.dribbling]`).
    Dribbling,
    /// The high level choosing among frozen skills at 10 Hz ([`crate::high_level`]; needs
    /// `[env.high_level]` and `[env.dribbling]`).
    HighLevel,
    /// A point mass driven to the origin (a seconds-long task for tests).
    PointMass,
}

/// The simulated worlds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Which environment.
    pub kind: EnvKind,
    /// Episode length, s.
    pub episode_s: f64,
    /// A new command every this many seconds.
    pub command_resample_s: f64,
    /// Commanded body vx range, m/s.
    pub command_vx_m_s: [f64; 2],
    /// Commanded body vy range, m/s.
    pub command_vy_m_s: [f64; 2],
    /// Commanded yaw rate range, rad/s.
    pub command_yaw_rad_s: [f64; 2],
    /// Probability that a drawn command is zero (standing still).
    pub command_zero_probability: f64,
    /// Terminate when the base is lower than this above the terrain, m (base contact).
    pub termination_height_m: f64,
    /// Terminate when the body tilts more than this, rad.
    pub termination_tilt_rad: f64,
    /// Terrains and the curriculum.
    pub terrain: TerrainCurriculum,
    /// Domain randomisation.
    pub randomisation: Randomisation,
    /// Sensor noise (the bench's noise model) on every state read; false: clean.
    pub sensor_noise: bool,
    /// The ball, its commands and how the skill sees it (dribbling and the high level).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dribbling: Option<DribblingConfig>,
    /// The frozen skills and the decisions (the high level only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high_level: Option<HighLevelConfig>,
}

/// The high level's environment: which skills it runs and how its episodes are judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighLevelConfig {
    /// Folders searched in order for the skill packages the manifest's `[high_level] skills`
    /// name (relative to the configuration file): the trained set first, the bundled
    /// placeholders for the skills not trained yet.
    pub skills_dirs: Vec<PathBuf>,
    /// Skill periods each decision is held for (the paper: 5, 10 Hz over 50 Hz skills).
    pub decision_periods: usize,
    /// The curriculum's largest target ball speed per axis, m/s.
    pub ball_speed_max_m_s: f64,
    /// The episode ends when the ball is farther than this from the base, m.
    pub ball_lost_m: f64,
    /// An episode succeeds (for the curriculum) without a fall and with at least this mean
    /// ball-velocity kernel, 0..1.
    pub success_ball_velocity: f64,
    /// The policy update: DSF-PO or the PPO baseline.
    pub update: HighLevelUpdate,
    /// DSF-PO: detach the skill probabilities that weight the command ratios.
    pub detach_weights: bool,
    /// The trained context estimator φ (a package of kind `estimator` reading the high level's
    /// own observation), relative to the configuration file: its output z follows the history
    /// in the actor's input, and its model is copied into the exported package.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub context_dir: Option<PathBuf>,
}

/// The high level's policy update.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HighLevelUpdate {
    /// The paper's DSF-PO.
    DsfPo,
    /// Standard PPO on the joint action (the baseline).
    Ppo,
}

impl std::str::FromStr for HighLevelUpdate {
    type Err = String;

    /// The configuration's spellings (`dsf_po`, `ppo`), through the same serde names.
    fn from_str(s: &str) -> Result<Self, String> {
        use serde::de::IntoDeserializer;
        let name: serde::de::value::StrDeserializer<'_, serde::de::value::Error> =
            s.into_deserializer();
        Self::deserialize(name).map_err(|e| e.to_string())
    }
}

impl EnvConfig {
    /// Every drawn range with its field name and the lowest value it may reach (a friction, a
    /// delay or a force below zero means nothing). A reversed range would silently draw its
    /// low end only (`body::uniform`), so validation rejects it instead.
    fn ranges(&self) -> Vec<(&'static str, [f64; 2], Option<f64>)> {
        let r = &self.randomisation;
        let mut ranges = vec![
            ("env.command_vx_m_s", self.command_vx_m_s, None),
            ("env.command_vy_m_s", self.command_vy_m_s, None),
            ("env.command_yaw_rad_s", self.command_yaw_rad_s, None),
            ("env.randomisation.friction", r.friction, Some(0.0)),
            ("env.randomisation.added_mass_kg", r.added_mass_kg, None),
            (
                "env.randomisation.motor_strength",
                r.motor_strength,
                Some(0.0),
            ),
            ("env.randomisation.kp_factor", r.kp_factor, Some(0.0)),
            ("env.randomisation.kd_factor", r.kd_factor, Some(0.0)),
            (
                "env.randomisation.action_delay_s",
                r.action_delay_s,
                Some(0.0),
            ),
            ("env.randomisation.push_force_n", r.push_force_n, Some(0.0)),
            (
                "env.randomisation.start_joint_scale",
                r.start_joint_scale,
                Some(0.0),
            ),
        ];
        if let Some(d) = &self.dribbling {
            ranges.push(("env.dribbling.ball_speed_m_s", d.ball_speed_m_s, Some(0.0)));
            ranges.push(("env.dribbling.ball_bearing_rad", d.ball_bearing_rad, None));
            if let Some(bearing) = d.command_bearing_rad {
                ranges.push(("env.dribbling.command_bearing_rad", bearing, None));
            }
        }
        ranges
    }
}

/// The dribbling task: commands are the ball's velocity in the world frame, drawn with a
/// uniform direction; the body-velocity command ranges above are not used.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DribblingConfig {
    /// Commanded ball speed range, m/s.
    pub ball_speed_m_s: [f64; 2],
    /// Ball start: distance from the robot's base, m.
    pub ball_distance_m: [f64; 2],
    /// Ball start: bearing from the robot's heading, rad.
    pub ball_bearing_rad: [f64; 2],
    /// Probability that a policy step receives a fresh ball reading (DribbleBot: 0.7).
    pub receive_probability: f64,
    /// Uniform noise on each received reading, ± m per axis (DribbleBot: 0.05).
    pub ball_noise_m: f64,
    /// Commanded ball direction relative to the robot's heading when the command is drawn, rad
    /// (an easier task: the ball mostly pushed ahead). Absent: a uniform world-frame direction,
    /// DribbleBot's.
    #[serde(default)]
    pub command_bearing_rad: Option<[f64; 2]>,
}

/// Terrains and their levels: each world has a level; under legged_gym's curriculum (the
/// default `level_rule`) a world that walked far enough in its episode moves up, one that walked
/// less than half its commanded distance moves down.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainCurriculum {
    /// Terrain kinds the worlds are spread over (flat, rough, ramp_up, ramp_down, stairs).
    pub kinds: Vec<String>,
    /// Number of difficulty levels; level l scales roughness, slope and step height by
    /// (l + 1) / levels.
    pub levels: usize,
    /// Starting level (the highest level a world may start at).
    pub start_level: usize,
    /// Distance walked in an episode that promotes a world, m.
    pub promote_distance_m: f64,
    /// Whether levels move between episodes (the curriculum, the default) or stay fixed.
    #[serde(default, skip_serializing_if = "LevelRule::is_curriculum")]
    pub level_rule: LevelRule,
}

/// How a world's terrain level moves between its episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LevelRule {
    /// legged_gym's curriculum ([`crate::curriculum`]): up after crossing ground, down after a
    /// fall or a walk shorter than half the commanded path.
    #[default]
    Curriculum,
    /// Each world keeps the level it drew at its start (0 to `start_level`), as DribbleBot
    /// trains (`terrain.curriculum: false`). A dribbler walks at the ball's pace, far less than
    /// the commanded path the curriculum measures, so the curriculum held `dribble_1` run 3 on
    /// level 0; `start_level = levels - 1` spreads the worlds over every level.
    Fixed,
}

impl LevelRule {
    fn is_curriculum(&self) -> bool {
        *self == Self::Curriculum
    }
}

/// Domain randomisation, drawn per episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Randomisation {
    /// Ground friction coefficient range.
    pub friction: [f64; 2],
    /// Mass added to the base, kg.
    pub added_mass_kg: [f64; 2],
    /// Motor strength factor (scales kp and kd together).
    pub motor_strength: [f64; 2],
    /// kp factor.
    pub kp_factor: [f64; 2],
    /// kd factor.
    pub kd_factor: [f64; 2],
    /// Action delay, s (commands reach the motors this late, in physics steps).
    pub action_delay_s: [f64; 2],
    /// Push every this many seconds (0: no pushes).
    pub push_interval_s: f64,
    /// Push force magnitude range, N (horizontal, random direction).
    pub push_force_n: [f64; 2],
    /// Push duration, s.
    pub push_duration_s: f64,
    /// Start pose: each joint's default angle times a factor drawn from this range, clamped
    /// to the joint limits (legged_gym draws 0.5–1.5); absent: the default pose. A skill
    /// trained from one start pose only has fallen where the robot is handed to it otherwise.
    #[serde(default = "unit_range")]
    pub start_joint_scale: [f64; 2],
    /// Start base velocity: each linear component drawn from ±this, m/s (legged_gym 0.5).
    #[serde(default)]
    pub start_base_velocity_m_s: f64,
    /// Start base angular velocity: each component drawn from ±this, rad/s (legged_gym 0.5).
    #[serde(default)]
    pub start_base_angular_velocity_rad_s: f64,
}

fn unit_range() -> [f64; 2] {
    [1.0, 1.0]
}

/// Reward terms: weight per term (0 disables it) and kernel widths. Terms are summed times the
/// policy period (legged_gym scales by dt), optionally clipped at zero.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// Weight per term name (see [`crate::reward::TERMS`]).
    pub weights: BTreeMap<String, f64>,
    /// Tracking kernel width: exp(−error² / sigma).
    pub tracking_sigma: f64,
    /// Air time the feet-air-time reward is measured against, s.
    pub feet_air_time_target_s: f64,
    /// Base height the base-height penalty is measured against, m.
    pub base_height_target_m: f64,
    /// legged_gym's `only_positive_rewards`: clip each step's total at zero.
    pub only_positive: bool,
}

/// PPO hyperparameters (rsl_rl's names and defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// Learning rate (start value with the adaptive schedule).
    pub learning_rate: f64,
    /// KL-adaptive schedule target; 0 keeps the rate fixed.
    pub desired_kl: f64,
    /// Discount.
    pub gamma: f64,
    /// GAE lambda.
    pub lam: f64,
    /// Surrogate clip.
    pub clip_param: f64,
    /// Value loss coefficient.
    pub value_loss_coef: f64,
    /// Clip the value loss like the surrogate.
    pub use_clipped_value_loss: bool,
    /// Entropy bonus coefficient.
    pub entropy_coef: f64,
    /// Epochs over each batch.
    pub learning_epochs: usize,
    /// Minibatches per epoch.
    pub mini_batches: usize,
    /// Gradient-norm clip.
    pub max_grad_norm: f64,
}

impl Default for PpoConfig {
    /// rsl_rl's `PPO` defaults with legged_gym's learning rate.
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            desired_kl: 0.01,
            gamma: 0.99,
            lam: 0.95,
            clip_param: 0.2,
            value_loss_coef: 1.0,
            use_clipped_value_loss: true,
            entropy_coef: 0.01,
            learning_epochs: 5,
            mini_batches: 4,
            max_grad_norm: 1.0,
        }
    }
}

/// Network sizes (ELU MLPs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// Actor hidden widths.
    pub actor_hidden: Vec<usize>,
    /// Critic hidden widths.
    pub critic_hidden: Vec<usize>,
    /// Initial action standard deviation.
    pub init_std: f64,
}

impl Default for NetworkConfig {
    /// legged_gym's actor and critic.
    fn default() -> Self {
        Self {
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            init_std: 1.0,
        }
    }
}

impl TrainConfig {
    /// Read and validate `path`; the package manifest path is resolved against its folder.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut config = Self::parse(path, &text)?;
        if config.package.manifest.is_relative() {
            let base = path.parent().unwrap_or(Path::new("."));
            config.package.manifest = base.join(&config.package.manifest);
        }
        if let Some(h) = config.env.high_level.as_mut() {
            for dir in h.skills_dirs.iter_mut().filter(|d| d.is_relative()) {
                *dir = path.parent().unwrap_or(Path::new(".")).join(&*dir);
            }
        }
        if let Some(file) = config
            .context
            .as_mut()
            .map(|c| &mut c.high_level_manifest)
            .filter(|f| f.is_relative())
        {
            *file = path.parent().unwrap_or(Path::new(".")).join(&*file);
        }
        if let Some(dir) = config
            .env
            .high_level
            .as_mut()
            .and_then(|h| h.context_dir.as_mut())
            .filter(|d| d.is_relative())
        {
            *dir = path.parent().unwrap_or(Path::new(".")).join(&*dir);
        }
        if let Some(dir) = config
            .package
            .warm_start
            .as_mut()
            .filter(|d| d.is_relative())
        {
            *dir = path.parent().unwrap_or(Path::new(".")).join(&*dir);
        }
        Ok(config)
    }

    /// Parse and validate `text` (read from `path`, for messages).
    pub fn parse(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        config.validate(path)?;
        Ok(config)
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let invalid = |field: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field: field.to_string(),
            message,
        };
        let r = &self.run;
        for (field, v) in [
            ("run.worlds", r.worlds),
            ("run.steps_per_iteration", r.steps_per_iteration),
            ("run.checkpoint_every", r.checkpoint_every),
            ("run.log_every", r.log_every),
            ("ppo.learning_epochs", self.ppo.learning_epochs),
            ("ppo.mini_batches", self.ppo.mini_batches),
            ("env.terrain.levels", self.env.terrain.levels),
        ] {
            if v == 0 {
                return Err(invalid(field, "must be at least 1".into()));
            }
        }
        if self.package.critic_warmup_iterations > 0
            && (self.package.warm_start.is_none() || self.env.kind == EnvKind::HighLevel)
        {
            return Err(invalid(
                "package.critic_warmup_iterations",
                "warms up the critic of a skill's warm start (package.warm_start)".into(),
            ));
        }
        let (field, mini_batches) = match &self.context {
            Some(c) => ("context.mini_batches", c.mini_batches),
            None => ("ppo.mini_batches", self.ppo.mini_batches),
        };
        if mini_batches == 0 || !(r.worlds * r.steps_per_iteration).is_multiple_of(mini_batches) {
            return Err(invalid(
                field,
                format!(
                    "{mini_batches} must divide worlds × steps_per_iteration = {}",
                    r.worlds * r.steps_per_iteration
                ),
            ));
        }
        if let Some(c) = &self.context {
            if self.env.kind != EnvKind::HighLevel {
                return Err(invalid(
                    "context",
                    "the context estimator learns on kind = \"high_level\" worlds".into(),
                ));
            }
            if c.epochs == 0 || c.hidden.is_empty() || c.decision_hold_s <= 0.0 {
                return Err(invalid(
                    "context",
                    "epochs, hidden and decision_hold_s must be above zero".into(),
                ));
            }
        }
        for (field, range, floor) in self.env.ranges() {
            if !(range[0].is_finite() && range[1].is_finite() && range[0] <= range[1]) {
                return Err(invalid(
                    field,
                    format!("{range:?} is not a range [low, high] with low ≤ high"),
                ));
            }
            if let Some(floor) = floor
                && range[0] < floor
            {
                return Err(invalid(field, format!("{range:?} reaches below {floor}")));
            }
        }
        if self.env.kind == EnvKind::HighLevel && self.env.terrain.level_rule == LevelRule::Fixed {
            return Err(invalid(
                "env.terrain.level_rule",
                "the high level's levels come from its box curriculum; leave it out".into(),
            ));
        }
        if self.env.terrain.start_level >= self.env.terrain.levels {
            return Err(invalid(
                "env.terrain.start_level",
                format!("must be below levels = {}", self.env.terrain.levels),
            ));
        }
        for name in self.rewards.weights.keys() {
            if !crate::reward::TERMS.contains(&name.as_str()) {
                return Err(invalid(
                    "rewards.weights",
                    format!(
                        "unknown term '{name}' (known: {})",
                        crate::reward::TERMS.join(", ")
                    ),
                ));
            }
        }
        for (i, kind) in self.env.terrain.kinds.iter().enumerate() {
            if dribble_hal_sim::terrain::TerrainKind::from_name(kind).is_none() {
                return Err(invalid(
                    &format!("env.terrain.kinds[{i}]"),
                    format!("unknown terrain '{kind}'"),
                ));
            }
        }
        if self.env.terrain.kinds.is_empty() {
            return Err(invalid("env.terrain.kinds", "name at least one".into()));
        }
        match (&self.env.high_level, self.env.kind) {
            (None, EnvKind::HighLevel) => {
                return Err(invalid(
                    "env.high_level",
                    "kind = \"high_level\" needs it".into(),
                ));
            }
            (Some(h), EnvKind::HighLevel) if h.decision_periods == 0 => {
                return Err(invalid(
                    "env.high_level.decision_periods",
                    "must be at least 1".into(),
                ));
            }
            (Some(_), kind) if kind != EnvKind::HighLevel => {
                return Err(invalid(
                    "env.high_level",
                    "only kind = \"high_level\" runs frozen skills".into(),
                ));
            }
            _ => {}
        }
        let has_ball = matches!(self.env.kind, EnvKind::Dribbling | EnvKind::HighLevel);
        match (&self.env.dribbling, has_ball) {
            (None, true) => {
                return Err(invalid(
                    "env.dribbling",
                    format!("kind = {:?} needs the ball", self.env.kind),
                ));
            }
            (Some(d), true) => {
                if !(0.0..=1.0).contains(&d.receive_probability) {
                    return Err(invalid(
                        "env.dribbling.receive_probability",
                        format!("{} is not a probability", d.receive_probability),
                    ));
                }
                if d.ball_noise_m.is_nan() || d.ball_noise_m < 0.0 {
                    return Err(invalid(
                        "env.dribbling.ball_noise_m",
                        format!("{} is not a noise amplitude (≥ 0 m)", d.ball_noise_m),
                    ));
                }
                if d.ball_distance_m[0] <= 0.0 || d.ball_distance_m[1] < d.ball_distance_m[0] {
                    return Err(invalid(
                        "env.dribbling.ball_distance_m",
                        format!("{:?} is not a range above 0", d.ball_distance_m),
                    ));
                }
            }
            (Some(_), false) => {
                return Err(invalid(
                    "env.dribbling",
                    "only kind = \"dribbling\" or \"high_level\" has a ball".into(),
                ));
            }
            (None, false) => {}
        }
        Ok(())
    }
}
