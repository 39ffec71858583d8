//! A whole run from a configuration file: the environment, the loop with progress lines,
//! checkpoints, curves and the exported package.

use crate::config::{EnvKind, HighLevelUpdate, TrainConfig};
use crate::context::ContextTrainer;
use crate::curves;
use crate::env::{Contract, RobotEnv};
use crate::export;
use crate::high_level::{HighLevelContract, HighLevelEnv};
use crate::high_level_ppo::{HighLevelTrainer, Update};
use crate::point_mass::PointMassEnv;
use crate::rollout::Rollout;
use crate::trainer::{CheckpointMeta, CurveRow, Learner, Trainer};
use crate::worker::ProcessRollout;
use dribble_skills::Manifest;
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The configuration file.
    pub config: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Iteration count override.
    pub iterations: Option<usize>,
    /// Thread count override.
    pub threads: Option<usize>,
    /// World count override.
    pub worlds: Option<usize>,
    /// Seed override.
    pub seed: Option<u64>,
    /// High-level update override (an error for other environments).
    pub update: Option<HighLevelUpdate>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The package manifest.
    #[error(transparent)]
    Manifest(#[from] dribble_skills::ManifestError),
    /// The environment.
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    /// The network or the update.
    #[error("training: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Output files.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Export.
    #[error(transparent)]
    Export(#[from] export::ExportError),
}

/// Threads to use for `requested` (0: all cores).
pub fn thread_count(requested: usize) -> usize {
    if requested > 0 {
        requested
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Load `options.config` with its overrides applied.
pub fn load_config(options: &RunOptions) -> Result<(TrainConfig, String), RunError> {
    let text = std::fs::read_to_string(&options.config).map_err(|source| RunError::Io {
        path: options.config.clone(),
        source,
    })?;
    let mut config = TrainConfig::load(&options.config)?;
    if let Some(n) = options.iterations {
        config.run.iterations = n;
    }
    if let Some(n) = options.threads {
        config.run.threads = n;
    }
    if let Some(n) = options.worlds {
        config.run.worlds = n;
    }
    if let Some(seed) = options.seed {
        config.run.seed = seed;
    }
    if let Some(update) = options.update {
        let Some(h) = config.env.high_level.as_mut() else {
            return Err(crate::config::ConfigError::Invalid {
                path: options.config.clone(),
                field: "env.high_level".to_string(),
                message: "--update applies to high-level runs only".to_string(),
            }
            .into());
        };
        h.update = update;
    }
    let text = text_with_overrides(&text, options, &config).map_err(|message| {
        crate::config::ConfigError::Invalid {
            path: options.config.clone(),
            field: "(the file)".to_string(),
            message,
        }
    })?;
    Ok((config, text))
}

/// The configuration's text with the command-line overrides written into their keys, so a
/// package's `train.toml` alone reproduces its run (comments and layout kept); `--threads`
/// is left out: the same seed gives the same run on any thread count.
fn text_with_overrides(
    text: &str,
    options: &RunOptions,
    config: &TrainConfig,
) -> Result<String, String> {
    let mut flags = Vec::new();
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    if options.iterations.is_some() {
        doc["run"]["iterations"] = toml_edit::value(config.run.iterations as i64);
        flags.push(format!("--iterations {}", config.run.iterations));
    }
    if options.worlds.is_some() {
        doc["run"]["worlds"] = toml_edit::value(config.run.worlds as i64);
        flags.push(format!("--worlds {}", config.run.worlds));
    }
    if options.seed.is_some() {
        let seed = i64::try_from(config.run.seed)
            .map_err(|_| format!("--seed {} is beyond a TOML integer", config.run.seed))?;
        doc["run"]["seed"] = toml_edit::value(seed);
        flags.push(format!("--seed {}", config.run.seed));
    }
    if let (Some(update), Some(_)) = (options.update, &config.env.high_level) {
        let name = toml::Value::try_from(update).map_err(|e| e.to_string())?;
        let name = name.as_str().unwrap_or_default().to_string();
        doc["env"]["high_level"]["update"] = toml_edit::value(name.as_str());
        flags.push(format!("--update {name}"));
    }
    if flags.is_empty() {
        return Ok(text.to_string());
    }
    Ok(format!(
        "# The run's configuration file with its command-line overrides ({}) written in.\n{doc}",
        flags.join(" ")
    ))
}

/// Build the configured high-level environment's worlds (from the package's manifest, or
/// for a context run from the high level's that φ reads).
pub fn build_high_level_env(config: &TrainConfig) -> Result<HighLevelEnv, RunError> {
    let path = config
        .context
        .as_ref()
        .map_or(&config.package.manifest, |c| &c.high_level_manifest);
    let manifest = Manifest::load(path)?;
    let contract = HighLevelContract::compile(&manifest)?;
    Ok(HighLevelEnv::new(
        contract,
        &config.env,
        config.rewards.tracking_sigma,
        config.run.worlds,
        thread_count(config.run.threads),
        config.run.seed,
    )?)
}

/// Build the configured environment's worlds.
pub fn build_robot_env(config: &TrainConfig) -> Result<RobotEnv, RunError> {
    build_robot_env_slice(config, 0..config.run.worlds)
}

/// Build worlds `indices` of the configured environment (a rollout process's share).
pub fn build_robot_env_slice(
    config: &TrainConfig,
    indices: std::ops::Range<usize>,
) -> Result<RobotEnv, RunError> {
    let manifest = Manifest::load(&config.package.manifest)?;
    let contract = Contract::compile(&manifest)?;
    Ok(RobotEnv::slice(
        contract,
        &config.env,
        &config.rewards,
        indices,
        thread_count(config.run.threads),
        config.run.seed,
    )?)
}

/// The overrides of `options` a rollout process needs, as command-line arguments (its worlds
/// come with `--worker`).
fn override_args(options: &RunOptions) -> Vec<String> {
    let mut args = Vec::new();
    if let Some(n) = options.threads {
        args.extend(["--threads".to_string(), n.to_string()]);
    }
    if let Some(seed) = options.seed {
        args.extend(["--seed".to_string(), seed.to_string()]);
    }
    args
}

/// Train per `options`; returns a closing summary.
pub fn train(options: &RunOptions) -> Result<String, RunError> {
    let (config, text) = load_config(options)?;
    // Read once: every checkpoint's package is filled from the template the run started with.
    let template = match config.env.kind {
        EnvKind::PointMass => String::new(),
        _ => export::RunInputs::read_template(&config)?,
    };
    match config.env.kind {
        EnvKind::Locomotion | EnvKind::Dribbling if config.run.processes > 1 => {
            let skill = Manifest::load(&config.package.manifest)?.skill.name;
            let exe = std::env::current_exe().map_err(io_at(&options.config))?;
            let env = ProcessRollout::spawn(
                &exe,
                &options.config,
                config.run.worlds,
                config.run.processes,
                &override_args(options),
            )
            .map_err(io_at(&exe))?;
            run_skill(env, &config, (&text, &template), options, &skill)
        }
        EnvKind::Locomotion | EnvKind::Dribbling => {
            let env = build_robot_env(&config)?;
            let skill = env.contract().manifest.skill.name.clone();
            run_skill(env, &config, (&text, &template), options, &skill)
        }
        EnvKind::HighLevel if config.context.is_some() => {
            let env = build_high_level_env(&config)?;
            let estimator = Manifest::load(&config.package.manifest)?;
            if estimator.observation != env.contract().manifest.observation {
                return Err(RunError::Env(crate::env::EnvError::Manifest(format!(
                    "{}: [observation] differs from {}'s: φ reads the high level's history",
                    config.package.manifest.display(),
                    env.contract().manifest.skill.name
                ))));
            }
            let skill = estimator.skill.name;
            let trainer = ContextTrainer::new(env, &config)?;
            let export = Export {
                skill: &skill,
                frozen: &[],
                template: &template,
            };
            run_loop(trainer, &config, &text, options, &export)
        }
        EnvKind::HighLevel => {
            let env = build_high_level_env(&config)?;
            let skill = env.contract().manifest.skill.name.clone();
            env.check_actor_input()?;
            let frozen: Vec<PathBuf> = env.context_model().into_iter().collect();
            let groups = env.command_groups();
            let groups: Vec<&[usize]> = groups.iter().map(Vec::as_slice).collect();
            let h = config.env.high_level.as_ref().expect("validated");
            let update = match h.update {
                HighLevelUpdate::DsfPo => Update::DsfPo {
                    detach_weights: h.detach_weights,
                },
                HighLevelUpdate::Ppo => Update::Ppo,
            };
            let trainer = HighLevelTrainer::new(env, &groups, &config, update)?;
            let export = Export {
                skill: &skill,
                frozen: &frozen,
                template: &template,
            };
            run_loop(trainer, &config, &text, options, &export)
        }
        EnvKind::PointMass => {
            let env = PointMassEnv::new(config.run.worlds, config.run.seed);
            run_skill(env, &config, (&text, &template), options, "point_mass")
        }
    }
}

fn io_at(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One progress line.
pub fn progress_line(row: &CurveRow, iterations: usize, eta_s: f64) -> String {
    let term = |name: &str| {
        row.terms
            .iter()
            .find(|t| t.0 == name)
            .map_or(f64::NAN, |t| t.1)
    };
    let tracking = if row.terms.iter().any(|t| t.0 == "validation_mse") {
        let r2: Vec<String> = crate::context::CONTEXT_GROUPS
            .iter()
            .map(|(g, _)| format!("{g} {:.2}", term(&format!("r2_{g}"))))
            .collect();
        format!("val mse {:.4}  R² {}", term("validation_mse"), r2.join(" "))
    } else if row.terms.iter().any(|t| t.0 == "ball_velocity_error_m_s") {
        format!(
            "ball err {:.3} m/s  ball dist {:.2} m",
            term("ball_velocity_error_m_s"),
            term("robot_ball_distance_m")
        )
    } else {
        format!(
            "lin err {:.3} m/s  yaw err {:.3} rad/s",
            term("tracking_error_lin_m_s"),
            term("tracking_error_yaw_rad_s")
        )
    };
    // Episode statistics exist only where episodes ended (a context run's R² every iteration).
    let episodes = if row.episodes > 0 || tracking.starts_with("val mse") {
        format!(
            "return {:>8.3}  ep len {:>6.1}  {tracking}  falls {:.2}",
            row.mean_return,
            row.mean_episode_length,
            term("fall_fraction")
        )
    } else {
        "no episode ended".to_string()
    };
    format!(
        "it {:>5}/{iterations}  steps {:>6.2} M  {:>6.0} steps/s  {episodes}  std {:.3}  lr {:.1e}  collect {:.1} s  learn {:.1} s  ETA {}",
        row.iteration,
        row.env_steps as f64 / 1e6,
        row.steps_per_s,
        row.mean_std,
        row.update.learning_rate,
        row.collect_s,
        row.learn_s,
        format_duration(eta_s)
    )
}

fn format_duration(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

/// What a run exports: the package's skill name, the trained model files it carries
/// unchanged (the high level's φ) and its manifest template as read at the start.
struct Export<'a> {
    skill: &'a str,
    frozen: &'a [PathBuf],
    template: &'a str,
}

fn write_outputs<L: Learner>(
    learner: &L,
    config: &TrainConfig,
    text: &str,
    options: &RunOptions,
    Export {
        skill,
        frozen,
        template,
    }: &Export<'_>,
) -> Result<(), RunError> {
    let out = &options.out;
    learner.save_checkpoint(out).map_err(io_at(out))?;
    let csv_path = out.join("curves.csv");
    std::fs::write(&csv_path, curves::csv(learner.curves())).map_err(io_at(&csv_path))?;
    // A figure failure (no font, odd data) must not stop the run; the CSV holds the numbers.
    let _ = curves::draw(&out.join("curves.png"), learner.curves());
    if config.env.kind != EnvKind::PointMass {
        let inputs = export::RunInputs {
            config,
            config_text: text,
            config_file: &options.config.display().to_string(),
            template,
        };
        export::write_learner_package(
            learner,
            (skill, frozen),
            &inputs,
            &out.join("package").join(skill),
        )?;
    }
    Ok(())
}

/// Resume when asked, then iterate to the configured count or the wall-time limit, printing
/// progress and writing checkpoints, curves and the package every `checkpoint_every`.
fn run_loop<L: Learner>(
    mut learner: L,
    config: &TrainConfig,
    text: &str,
    options: &RunOptions,
    export: &Export<'_>,
) -> Result<String, RunError> {
    if options.resume {
        learner.resume(&options.out).map_err(io_at(&options.out))?;
        println!(
            "resumed at iteration {} ({} env steps, {:.0} s)",
            learner.iteration(),
            learner.env_steps(),
            learner.wall_s()
        );
    }
    let terminal = std::io::stdout().is_terminal();
    let total = config.run.iterations;
    let started = Instant::now();
    let first = learner.iteration();
    let limit = config.run.wall_time_limit_s;
    while learner.iteration() < total {
        if limit > 0.0 && learner.wall_s() >= limit {
            println!("wall-time limit of {limit:.0} s reached");
            break;
        }
        let row = learner.iterate()?.clone();
        let done = learner.iteration() - first;
        let per_iteration = started.elapsed().as_secs_f64() / done as f64;
        let mut eta = per_iteration * (total - learner.iteration()) as f64;
        if limit > 0.0 {
            eta = eta.min(limit - learner.wall_s());
        }
        let line = progress_line(&row, total, eta);
        if terminal {
            print!("\r{line}");
            let _ = std::io::stdout().flush();
        } else if learner.iteration().is_multiple_of(config.run.log_every)
            || learner.iteration() == 1
        {
            println!("{line}");
        }
        if learner
            .iteration()
            .is_multiple_of(config.run.checkpoint_every)
        {
            write_outputs(&learner, config, text, options, export)?;
        }
    }
    if terminal {
        println!();
    }
    write_outputs(&learner, config, text, options, export)?;
    let last = learner.curves().last().cloned().unwrap_or_default();
    Ok(format!(
        "done: {} iterations, {} env steps, {} wall; last return {:.3}; outputs in {}",
        learner.iteration(),
        learner.env_steps(),
        format_duration(learner.wall_s()),
        last.mean_return,
        options.out.display()
    ))
}

/// A low-level skill's run: a fresh [`Trainer`], its actor warm-started from the configured
/// package unless the run resumes.
fn run_skill<R: Rollout>(
    env: R,
    config: &TrainConfig,
    (text, template): (&str, &str),
    options: &RunOptions,
    skill: &str,
) -> Result<String, RunError> {
    let mut trainer = Trainer::new(env, config)?;
    if let (false, Some(dir)) = (options.resume, &config.package.warm_start) {
        let manifest = Manifest::load(&config.package.manifest)?;
        trainer.warm_start(dir, &manifest).map_err(io_at(dir))?;
        println!("actor initialised from {}", dir.display());
    }
    let export = Export {
        skill,
        frozen: &[],
        template,
    };
    run_loop(trainer, config, text, options, &export)
}

/// `dribble-train --compare NAME=DIR,DIR… [--compare …] --out FIG.png`: each method's runs
/// (their `checkpoint.json` curves) drawn as mean and spread over seeds; returns a summary of
/// each method's final return (mean of its last 10 iterations with episodes, per seed).
pub fn compare(specs: &[String], out: &Path) -> Result<String, RunError> {
    let bad = |spec: &str, message: String| RunError::Io {
        path: PathBuf::from(spec),
        source: std::io::Error::other(message),
    };
    let mut methods = Vec::new();
    for spec in specs {
        let (name, dirs) = spec
            .split_once('=')
            .ok_or_else(|| bad(spec, "--compare takes NAME=DIR,DIR,...".into()))?;
        let mut runs = Vec::new();
        for dir in dirs.split(',').filter(|d| !d.is_empty()) {
            let path = Path::new(dir).join("checkpoint.json");
            let text = std::fs::read_to_string(&path).map_err(io_at(&path))?;
            let meta: CheckpointMeta = serde_json::from_str(&text)
                .map_err(|e| bad(&path.display().to_string(), e.to_string()))?;
            runs.push(meta.curves);
        }
        if runs.is_empty() {
            return Err(bad(spec, "names no run folder".into()));
        }
        methods.push(curves::MethodRuns {
            name: name.to_string(),
            runs,
        });
    }
    curves::draw_comparison(out, &methods).map_err(|e| bad(&out.display().to_string(), e))?;
    let mut summary = format!("wrote {}", out.display());
    for m in &methods {
        let finals: Vec<f64> = curves::final_returns(&m.runs, 10)
            .into_iter()
            .filter(|v| v.is_finite())
            .collect();
        if finals.is_empty() {
            summary.push_str(&format!("\n{}: no run finished an episode", m.name));
            continue;
        }
        let mean = finals.iter().sum::<f64>() / finals.len() as f64;
        let lo = finals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = finals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        summary.push_str(&format!(
            "\n{}: final return {mean:.3} over {} of {} seeds (lowest {lo:.3}, highest {hi:.3})",
            m.name,
            finals.len(),
            m.runs.len()
        ));
    }
    Ok(summary)
}

/// `dribble-train --worker FIRST:COUNT`: serve worlds `FIRST..FIRST+COUNT` of `options.config`
/// on stdin / stdout for a parent's [`ProcessRollout`].
pub fn serve_worker(options: &RunOptions, share: &str) -> Result<(), RunError> {
    let (config, _) = load_config(options)?;
    let bad = || RunError::Io {
        path: options.config.clone(),
        source: std::io::Error::other(format!("--worker {share}: expected FIRST:COUNT")),
    };
    let (first, count) = share.split_once(':').ok_or_else(bad)?;
    let first: usize = first.parse().map_err(|_| bad())?;
    let count: usize = count.parse().map_err(|_| bad())?;
    let env = build_robot_env_slice(&config, first..first + count)?;
    let (mut input, mut output) = (std::io::stdin().lock(), std::io::stdout().lock());
    crate::worker::serve(env, &mut input, &mut output).map_err(io_at(&options.config))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(config: &str) -> RunOptions {
        RunOptions {
            config: Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("configs")
                .join(config),
            out: PathBuf::new(),
            resume: false,
            iterations: None,
            threads: None,
            worlds: None,
            seed: Some(3),
            update: Some(HighLevelUpdate::Ppo),
        }
    }

    #[test]
    fn the_seed_and_update_overrides_reach_the_config_and_its_provenance() {
        let (config, _) = load_config(&options("high_level.toml")).unwrap();
        assert_eq!(config.run.seed, 3);
        let h = config.env.high_level.as_ref().unwrap();
        assert_eq!(h.update, HighLevelUpdate::Ppo);
        let p = export::provenance(&config, "high_level", None, 0.0, 0, "high_level.toml");
        assert_eq!((p.seed, p.update), (3, Some(HighLevelUpdate::Ppo)));
    }

    #[test]
    fn the_packages_config_text_carries_the_overrides_and_reloads_to_the_same_config() {
        let (_, text) = load_config(&options("high_level.toml")).unwrap();
        assert!(text.starts_with("# The run's configuration file with its command-line overrides (--seed 3 --update ppo)"), "{text}");
        // The file's own comments are kept.
        assert!(text.contains("# DSF-PO (the paper) or ppo"), "{text}");
        let reloaded: TrainConfig = toml::from_str(&text).unwrap();
        assert_eq!(reloaded.run.seed, 3);
        assert_eq!(
            reloaded.env.high_level.unwrap().update,
            HighLevelUpdate::Ppo
        );
        // Without overrides the text is the file's, byte for byte.
        let plain = RunOptions {
            seed: None,
            update: None,
            ..options("high_level.toml")
        };
        let file = std::fs::read_to_string(&plain.config).unwrap();
        assert_eq!(load_config(&plain).unwrap().1, file);
    }

    #[test]
    fn a_progress_line_without_finished_episodes_says_so_instead_of_printing_nan() {
        let row = CurveRow {
            iteration: 7,
            ..CurveRow::default()
        }
        .with_episodes(crate::rollout::EpisodeStats::default());
        let line = progress_line(&row, 10, 0.0);
        assert!(
            line.contains("no episode ended") && !line.contains("NaN"),
            "{line}"
        );
    }

    #[test]
    fn an_update_override_on_a_skill_run_is_an_error_naming_the_field() {
        let e = load_config(&options("loco_fast.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("loco_fast.toml") && e.contains("env.high_level"),
            "{e}"
        );
    }
}
