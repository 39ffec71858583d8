//! PNG figures of an evaluation, drawn with plotters from the results read back from
//! `results.json`: the success table in the layout of the paper's Table I, the skill-usage
//! heat map per terrain, and the course figure (active skill, ball speed and ball heading
//! against the position along the course).
//!
//! Text is rasterised by plotters' `ab_glyph` backend from a TrueType font read at run time
//! from the system ([`FONT_PATHS`]; DejaVu Sans is Debian's `fonts-dejavu-core`), so no
//! fontconfig or freetype library is linked and no font file is shipped. The text each figure
//! shows is computed by the `*_cells` functions, which the tests compare with the results.

use super::{CoursePoint, CourseTrace, EvalError, EvalResults};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::OnceLock;

/// TrueType fonts tried in order (Debian/Ubuntu, Arch, Fedora, then other common families).
pub const FONT_PATHS: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
];

/// The family name figures ask plotters for.
pub(crate) const FAMILY: &str = "sans-serif";

/// File names of the figures in the output directory.
pub const SUCCESS_TABLE_FILE: &str = "success_table.png";
/// The heat map.
pub const SKILL_USAGE_FILE: &str = "skill_usage.png";
/// The course figure.
pub const COURSE_FILE: &str = "course.png";

/// The figures written (names relative to the output directory).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FigureFiles {
    /// The success table.
    pub success_table: String,
    /// The skill-usage heat map.
    pub skill_usage: String,
    /// The course figure, when the course was run.
    pub course: Option<String>,
}

/// Read the first font of [`FONT_PATHS`] that exists and register it with plotters (once per
/// process).
pub(crate) fn register_font() -> Result<(), EvalError> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            for path in FONT_PATHS {
                let Ok(bytes) = std::fs::read(path) else {
                    continue;
                };
                // plotters keeps fonts for the life of the process.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font(FAMILY, FontStyle::Normal, bytes)
                    .map_err(|_| format!("{path}: not a usable TrueType font"));
            }
            Err(format!(
                "no TrueType font for the figures; looked for {} (install Debian's \
                 fonts-dejavu-core)",
                FONT_PATHS.join(", ")
            ))
        })
        .clone()
        .map_err(|message| EvalError::Output {
            path: "figures".into(),
            message,
        })
}

fn figure_error(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Output {
        path: path.display().to_string(),
        message: format!("drawing failed: {e}"),
    }
}

fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

fn centred(style: TextStyle<'static>) -> TextStyle<'static> {
    style.pos(Pos::new(HPos::Center, VPos::Center))
}

/// The success table's cells, row by row: the header (terrain titles), then success %, the
/// interval and the trial count per terrain; the first column holds the row names.
pub fn success_table_cells(results: &EvalResults) -> Vec<Vec<String>> {
    let ts = &results.terrains;
    let mut header = vec![String::new()];
    header.extend(ts.iter().map(|t| t.title.clone()));
    let mut rate = vec!["success %".to_string()];
    rate.extend(ts.iter().map(|t| t.success_rate_pct.to_string()));
    let mut interval = vec![format!("{} % interval", results.protocol.confidence_pct)];
    interval.extend(
        ts.iter()
            .map(|t| format!("{}–{}", t.ci95_low_pct, t.ci95_high_pct)),
    );
    let mut with_ball = vec!["with the ball within 1 m %".to_string()];
    with_ball.extend(ts.iter().map(|t| t.success_with_ball_pct.to_string()));
    let mut paper = vec!["paper: DribbleBot %".to_string()];
    paper.extend(ts.iter().map(|t| {
        t.paper_dribblebot_pct
            .map_or("—".to_string(), |p| p.to_string())
    }));
    let mut trials = vec!["trials".to_string()];
    trials.extend(ts.iter().map(|t| t.trials.to_string()));
    vec![header, rate, interval, with_ball, paper, trials]
}

/// The heat map's cells: per terrain (row) and skill (column), the fraction shown.
pub fn skill_usage_cells(results: &EvalResults) -> Vec<Vec<f64>> {
    results
        .terrains
        .iter()
        .map(|t| t.heat_map.fractions.clone())
        .collect()
}

fn draw_success_table(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    results: &EvalResults,
) -> Result<(), Box<dyn std::error::Error>> {
    area.fill(&WHITE)?;
    let cells = success_table_cells(results);
    let (w, _) = area.dim_in_pixel();
    let columns = cells[0].len();
    let first = 190i32;
    let column_w = ((w as i32 - first - 20) / (columns as i32 - 1)).max(60);
    let row_h = 44i32;
    let top = 70i32;
    let p = &results.protocol;
    area.draw(&Text::new(
        format!(
            "Success rate, {} on the simulated terrains (seed {})",
            p.robot, p.seed
        ),
        (w as i32 / 2, 24),
        centred(font(22)),
    ))?;
    area.draw(&Text::new(
        format!(
            "success = tile boundary reached without a fall (the paper's); {}",
            p.actuation.label()
        ),
        (w as i32 / 2, 50),
        centred(font(15)),
    ))?;
    let right = first + column_w * (columns as i32 - 1);
    for (r, row) in cells.iter().enumerate() {
        let y = top + r as i32 * row_h;
        if r == 1 {
            area.draw(&Rectangle::new(
                [(10, y), (right, y + row_h)],
                RGBColor(230, 238, 250).filled(),
            ))?;
        }
        for (c, text) in row.iter().enumerate() {
            let x = if c == 0 {
                10 + (first - 10) / 2
            } else {
                first + column_w * (c as i32 - 1) + column_w / 2
            };
            if r == 0 {
                // "Name (parameters)" on two lines.
                let (name, detail) = text.split_once(" (").unwrap_or((text, ""));
                let detail = detail.trim_end_matches(')');
                let dy = if detail.is_empty() { 0 } else { 9 };
                area.draw(&Text::new(
                    name.to_string(),
                    (x, y + row_h / 2 - dy),
                    centred(font(16)),
                ))?;
                area.draw(&Text::new(
                    detail.to_string(),
                    (x, y + row_h / 2 + dy),
                    centred(font(13)),
                ))?;
            } else {
                let size = if r == 1 { 22 } else { 16 };
                area.draw(&Text::new(
                    text.clone(),
                    (x, y + row_h / 2),
                    centred(font(size)),
                ))?;
            }
        }
        area.draw(&PathElement::new(
            vec![(10, y + row_h), (right, y + row_h)],
            BLACK.stroke_width(if r == 0 { 2 } else { 1 }),
        ))?;
    }
    area.draw(&PathElement::new(
        vec![(10, top), (right, top)],
        BLACK.stroke_width(2),
    ))?;
    Ok(())
}

/// White to dark blue by fraction.
fn heat_colour(f: f64) -> RGBColor {
    let f = f.clamp(0.0, 1.0);
    let mix = |from: f64, to: f64| (from + (to - from) * f).round() as u8;
    RGBColor(mix(247.0, 8.0), mix(251.0, 48.0), mix(255.0, 107.0))
}

fn draw_skill_usage(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    results: &EvalResults,
) -> Result<(), Box<dyn std::error::Error>> {
    area.fill(&WHITE)?;
    let cells = skill_usage_cells(results);
    let (w, _) = area.dim_in_pixel();
    let left = 190i32;
    let top = 90i32;
    let cell_w = ((w as i32 - left - 40) / results.skills.len().max(1) as i32).max(60);
    let cell_h = 56i32;
    area.draw(&Text::new(
        "Skill usage per terrain (fraction of skill steps)".to_string(),
        (w as i32 / 2, 24),
        centred(font(22)),
    ))?;
    for (c, skill) in results.skills.iter().enumerate() {
        area.draw(&Text::new(
            skill.clone(),
            (left + c as i32 * cell_w + cell_w / 2, top - 16),
            centred(font(16)),
        ))?;
    }
    for (r, (t, row)) in results.terrains.iter().zip(&cells).enumerate() {
        let y = top + r as i32 * cell_h;
        area.draw(&Text::new(
            t.terrain.clone(),
            (left - 10, y + cell_h / 2 - 9),
            font(16).pos(Pos::new(HPos::Right, VPos::Center)),
        ))?;
        area.draw(&Text::new(
            format!("{} steps", t.heat_map.steps),
            (left - 10, y + cell_h / 2 + 10),
            font(12).pos(Pos::new(HPos::Right, VPos::Center)),
        ))?;
        for (c, &f) in row.iter().enumerate() {
            let x = left + c as i32 * cell_w;
            area.draw(&Rectangle::new(
                [(x, y), (x + cell_w, y + cell_h)],
                heat_colour(f).filled(),
            ))?;
            area.draw(&Rectangle::new(
                [(x, y), (x + cell_w, y + cell_h)],
                RGBColor(180, 180, 180),
            ))?;
            let ink = if f > 0.5 { WHITE } else { BLACK };
            area.draw(&Text::new(
                f.to_string(),
                (x + cell_w / 2, y + cell_h / 2),
                centred((FAMILY, 18).into_font().color(&ink)),
            ))?;
        }
    }
    let p = &results.protocol;
    let y = top + results.terrains.len() as i32 * cell_h + 24;
    area.draw(&Text::new(
        format!(
            "each row: the first whole trials reaching {} skill steps (all trials if fewer)",
            p.heat_map_steps
        ),
        (w as i32 / 2, y),
        centred(font(14)),
    ))?;
    Ok(())
}

/// Colours of the skills (and the tiles behind the course panels).
const SKILL_COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];
const TILE_COLOURS: [RGBColor; 5] = [
    RGBColor(200, 200, 200),
    RGBColor(255, 230, 180),
    RGBColor(210, 230, 200),
    RGBColor(200, 220, 255),
    RGBColor(240, 240, 240),
];

/// What an empty panel says.
pub const NO_DATA: &str = "no data";

/// Below this spread of the base's x the course figure is drawn against time, m.
pub const MIN_COURSE_SPAN_M: f64 = 1.0;

/// The course figure's x axis: (against time, start, end). Positions along the course when the
/// base moved at least [`MIN_COURSE_SPAN_M`], else time (a robot that barely moved would put
/// every point on one vertical line).
pub fn course_axis(results: &EvalResults, course: &CourseTrace) -> (bool, f64, f64) {
    let xs = course.points.iter().map(|q| q.x_m);
    let span = xs.clone().fold(f64::NEG_INFINITY, f64::max) - xs.fold(f64::INFINITY, f64::min);
    if course.points.is_empty() || span >= MIN_COURSE_SPAN_M {
        // A metre of the apron behind the start, so points at the start stay visible.
        let x_min = results.protocol.course_start_x_m.min(0.0) - 1.0;
        let x_max = course
            .tiles
            .last()
            .map_or(1.0, |t| t.x_end_m)
            .max(course.points.iter().map(|q| q.x_m).fold(0.0, f64::max));
        return (false, x_min, x_max);
    }
    let t_first = course.points.first().map_or(0.0, |q| q.time_s);
    let t_last = course.points.last().map_or(1.0, |q| q.time_s);
    (true, t_first, t_last.max(t_first + 1.0))
}

fn draw_course(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    results: &EvalResults,
    course: &CourseTrace,
) -> Result<(), Box<dyn std::error::Error>> {
    area.fill(&WHITE)?;
    let (by_time, x_min, x_max) = course_axis(results, course);
    let along = |q: &CoursePoint| if by_time { q.time_s } else { q.x_m };
    let (title, body) = area.split_vertically(60);
    let (w, _) = title.dim_in_pixel();
    title.draw(&Text::new(
        format!(
            "Along the course: trial {} (seed {}), {} — {}; reached x = {} m",
            course.trial,
            course.seed,
            course.outcome.name(),
            course.cause,
            course
                .points
                .last()
                .map_or(results.protocol.course_start_x_m, |q| q.x_m)
        ) + if by_time {
            "; the base barely moved, so against time"
        } else {
            ""
        },
        (w as i32 / 2, 30),
        centred(font(18)),
    ))?;
    let panels = body.split_evenly((3, 1));
    let skills = &results.skills;
    let n = skills.len().max(1) as f64;
    let max_speed = course
        .points
        .iter()
        .map(|q| q.ball_speed_m_s)
        .fold(0.5, f64::max)
        * 1.1;
    let ranges = [(-0.5, n - 0.5), (0.0, max_speed), (-180.0, 180.0)];
    let y_names = ["skill", "ball speed, m/s", "ball heading, deg"];
    for (k, panel) in panels.iter().enumerate() {
        let (y0, y1) = ranges[k];
        let mut chart = ChartBuilder::on(panel)
            .margin_left(10)
            .margin_right(20)
            .margin_top(8)
            .x_label_area_size(if k == 2 { 40 } else { 20 })
            .y_label_area_size(110)
            .build_cartesian_2d(x_min..x_max, y0..y1)?;
        let skill_label = |v: &f64| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < skills.len() {
                skills[i as usize].clone()
            } else {
                String::new()
            }
        };
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(y_names[k])
            .x_label_formatter(&|v: &f64| format!("{v:.0}"))
            .label_style(font(13))
            .axis_desc_style(font(15))
            .light_line_style(RGBColor(235, 235, 235));
        if k == 0 {
            mesh.y_labels(skills.len())
                .y_label_formatter(&skill_label)
                .disable_y_mesh();
        }
        if k == 2 {
            mesh.x_desc(if by_time {
                "time since the start of the run, s"
            } else {
                "base position along the course x, m"
            })
            .y_labels(9)
            .y_label_formatter(&|v: &f64| format!("{v:.0}"));
        }
        mesh.draw()?;
        let has_data = match k {
            0 => course.points.iter().any(|q| q.skill.is_some()),
            1 => !course.points.is_empty(),
            _ => course.points.iter().any(|q| q.ball_heading_deg.is_some()),
        };
        if !has_data {
            chart.draw_series(std::iter::once(Text::new(
                NO_DATA,
                ((x_min + x_max) / 2.0, (y0 + y1) / 2.0),
                centred(font(18)),
            )))?;
        }
        let tiles = if by_time { &[][..] } else { &course.tiles[..] };
        chart.draw_series(tiles.iter().enumerate().map(|(i, t)| {
            Rectangle::new(
                [(t.x_start_m, y0), (t.x_end_m, y1)],
                TILE_COLOURS[i % TILE_COLOURS.len()].mix(0.45).filled(),
            )
        }))?;
        if k == 0 {
            chart.draw_series(tiles.iter().map(|t| {
                Text::new(
                    t.terrain.clone(),
                    (t.x_start_m + 0.3, y1 - 0.05 * (y1 - y0)),
                    font(13).pos(Pos::new(HPos::Left, VPos::Top)),
                )
            }))?;
            chart.draw_series(course.points.iter().filter_map(|q| {
                q.skill.map(|s| {
                    Circle::new(
                        (along(q), s as f64),
                        3,
                        SKILL_COLOURS[s % SKILL_COLOURS.len()].filled(),
                    )
                })
            }))?;
        } else if k == 1 {
            chart.draw_series(LineSeries::new(
                course.points.iter().map(|q| (along(q), q.ball_speed_m_s)),
                SKILL_COLOURS[0].stroke_width(2),
            ))?;
            chart.draw_series(course.points.iter().map(|q| {
                Circle::new((along(q), q.ball_speed_m_s), 2, SKILL_COLOURS[0].filled())
            }))?;
        } else {
            chart.draw_series(course.points.iter().filter_map(|q| {
                q.ball_heading_deg
                    .map(|h| Circle::new((along(q), h), 2, SKILL_COLOURS[3].filled()))
            }))?;
        }
    }
    Ok(())
}

/// The line under every figure when the skills are untrained placeholders.
pub fn placeholder_banner(results: &EvalResults) -> Option<String> {
    (!results.placeholder_skills.is_empty()).then(|| {
        format!(
            "PLACEHOLDER skills (untrained weights): {}",
            results.placeholder_skills.join(", ")
        )
    })
}

/// Height of the placeholder strip under a figure, pixels.
pub const BANNER_HEIGHT: u32 = 28;

fn render(
    path: &Path,
    size: (u32, u32),
    banner: Option<&str>,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), EvalError> {
    let strip_h = if banner.is_some() { BANNER_HEIGHT } else { 0 };
    let area = BitMapBackend::new(path, (size.0, size.1 + strip_h)).into_drawing_area();
    let (figure, strip) = area.split_vertically(size.1);
    draw(&figure).map_err(|e| figure_error(path, e))?;
    if let Some(text) = banner {
        let drawn = strip.fill(&RGBColor(255, 232, 232)).and_then(|()| {
            strip.draw(&Text::new(
                text.to_string(),
                (size.0 as i32 / 2, strip_h as i32 / 2),
                centred((FAMILY, 15).into_font().color(&RGBColor(180, 0, 0))),
            ))
        });
        drawn.map_err(|e| figure_error(path, e))?;
    }
    area.present().map_err(|e| figure_error(path, e))
}

/// Draw every figure into `dir`.
pub fn draw_all(dir: &Path, results: &EvalResults) -> Result<FigureFiles, EvalError> {
    register_font()?;
    let banner = placeholder_banner(results);
    let banner = banner.as_deref();
    let columns = results.terrains.len() as u32;
    let table_rows = success_table_cells(results).len() as u32;
    render(
        &dir.join(SUCCESS_TABLE_FILE),
        (190 + 200 * columns, 70 + table_rows * 44 + 20),
        banner,
        |a| draw_success_table(a, results),
    )?;
    let rows = results.terrains.len() as u32;
    render(
        &dir.join(SKILL_USAGE_FILE),
        (
            240 + 150 * results.skills.len().max(1) as u32,
            90 + 56 * rows + 50,
        ),
        banner,
        |a| draw_skill_usage(a, results),
    )?;
    let course = match &results.course {
        Some(course) => {
            render(&dir.join(COURSE_FILE), (1400, 900), banner, |a| {
                draw_course(a, results, course)
            })?;
            Some(COURSE_FILE.to_string())
        }
        None => None,
    };
    Ok(FigureFiles {
        success_table: SUCCESS_TABLE_FILE.to_string(),
        skill_usage: SKILL_USAGE_FILE.to_string(),
        course,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::outcome::Outcome;
    use crate::evaluation::{
        CoursePoint, EvalConfig, HeatRow, OutcomeCounts, TerrainSummary, TileSpan,
    };
    use dribble_hal::RobotKind;
    use dribble_hal_sim::terrain::TerrainKind;

    fn summary(terrain: &str, fractions: Vec<f64>) -> TerrainSummary {
        TerrainSummary {
            terrain: terrain.into(),
            title: terrain.into(),
            boundary_x_m: 10.0,
            half_width_m: 5.0,
            back_x_m: -4.0,
            time_limit_s: 20.0,
            trials: 3,
            outcomes: OutcomeCounts {
                success: 2,
                fall: 1,
                ..OutcomeCounts::default()
            },
            success_rate_pct: 66.7,
            ci95_low_pct: 20.8,
            ci95_high_pct: 93.9,
            success_with_ball_pct: 33.3,
            paper_dribblebot_pct: Some(100.0),
            mean_time_s: 9.5,
            mean_progress_m: 8.2,
            mean_success_speed_m_s: 0.8,
            mean_ball_heading_drift_deg: Some(12.0),
            heat_map: HeatRow {
                trials_counted: 3,
                steps: 1000,
                counts: fractions.iter().map(|f| (f * 1000.0) as u64).collect(),
                fractions,
            },
        }
    }

    /// The placeholder Go2 skills on `terrains`, `trials` each, one course trial, seed 0.
    fn test_config(terrains: Vec<TerrainKind>, trials: usize) -> EvalConfig {
        EvalConfig {
            skills_dir: "skills/placeholders".into(),
            robot: RobotKind::Go2,
            terrains,
            trials,
            course_trials: 1,
            time_limit_per_tile_s: 20.0,
            jobs: 1,
            seed: 0,
            fixed_skill: None,
            actuation: Default::default(),
            shard: None,
        }
    }

    /// A synthetic course run that moves: the figures must show it (and can be looked at in
    /// the temp directory the test names).
    #[test]
    fn figures_draw_a_moving_course_run() {
        let config = test_config(vec![TerrainKind::Flat, TerrainKind::Course], 3);
        let points = (0..400)
            .map(|k| {
                let x = (k as f64 - 10.0) / 10.0;
                CoursePoint {
                    time_s: k as f64 * 0.1,
                    x_m: x,
                    skill: Some(if (10.0..20.0).contains(&x) {
                        3
                    } else {
                        k / 100
                    }),
                    ball_speed_m_s: 1.0 + 0.3 * (x / 3.0).sin(),
                    ball_heading_deg: Some(20.0 * (x / 2.0).sin()),
                }
            })
            .collect();
        let results = EvalResults {
            protocol: config.protocol(),
            skills: ["dribble_1", "dribble_2", "loco_fast", "loco_rough"]
                .map(String::from)
                .to_vec(),
            placeholder_skills: vec![],
            terrains: vec![
                summary("flat", vec![0.6, 0.3, 0.1, 0.0]),
                summary("course", vec![0.25, 0.25, 0.2, 0.3]),
            ],
            trials: vec![],
            course: Some(CourseTrace {
                trial: 0,
                seed: 1,
                outcome: Outcome::Fall,
                cause: "synthetic".into(),
                tiles: (0..5)
                    .map(|i| TileSpan {
                        terrain: TerrainKind::Course.tiles()[i].name().into(),
                        x_start_m: 10.0 * i as f64,
                        x_end_m: 10.0 * (i + 1) as f64,
                    })
                    .collect(),
                points,
            }),
        };
        let dir = dribble_test_support::scratch("figures");
        let files = draw_all(&dir, &results).unwrap();
        assert_eq!(files.course.as_deref(), Some(COURSE_FILE));
        for f in [SUCCESS_TABLE_FILE, SKILL_USAGE_FILE, COURSE_FILE] {
            let bytes = std::fs::read(dir.join(f)).unwrap();
            assert_eq!(&bytes[1..4], b"PNG", "{f}");
            assert!(bytes.len() > 10_000, "{f}: {} bytes", bytes.len());
        }
        assert_eq!(skill_usage_cells(&results)[1], [0.25, 0.25, 0.2, 0.3]);
        assert_eq!(
            success_table_cells(&results)[2],
            ["95 % interval", "20.8–93.9", "20.8–93.9"]
        );
    }

    fn read_png(path: &Path) -> (Vec<u8>, u32, u32, usize) {
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut data = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut data).unwrap();
        (data, info.width, info.height, info.color_type.samples())
    }

    /// A robot that stood still with placeholder skills: the course figure is drawn against
    /// time, an empty panel says so, and every figure carries the placeholder strip.
    #[test]
    fn a_still_placeholder_run_is_drawn_against_time_with_the_banner() {
        let config = test_config(vec![TerrainKind::Course], 1);
        let points = (0..300)
            .map(|k| CoursePoint {
                time_s: 0.5 + k as f64 * 0.1,
                x_m: 0.01 * (k as f64 / 300.0),
                skill: Some(2),
                ball_speed_m_s: 0.0,
                ball_heading_deg: None,
            })
            .collect();
        let results = EvalResults {
            protocol: config.protocol(),
            skills: ["dribble_1", "dribble_2", "loco_fast", "loco_rough"]
                .map(String::from)
                .to_vec(),
            placeholder_skills: vec!["dribble_1".into(), "loco_fast".into()],
            terrains: vec![summary("course", vec![0.0, 0.0, 1.0, 0.0])],
            trials: vec![],
            course: Some(CourseTrace {
                trial: 0,
                seed: 1,
                outcome: Outcome::Timeout,
                cause: "synthetic".into(),
                tiles: vec![],
                points,
            }),
        };
        let course = results.course.as_ref().unwrap();
        assert_eq!(
            course_axis(&results, course),
            (true, 0.5, 0.5 + 299.0 * 0.1)
        );
        assert_eq!(
            placeholder_banner(&results).as_deref(),
            Some("PLACEHOLDER skills (untrained weights): dribble_1, loco_fast")
        );
        let dir = dribble_test_support::scratch("figures-still");
        draw_all(&dir, &results).unwrap();
        for (file, height) in [
            (SKILL_USAGE_FILE, 90 + 56 + 50),
            (
                SUCCESS_TABLE_FILE,
                70 + success_table_cells(&results).len() as u32 * 44 + 20,
            ),
            (COURSE_FILE, 900),
        ] {
            let (data, w, h, n) = read_png(&dir.join(file));
            assert_eq!(h, height + BANNER_HEIGHT, "{file}");
            let red = (height..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let at = (y * w + x) as usize * n;
                    data[at] > 150 && data[at + 1] < 60
                })
                .count();
            assert!(red > 100, "{file}: {red} red banner pixels");
        }
        // The heading panel (the third of the course body) has no data: dark text mid-panel.
        let (data, w, _, n) = read_png(&dir.join(COURSE_FILE));
        let panel_h = (900 - 60) / 3;
        // The text sits at the centre of the plotting area, above the x labels.
        let (cx, cy) = (w / 2 + 55, 60 + 2 * panel_h + panel_h / 2 - 20);
        let ink = (cy - 30..cy + 30)
            .flat_map(|y| (cx - 80..cx + 80).map(move |x| (x, y)))
            .filter(|&(x, y)| data[(y * w + x) as usize * n] < 128)
            .count();
        assert!(ink > 50, "{ink} dark pixels where \"{NO_DATA}\" goes");
    }
}
