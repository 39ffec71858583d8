//! Training curves: a CSV with one row per iteration and a PNG of return, episode length,
//! tracking errors and throughput; and the comparison of methods over seeds (DSF-PO against
//! PPO: mean and spread of return and episode length per iteration).

use crate::trainer::CurveRow;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// The CSV text of `rows` (fixed columns, then the per-term columns of the first row).
pub fn csv(rows: &[CurveRow]) -> String {
    let mut s = String::from(
        "iteration,env_steps,wall_s,steps_per_s,mean_step_reward,mean_return,mean_episode_length,episodes,surrogate,value,entropy,kl,learning_rate,grad_norm,mean_std,collect_s,learn_s",
    );
    let names: Vec<String> = rows.first().map_or(Vec::new(), |r| {
        r.terms.iter().map(|t| t.0.clone()).collect()
    });
    for n in &names {
        let _ = write!(s, ",{n}");
    }
    s.push('\n');
    for r in rows {
        let u = &r.update;
        let _ = write!(
            s,
            "{},{},{:.2},{:.1},{:.6},{:.4},{:.1},{},{:.5},{:.5},{:.4},{:.5},{:.3e},{:.4},{:.4},{:.3},{:.3}",
            r.iteration,
            r.env_steps,
            r.wall_s,
            r.steps_per_s,
            r.mean_step_reward,
            r.mean_return,
            r.mean_episode_length,
            r.episodes,
            u.surrogate,
            u.value,
            u.entropy,
            u.kl,
            u.learning_rate,
            u.grad_norm,
            r.mean_std,
            r.collect_s,
            r.learn_s
        );
        for n in &names {
            let v = r.terms.iter().find(|t| &t.0 == n).map_or(f64::NAN, |t| t.1);
            let _ = write!(s, ",{v:.5}");
        }
        s.push('\n');
    }
    s
}

/// Where the curves' font is looked for (Debian's fonts-dejavu-core first, as the bench's
/// figures do).
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Register the first font found with plotters (once per process); whether one was.
fn register_font() -> bool {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *REGISTERED.get_or_init(|| {
        FONT_PATHS.iter().any(|path| {
            std::fs::read(path).is_ok_and(|bytes| {
                // plotters keeps fonts for the life of the process.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
            })
        })
    })
}

/// A panel's value axis over data from `lo` to `hi`: a flat curve gets a unit-high window
/// around it; no data, the unit interval.
fn y_range(lo: f64, hi: f64) -> (f64, f64) {
    match (lo.is_finite(), hi > lo) {
        (true, true) => (lo, hi),
        (true, false) => (lo - 0.5, lo + 0.5),
        _ => (0.0, 1.0),
    }
}

fn series(rows: &[CurveRow], f: impl Fn(&CurveRow) -> f64) -> Vec<(f64, f64)> {
    rows.iter()
        .map(|r| (r.env_steps as f64 / 1e6, f(r)))
        .filter(|p| p.1.is_finite())
        .collect()
}

fn term(r: &CurveRow, name: &str) -> f64 {
    r.terms
        .iter()
        .find(|t| t.0 == name)
        .map_or(f64::NAN, |t| t.1)
}

/// Draw the curves to `path` (PNG, 1200 × 800): a policy's return, episode length, tracking
/// error and speed, or the context estimator's error and R². Text needs DejaVu Sans where the bench's
/// figures find it; without the font the panels are drawn without labels.
pub fn draw(path: &Path, rows: &[CurveRow]) -> Result<(), String> {
    let root = BitMapBackend::new(path, (1200, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let panels = root.split_evenly((2, 2));
    let font = register_font();
    let estimator = rows
        .iter()
        .any(|r| r.terms.iter().any(|t| t.0 == "validation_mse"));
    let specs: [(&str, Vec<(f64, f64)>); 4] = if estimator {
        [
            (
                "validation MSE (fresh samples)",
                series(rows, |r| term(r, "validation_mse")),
            ),
            ("R² body velocity", series(rows, |r| term(r, "r2_velocity"))),
            ("R² ball state", series(rows, |r| term(r, "r2_ball"))),
            ("R² terrain type", series(rows, |r| term(r, "r2_terrain"))),
        ]
    } else {
        [
            ("mean return", series(rows, |r| r.mean_return)),
            (
                "episode length (steps)",
                series(rows, |r| r.mean_episode_length),
            ),
            (
                "tracking error lin (m/s)",
                series(rows, |r| term(r, "tracking_error_lin_m_s")),
            ),
            ("env steps/s", series(rows, |r| r.steps_per_s)),
        ]
    };
    for (area, (title, data)) in panels.iter().zip(specs) {
        let x_max = data.iter().map(|p| p.0).fold(1e-3, f64::max);
        let (lo, hi) = data
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.1), b.max(p.1))
            });
        let (lo, hi) = y_range(lo, hi);
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(55);
        if font {
            builder.caption(title, ("sans-serif", 20));
        }
        let mut chart = builder
            .build_cartesian_2d(0.0..x_max, lo..hi)
            .map_err(|e| e.to_string())?;
        if font {
            chart
                .configure_mesh()
                .x_desc("env steps (M)")
                .draw()
                .map_err(|e| e.to_string())?;
        }
        chart
            .draw_series(LineSeries::new(data, &BLUE))
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// One method's runs (one curve per seed).
#[derive(Clone, Debug)]
pub struct MethodRuns {
    /// The method's name (a legend entry).
    pub name: String,
    /// Each seed's curves.
    pub runs: Vec<Vec<CurveRow>>,
}

/// Per iteration over the seeds that finished episodes there: (iteration, mean, min, max).
fn band(runs: &[Vec<CurveRow>], f: impl Fn(&CurveRow) -> f64) -> Vec<(f64, f64, f64, f64)> {
    let longest = runs.iter().map(Vec::len).max().unwrap_or(0);
    (0..longest)
        .filter_map(|i| {
            let values: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.get(i).map(&f))
                .filter(|v| v.is_finite())
                .collect();
            if values.is_empty() {
                return None;
            }
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            Some(((i + 1) as f64, mean, lo, hi))
        })
        .collect()
}

/// Each seed's mean return over its last `tail` iterations with finished episodes (NaN for a
/// seed that finished none).
pub fn final_returns(runs: &[Vec<CurveRow>], tail: usize) -> Vec<f64> {
    runs.iter()
        .map(|r| {
            let finished: Vec<f64> = r
                .iter()
                .map(|row| row.mean_return)
                .filter(|v| v.is_finite())
                .collect();
            let last = &finished[finished.len().saturating_sub(tail)..];
            if last.is_empty() {
                return f64::NAN;
            }
            last.iter().sum::<f64>() / last.len() as f64
        })
        .collect()
}

/// A curve row's plotted value.
type Quantity = fn(&CurveRow) -> f64;

/// Draw the methods' mean return and mean episode length against iterations, each the mean
/// over seeds with the band from the lowest to the highest seed (PNG, 1200 × 500).
pub fn draw_comparison(path: &Path, methods: &[MethodRuns]) -> Result<(), String> {
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let panels = root.split_evenly((1, 2));
    let font = register_font();
    let colours = [BLUE, RED, GREEN, MAGENTA];
    let quantities: [(&str, Quantity); 2] = [
        ("average total reward", |r| r.mean_return),
        ("average episode length (steps)", |r| r.mean_episode_length),
    ];
    for (area, (title, f)) in panels.iter().zip(quantities) {
        let bands: Vec<_> = methods.iter().map(|m| band(&m.runs, f)).collect();
        let points = bands.iter().flatten();
        let x_max = points.clone().map(|p| p.0).fold(1.0, f64::max);
        let lo = points.clone().map(|p| p.2).fold(f64::INFINITY, f64::min);
        let hi = points.map(|p| p.3).fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = y_range(lo, hi);
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(55);
        if font {
            builder.caption(title, ("sans-serif", 20));
        }
        let mut chart = builder
            .build_cartesian_2d(0.0..x_max, lo..hi)
            .map_err(|e| e.to_string())?;
        if font {
            chart
                .configure_mesh()
                .x_desc("iteration")
                .draw()
                .map_err(|e| e.to_string())?;
        }
        for ((method, band), colour) in methods.iter().zip(&bands).zip(colours.iter().cycle()) {
            let mut outline: Vec<(f64, f64)> = band.iter().map(|p| (p.0, p.3)).collect();
            outline.extend(band.iter().rev().map(|p| (p.0, p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(outline, colour.mix(0.2))))
                .map_err(|e| e.to_string())?;
            let line = chart
                .draw_series(LineSeries::new(band.iter().map(|p| (p.0, p.1)), colour))
                .map_err(|e| e.to_string())?;
            if font {
                let c = *colour;
                line.label(method.name.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c));
            }
        }
        if font {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}
