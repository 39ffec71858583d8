//! `dribble-rt plot`: one PNG of a run from its telemetry log, five panels over time —
//! commanded against measured base velocity, ball distance, ball speed, the active skill and
//! the supervisor mode, and the deadline misses. Text uses the evaluation figures' font.

use crate::evaluation::EvalError;
use crate::evaluation::figures::{FAMILY, register_font};
use dribble_runtime::export::{
    NATIVE_SKILL, RunInfo, ball_estimate, mode_name, time_s, true_ball, truth_of,
};
use dribble_runtime::telemetry::{TelemetryLog, TelemetryRecord};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// Size of the figure, pixels.
pub const PLOT_SIZE: (u32, u32) = (1400, 1300);
/// Height of the title band, pixels.
pub const TITLE_HEIGHT: u32 = 80;
/// Panels, top to bottom.
pub const PANELS: [&str; 6] = [
    "base velocity, m/s",
    "ball distance, m",
    "ball speed, m/s",
    "skill",
    "mode",
    "deadline misses",
];

pub(crate) const COMMANDED: RGBColor = RGBColor(214, 39, 40);
pub(crate) const MEASURED: RGBColor = RGBColor(31, 119, 180);
const ESTIMATE: RGBColor = RGBColor(44, 160, 44);
const SIDEWAYS: RGBColor = RGBColor(255, 127, 14);
const MODES: [&str; 4] = ["Passive", "StandUp", "Running", "Damping"];

pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// The base velocity in the heading frame (forward, left), m/s, from the ground truth.
fn heading_velocity(r: &TelemetryRecord) -> Option<[f64; 2]> {
    let t = truth_of(r)?;
    let (s, c) = dribble_hal::roll_pitch_yaw_rad(t.base_quaternion_wxyz)[2].sin_cos();
    let v = t.base_linear_velocity_m_s;
    Some([c * v[0] + s * v[1], -s * v[0] + c * v[1]])
}

/// Planar distance from the base to the ball: (estimate, ground truth), m.
fn ball_distance(r: &TelemetryRecord) -> (f64, Option<f64>) {
    let (_, p, _) = ball_estimate(r);
    let base = r.truth.base_position_m;
    let truth = true_ball(r).map(|(b, _)| (b[0] - base[0]).hypot(b[1] - base[1]));
    (p[0].hypot(p[1]), truth)
}

/// Planar ball speed: (estimate, ground truth), m/s.
fn ball_speed(r: &TelemetryRecord) -> (f64, Option<f64>) {
    let (_, _, v) = ball_estimate(r);
    let truth = true_ball(r).map(|(_, b)| b[0].hypot(b[1]));
    (v[0].hypot(v[1]), truth)
}

/// A series of `(time, value)` over the records where `value` is known.
fn series(
    records: &[TelemetryRecord],
    value: impl Fn(&TelemetryRecord) -> Option<f64>,
) -> Vec<(f64, f64)> {
    records
        .iter()
        .filter_map(|r| value(r).map(|v| (time_s(r.stamp_ns), v)))
        .collect()
}

/// A value range covering every series, with a margin; `floor` keeps flat lines readable.
fn range_of(all: &[&[(f64, f64)]], floor: f64) -> (f64, f64) {
    let (lo, hi) = all
        .iter()
        .flat_map(|s| s.iter())
        .fold((0.0f64, floor), |(lo, hi), &(_, v)| (lo.min(v), hi.max(v)));
    let pad = 0.08 * (hi - lo).max(1e-3);
    (lo - pad, hi + pad)
}

/// One line of `(label, colour, points)`.
pub(crate) type Line<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A panel of lines over time (`last`: the bottom panel, with the time axis's name).
pub(crate) fn draw_lines(
    panel: &Area<'_>,
    name: &str,
    t_end_s: f64,
    lines: &[Line<'_>],
    floor: f64,
    last: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let refs: Vec<&[(f64, f64)]> = lines.iter().map(|l| l.2.as_slice()).collect();
    let (y0, y1) = range_of(&refs, floor);
    let mut chart = ChartBuilder::on(panel)
        .margin_left(10)
        .margin_right(20)
        .margin_top(6)
        .x_label_area_size(if last { 40 } else { 20 })
        .y_label_area_size(110)
        .build_cartesian_2d(0.0..t_end_s, y0..y1)?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(name)
        .label_style(font(13))
        .axis_desc_style(font(15))
        .light_line_style(RGBColor(235, 235, 235));
    if last {
        mesh.x_desc("time since start, s");
    }
    mesh.draw()?;
    if lines.iter().all(|l| l.2.is_empty()) {
        chart.draw_series(std::iter::once(Text::new(
            "no data in this log",
            (t_end_s / 2.0, (y0 + y1) / 2.0),
            font(18).pos(Pos::new(HPos::Center, VPos::Center)),
        )))?;
        return Ok(());
    }
    for (label, colour, points) in lines.iter().filter(|l| !l.2.is_empty()) {
        let colour = *colour;
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                colour.stroke_width(2),
            ))?
            .label(*label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(font(13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .draw()?;
    Ok(())
}

/// A categorical panel: one dot row per category, time on x.
fn draw_categories(
    panel: &Area<'_>,
    name: &str,
    t_end_s: f64,
    categories: &[String],
    points: &[(f64, usize)],
) -> Result<(), Box<dyn std::error::Error>> {
    let n = categories.len().max(1) as f64;
    let mut chart = ChartBuilder::on(panel)
        .margin_left(10)
        .margin_right(20)
        .margin_top(6)
        .x_label_area_size(20)
        .y_label_area_size(110)
        .build_cartesian_2d(0.0..t_end_s, -0.5..n - 0.5)?;
    let label = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < categories.len() {
            categories[i as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .y_desc(name)
        .y_labels(categories.len())
        .y_label_formatter(&label)
        .disable_y_mesh()
        .label_style(font(13))
        .axis_desc_style(font(15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    chart.draw_series(
        points
            .iter()
            .map(|&(t, c)| Circle::new((t, c as f64), 2, MEASURED.filled())),
    )?;
    Ok(())
}

/// What the plot shows, for the caller's message and the tests.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotSummary {
    /// Records plotted.
    pub records: usize,
    /// Duration covered, s.
    pub duration_s: f64,
    /// Records carrying the simulator's ground truth.
    pub with_truth: usize,
    /// Deadline misses at the end.
    pub deadline_misses: u32,
    /// The skills' names on the skill panel, then "native".
    pub skills: Vec<String>,
}

fn title(log: &TelemetryLog, info: &RunInfo, s: &PlotSummary) -> (String, String) {
    let what = format!(
        "{} via {} on {}: {} IO periods, {:.1} s",
        if info.robot.is_empty() {
            "robot"
        } else {
            &info.robot
        },
        if info.hal.is_empty() { "?" } else { &info.hal },
        if info.terrain.is_empty() {
            "?"
        } else {
            &info.terrain
        },
        log.records.len(),
        s.duration_s
    );
    let note = if info.placeholder_skills.is_empty() {
        "measured = simulator ground truth (heading frame); estimate = the ball filter the skills saw".into()
    } else {
        format!(
            "PLACEHOLDER skills (untrained weights): {} — the robot is not expected to walk or dribble",
            info.placeholder_skills.join(", ")
        )
    };
    (what, note)
}

fn draw(
    area: &Area<'_>,
    log: &TelemetryLog,
    info: &RunInfo,
    s: &PlotSummary,
) -> Result<(), Box<dyn std::error::Error>> {
    area.fill(&WHITE)?;
    let (top, body) = area.split_vertically(TITLE_HEIGHT);
    let (what, note) = title(log, info, s);
    let centre = Pos::new(HPos::Center, VPos::Center);
    let w = PLOT_SIZE.0 as i32;
    top.draw(&Text::new(what, (w / 2, 26), font(20).pos(centre)))?;
    let ink = if info.placeholder_skills.is_empty() {
        BLACK
    } else {
        COMMANDED
    };
    top.draw(&Text::new(
        note,
        (w / 2, 56),
        (FAMILY, 15).into_font().color(&ink).pos(centre),
    ))?;
    let panels = body.split_evenly((PANELS.len(), 1));
    let r = &log.records;
    let t_end = s.duration_s.max(1e-3);
    let velocity = |k: usize| series(r, move |x| heading_velocity(x).map(|v| v[k]));
    draw_lines(
        &panels[0],
        PANELS[0],
        t_end,
        &[
            (
                "high-level command vx",
                COMMANDED,
                series(r, |x| Some(f64::from(x.estimate.high_level_command[2]))),
            ),
            ("measured vx", MEASURED, velocity(0)),
            (
                "high-level command vy",
                SIDEWAYS,
                series(r, |x| Some(f64::from(x.estimate.high_level_command[3]))),
            ),
            ("measured vy", ESTIMATE, velocity(1)),
        ],
        0.2,
        false,
    )?;
    draw_lines(
        &panels[1],
        PANELS[1],
        t_end,
        &[
            (
                "estimate",
                ESTIMATE,
                series(r, |x| x.estimate.ball_seen.then(|| ball_distance(x).0)),
            ),
            ("ground truth", MEASURED, series(r, |x| ball_distance(x).1)),
        ],
        0.5,
        false,
    )?;
    draw_lines(
        &panels[2],
        PANELS[2],
        t_end,
        &[
            (
                "estimate",
                ESTIMATE,
                series(r, |x| x.estimate.ball_seen.then(|| ball_speed(x).0)),
            ),
            ("ground truth", MEASURED, series(r, |x| ball_speed(x).1)),
        ],
        0.2,
        false,
    )?;
    let native = s.skills.len() - 1;
    let skill_points: Vec<(f64, usize)> = r
        .iter()
        .map(|x| {
            let k = if x.skill == NATIVE_SKILL {
                native
            } else {
                usize::from(x.skill).min(native)
            };
            (time_s(x.stamp_ns), k)
        })
        .collect();
    draw_categories(&panels[3], PANELS[3], t_end, &s.skills, &skill_points)?;
    let modes: Vec<String> = MODES.map(String::from).into();
    let mode_points: Vec<(f64, usize)> = r
        .iter()
        .filter_map(|x| {
            MODES
                .iter()
                .position(|m| *m == mode_name(x.mode))
                .map(|k| (time_s(x.stamp_ns), k))
        })
        .collect();
    draw_categories(&panels[4], PANELS[4], t_end, &modes, &mode_points)?;
    draw_lines(
        &panels[5],
        PANELS[5],
        t_end,
        &[
            (
                "skipped ticks",
                MEASURED,
                series(r, |x| Some(f64::from(x.timing.skipped_ticks))),
            ),
            (
                "deadline misses (all tasks)",
                COMMANDED,
                series(r, |x| Some(f64::from(x.timing.deadline_misses))),
            ),
        ],
        1.0,
        true,
    )?;
    Ok(())
}

/// Draw `log` into the PNG at `path`.
pub fn plot_log(log: &TelemetryLog, info: &RunInfo, path: &Path) -> Result<PlotSummary, EvalError> {
    register_font()?;
    let mut skills: Vec<String> = if info.skills.is_empty() {
        let highest = log
            .records
            .iter()
            .map(|r| r.skill)
            .filter(|&s| s != NATIVE_SKILL)
            .max();
        highest.map_or(Vec::new(), |h| {
            (0..=h).map(|k| info.skill_name(k)).collect()
        })
    } else {
        info.skills.clone()
    };
    skills.push("native".into());
    let summary = PlotSummary {
        records: log.records.len(),
        duration_s: log
            .records
            .last()
            .map_or(0.0, |r| time_s(r.stamp_ns + log.header.tick_ns)),
        with_truth: log.records.iter().filter(|r| r.truth.known).count(),
        deadline_misses: log.records.last().map_or(0, |r| r.timing.deadline_misses),
        skills,
    };
    let failed = |e: &dyn std::fmt::Display| EvalError::Output {
        path: path.display().to_string(),
        message: format!("drawing failed: {e}"),
    };
    let area = BitMapBackend::new(path, PLOT_SIZE).into_drawing_area();
    draw(&area, log, info, &summary).map_err(|e| failed(&e))?;
    area.present().map_err(|e| failed(&e))?;
    Ok(summary)
}
