//! The evaluation's outputs: `results.json`, the Markdown report and the figures.
//!
//! [`write_outputs`] writes `results.json` first and reads it back; the report and the figures
//! are then made from what was read, so every number they show is one the file holds. The
//! report's prose names numbers only through the protocol recorded in the file (criteria,
//! placement, limits), and never wall-clock timings, which are not reproducible.

use super::figures::{self, FigureFiles};
use super::outcome::Outcome;
use super::{EvalError, EvalResults};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Name of the results file in the output directory.
pub const RESULTS_FILE: &str = "results.json";
/// Name of the Markdown report in the output directory.
pub const REPORT_FILE: &str = "report.md";

/// What [`write_outputs`] wrote.
#[derive(Clone, Debug)]
pub struct Outputs {
    /// `results.json`.
    pub results: PathBuf,
    /// `report.md`.
    pub report: PathBuf,
    /// The figures.
    pub figures: FigureFiles,
}

fn output_error(path: &Path, message: impl std::fmt::Display) -> EvalError {
    EvalError::Output {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// The Markdown report (see the module docs for where its numbers come from).
pub fn markdown(results: &EvalResults, files: &FigureFiles) -> String {
    let p = &results.protocol;
    let c = &p.criteria;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Evaluation: {} with the skills in `{}`\n",
        p.robot, p.skills_dir
    );
    let _ = writeln!(
        md,
        "Seed {}; {} trials per terrain, {} on the course. Produced by `dribble-rt eval`; every \
         number here and in the figures is read from [`{RESULTS_FILE}`]({RESULTS_FILE}).\n",
        p.seed, p.trials_per_terrain, p.course_trials
    );
    if !results.placeholder_skills.is_empty() {
        let _ = writeln!(
            md,
            "**Placeholder weights.** The manifests of {} mark them as untrained placeholders: \
             these numbers measure the bench, not a trained controller.\n",
            results
                .placeholder_skills
                .iter()
                .map(|s| format!("`{s}`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    md.push_str("## Protocol and criteria\n\n");
    let tile = p.terrain_params.tile_size_m;
    let _ = writeln!(
        md,
        "- Each trial runs the daemon's control stack (skills, scheduler, supervisor, PD stage) \
         in virtual time on the simulated robot with {}. A single terrain is a {tile} m × \
         {tile} m tile (legged_gym's pyramids around a {} m platform for the ramps and stairs); \
         the robot starts at its centre, offset up to ±{} m in x and y, with a uniformly random \
         yaw. On the course it starts at x = {} m facing +x.",
        p.actuation.label(),
        p.terrain_params.platform_m,
        p.start_offset_max_m,
        p.course_start_x_m
    );
    let _ = writeln!(
        md,
        "- The ball is placed {}–{} m ahead of the robot, within ±{} degrees of its heading \
         (seeded per trial).",
        p.ball_distance_min_m, p.ball_distance_max_m, p.ball_bearing_max_deg
    );
    let command = match &p.fixed_skill {
        Some(f) => format!(
            "the fixed skill `{}` with the command {:?}",
            f.skill, f.command
        ),
        None => format!(
            "the user command ({}, {}) m/s",
            p.user_command[0], p.user_command[1]
        ),
    };
    let _ = writeln!(
        md,
        "- Passive for {} s, stand-up for {} s, then Running with {command} held; at most {} s \
         of Running per tile.",
        p.passive_s, p.stand_up_s, p.time_limit_per_tile_s,
    );
    let _ = writeln!(
        md,
        "- Judged on ground truth every {} s, in this order: **fall** (supervisor in Damping, \
         |roll| or |pitch| beyond {} rad, or the base below {} m above the terrain); \
         **success** (the paper's definition) when the base reaches the tile's boundary in any \
         direction (on the course: its far edge) without a fall; **out of bounds** (the course \
         only: the base leaves it sideways or behind the start apron); **timeout** at the time \
         limit. The stricter rate beside it counts the successes with the ball within {} m \
         (planar) of the base at the boundary.",
        p.sample_period_s, c.tilt_limit_rad, c.fall_height_m, c.control_radius_m,
    );
    let _ = writeln!(
        md,
        "- Success rates with the Wilson score {} % interval.\n",
        p.confidence_pct
    );

    md.push_str("## Success rate\n\n");
    let _ = writeln!(md, "![Success rates]({})\n", files.success_table);
    md.push_str("| |");
    for t in &results.terrains {
        let _ = write!(md, " {} |", t.title);
    }
    md.push_str("\n|---|");
    for _ in &results.terrains {
        md.push_str("---|");
    }
    md.push_str("\n| success % |");
    for t in &results.terrains {
        let _ = write!(md, " {} |", t.success_rate_pct);
    }
    let _ = write!(md, "\n| {} % interval |", p.confidence_pct);
    for t in &results.terrains {
        let _ = write!(md, " {}–{} |", t.ci95_low_pct, t.ci95_high_pct);
    }
    md.push_str("\n| with the ball within 1 m % |");
    for t in &results.terrains {
        let _ = write!(md, " {} |", t.success_with_ball_pct);
    }
    md.push_str("\n| paper: DribbleBot % |");
    for t in &results.terrains {
        let paper = t
            .paper_dribblebot_pct
            .map_or("—".to_string(), |p| p.to_string());
        let _ = write!(md, " {paper} |");
    }
    md.push_str("\n| trials |");
    for t in &results.terrains {
        let _ = write!(md, " {} |", t.trials);
    }
    md.push_str("\n\n");

    md.push_str("## Outcomes\n\n| terrain | boundary x m | time limit s |");
    for o in Outcome::ALL {
        let _ = write!(md, " {} |", o.name());
    }
    md.push_str(
        " mean time s | mean progress m | success speed m/s | ball heading drift deg |\n|---|---|---|",
    );
    for _ in Outcome::ALL {
        md.push_str("---|");
    }
    md.push_str("---|---|---|---|\n");
    for t in &results.terrains {
        let _ = write!(
            md,
            "| {} | {} | {} |",
            t.terrain, t.boundary_x_m, t.time_limit_s
        );
        for o in Outcome::ALL {
            let _ = write!(md, " {} |", t.outcomes.get(o));
        }
        let drift = t
            .mean_ball_heading_drift_deg
            .map_or("—".to_string(), |d| d.to_string());
        let _ = writeln!(
            md,
            " {} | {} | {} | {drift} |",
            t.mean_time_s, t.mean_progress_m, t.mean_success_speed_m_s
        );
    }
    md.push('\n');

    md.push_str("## Skill usage\n\n");
    let _ = writeln!(
        md,
        "Fraction of skill steps per skill, counted over each terrain's trials in order (whole \
         trials) until {} steps are reached, or over all its trials when they have fewer.\n",
        p.heat_map_steps
    );
    let _ = writeln!(md, "![Skill usage]({})\n", files.skill_usage);
    md.push_str("| terrain | trials counted | skill steps |");
    for s in &results.skills {
        let _ = write!(md, " {s} |");
    }
    md.push_str("\n|---|---|---|");
    for _ in &results.skills {
        md.push_str("---|");
    }
    md.push('\n');
    for t in &results.terrains {
        let h = &t.heat_map;
        let _ = write!(md, "| {} | {} | {} |", t.terrain, h.trials_counted, h.steps);
        for f in &h.fractions {
            let _ = write!(md, " {f} |");
        }
        md.push('\n');
    }
    md.push('\n');

    md.push_str("## Along the course\n\n");
    match (&results.course, &files.course) {
        (Some(course), Some(figure)) => {
            let reached = course.points.last().map_or(p.course_start_x_m, |q| q.x_m);
            let _ = writeln!(
                md,
                "Course trial {} (seed {}): {} — {}. Active skill, ball speed and ball heading \
                 every {} s of Running against the base's position along the course, up to x = \
                 {} m.\n",
                course.trial,
                course.seed,
                course.outcome.name(),
                course.cause,
                p.trace_period_s,
                reached
            );
            let _ = writeln!(md, "![Along the course]({figure})\n");
        }
        _ => md.push_str("The course was not run.\n\n"),
    }

    md.push_str("## Causes\n\n| terrain | trial | outcome | cause |\n|---|---|---|---|\n");
    for t in &results.trials {
        if t.outcome != Outcome::Success {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                t.terrain,
                t.trial,
                t.outcome.name(),
                t.cause
            );
        }
    }
    md
}

/// Write `results.json`, read it back, and make the report and the figures from it.
pub fn write_outputs(dir: &Path, results: &EvalResults) -> Result<Outputs, EvalError> {
    std::fs::create_dir_all(dir).map_err(|e| output_error(dir, e))?;
    let results_path = dir.join(RESULTS_FILE);
    let mut json =
        serde_json::to_string_pretty(results).map_err(|e| output_error(&results_path, e))?;
    json.push('\n');
    std::fs::write(&results_path, &json).map_err(|e| output_error(&results_path, e))?;
    let text =
        std::fs::read_to_string(&results_path).map_err(|e| output_error(&results_path, e))?;
    let read: EvalResults =
        serde_json::from_str(&text).map_err(|e| output_error(&results_path, e))?;
    let files = figures::draw_all(dir, &read)?;
    let report_path = dir.join(REPORT_FILE);
    std::fs::write(&report_path, markdown(&read, &files))
        .map_err(|e| output_error(&report_path, e))?;
    Ok(Outputs {
        results: results_path,
        report: report_path,
        figures: files,
    })
}
