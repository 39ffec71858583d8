//! The real-time path allocates nothing: a counting global allocator watches push_detection and
//! step over 10 s of a rolling ball seen by both cameras, with latency, dropouts and outliers
//! (replays, gating, track restarts and buffer retirement all run).

mod common;

use common::{CameraSim, PERIOD_NS, SyntheticScene};
use dribble_estimators::evaluation::BallScene;
use dribble_estimators::{BallEstimator, BallEstimatorConfig};
use dribble_test_support::{CountingAllocator, allocations_during};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn push_detection_and_step_do_not_allocate() {
    let sim = CameraSim {
        dropout_probability: 0.3,
        outlier_probability: 0.1,
        latency_ns: 3 * PERIOD_NS,
        ..CameraSim::default()
    };
    // A ball rolling back and forth in front of the robot for 10 s.
    let path: common::BallPath = Box::new(|t: f64| {
        let x = 1.5 + 1.0 * (0.6 * t).sin();
        let y = 0.6 * (0.9 * t).cos();
        Some((
            [x, y, 0.0889],
            [0.6 * (0.6 * t).cos(), -0.54 * (0.9 * t).sin(), 0.0],
        ))
    });
    let mut scene = SyntheticScene::new(sim, 11, 10.0, path, Box::new(|t| (0.3 * t, 0.3)));
    // Detections and truths are produced outside the counted region.
    let mut periods = Vec::new();
    let mut arrived = Vec::new();
    let mut now = 0;
    while let Some(truth) = scene.advance(now, &mut arrived) {
        periods.push((now, truth, arrived.clone()));
        arrived.clear();
        now += PERIOD_NS;
    }
    let mut estimator = BallEstimator::new(BallEstimatorConfig::default()).unwrap();
    let mut seen = 0;
    // The counter sees an allocation on this thread...
    let (one, _) = allocations_during(|| std::hint::black_box(Box::new(1u64)));
    assert_eq!(one, 1);
    // ...and none in 10 s of perception (only this thread is counted: the harness's threads
    // allocate when they like).
    let (n, ()) = allocations_during(|| {
        for (now, truth, detections) in &periods {
            for d in detections {
                estimator.push_detection(d);
            }
            seen += usize::from(estimator.step(*now, &truth.motion).ball_seen);
        }
    });
    assert_eq!(n, 0);
    let counters = estimator.counters();
    assert_eq!(periods.len(), 501);
    assert!(seen > 350, "seen {seen}");
    assert!(
        counters.filter.gated_out > 10 && counters.filter.accepted > 150,
        "{counters:?}"
    );
}
