//! The real-time path allocates nothing: a counting global allocator watches push_detection and
//! step over 10 s of a rolling ball seen by both cameras, with latency, dropouts and outliers
//! (replays, gating, track restarts and buffer retirement all run).

mod common;

use common::{CameraSim, PERIOD_NS, SyntheticScene};
use dribble_estimators::evaluation::BallScene;
use dribble_estimators::{BallEstimator, BallEstimatorConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

thread_local! {
    // Only the test's own thread is watched: the harness's threads allocate when they like.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn counting() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    COUNTING.with(|c| c.set(true));
    std::hint::black_box(Box::new(1u64));
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.swap(0, Ordering::SeqCst), 1);
    // ...and none in 10 s of perception.
    COUNTING.with(|c| c.set(true));
    for (now, truth, detections) in &periods {
        for d in detections {
            estimator.push_detection(d);
        }
        seen += usize::from(estimator.step(*now, &truth.motion).ball_seen);
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0);
    let counters = estimator.counters();
    assert_eq!(periods.len(), 501);
    assert!(seen > 350, "seen {seen}");
    assert!(
        counters.filter.gated_out > 10 && counters.filter.accepted > 150,
        "{counters:?}"
    );
}
