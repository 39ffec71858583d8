//! `dribble-rt check DIR`: load and validate every skill package in a directory without running
//! the robot. Prints one row per skill (kind, models with input/output shapes and SHA-256,
//! observation size, history, load time, step and inference p50/p99 over a short run on a
//! neutral state) or, with `--json`, the same as JSON. Any problem — a package that does not
//! load, or packages that disagree (the high-level actor naming a missing skill) — is printed
//! with its cause and makes the exit status non-zero.

use dribble_hal::RobotKind;
use dribble_skills::{Registry, Signals, Skill};
use serde::Serialize;
use std::process::ExitCode;

/// Steps timed per skill.
const TIMED_STEPS: usize = 200;

/// Arguments of `dribble-rt check`.
#[derive(clap::Args)]
pub struct CheckArgs {
    /// Directory of skill packages, or one package folder.
    pub dir: std::path::PathBuf,
    /// The robot the packages must be for (go2 or go1); without it, they must agree.
    #[arg(long, value_parser = super::parse_robot)]
    pub robot: Option<RobotKind>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct ModelRow {
    name: String,
    file: String,
    sha256: String,
    input: String,
    input_shape: Vec<usize>,
    outputs: Vec<(String, Vec<usize>)>,
}

#[derive(Serialize)]
struct SkillRow {
    name: String,
    kind: String,
    robot: String,
    placeholder: bool,
    models: Vec<ModelRow>,
    frame_len: usize,
    history: usize,
    observation_len: usize,
    load_ms: f64,
    step_p50_us: f64,
    step_p99_us: f64,
    inference_p50_us: f64,
    inference_p99_us: f64,
}

#[derive(Serialize)]
struct Report {
    dir: String,
    ok: bool,
    skills: Vec<SkillRow>,
    problems: Vec<String>,
}

fn row(skill: &mut Skill, problems: &mut Vec<String>) -> SkillRow {
    let (step, inference) = match skill.measure(&Signals::ZERO, TIMED_STEPS) {
        Ok(t) => t,
        Err(e) => {
            problems.push(format!("{}: step failed: {e}", skill.dir().display()));
            Default::default()
        }
    };
    let us = |ns: u64| ns as f64 / 1000.0;
    let plan = skill.plan();
    SkillRow {
        name: skill.name().to_string(),
        kind: skill.kind().name().to_string(),
        robot: skill.robot().to_string(),
        placeholder: skill.manifest().skill.placeholder,
        models: skill
            .model_summaries()
            .iter()
            .map(|m| ModelRow {
                name: m.name.clone(),
                file: m.path.display().to_string(),
                sha256: m.sha256.clone(),
                input: m.input.name.clone(),
                input_shape: m.input.shape.clone(),
                outputs: m
                    .outputs
                    .iter()
                    .map(|o| (o.name.clone(), o.shape.clone()))
                    .collect(),
            })
            .collect(),
        frame_len: plan.frame_len(),
        history: plan.history_len(),
        observation_len: plan.frame_len() * plan.history_len(),
        load_ms: skill.load_time_ns() as f64 / 1e6,
        step_p50_us: us(step.p50_ns),
        step_p99_us: us(step.p99_ns),
        inference_p50_us: us(inference.p50_ns),
        inference_p99_us: us(inference.p99_ns),
    }
}

fn shape(s: &[usize]) -> String {
    let d: Vec<String> = s.iter().map(|v| v.to_string()).collect();
    format!("[{}]", d.join(","))
}

fn print_table(report: &Report) {
    println!("skill packages in {}", report.dir);
    println!(
        "{:<12} {:<11} {:>5}x{:<3} {:>6} {:>9} {:>15} {:>15}",
        "skill", "kind", "frame", "his", "obs", "load ms", "step p50/p99us", "infer p50/p99us"
    );
    for s in &report.skills {
        println!(
            "{:<12} {:<11} {:>5}x{:<3} {:>6} {:>9.1} {:>7.1}/{:<7.1} {:>7.1}/{:<7.1}{}",
            s.name,
            s.kind,
            s.frame_len,
            s.history,
            s.observation_len,
            s.load_ms,
            s.step_p50_us,
            s.step_p99_us,
            s.inference_p50_us,
            s.inference_p99_us,
            if s.placeholder { "  (placeholder)" } else { "" }
        );
        for m in &s.models {
            let outputs: Vec<String> = m
                .outputs
                .iter()
                .map(|(n, sh)| format!("{n}{}", shape(sh)))
                .collect();
            println!(
                "    model {:<11} {}{} -> {}  sha256 {}",
                m.name,
                m.input,
                shape(&m.input_shape),
                outputs.join(" "),
                m.sha256
            );
        }
    }
    if report.problems.is_empty() {
        println!("ok: {} skills, no problems", report.skills.len());
    } else {
        println!("{} problem(s):", report.problems.len());
        for p in &report.problems {
            println!("  error: {p}");
        }
    }
}

/// Run the check.
pub fn run(args: CheckArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let reports = Registry::scan(&args.dir)?;
    let mut problems = Vec::new();
    let mut skills = Vec::new();
    if reports.is_empty() {
        problems.push(format!(
            "{}: no skill packages (folders holding skill.toml)",
            args.dir.display()
        ));
    }
    let mut unloaded = Vec::new();
    for report in reports {
        let name = report.name();
        match report.result {
            Ok(skill) => skills.push(skill),
            Err(e) => {
                problems.push(e.to_string());
                unloaded.push(name);
            }
        }
    }
    problems.extend(Registry::cross_check(
        &skills.iter().collect::<Vec<_>>(),
        &unloaded,
        args.robot,
    ));
    let rows: Vec<SkillRow> = skills.iter_mut().map(|s| row(s, &mut problems)).collect();
    let report = Report {
        dir: args.dir.display().to_string(),
        ok: problems.is_empty(),
        skills: rows,
        problems,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(if report.ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
