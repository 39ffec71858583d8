//! `dribble-rt eval`: the evaluation bench (ARCHITECTURE.md §9) — trials of the daemon's control
//! stack on the simulated terrains, in parallel, with `results.json`, a Markdown report and
//! PNG figures in `--out` (see `dribble_bench::evaluation`).

use super::run::{CommandValues, fixed_skill, parse_command};
use dribble_bench::PeriodView;
use dribble_bench::evaluation::locomotion::{self, LocomotionProtocol, run_locomotion};
use dribble_bench::evaluation::report::write_outputs;
use dribble_bench::evaluation::{EvalConfig, EvalResults, Shard, TrialRecord, merge, run_eval};
use dribble_bench::recording::Recording;
use dribble_hal::RobotKind;
use dribble_hal_sim::actuation::Actuation;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_runtime::config::RunLength;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::ops::ControlFlow;
use std::path::Path;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt eval`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct EvalArgs {
    /// `merge DIR...`: merge the results of `--shard` runs.
    #[command(subcommand)]
    pub action: Option<EvalAction>,
    /// `dribbling`: the paper's protocol (Table I, Fig. 4, Fig. 5). `locomotion`: velocity
    /// tracking of one locomotion skill (`--skill`, default loco_fast) under pushes.
    /// `crossing`: one locomotion skill (`--skill`, default loco_rough) walking 5 m forward
    /// across each terrain (default rough, ramp_up, ramp_down, stairs).
    #[arg(long, default_value = "dribbling", value_parser = ["dribbling", "locomotion", "crossing"])]
    pub task: String,
    /// Directory of skill packages.
    #[arg(long, default_value = "skills/go2")]
    pub skills: PathBuf,
    /// Robot: go2 or go1.
    #[arg(long, default_value = "go2", value_parser = super::parse_robot)]
    pub robot: RobotKind,
    /// Terrains: `all` (flat, ramp_up, ramp_down, rough, stairs and the course) or a
    /// comma-separated list of them [default: all; locomotion: flat, one terrain].
    #[arg(long, value_parser = parse_terrains)]
    pub terrain: Option<TerrainList>,
    /// Trials per single terrain [default: 100; locomotion and crossing: 50].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Locomotion: the push every 4 s, N (0: none).
    #[arg(long, default_value_t = 50.0)]
    pub push_n: f64,
    /// Trials on the course (five tiles long, so counted apart).
    #[arg(long, default_value_t = 1)]
    pub course_trials: usize,
    /// Running time allowed per tile, s.
    #[arg(long, default_value_t = 20.0)]
    pub time_limit: f64,
    /// Worker threads (default: the cores available).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Seed of the whole evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long, default_value = "out/eval")]
    pub out: PathBuf,
    /// Record the first N trials (in the order of results.json) as GIFs in the output
    /// directory, 30 frames/s, from the start to half a second after the decision.
    #[arg(long, default_value_t = 0)]
    pub record_trials: usize,
    /// Run this one low-level skill with `--command` instead of the high-level actor
    /// (locomotion: the skill evaluated, its commands drawn by the protocol).
    #[arg(long)]
    pub skill: Option<String>,
    /// The fixed skill's command, one value per dim of its `[command] dims`.
    #[arg(long, requires = "skill", value_parser = parse_command, allow_hyphen_values = true)]
    pub command: Option<CommandValues>,
    /// Simulated actuation: `pd` (ideal PD at the physics step) or `net` (the Go1 actuator
    /// network at its 5 ms step; the physics step is then 1 ms).
    #[arg(long, default_value = "pd", value_parser = ["pd", "net"])]
    pub actuation: String,
    /// Action delay of the simulated motors, ms (after the runtime's own latency).
    #[arg(long, default_value_t = 0.0)]
    pub action_delay_ms: f64,
    /// Run only shard i of n (`i/n`, 0-based) of the trials; merge with `eval merge`.
    #[arg(long, value_parser = Shard::parse)]
    pub shard: Option<Shard>,
}

/// Subcommands of `dribble-rt eval`.
#[derive(clap::Subcommand)]
pub enum EvalAction {
    /// Merge the `results.json` of every shard into the unsharded run's results, report and
    /// figures.
    Merge {
        /// The shards' output directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out/eval")]
        out: PathBuf,
    },
}

/// The terrains chosen on the command line.
#[derive(Clone, Debug)]
pub struct TerrainList(pub Vec<TerrainKind>);

/// Parse `all` or a comma-separated list of terrain names for clap.
pub fn parse_terrains(text: &str) -> Result<TerrainList, String> {
    if text == "all" {
        let mut all = TerrainKind::SINGLE.to_vec();
        all.push(TerrainKind::Course);
        return Ok(TerrainList(all));
    }
    text.split(',')
        .map(|name| super::sim::parse_terrain(name.trim()))
        .collect::<Result<Vec<_>, _>>()
        .map(TerrainList)
}

/// Run `trial` again (the same seed, so the same run) with a recording, from the start to
/// half a second after its decision (then the stop sequence); returns the GIF's path, its
/// frames and the seconds run.
fn record_trial(
    config: &EvalConfig,
    trial: &TrialRecord,
    dir: &Path,
) -> Result<(PathBuf, usize, f64), Box<dyn std::error::Error>> {
    let terrain = TerrainKind::from_name(&trial.terrain)
        .ok_or_else(|| format!("results: unknown terrain {:?}", trial.terrain))?;
    let mut trial_config = config.daemon_config(terrain, trial.trial);
    // The trial's clock counts running time; Running starts after Passive and the stand-up.
    let lead_in_s = trial_config.running_from_s();
    let duration_s = lead_in_s + trial.time_s + 0.5;
    trial_config.duration_s = Some(RunLength::Seconds(duration_s));
    let mut recording = Recording::new(&trial_config.sim_config(), duration_s)?;
    let mut observe = |view: &PeriodView<'_>| {
        recording.observe(view);
        ControlFlow::Continue(())
    };
    let summary = dribble_bench::run_sim_observed(trial_config, &mut observe)?;
    let path = dir.join(format!("trial_{}_{}.gif", trial.terrain, trial.trial));
    let frames = recording.write(&path)?;
    Ok((path, frames, summary.simulated_s))
}

/// The actuation `--actuation` and `--action-delay-ms` name.
fn actuation(args: &EvalArgs) -> Actuation {
    let delay_s = args.action_delay_ms / 1e3;
    if args.actuation == "net" {
        Actuation::go1_network(delay_s)
    } else {
        Actuation {
            action_delay_s: delay_s,
            ..Actuation::default()
        }
    }
}

/// Per-terrain lines of the results.
fn print_terrains(results: &EvalResults) {
    for t in &results.terrains {
        let paper = t
            .paper_dribblebot_pct
            .map_or(String::new(), |p| format!(" (paper DribbleBot {p} %)"));
        println!(
            "{:10} {:3} trials: success {:5.1} % (95 % {:.1}–{:.1}){paper}, with the ball {:5.1} %; fall {}, out of bounds {}, timeout {}",
            t.terrain,
            t.trials,
            t.success_rate_pct,
            t.ci95_low_pct,
            t.ci95_high_pct,
            t.success_with_ball_pct,
            t.outcomes.fall,
            t.outcomes.out_of_bounds,
            t.outcomes.timeout
        );
    }
}

/// Run the evaluation (or merge shards) and write its outputs.
pub fn run(args: EvalArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    // Checked before the trials run, not after them.
    if args.out.exists() && !args.out.is_dir() {
        return Err(format!(
            "--out {}: exists and is not a directory (the evaluation writes results.json, \
             report.md and its figures into a directory)",
            args.out.display()
        )
        .into());
    }
    if let Some(EvalAction::Merge { dirs, out }) = &args.action {
        let results = merge(dirs)?;
        let outputs = write_outputs(out, &results)?;
        print_terrains(&results);
        println!(
            "merged {} shards, {} trials; wrote {}, {}",
            dirs.len(),
            results.trials.len(),
            outputs.results.display(),
            outputs.report.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    match args.task.as_str() {
        "locomotion" => return run_locomotion_task(&args, jobs),
        "crossing" => return run_crossing_task(&args, jobs),
        _ => {}
    }
    if args.skill.is_some() && args.command.is_none() {
        return Err(
            "--skill NAME needs --command VALUES (one per dim of its [command] dims)".into(),
        );
    }
    let config = EvalConfig {
        fixed_skill: fixed_skill(&args.skill, &args.command),
        actuation: actuation(&args),
        shard: args.shard,
        skills_dir: args.skills,
        robot: args.robot,
        terrains: args.terrain.map_or_else(
            || parse_terrains("all").map(|t| t.0).unwrap_or_default(),
            |t| t.0,
        ),
        trials: args.trials.unwrap_or(100),
        course_trials: args.course_trials,
        time_limit_per_tile_s: args.time_limit,
        jobs,
        seed: args.seed,
    };
    let all: usize = config.terrains.iter().map(|&t| config.trials_on(t)).sum();
    let total = (0..all)
        .filter(|&k| config.shard.is_none_or(|s| s.holds(k)))
        .count();
    // Hidden when stderr is not a terminal.
    let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} trials, eta {eta}, last: {msg}",
        )?
        .progress_chars("=> "),
    );
    let run = run_eval(&config, &|record| {
        bar.set_message(format!("{} {}", record.terrain, record.outcome.name()));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let outputs = write_outputs(&args.out, &run.results)?;
    print_terrains(&run.results);
    println!(
        "{} trials in {:.1} s on {} workers: {:.1} trials/min, real-time factor {:.1} ({:.0} s simulated)",
        run.results.trials.len(),
        run.wall_s,
        jobs,
        run.trials_per_minute(),
        run.real_time_factor(),
        run.simulated_s
    );
    println!(
        "wrote {}, {}",
        outputs.results.display(),
        outputs.report.display()
    );
    for trial in run.results.trials.iter().take(args.record_trials) {
        let (path, frames, run_s) = record_trial(&config, trial, &args.out)?;
        println!(
            "recorded {} ({frames} frames, {run_s:.3} s run)",
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A progress bar over `trials` on stderr.
fn trial_bar(trials: usize) -> Result<ProgressBar, Box<dyn std::error::Error>> {
    let bar = ProgressBar::with_draw_target(Some(trials as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} trials, eta {eta}")?
            .progress_chars("=> "),
    );
    Ok(bar)
}

/// `eval --task crossing`: one locomotion skill crossing 5 m of each terrain; per terrain the
/// results, table and figure in `--out/<terrain>/`, and the table of all in `--out/crossing.md`.
fn run_crossing_task(args: &EvalArgs, jobs: usize) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let skill = args.skill.as_deref().unwrap_or("loco_rough");
    let terrains = args.terrain.as_ref().map_or_else(
        || {
            vec![
                TerrainKind::Rough,
                TerrainKind::RampUp,
                TerrainKind::RampDown,
                TerrainKind::Stairs,
            ]
        },
        |t| t.0.clone(),
    );
    let started = std::time::Instant::now();
    let mut all = Vec::new();
    for terrain in terrains {
        let mut protocol =
            LocomotionProtocol::crossing(args.skills.clone(), args.robot, skill, terrain);
        protocol.jobs = jobs;
        protocol.seed = args.seed;
        if let Some(trials) = args.trials {
            protocol.trials = trials;
        }
        let bar = trial_bar(protocol.trials)?;
        let results = run_locomotion(&protocol, &|_| bar.inc(1))?;
        bar.finish_and_clear();
        locomotion::write_outputs(&args.out.join(terrain.name()), &results)?;
        all.push(results);
    }
    let table = locomotion::crossing_table(&all);
    let path = args.out.join("crossing.md");
    std::fs::write(&path, &table).map_err(|e| format!("{}: {e}", path.display()))?;
    print!("{table}");
    println!(
        "{} trials in {:.1} s on {jobs} workers; wrote {}",
        all.iter().map(|r| r.trials.len()).sum::<usize>(),
        started.elapsed().as_secs_f64(),
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `eval --task locomotion`: the velocity-tracking protocol of one locomotion skill.
fn run_locomotion_task(
    args: &EvalArgs,
    jobs: usize,
) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let skill = args.skill.as_deref().unwrap_or("loco_fast");
    let mut protocol = LocomotionProtocol::new(args.skills.clone(), args.robot, skill);
    protocol.jobs = jobs;
    protocol.seed = args.seed;
    protocol.push_force_n = args.push_n;
    if let Some(trials) = args.trials {
        protocol.trials = trials;
    }
    match args.terrain.as_ref().map(|t| t.0.as_slice()) {
        None => {}
        Some([one]) => protocol.terrain = *one,
        Some(_) => return Err("--terrain: the locomotion task runs on one terrain".into()),
    }
    let bar = trial_bar(protocol.trials)?;
    let started = std::time::Instant::now();
    let results = run_locomotion(&protocol, &|_| bar.inc(1))?;
    bar.finish_and_clear();
    let files = locomotion::write_outputs(&args.out, &results)?;
    print!("{}", locomotion::table_markdown(&results));
    println!(
        "{} trials in {:.1} s on {jobs} workers; wrote {}, {}, {}",
        results.trials.len(),
        started.elapsed().as_secs_f64(),
        files.results.display(),
        files.table.display(),
        files.figure.display()
    );
    Ok(ExitCode::SUCCESS)
}
