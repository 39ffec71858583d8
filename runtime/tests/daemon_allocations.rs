//! After start-up the daemon's IO, estimator, skill, high-level and telemetry jobs make no
//! heap allocation of their own; what tract allocates inside `run` is measured separately,
//! reported, and subtracted.
//!
//! The counting allocator (`dribble_onnx::CountingAllocator`, per-thread counts) is this test
//! binary's global allocator. The daemon loop runs on the test thread (the telemetry writer
//! has its own thread, whose allocations are not counted). The observer is called after every
//! IO period on the loop's thread, so the difference between two consecutive observer calls
//! is everything the loop did in one tick: the jobs released at that tick, the loop's own
//! bookkeeping and the physics step. Ticks release jobs in a fixed pattern (base tick 2 ms):
//! the IO job every tick, the estimator and skill jobs every 10th tick, the high-level and
//! telemetry jobs every 50th, so:
//!
//! `allocations(tick k) = [k % 10 == 0]·A_skill(active) + [k % 50 == 0]·A_high_level + R(k)`
//!
//! where `A_*` is tract's allocation count for one step of that skill's models (measured
//! here on the same packages and checked constant per call) and `R(k)` is what the daemon
//! itself allocated. The test asserts `R(k) = 0` for every tick after the first (Passive,
//! StandUp and Running alike), and that tract's per-step counts are constant.

mod fixtures;

use dribble_bench::run_sim_observed;
use dribble_hal::{JOINT_COUNT, RobotIo};
use dribble_hal_sim::SimRobot;
use dribble_onnx::{CountingAllocator, counting_active, thread_allocations};
use dribble_runtime::supervisor::Mode;
use dribble_skills::{Signals, Skill};
use std::ops::ControlFlow;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Ticks run (3.5 s).
const TICKS: usize = 1750;
/// The stop sequence after the duration: 0.5 s of damping and one passive period.
const STOP_TICKS: usize = 251;

/// tract's allocations per step of the skill in `dir` (sum over its models), after warm-up,
/// and the allocations of the whole `Skill::step` (which must be the same: the skill code
/// itself allocates nothing).
fn tract_allocations_per_step(dir: &std::path::Path) -> u64 {
    let mut skill = Skill::load(dir).unwrap();
    let mut robot = SimRobot::new(dribble_hal_sim::SimConfig::default()).unwrap();
    let mut signals = Signals::ZERO;
    signals.update_from_low_state(&robot.read_state().unwrap());
    signals.high_level_command = [0.3, -0.2, 0.5, 0.1, 0.2];
    for _ in 0..30 {
        skill.step(&signals).unwrap();
    }
    let mut per_step = None;
    for k in 0..50 {
        signals.joint_position_rad[k % JOINT_COUNT] += 0.01;
        let before = thread_allocations();
        skill.step(&signals).unwrap();
        let total = thread_allocations() - before;
        let tract: u64 = skill
            .models()
            .iter()
            .map(|m| m.stats().last_allocations)
            .sum();
        assert_eq!(total, tract, "{}: the skill code allocated", skill.name());
        assert_eq!(
            *per_step.get_or_insert(tract),
            tract,
            "{}: not constant",
            skill.name()
        );
    }
    per_step.unwrap()
}

#[test]
fn after_start_up_the_daemon_allocates_only_inside_tract() {
    assert!(counting_active());
    let packages = fixtures::bundled_packages();
    let names = ["dribble_1", "dribble_2", "loco_fast", "loco_rough"];
    let low: Vec<u64> = names
        .iter()
        .map(|n| tract_allocations_per_step(&packages.join(n)))
        .collect();
    let high = tract_allocations_per_step(&packages.join("high_level"));
    eprintln!("tract allocations per step: {names:?} {low:?}, high_level {high}");

    let dir = fixtures::scratch("allocations");
    let config = fixtures::config(packages, 6, TICKS as f64 * 0.002, dir.join("alloc.tlm"));
    // Per tick: allocations so far, mode, active skill. Reserved up front so recording
    // allocates nothing.
    let mut seen: Vec<(u64, u8, Option<usize>)> = Vec::with_capacity(TICKS + STOP_TICKS + 1);
    let summary = run_sim_observed(config, &mut |view| {
        seen.push((thread_allocations(), view.mode as u8, view.active_skill));
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(seen.len(), TICKS + STOP_TICKS);
    assert_eq!(summary.mode_at_stop, Mode::Running);
    assert_eq!(summary.final_mode, Mode::Passive);

    // Every tick after the first (tick 0 ends the start-up: it holds the first IO job, the
    // first estimator job and everything `run` did before the loop) is accounted for.
    let mut daemon_allocations = 0u64;
    let mut tract_total = 0u64;
    let mut io_only_ticks = 0;
    let mut skill_jobs = 0;
    let mut high_level_jobs = 0;
    for k in 1..seen.len() {
        let delta = seen[k].0 - seen[k - 1].0;
        let (mode, active) = (seen[k].1, seen[k].2);
        // The skill runs in Running from the release at 2.52 s (tick 1260; the first whose IO
        // snapshot is Running), the high level from the first release whose snapshot shows
        // StandUp (0.6 s, tick 300).
        // No skill or high-level job runs in the stop sequence (from tick TICKS on).
        let skill_ran = k.is_multiple_of(10) && mode == 2 && k >= 1260;
        let high_ran = k.is_multiple_of(50) && (300..TICKS).contains(&k);
        skill_jobs += usize::from(skill_ran);
        high_level_jobs += usize::from(high_ran);
        let expected_tract =
            if skill_ran { low[active.unwrap()] } else { 0 } + if high_ran { high } else { 0 };
        if !k.is_multiple_of(10) {
            io_only_ticks += 1;
        }
        assert_eq!(
            delta, expected_tract,
            "tick {k} (mode {mode}): {delta} allocations, tract accounts for {expected_tract}"
        );
        daemon_allocations += delta - expected_tract;
        tract_total += expected_tract;
    }
    eprintln!(
        "ticks 1..{}: daemon code {daemon_allocations} allocations, tract {tract_total} \
         ({skill_jobs} skill jobs, {high_level_jobs} high-level jobs); {io_only_ticks} IO-only \
         ticks allocated nothing",
        seen.len()
    );
    assert_eq!(daemon_allocations, 0);
    assert_eq!((skill_jobs, high_level_jobs, io_only_ticks), (49, 29, 1800));
}
