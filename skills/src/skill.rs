//! A loaded skill: manifest, observation plan, models and decoder, stepped by the runtime.

use crate::decode::{ActionDecoder, HighLevelDecision, HighLevelDecoder, JointAction};
use crate::joints::JointMap;
use crate::manifest::{Manifest, ManifestError, SkillKind};
use crate::observation::ObservationPlan;
use crate::signals::Signals;
use dribble_hal::{JOINT_COUNT, JointArray, RobotKind};
use dribble_onnx::{LatencySummary, Model, ModelError, RunError, TensorSpec, external_data_files};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The manifest file name in a package folder.
pub const MANIFEST_FILE: &str = "skill.toml";

/// Why a skill package could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SkillError {
    /// The manifest is unreadable or invalid.
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// The manifest names a robot this runtime does not know, or not the expected one.
    #[error("{path}: skill.robot: {message}")]
    Robot {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The joint names do not map onto the robot.
    #[error("{path}: joints.policy_order: {message}")]
    Joints {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A model file is missing or unreadable.
    #[error("{path}: model file cannot be read: {source}")]
    ModelFile {
        /// The model file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A model file is not the one the manifest pins.
    #[error("{path}: sha256 is {actual}, the manifest says {expected}")]
    Sha256 {
        /// The model file.
        path: PathBuf,
        /// What the manifest says.
        expected: String,
        /// What the file hashes to.
        actual: String,
    },
    /// The model does not load or does not match the manifest.
    #[error("{source} (skill '{skill}', model '{model}', input = {composition})")]
    Model {
        /// The skill.
        skill: String,
        /// The model entry.
        model: String,
        /// How the manifest composes the model's input.
        composition: String,
        /// The loader's error.
        source: Box<ModelError>,
    },
}

/// Why one step failed; the runtime holds the last output (ARCHITECTURE.md §5).
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// tract failed.
    #[error(transparent)]
    Inference(#[from] RunError),
    /// An output was NaN or infinite.
    #[error("model output element {index} is not finite")]
    NonFinite {
        /// Element index in the decoded output.
        index: usize,
    },
}

/// A part of a model input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    History,
    Frame,
    Output { model: usize, output: usize },
}

/// What a skill produces each step.
#[derive(Clone, Copy, Debug)]
pub enum SkillOutput<'a> {
    /// Joint targets and gains (dribble, locomotion).
    Action(&'a JointAction),
    /// Skill choice and command (high level).
    HighLevel(&'a HighLevelDecision),
    /// An estimate vector (estimator).
    Estimate(&'a [f32]),
}

#[derive(Debug)]
enum Decoder {
    Action {
        decoder: Box<ActionDecoder>,
        source: (usize, usize),
        action: Box<JointAction>,
    },
    HighLevel {
        decoder: Box<HighLevelDecoder>,
        distribution: (usize, usize),
        command: (usize, usize),
        decision: Box<HighLevelDecision>,
    },
    Estimate {
        source: (usize, usize),
    },
}

/// Facts about a loaded model, for `check` and telemetry.
#[derive(Clone, Debug)]
pub struct ModelSummary {
    /// Manifest name.
    pub name: String,
    /// File path.
    pub path: PathBuf,
    /// SHA-256 (verified).
    pub sha256: String,
    /// Input shape.
    pub input: TensorSpec,
    /// Output shapes.
    pub outputs: Vec<TensorSpec>,
}

/// A loaded skill package.
#[derive(Debug)]
pub struct Skill {
    manifest: Manifest,
    dir: PathBuf,
    robot: RobotKind,
    plan: ObservationPlan,
    models: Vec<Model>,
    parts: Vec<Vec<Part>>,
    summaries: Vec<ModelSummary>,
    decoder: Decoder,
    load_time_ns: u64,
    manifest_sha256: String,
}

fn resolve(manifest: &Manifest, reference: &str, before: usize) -> (usize, usize) {
    let (model, tensor) = reference.split_once('.').unwrap_or((reference, ""));
    let m = manifest.model[..before]
        .iter()
        .position(|e| e.name == model)
        .unwrap_or(0);
    let o = manifest.model[m]
        .outputs
        .iter()
        .position(|o| o.tensor == tensor)
        .unwrap_or(0);
    (m, o)
}

/// Lowercase hex SHA-256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A model's pinned hash: the SHA-256 of the `.onnx` file followed by its external data files
/// (`*.onnx.data`) in the order the model first references them, so the hash covers every
/// byte of weights (`cat body.onnx body.onnx.data | sha256sum`; just `sha256sum body.onnx`
/// for a model with embedded weights).
pub fn model_sha256(path: &Path, bytes: &[u8]) -> Result<String, SkillError> {
    let folder = path.parent().unwrap_or(Path::new("."));
    let mut hasher = Sha256::new();
    hasher.update(bytes);
    // A file that does not decode references nothing; loading it reports why, with context.
    for file in external_data_files(path, bytes).unwrap_or_default() {
        let data_path = folder.join(&file);
        let data = std::fs::read(&data_path).map_err(|source| SkillError::ModelFile {
            path: data_path,
            source,
        })?;
        hasher.update(&data);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

impl Skill {
    /// Load the package in `dir`: validate the manifest, verify each model's SHA-256, load and
    /// check the models against the observation and output sizes, compile the plan and the
    /// decoder.
    pub fn load(dir: &Path) -> Result<Self, SkillError> {
        let started = Instant::now();
        let manifest_path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&manifest_path).map_err(|source| {
            SkillError::Manifest(ManifestError::Io {
                path: manifest_path.clone(),
                source,
            })
        })?;
        let manifest = Manifest::parse(&manifest_path, &text)?;
        let manifest_sha256 = sha256_hex(text.as_bytes());
        let robot =
            RobotKind::from_name(&manifest.skill.robot).ok_or_else(|| SkillError::Robot {
                path: manifest_path.clone(),
                message: format!("unknown robot '{}' (known: go2, go1)", manifest.skill.robot),
            })?;
        let spec = robot.spec();
        let joints = match &manifest.joints {
            Some(j) => Some(JointMap::by_name(&j.policy_order, spec).map_err(|message| {
                SkillError::Joints {
                    path: manifest_path.clone(),
                    message,
                }
            })?),
            None => None,
        };
        let plan = ObservationPlan::compile(&manifest, joints.as_ref()).map_err(|message| {
            SkillError::Joints {
                path: manifest_path.clone(),
                message,
            }
        })?;
        let mut models = Vec::with_capacity(manifest.model.len());
        let mut parts = Vec::with_capacity(manifest.model.len());
        let mut summaries = Vec::with_capacity(manifest.model.len());
        for (index, entry) in manifest.model.iter().enumerate() {
            let path = dir.join(&entry.file);
            let bytes = std::fs::read(&path).map_err(|source| SkillError::ModelFile {
                path: path.clone(),
                source,
            })?;
            let actual = model_sha256(&path, &bytes)?;
            if actual != entry.sha256.to_lowercase() {
                return Err(SkillError::Sha256 {
                    path,
                    expected: entry.sha256.clone(),
                    actual,
                });
            }
            let input = TensorSpec::vector(&entry.input.tensor, manifest.model_input_len(index));
            let outputs: Vec<TensorSpec> = entry
                .outputs
                .iter()
                .map(|o| TensorSpec::vector(&o.tensor, o.size))
                .collect();
            let model = Model::from_bytes(&path, &bytes, std::slice::from_ref(&input), &outputs)
                .map_err(|source| SkillError::Model {
                    skill: manifest.skill.name.clone(),
                    model: entry.name.clone(),
                    composition: manifest.model_input_description(index),
                    source: Box::new(source),
                })?;
            parts.push(
                entry
                    .input
                    .from
                    .iter()
                    .map(|p| match p.as_str() {
                        "history" => Part::History,
                        "frame" => Part::Frame,
                        other => {
                            let (model, output) = resolve(&manifest, other, index);
                            Part::Output { model, output }
                        }
                    })
                    .collect(),
            );
            summaries.push(ModelSummary {
                name: entry.name.clone(),
                path,
                sha256: actual,
                input,
                outputs,
            });
            models.push(model);
        }
        let last = manifest.model.len();
        let decoder = match manifest.skill.kind {
            SkillKind::Dribble | SkillKind::Locomotion => {
                // Validation guarantees [action] and [joints] for low-level kinds.
                let (Some(action), Some(j), Some(map)) =
                    (&manifest.action, &manifest.joints, joints)
                else {
                    return Err(SkillError::Joints {
                        path: manifest_path,
                        message: "a low-level skill needs [joints] and [action]".into(),
                    });
                };
                let default_policy: [f64; JOINT_COUNT] = core::array::from_fn(|i| {
                    j.default_position_rad
                        .get(&j.policy_order[i])
                        .copied()
                        .unwrap_or(0.0)
                });
                Decoder::Action {
                    decoder: Box::new(ActionDecoder::new(
                        action,
                        map,
                        &j.policy_order,
                        &default_policy,
                    )),
                    source: resolve(&manifest, &action.output, last),
                    action: Box::new(JointAction::ZERO),
                }
            }
            SkillKind::HighLevel => {
                let Some(hl) = &manifest.high_level else {
                    return Err(SkillError::Joints {
                        path: manifest_path,
                        message: "a high-level skill needs [high_level]".into(),
                    });
                };
                Decoder::HighLevel {
                    decoder: Box::new(HighLevelDecoder::new(hl)),
                    distribution: resolve(&manifest, &hl.distribution, last),
                    command: resolve(&manifest, &hl.command, last),
                    decision: Box::new(HighLevelDecision::NONE),
                }
            }
            SkillKind::Estimator => Decoder::Estimate {
                source: resolve(
                    &manifest,
                    manifest
                        .estimator
                        .as_ref()
                        .map_or("", |e| e.output.as_str()),
                    last,
                ),
            },
        };
        Ok(Self {
            manifest,
            dir: dir.to_path_buf(),
            robot,
            plan,
            models,
            parts,
            summaries,
            decoder,
            load_time_ns: started.elapsed().as_nanos() as u64,
            manifest_sha256,
        })
    }

    /// The skill's name.
    pub fn name(&self) -> &str {
        &self.manifest.skill.name
    }

    /// The skill's kind.
    pub fn kind(&self) -> SkillKind {
        self.manifest.skill.kind
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Values in the estimate (an estimator's output; 0 for the other kinds).
    pub fn estimate_len(&self) -> usize {
        match &self.decoder {
            Decoder::Estimate { source: (m, o) } => self.models[*m].output(*o).len(),
            _ => 0,
        }
    }

    /// The package folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The robot the skill was trained for.
    pub fn robot(&self) -> RobotKind {
        self.robot
    }

    /// The compiled observation.
    pub fn plan(&self) -> &ObservationPlan {
        &self.plan
    }

    /// The loaded models, in run order.
    pub fn models(&self) -> &[Model] {
        &self.models
    }

    /// Facts about each model.
    pub fn model_summaries(&self) -> &[ModelSummary] {
        &self.summaries
    }

    /// The input buffer model `index` saw on the last step.
    pub fn model_input(&self, index: usize) -> &[f32] {
        self.models[index].input(0)
    }

    /// Load duration, ns (manifest, hashing, model loading and optimisation).
    pub fn load_time_ns(&self) -> u64 {
        self.load_time_ns
    }

    /// SHA-256 of the `skill.toml` text loaded (with the model hashes, it identifies the
    /// version: the hot-swap stager refuses a candidate identical to the running skill).
    pub fn manifest_sha256(&self) -> &str {
        &self.manifest_sha256
    }

    /// The high-level actor's skill name for distribution index `index`.
    pub fn skill_name(&self, index: usize) -> Option<&str> {
        self.manifest
            .high_level
            .as_ref()
            .and_then(|h| h.skills.get(index))
            .map(String::as_str)
    }

    /// A low-level skill's default pose (its action 0), SDK joint order.
    pub fn default_position_sdk(&self) -> Option<&JointArray> {
        match &self.decoder {
            Decoder::Action { decoder, .. } => Some(decoder.default_sdk()),
            _ => None,
        }
    }

    /// The dims of the high-level command a low-level skill takes.
    pub fn command_dims(&self) -> &[usize] {
        self.manifest.command.as_ref().map_or(&[], |c| &c.dims)
    }

    /// Start over: clear the history per the reset rule, restart the gait clock.
    pub fn reset(&mut self) {
        self.plan.reset();
    }

    /// Advance the skill by one period without running its models: build the observation
    /// from `signals`, push it into the history and advance the gait clock, exactly as
    /// [`Skill::step`] does before inference. The daemon calls it every period on the skills
    /// that are not active, so their histories are current and a switch is bumpless.
    /// Allocation-free. A high-level actor's sampling sequence is not advanced: it draws once
    /// per decision, and an observed period makes none.
    pub fn observe(&mut self, signals: &Signals) {
        self.plan.step(signals);
    }

    /// Take over `from`'s observation history and gait clock when both skills compile the
    /// same observation (same terms, scales, clips, history, frame order, reset rule and
    /// clock); returns whether it did. Used when a new version of a skill replaces the running
    /// one (hot swap): with an unchanged layout the new version continues exactly where the
    /// old one was, otherwise it keeps its reset state. Allocation-free.
    pub fn adopt_history(&mut self, from: &Skill) -> bool {
        self.plan.adopt(&from.plan)
    }

    /// Restart the high-level sampling sequence (no effect on other kinds).
    pub fn reseed(&mut self, seed: u64) {
        if let Decoder::HighLevel { decoder, .. } = &mut self.decoder {
            decoder.reseed(seed);
        }
    }

    /// Build the observation from `signals`, run the models in order and decode the result.
    /// Allocation-free apart from what tract allocates inside its `run` (counted per model in
    /// [`Model::stats`]).
    pub fn step(&mut self, signals: &Signals) -> Result<SkillOutput<'_>, StepError> {
        self.observe(signals);
        for index in 0..self.models.len() {
            let (done, rest) = self.models.split_at_mut(index);
            let model = &mut rest[0];
            let input = model.input_mut(0);
            let mut at = 0;
            for part in &self.parts[index] {
                let src: &[f32] = match *part {
                    Part::History => self.plan.history(),
                    Part::Frame => self.plan.frame(),
                    Part::Output { model, output } => done[model].output(output),
                };
                input[at..at + src.len()].copy_from_slice(src);
                at += src.len();
            }
            model.run()?;
        }
        match &mut self.decoder {
            Decoder::Action {
                decoder,
                source: (m, o),
                action,
            } => {
                decoder
                    .decode(self.models[*m].output(*o), action)
                    .map_err(|index| StepError::NonFinite { index })?;
                Ok(SkillOutput::Action(action))
            }
            Decoder::HighLevel {
                decoder,
                distribution: (dm, dout),
                command: (cm, cout),
                decision,
            } => {
                decoder
                    .decode(
                        self.models[*dm].output(*dout),
                        self.models[*cm].output(*cout),
                        decision,
                    )
                    .map_err(|index| StepError::NonFinite { index })?;
                Ok(SkillOutput::HighLevel(decision))
            }
            Decoder::Estimate { source: (m, o) } => {
                Ok(SkillOutput::Estimate(self.models[*m].output(*o)))
            }
        }
    }

    /// Step `calls` times on `signals` and summarise whole-step and inference-only latencies;
    /// for `check` and benchmarks (allocates the sample buffers). Resets the skill afterwards.
    pub fn measure(
        &mut self,
        signals: &Signals,
        calls: usize,
    ) -> Result<(LatencySummary, LatencySummary), StepError> {
        let mut step_ns = Vec::with_capacity(calls);
        let mut inference_ns = Vec::with_capacity(calls);
        for _ in 0..calls {
            let started = Instant::now();
            self.step(signals)?;
            step_ns.push(started.elapsed().as_nanos() as u64);
            inference_ns.push(self.models.iter().map(|m| m.stats().last_ns).sum());
        }
        self.reset();
        Ok((
            LatencySummary::from_samples(&mut step_ns),
            LatencySummary::from_samples(&mut inference_ns),
        ))
    }
}
