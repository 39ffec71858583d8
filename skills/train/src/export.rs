//! Export: the trained actor as ONNX (fixed shapes, `Gemm` + `Elu` as torch exports
//! `nn.Linear` / `nn.ELU`), a complete skill package (the manifest template with the model's
//! sha256, `placeholder = false` and the version) and a provenance file.

use crate::config::TrainConfig;
use crate::model::Mlp;
use crate::trainer::CurveRow;
use dribble_onnx::author::{BatchAxis, LinearStyle, OnnxGraph, WeightStorage};
use dribble_skills::sha256_hex;
use dribble_skills::skill::MANIFEST_FILE;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The model file of an exported package.
pub const POLICY_FILE: &str = "policy.onnx";
/// The provenance file of an exported package.
pub const PROVENANCE_FILE: &str = "provenance.toml";
/// The training configuration copied into an exported package.
pub const CONFIG_FILE: &str = "train.toml";
/// The placeholder hash a manifest template carries for the policy.
pub const TEMPLATE_SHA256: &str =
    "0000000000000000000000000000000000000000000000000000000000000000";

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The manifest template is not usable.
    #[error("{path}: {message}")]
    Template {
        /// The template.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading the weights failed.
    #[error("weights: {0}")]
    Weights(#[from] candle_core::Error),
}

/// What the provenance file records.
#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    /// Skill name.
    pub skill: String,
    /// Package version.
    pub version: String,
    /// Run seed.
    pub seed: u64,
    /// A high-level run's policy update (it may be overridden on the command line).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub update: Option<crate::config::HighLevelUpdate>,
    /// Worker threads.
    pub threads: usize,
    /// Git commit the training binary was built from, `-dirty` when its sources differed from
    /// it ([`git_commit`]).
    pub commit: String,
    /// Iterations trained.
    pub iterations: usize,
    /// Environment steps.
    pub env_steps: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// The last iteration's mean return and episode length.
    pub final_mean_return: f64,
    /// Mean episode length, steps.
    pub final_mean_episode_length: f64,
    /// Last iteration's per-term episode sums per second, tracking errors, falls.
    pub final_terms: std::collections::BTreeMap<String, f64>,
    /// The configuration file of the run (also copied as `train.toml`).
    pub config_file: String,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The high level's actor as an ONNX graph: input `obs` `[1, in]`, the shared ELU MLP, then
/// `skill_probs` (softmax) and `command` (tanh), as the runtime's `[high_level]` reads them.
pub fn high_level_graph(
    model: &crate::high_level_ppo::HighLevelActorCritic,
    name: &str,
) -> Result<OnnxGraph, ExportError> {
    let trunk = model.trunk.export_layers()?;
    let mut g = OnnxGraph::new(name, 0, BatchAxis::Fixed);
    let in_features = trunk[0].0.len() / trunk[0].1.len();
    let mut h = g.input("obs", in_features);
    for (w, b) in trunk {
        h = g.linear_with(&h, w, b, LinearStyle::Gemm);
        h = g.elu(&h);
    }
    let head = |g: &mut OnnxGraph, mlp: &Mlp, x| -> Result<_, ExportError> {
        let (w, b) = mlp.export_layers()?.remove(0);
        Ok(g.linear_with(x, w, b, LinearStyle::Gemm))
    };
    let logits = head(&mut g, &model.skill_head, &h)?;
    let probs = g.softmax(&logits);
    g.output("skill_probs", &probs);
    let pre = head(&mut g, &model.command_head, &h)?;
    let command = g.tanh(&pre);
    g.output("command", &command);
    Ok(g)
}

/// The actor as an ONNX graph: input `obs` `[1, in]`, output `actions` `[1, out]`.
pub fn actor_graph(actor: &Mlp, name: &str) -> Result<OnnxGraph, ExportError> {
    mlp_graph(actor, name, "actions")
}

/// An ELU MLP as an ONNX graph: input `obs` `[1, in]`, the layers as `Gemm` with `Elu`
/// between them, the last one's result named `output`.
pub fn mlp_graph(mlp: &Mlp, name: &str, output: &str) -> Result<OnnxGraph, ExportError> {
    let layers = mlp.export_layers()?;
    let mut g = OnnxGraph::new(name, 0, BatchAxis::Fixed);
    let in_features = layers[0].0.len() / layers[0].1.len();
    let mut h = g.input("obs", in_features);
    let last = layers.len() - 1;
    for (k, (w, b)) in layers.into_iter().enumerate() {
        h = g.linear_with(&h, w, b, LinearStyle::Gemm);
        if k != last {
            h = g.elu(&h);
        }
    }
    g.output(output, &h);
    Ok(g)
}

/// The commit this binary was built from, `-dirty` if its sources differed from it, or
/// "unknown" outside a git checkout (build.rs).
pub fn git_commit() -> &'static str {
    env!("DRIBBLE_TRAIN_COMMIT")
}

/// Fill a manifest template: each model's hash (`shas`: file name and sha256; the placeholder
/// of the `[[model]]` whose `file` it is), `placeholder = false`, the version.
pub fn fill_template(
    template: &str,
    shas: &[(&str, String)],
    version: &str,
) -> Result<String, String> {
    if !template.contains(TEMPLATE_SHA256) {
        return Err(format!(
            "no model with sha256 = \"{TEMPLATE_SHA256}\" to fill"
        ));
    }
    let mut out = String::with_capacity(template.len());
    let mut version_done = false;
    let mut file: Option<String> = None;
    for line in template.lines() {
        let trimmed = line.trim_start();
        if let Some(value) = trimmed.strip_prefix("file") {
            file = value
                .trim_start()
                .strip_prefix('=')
                .map(|v| v.trim().trim_matches('"').to_string());
        }
        if trimmed.starts_with("placeholder") {
            out.push_str("placeholder = false");
        } else if !version_done && trimmed.starts_with("version") {
            out.push_str(&format!("version = \"{version}\""));
            version_done = true;
        } else if line.contains(TEMPLATE_SHA256) {
            let named = file.as_deref().unwrap_or("");
            let sha = shas
                .iter()
                .find(|(f, _)| *f == named)
                .ok_or_else(|| format!("no model file '{named}' exported for its sha256"))?;
            out.push_str(&line.replace(TEMPLATE_SHA256, &sha.1));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    Ok(out)
}

/// A run's inputs as read when it started. Every package the run writes is filled from these,
/// not from the files on disk at export time: a template edited during a long run must not
/// describe a network the run did not build.
#[derive(Clone, Copy, Debug)]
pub struct RunInputs<'a> {
    /// The parsed configuration.
    pub config: &'a TrainConfig,
    /// Its text, copied as `train.toml`.
    pub config_text: &'a str,
    /// Its path as given, named in the provenance.
    pub config_file: &'a str,
    /// The text of its `[package] manifest` template.
    pub template: &'a str,
}

impl RunInputs<'_> {
    /// Read the template `config` names.
    pub fn read_template(config: &TrainConfig) -> Result<String, ExportError> {
        let path = &config.package.manifest;
        std::fs::read_to_string(path).map_err(io(path))
    }
}

/// Write the package `dir`: the policy `graph` as `model_file` (the file its manifest
/// template names), copies of the `frozen` model files it chains to (the high level's φ),
/// `skill.toml`, `provenance.toml`, `train.toml`.
pub fn write_package(
    dir: &Path,
    (graph, model_file): (&OnnxGraph, &str),
    frozen: &[PathBuf],
    inputs: &RunInputs<'_>,
    provenance: &Provenance,
) -> Result<PathBuf, ExportError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let template_path = &inputs.config.package.manifest;
    let model_path = dir.join(model_file);
    graph
        .write(&model_path, WeightStorage::Embedded)
        .map_err(io(&model_path))?;
    let bytes = std::fs::read(&model_path).map_err(io(&model_path))?;
    let mut shas = vec![(model_file, sha256_hex(&bytes))];
    for source in frozen {
        let name = source.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let bytes = std::fs::read(source).map_err(io(source))?;
        let copy = dir.join(name);
        std::fs::write(&copy, &bytes).map_err(io(&copy))?;
        shas.push((name, sha256_hex(&bytes)));
    }
    let version = &inputs.config.package.version;
    let manifest = fill_template(inputs.template, &shas, version).map_err(|message| {
        ExportError::Template {
            path: template_path.clone(),
            message,
        }
    })?;
    let manifest = format!(
        "# Trained by dribble-train (skills/train); provenance in {PROVENANCE_FILE}, the run's\n# configuration in {CONFIG_FILE}.\n{}",
        manifest
            .lines()
            .filter(|l| !l.starts_with("# TEMPLATE"))
            .collect::<Vec<_>>()
            .join("\n")
            + "\n"
    );
    let manifest_path = dir.join(MANIFEST_FILE);
    std::fs::write(&manifest_path, manifest).map_err(io(&manifest_path))?;
    let prov = toml::to_string(provenance).map_err(|e| ExportError::Template {
        path: dir.join(PROVENANCE_FILE),
        message: e.to_string(),
    })?;
    std::fs::write(dir.join(PROVENANCE_FILE), prov).map_err(io(&dir.join(PROVENANCE_FILE)))?;
    let config_path = dir.join(CONFIG_FILE);
    std::fs::write(&config_path, inputs.config_text).map_err(io(&config_path))?;
    Ok(dir.to_path_buf())
}

/// Export `learner`'s package `dir`: its policy, the `frozen` models it chains to, the manifest
/// filled from the run's template, the provenance at its last curve row and the
/// configuration's text.
pub fn write_learner_package<L: crate::trainer::Learner>(
    learner: &L,
    (skill, frozen): (&str, &[PathBuf]),
    inputs: &RunInputs<'_>,
    dir: &Path,
) -> Result<PathBuf, ExportError> {
    let provenance = provenance(
        inputs.config,
        skill,
        learner.curves().last(),
        learner.wall_s(),
        learner.env_steps(),
        inputs.config_file,
    );
    let (graph, file) = learner.policy_graph(skill)?;
    write_package(dir, (&graph, file), frozen, inputs, &provenance)
}

/// The provenance of a run at its last curve row.
pub fn provenance(
    config: &TrainConfig,
    skill: &str,
    last: Option<&CurveRow>,
    wall_s: f64,
    env_steps: u64,
    config_file: &str,
) -> Provenance {
    Provenance {
        skill: skill.to_string(),
        version: config.package.version.clone(),
        seed: config.run.seed,
        update: config.env.high_level.as_ref().map(|h| h.update),
        threads: config.run.threads,
        commit: git_commit().to_string(),
        iterations: last.map_or(0, |r| r.iteration),
        env_steps,
        wall_time_s: wall_s,
        final_mean_return: last.map_or(f64::NAN, |r| r.mean_return),
        final_mean_episode_length: last.map_or(f64::NAN, |r| r.mean_episode_length),
        final_terms: last.map_or_else(Default::default, |r| r.terms.iter().cloned().collect()),
        config_file: config_file.to_string(),
    }
}
