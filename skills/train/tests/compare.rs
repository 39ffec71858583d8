//! `dribble-train --compare`: methods' runs over seeds drawn as mean and spread, with each
//! method's final return summarised per seed.

use dribble_train::run::compare;
use dribble_train::trainer::{CheckpointMeta, CurveRow};
use std::path::Path;

/// A run folder whose curves rise linearly to `end` over 20 iterations (every third without
/// finished episodes, as a high level's iterations can be).
fn run(dir: &Path, end: f64) {
    std::fs::create_dir_all(dir).unwrap();
    let curves = (1..=20)
        .map(|i| CurveRow {
            iteration: i,
            mean_return: if i % 3 == 0 {
                f64::NAN
            } else {
                end * i as f64 / 20.0
            },
            mean_episode_length: 10.0 * i as f64,
            ..CurveRow::default()
        })
        .collect();
    let meta = CheckpointMeta {
        iteration: 20,
        env_steps: 0,
        wall_s: 0.0,
        learning_rate: 1e-3,
        adam_steps: 0,
        curves,
    };
    std::fs::write(
        dir.join("checkpoint.json"),
        serde_json::to_string(&meta).unwrap(),
    )
    .unwrap();
}

#[test]
fn two_methods_over_three_seeds_are_drawn_and_summarised() {
    let dir = dribble_test_support::scratch("train-compare");
    let mut specs = Vec::new();
    for (method, ends) in [("dsf_po", [10.0, 12.0, 14.0]), ("ppo", [6.0, 8.0, 7.0])] {
        let dirs: Vec<String> = ends
            .iter()
            .enumerate()
            .map(|(seed, &end)| {
                let d = dir.join(format!("{method}{seed}"));
                run(&d, end);
                d.display().to_string()
            })
            .collect();
        specs.push(format!("{method}={}", dirs.join(",")));
    }
    let figure = dir.join("comparison.png");
    let summary = compare(&specs, &figure).unwrap();
    let png = std::fs::read(&figure).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let size = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
    assert_eq!((size(16), size(20)), (1200, 500));
    // The last 10 iterations with episodes are 7, 8, 10, 11, 13, 14, 16, 17, 19 and 20: mean
    // i = 13.5, so a run ending at E scores E · 13.5 / 20.
    let f = |e: f64| e * 13.5 / 20.0;
    let dsf = format!(
        "dsf_po: final return {:.3} over 3 of 3 seeds (lowest {:.3}, highest {:.3})",
        f(12.0),
        f(10.0),
        f(14.0)
    );
    assert!(summary.contains(&dsf), "{summary}\nwanted {dsf}");
    assert!(summary.contains(&format!(
        "ppo: final return {:.3} over 3 of 3 seeds",
        f(7.0)
    )));
    let err = compare(&["nonsense".to_string()], &figure)
        .unwrap_err()
        .to_string();
    assert!(err.contains("NAME=DIR"), "{err}");
}
