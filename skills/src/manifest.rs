//! The skill manifest (`skill.toml`): schema, parsing and validation (ARCHITECTURE.md §6).
//!
//! A manifest says everything about a policy's interface, so a new policy needs no rebuild:
//! identity, the models and how they chain, the observation (ordered terms over named signals,
//! history), the gait clock, the policy's joint order by name, the action decoding, the
//! low-level skill's command slice, and for the high-level actor how to read its outputs.
//! Parsing rejects unknown fields; validation rejects anything the observation plan or the
//! decoders could not honour, with the field named. See `skills/README.md` for an annotated
//! example.

use crate::signals::{COMMAND_DIMS, FOOT_COUNT, SignalId};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The manifest schema version this runtime reads.
pub const SCHEMA_VERSION: u32 = 1;

/// What a manifest problem is, with the file and field named.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The manifest.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// TOML syntax or schema error, with its position.
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The manifest.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser said.
        message: String,
    },
    /// A field has a value the runtime cannot use.
    #[error("{path}: {field}: {message}")]
    Invalid {
        /// The manifest.
        path: PathBuf,
        /// The field, e.g. `observation.term[3].scale[1]`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// The kinds of skill package.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SkillKind {
    /// A low-level dribbling skill (takes command dims 0–1).
    Dribble,
    /// A low-level locomotion skill (takes command dims 2–4).
    Locomotion,
    /// The high-level actor choosing a skill and a command.
    HighLevel,
    /// A stand-alone estimator whose output is a vector.
    Estimator,
}

impl SkillKind {
    /// The manifest spelling.
    pub fn name(self) -> &'static str {
        match self {
            SkillKind::Dribble => "dribble",
            SkillKind::Locomotion => "locomotion",
            SkillKind::HighLevel => "high_level",
            SkillKind::Estimator => "estimator",
        }
    }

    /// Whether the skill outputs joint actions.
    pub fn is_low_level(self) -> bool {
        matches!(self, SkillKind::Dribble | SkillKind::Locomotion)
    }
}

/// One number or one per element.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Scalars {
    /// The same value for every element.
    One(f64),
    /// One value per element.
    Many(Vec<f64>),
}

impl Scalars {
    /// The value for element `i` of `len` (validated lengths only).
    pub fn at(&self, i: usize) -> f64 {
        match self {
            Scalars::One(v) => *v,
            Scalars::Many(v) => v[i],
        }
    }
}

/// `[skill]`: identity.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identity {
    /// Unique name; the high-level actor refers to low-level skills by it.
    pub name: String,
    /// What the package is.
    pub kind: SkillKind,
    /// Version of the trained policy.
    pub version: String,
    /// The robot it was trained for (`go2`, `go1`).
    pub robot: String,
    /// Policy rate, Hz (50 for the skills, 10 for the high level).
    pub rate_hz: f64,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// True for untrained placeholder weights.
    #[serde(default)]
    pub placeholder: bool,
    /// The delay from the state a step observes to the torque of its action, as the policy
    /// was trained, s (DribbleBot: 0.03; Isaac Lab / MuJoCo Playground defaults: 0). The
    /// daemon matches its output offset to it; absent: the default offset.
    #[serde(default)]
    pub trained_action_delay_s: Option<f64>,
}

/// One model input, assembled by concatenating parts.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelInput {
    /// Graph input name.
    pub tensor: String,
    /// Parts, concatenated in order: `history` (every frame, in the declared order), `frame`
    /// (the newest frame only) or `MODEL.TENSOR` (an output of an earlier model).
    pub from: Vec<String>,
}

/// One model output read by a later model or a decoder.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelOutput {
    /// Graph output name.
    pub tensor: String,
    /// Number of elements (batch 1).
    pub size: usize,
}

/// `[[model]]`: a model file and how it is fed. Models run in the order listed.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// Name other models and decoders use (`adaptation`, `body`, `estimator`, `actor`).
    pub name: String,
    /// File in the package folder.
    pub file: String,
    /// Lowercase hex SHA-256 of the file, checked at load.
    pub sha256: String,
    /// The single graph input.
    pub input: ModelInput,
    /// The outputs read.
    pub outputs: Vec<ModelOutput>,
}

/// Order of history frames in the model input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameOrder {
    /// Oldest frame first, newest last (walk-these-ways, DribbleBot).
    OldestFirst,
    /// Newest frame first.
    NewestFirst,
}

/// What the history holds after a reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResetFill {
    /// Zeros, the first frame at the newest position (walk-these-ways).
    Zeros,
    /// Every frame a copy of the first one.
    Repeat,
}

/// `[[observation.term]]`: one signal, transformed as `clamp((x − offset) · scale, −clip, clip)`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    /// Signal name (see the signal table).
    pub signal: String,
    /// Elements of the signal to take, by index (non-joint signals only); all when absent.
    #[serde(default)]
    pub elements: Option<Vec<usize>>,
    /// Values of a `constant` term.
    #[serde(default)]
    pub value: Option<Vec<f64>>,
    /// Multiplier (after the offset).
    #[serde(default)]
    pub scale: Option<Scalars>,
    /// Subtracted first.
    #[serde(default)]
    pub offset: Option<Scalars>,
    /// Symmetric bound applied last.
    #[serde(default)]
    pub clip: Option<f64>,
}

/// `[observation]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// Frames kept (1 = no history).
    pub history: usize,
    /// Order of frames in `history` parts.
    pub frame_order: FrameOrder,
    /// History contents after a reset.
    pub reset_fill: ResetFill,
    /// Symmetric bound on every element (legged_gym `clip_observations`).
    #[serde(default)]
    pub clip: Option<f64>,
    /// The terms of one frame, in order.
    pub term: Vec<Term>,
}

/// `[clock]`: walk-these-ways gait clock.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clock {
    /// Gait frequency, Hz; the phase advances by frequency / rate_hz per step.
    pub frequency_hz: f64,
    /// Phase offset per foot, in the policy's leg order (e.g. FL, FR, RL, RR).
    pub foot_phase_offsets: [f64; FOOT_COUNT],
}

/// `[joints]`: the policy's joint order and default pose, by name.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Joints {
    /// Joint names in the order the policy reads and writes them.
    pub policy_order: Vec<String>,
    /// Default pose by joint name, rad (action 0 target, and what `joint_position` is
    /// relative to).
    pub default_position_rad: BTreeMap<String, f64>,
}

/// `[action]`: decoding the low-level policy output.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Action {
    /// The output holding the action, `MODEL.TENSOR`.
    pub output: String,
    /// Scale per joint (one value, or one per joint in policy order).
    pub scale: Scalars,
    /// Scale of the hip joints, overriding `scale` (walk-these-ways: 0.25 × 0.5).
    #[serde(default)]
    pub hip_scale: Option<f64>,
    /// Symmetric bound on the raw action (legged_gym `clip_actions`).
    pub clip: f64,
    /// Position gain, N·m/rad.
    pub kp: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd: f64,
}

/// `[command]`: which high-level command dims a low-level skill takes.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandSlice {
    /// Indices into the 5-d high-level command (dribble: [0, 1]; locomotion: [2, 3, 4]).
    pub dims: Vec<usize>,
}

/// How the skill distribution is expressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DistributionKind {
    /// Unnormalised scores (softmax applied by the decoder).
    Logits,
    /// Probabilities summing to 1.
    Probabilities,
}

/// How a skill is chosen from the distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The most probable skill.
    Argmax,
    /// A draw from a seeded generator.
    Sample,
}

/// `[high_level]`: reading the high-level actor's outputs.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighLevel {
    /// The output holding the skill distribution, `MODEL.TENSOR`.
    pub distribution: String,
    /// Logits or probabilities.
    pub distribution_kind: DistributionKind,
    /// The output holding the command (tanh, in [−1, 1]), `MODEL.TENSOR`.
    pub command: String,
    /// Multiplier per command dim to physical units (m/s, rad/s).
    pub command_scale: [f64; COMMAND_DIMS],
    /// Skill name per distribution index.
    pub skills: Vec<String>,
    /// Argmax or sampling.
    pub selection: Selection,
    /// Seed of the sampling generator.
    #[serde(default)]
    pub seed: u64,
}

/// `[estimator]`: the output of an estimator package.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorOutput {
    /// The output holding the estimate, `MODEL.TENSOR`.
    pub output: String,
}

/// A whole manifest.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Schema version (1).
    pub schema: u32,
    /// Identity.
    pub skill: Identity,
    /// Models, run in order.
    pub model: Vec<ModelEntry>,
    /// Joint order and default pose.
    #[serde(default)]
    pub joints: Option<Joints>,
    /// The observation.
    pub observation: Observation,
    /// Gait clock.
    #[serde(default)]
    pub clock: Option<Clock>,
    /// Command slice (low-level skills).
    #[serde(default)]
    pub command: Option<CommandSlice>,
    /// Action decoding (low-level skills).
    #[serde(default)]
    pub action: Option<Action>,
    /// Output decoding (high-level actor).
    #[serde(default)]
    pub high_level: Option<HighLevel>,
    /// Output (estimators).
    #[serde(default)]
    pub estimator: Option<EstimatorOutput>,
}

/// 1-based line and column of byte `offset` in `text`.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// `text` with every control character written as its escape (`\n`, `\u{7f}`): names and
/// values quoted from a file keep an error message on one readable line.
pub fn escape_control(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

impl Manifest {
    /// Read and validate `path`.
    pub fn load(path: &Path) -> Result<Self, ManifestError> {
        let text = std::fs::read_to_string(path).map_err(|source| ManifestError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parse and validate manifest `text`; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, ManifestError> {
        let manifest: Manifest = toml::from_str(text).map_err(|e| {
            let (line, column) = e
                .span()
                .map_or((1, 1), |span| line_column(text, span.start));
            ManifestError::Syntax {
                path: path.to_path_buf(),
                line,
                column,
                message: escape_control(e.message()),
            }
        })?;
        manifest.validate(path)?;
        Ok(manifest)
    }

    /// Check everything that does not need the model files.
    fn validate(&self, path: &Path) -> Result<(), ManifestError> {
        // Names from the file are quoted in messages: control characters in them are escaped
        // so an error is always one readable line.
        let invalid = |field: String, message: String| ManifestError::Invalid {
            path: path.to_path_buf(),
            field: escape_control(&field),
            message: escape_control(&message),
        };
        if self.schema != SCHEMA_VERSION {
            return Err(invalid(
                "schema".into(),
                format!(
                    "version {} is not supported (this runtime reads {SCHEMA_VERSION})",
                    self.schema
                ),
            ));
        }
        if self.skill.name.is_empty() {
            return Err(invalid("skill.name".into(), "must not be empty".into()));
        }
        if let Some(d) = self.skill.trained_action_delay_s
            && !(d.is_finite() && (0.0..=1.0).contains(&d))
        {
            return Err(invalid(
                "skill.trained_action_delay_s".into(),
                format!("must be in [0, 1] s, got {d}"),
            ));
        }
        if !(self.skill.rate_hz.is_finite() && self.skill.rate_hz > 0.0) {
            return Err(invalid(
                "skill.rate_hz".into(),
                format!("must be positive, got {}", self.skill.rate_hz),
            ));
        }
        let obs = &self.observation;
        if obs.history == 0 {
            return Err(invalid(
                "observation.history".into(),
                "must be at least 1 (got 0)".into(),
            ));
        }
        if let Some(clip) = obs.clip {
            check_positive(clip).map_err(|m| invalid("observation.clip".into(), m))?;
        }
        if obs.term.is_empty() {
            return Err(invalid(
                "observation.term".into(),
                "at least one term is needed".into(),
            ));
        }
        for (i, term) in obs.term.iter().enumerate() {
            let field = format!("observation.term[{i}]");
            self.validate_term(term, &field)
                .map_err(|(f, m)| invalid(f, m))?;
        }
        if self.model.is_empty() {
            return Err(invalid(
                "model".into(),
                "at least one [[model]] is needed".into(),
            ));
        }
        for (i, m) in self.model.iter().enumerate() {
            let field = format!("model[{i}]");
            if m.sha256.len() != 64 || !m.sha256.chars().all(|c| c.is_ascii_hexdigit()) {
                return Err(invalid(
                    format!("{field}.sha256"),
                    format!("'{}' is not 64 hex digits", m.sha256),
                ));
            }
            if self.model[..i].iter().any(|o| o.name == m.name) {
                return Err(invalid(
                    format!("{field}.name"),
                    format!("duplicate model name '{}'", m.name),
                ));
            }
            if m.input.from.is_empty() {
                return Err(invalid(
                    format!("{field}.input.from"),
                    "at least one part is needed".into(),
                ));
            }
            for part in &m.input.from {
                if part != "history" && part != "frame" {
                    self.output_size(part, i)
                        .map_err(|message| invalid(format!("{field}.input.from"), message))?;
                }
            }
        }
        let last = self.model.len();
        let needs_joints = self.skill.kind.is_low_level()
            || obs
                .term
                .iter()
                .any(|t| SignalId::from_name(&t.signal).is_some_and(|s| s.info().per_joint));
        if needs_joints && self.joints.is_none() {
            return Err(invalid(
                "joints".into(),
                "a [joints] section is needed (policy joint order)".into(),
            ));
        }
        if let Some(joints) = &self.joints {
            for name in &joints.policy_order {
                if !joints.default_position_rad.contains_key(name) {
                    return Err(invalid(
                        "joints.default_position_rad".into(),
                        format!("no value for '{name}'"),
                    ));
                }
            }
            for (name, value) in &joints.default_position_rad {
                if !joints.policy_order.contains(name) {
                    return Err(invalid(
                        "joints.default_position_rad".into(),
                        format!("'{name}' is not in joints.policy_order"),
                    ));
                }
                if !finite_f32(*value) {
                    return Err(invalid(
                        format!("joints.default_position_rad.{name}"),
                        format!("{value} is not finite"),
                    ));
                }
            }
        }
        if let Some(clock) = &self.clock {
            check_positive(clock.frequency_hz)
                .map_err(|m| invalid("clock.frequency_hz".into(), m))?;
            if let Some(bad) = clock.foot_phase_offsets.iter().find(|v| !finite_f32(**v)) {
                return Err(invalid(
                    "clock.foot_phase_offsets".into(),
                    format!("{bad} is not finite"),
                ));
            }
        }
        match self.skill.kind {
            SkillKind::Dribble | SkillKind::Locomotion => {
                let action = self.action.as_ref().ok_or_else(|| {
                    invalid(
                        "action".into(),
                        "a low-level skill needs an [action] section".into(),
                    )
                })?;
                let joints = self.joints.as_ref().map_or(0, |j| j.policy_order.len());
                let size = self
                    .output_size(&action.output, last)
                    .map_err(|m| invalid("action.output".into(), m))?;
                if size != joints {
                    return Err(invalid(
                        "action.output".into(),
                        format!(
                            "'{}' has {size} elements, the policy has {joints} joints",
                            action.output
                        ),
                    ));
                }
                check_scalars(&action.scale, joints)
                    .map_err(|m| invalid("action.scale".into(), m))?;
                if let Some(h) = action.hip_scale {
                    check_finite(h).map_err(|m| invalid("action.hip_scale".into(), m))?;
                }
                check_positive(action.clip).map_err(|m| invalid("action.clip".into(), m))?;
                for (field, v) in [("action.kp", action.kp), ("action.kd", action.kd)] {
                    if !(finite_f32(v) && v >= 0.0) {
                        return Err(invalid(
                            field.into(),
                            format!("must be finite and non-negative, got {v}"),
                        ));
                    }
                }
                let command = self.command.as_ref().ok_or_else(|| invalid("command".into(), "a low-level skill needs a [command] section (its dims of the high-level command)".into()))?;
                if let Some(d) = command.dims.iter().find(|&&d| d >= COMMAND_DIMS) {
                    return Err(invalid(
                        "command.dims".into(),
                        format!("dim {d} is outside the {COMMAND_DIMS}-d command"),
                    ));
                }
            }
            SkillKind::HighLevel => {
                let hl = self.high_level.as_ref().ok_or_else(|| {
                    invalid(
                        "high_level".into(),
                        "a high-level skill needs a [high_level] section".into(),
                    )
                })?;
                let n = self
                    .output_size(&hl.distribution, last)
                    .map_err(|m| invalid("high_level.distribution".into(), m))?;
                if n != hl.skills.len() || n == 0 {
                    return Err(invalid(
                        "high_level.skills".into(),
                        format!("{} names for a distribution of {n}", hl.skills.len()),
                    ));
                }
                let c = self
                    .output_size(&hl.command, last)
                    .map_err(|m| invalid("high_level.command".into(), m))?;
                if c != COMMAND_DIMS {
                    return Err(invalid(
                        "high_level.command".into(),
                        format!("'{}' has {c} elements, expected {COMMAND_DIMS}", hl.command),
                    ));
                }
                if let Some(bad) = hl.command_scale.iter().find(|v| !finite_f32(**v)) {
                    return Err(invalid(
                        "high_level.command_scale".into(),
                        format!("{bad} is not finite"),
                    ));
                }
            }
            SkillKind::Estimator => {
                let est = self.estimator.as_ref().ok_or_else(|| {
                    invalid(
                        "estimator".into(),
                        "an estimator needs an [estimator] section".into(),
                    )
                })?;
                self.output_size(&est.output, last)
                    .map_err(|m| invalid("estimator.output".into(), m))?;
            }
        }
        Ok(())
    }

    fn validate_term(&self, term: &Term, field: &str) -> Result<(), (String, String)> {
        let id = SignalId::from_name(&term.signal).ok_or_else(|| {
            (
                format!("{field}.signal"),
                format!(
                    "unknown signal '{}'; known signals: {}",
                    term.signal,
                    crate::signals::signal_names().join(", ")
                ),
            )
        })?;
        let len = self.term_len(term).map_err(|m| (field.to_string(), m))?;
        if let Some(scale) = &term.scale {
            check_scalars(scale, len).map_err(|m| (format!("{field}.scale"), m))?;
        }
        if let Some(offset) = &term.offset {
            check_scalars(offset, len).map_err(|m| (format!("{field}.offset"), m))?;
        }
        if let Some(clip) = term.clip {
            check_positive(clip).map_err(|m| (format!("{field}.clip"), m))?;
        }
        if id == SignalId::Constant {
            let values = term.value.as_ref().ok_or_else(|| {
                (
                    format!("{field}.value"),
                    "a constant term needs value = [...]".to_string(),
                )
            })?;
            if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !finite_f32(**v)) {
                return Err((format!("{field}.value[{i}]"), format!("{v} is not finite")));
            }
        } else if term.value.is_some() {
            return Err((
                format!("{field}.value"),
                "only constant terms take a value".into(),
            ));
        }
        if matches!(id, SignalId::ClockPhases | SignalId::GaitTimingIndex) && self.clock.is_none() {
            return Err((
                format!("{field}.signal"),
                format!("'{}' needs a [clock] section", term.signal),
            ));
        }
        if id == SignalId::CommandSlice && self.command.is_none() {
            return Err((
                format!("{field}.signal"),
                "'command_slice' needs a [command] section".into(),
            ));
        }
        if id == SignalId::CommandSliceHeading
            && self.command.as_ref().is_none_or(|c| c.dims.len() != 2)
        {
            return Err((
                format!("{field}.signal"),
                "'command_slice_heading' needs a [command] section of two dims (a planar world-frame vector)".into(),
            ));
        }
        Ok(())
    }

    /// Elements one term contributes to a frame.
    pub fn term_len(&self, term: &Term) -> Result<usize, String> {
        let Some(id) = SignalId::from_name(&term.signal) else {
            return Err(format!("unknown signal '{}'", term.signal));
        };
        let full = match id {
            SignalId::Constant => term.value.as_ref().map_or(0, Vec::len),
            SignalId::CommandSlice => self.command.as_ref().map_or(0, |c| c.dims.len()),
            _ => id.info().len.unwrap_or(0),
        };
        match &term.elements {
            None => Ok(full),
            Some(_) if id.info().per_joint => Err(format!(
                "'{}' is per joint: joints are chosen by [joints] policy_order, not elements",
                term.signal
            )),
            Some(elements) => {
                if let Some(bad) = elements.iter().find(|&&e| e >= full) {
                    return Err(format!(
                        "element {bad} is outside '{}' ({full} elements)",
                        term.signal
                    ));
                }
                Ok(elements.len())
            }
        }
    }

    /// Elements of one observation frame.
    pub fn frame_len(&self) -> usize {
        self.observation
            .term
            .iter()
            .map(|t| self.term_len(t).unwrap_or(0))
            .sum()
    }

    /// Size of output `MODEL.TENSOR` of a model listed before index `before`.
    pub fn output_size(&self, reference: &str, before: usize) -> Result<usize, String> {
        let (model, tensor) = reference
            .split_once('.')
            .ok_or_else(|| format!("'{reference}' is not MODEL.TENSOR"))?;
        let entry = self.model[..before.min(self.model.len())]
            .iter()
            .find(|m| m.name == model)
            .ok_or_else(|| format!("'{reference}': no earlier model named '{model}'"))?;
        entry
            .outputs
            .iter()
            .find(|o| o.tensor == tensor)
            .map(|o| o.size)
            .ok_or_else(|| format!("'{reference}': model '{model}' declares no output '{tensor}'"))
    }

    /// Elements of a model's input, from its parts.
    pub fn model_input_len(&self, index: usize) -> usize {
        let frame = self.frame_len();
        self.model[index]
            .input
            .from
            .iter()
            .map(|part| match part.as_str() {
                "history" => frame * self.observation.history,
                "frame" => frame,
                other => self.output_size(other, index).unwrap_or(0),
            })
            .sum()
    }

    /// How a model's input is composed, for messages (`15 frames × 75 + adaptation.latent 6`).
    pub fn model_input_description(&self, index: usize) -> String {
        let frame = self.frame_len();
        let parts: Vec<String> = self.model[index]
            .input
            .from
            .iter()
            .map(|part| match part.as_str() {
                "history" => format!("{} frames × {frame}", self.observation.history),
                "frame" => format!("1 frame × {frame}"),
                other => format!("{other} {}", self.output_size(other, index).unwrap_or(0)),
            })
            .collect();
        parts.join(" + ")
    }
}

/// Finite in `f32`, the precision observations and actions are computed in: `1e39` is a
/// finite `f64` but infinite once it reaches the model.
fn finite_f32(v: f64) -> bool {
    v.is_finite() && (v as f32).is_finite()
}

fn check_finite(v: f64) -> Result<(), String> {
    if v.is_nan() {
        Err("is NaN".into())
    } else if !finite_f32(v) {
        Err(format!("{v} is not finite in f32 (the models' precision)"))
    } else {
        Ok(())
    }
}

fn check_positive(v: f64) -> Result<(), String> {
    check_finite(v)?;
    if v <= 0.0 {
        return Err(format!("must be positive, got {v}"));
    }
    Ok(())
}

fn check_scalars(s: &Scalars, len: usize) -> Result<(), String> {
    match s {
        Scalars::One(v) => check_finite(*v),
        Scalars::Many(values) => {
            if values.len() != len {
                return Err(format!("{} values for {len} elements", values.len()));
            }
            for (i, v) in values.iter().enumerate() {
                check_finite(*v).map_err(|m| format!("[{i}] {m}"))?;
            }
            Ok(())
        }
    }
}
