//! The main scenario, synthetic: the robot stands, the ball rolls past at 0.5–1.5 m/s
//! from 3 m in to 0.3 m, default detector noise, 30 % dropouts, two skill periods of latency.
//! The fused filter, each range model alone and the hold-last-value baseline run side by side
//! on the same detections through `evaluation::run_scene` (the runner the MuJoCo bench reuses).
//!
//! `cargo test -p dribble-estimators --test scenario -- --nocapture` prints the table.

mod common;

use common::{CameraSim, Draws, PERIOD_NS, SyntheticScene};
use dribble_estimators::evaluation::{
    BallTracker, HoldLastValue, TrackingErrors, format_breakdown, format_ratios, format_table,
    missed_targets, run_scene,
};
use dribble_estimators::{BallEstimator, BallEstimatorConfig, RangeModels};

const RADIUS: f64 = 0.0889;
/// Rolling resistance of the synthetic floor: a constant deceleration (not the filter's
/// exponential decay), so the filter faces a model mismatch as it would on the robot.
const DECELERATION_M_S2: f64 = 0.04;

/// A ball starting 3 m away within ±0.6 rad of the robot's heading, rolling straight at
/// `speed` past the robot, the scene ending at its closest approach 0.3 m from the base origin.
fn pass_by(draws: &mut Draws) -> (common::BallPath, f64) {
    let closest = 0.3;
    let start_bearing = draws.uniform_in(-0.6, 0.6);
    let side = if draws.uniform() < 0.5 { 1.0 } else { -1.0 };
    let speed = draws.uniform_in(0.5, 1.5);
    let length = (3.0f64.powi(2) - closest * closest).sqrt();
    // The closest-approach point is perpendicular to the track, `side` of the start bearing.
    let offset = side * (length / closest).atan();
    let c = [
        closest * (start_bearing + offset).cos(),
        closest * (start_bearing + offset).sin(),
    ];
    let s = [3.0 * start_bearing.cos(), 3.0 * start_bearing.sin()];
    let dir = [(c[0] - s[0]) / length, (c[1] - s[1]) / length];
    // Time to cover `length` under constant deceleration.
    let end_speed = (speed * speed - 2.0 * DECELERATION_M_S2 * length).sqrt();
    let duration = (speed - end_speed) / DECELERATION_M_S2;
    let path: common::BallPath = Box::new(move |t: f64| {
        let t = t.min(duration);
        let travelled = speed * t - 0.5 * DECELERATION_M_S2 * t * t;
        let v = speed - DECELERATION_M_S2 * t;
        Some((
            [s[0] + travelled * dir[0], s[1] + travelled * dir[1], RADIUS],
            [v * dir[0], v * dir[1], 0.0],
        ))
    });
    (path, duration)
}

#[test]
fn main_scenario_meets_the_targets() {
    let sim = CameraSim {
        dropout_probability: 0.3,
        latency_ns: 2 * PERIOD_NS,
        ..CameraSim::default()
    };
    let names = [
        "fused filter",
        "diameter-only filter",
        "ground-only filter",
        "hold last value",
    ];
    let mut totals = [TrackingErrors::default(); 4];
    let mut draws = Draws::new(2024);
    for trial in 0..30u64 {
        let (path, duration) = pass_by(&mut draws);
        let mut scene =
            SyntheticScene::new(sim, 500 + trial, duration, path, Box::new(|_| (0.0, 0.0)));
        let config = |range_models| BallEstimatorConfig {
            range_models,
            ..BallEstimatorConfig::default()
        };
        let mut fused = BallEstimator::new(config(RangeModels::Both)).unwrap();
        let mut diameter = BallEstimator::new(config(RangeModels::DiameterOnly)).unwrap();
        let mut ground = BallEstimator::new(config(RangeModels::GroundPlaneOnly)).unwrap();
        let mut hold = HoldLastValue::new(BallEstimatorConfig::default());
        let mut trackers: [&mut dyn BallTracker; 4] =
            [&mut fused, &mut diameter, &mut ground, &mut hold];
        let errors = run_scene(&mut scene, &mut trackers, 0, PERIOD_NS);
        for (total, e) in totals.iter_mut().zip(&errors) {
            total.merge(e);
        }
    }
    let rows: Vec<(&str, TrackingErrors)> = names.iter().copied().zip(totals).collect();
    println!(
        "{}\n{}\n{}",
        format_table(&rows),
        format_ratios(&rows),
        format_breakdown(names[0], &totals[0])
    );
    let missed = missed_targets(&totals[0], &totals[3]);
    assert!(
        missed.is_empty(),
        "fused tracker misses targets: {missed:#?}"
    );
}
