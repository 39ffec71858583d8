//! `Skill::observe` keeps an inactive skill's history and gait clock exactly where stepping it
//! would have put them, without allocating; `Skill::adopt_history` hands a history over to a
//! new version with the same layout.

use dribble_onnx::{CountingAllocator, counting_active, thread_allocations};
use dribble_skills::{Signals, Skill, SkillOutput};
use std::path::Path;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn load(name: &str) -> Skill {
    Skill::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("placeholders")
            .join(name),
    )
    .unwrap()
}

/// Period `k`'s signals: every runtime signal moves, so a frame out of place would show.
fn signals_at(k: usize) -> Signals {
    let t = k as f32;
    let mut s = Signals::ZERO;
    s.projected_gravity = [0.01 * (t * 0.3).sin(), -0.02 * (t * 0.2).cos(), -0.999];
    s.base_angular_velocity_rad_s = [0.1 * (t * 0.5).sin(), 0.0, 0.05];
    s.joint_position_rad = core::array::from_fn(|j| 0.8 + 0.01 * (t + j as f32).sin());
    s.joint_velocity_rad_s = core::array::from_fn(|j| 0.3 * (0.7 * t + j as f32).cos());
    s.last_action = core::array::from_fn(|j| 0.02 * (t - j as f32).sin());
    s.previous_action = core::array::from_fn(|j| 0.02 * (t - 1.0 - j as f32).sin());
    s.yaw_rad = [0.01 * t];
    s.ball_position_m = [0.4 + 0.01 * t, -0.1 + 0.005 * t, 0.09];
    s.user_command = [0.5, -0.2, 0.1];
    s.high_level_command = [0.8, -0.3, 0.6, 0.1, -0.2 + 0.01 * t];
    s
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The output of a step, as bit patterns.
fn output_bits(out: SkillOutput<'_>) -> Vec<u32> {
    match out {
        SkillOutput::Action(a) => {
            let mut v = bits(&a.raw_sdk);
            v.extend(a.position_rad.iter().map(|q| (*q as f32).to_bits()));
            v
        }
        SkillOutput::HighLevel(d) => {
            let mut v = bits(&d.probabilities);
            v.extend(bits(&d.command));
            v.push(d.skill_index as u32);
            v
        }
        SkillOutput::Estimate(e) => bits(e),
    }
}

#[test]
fn observing_k_periods_then_stepping_equals_stepping_k_plus_one() {
    assert!(counting_active());
    // dribble_1: zeros on reset, 15 frames, clock; loco_fast: 30 frames, clock; high_level:
    // repeat on reset, 5 frames, no clock.
    for name in ["dribble_1", "loco_fast", "high_level"] {
        for k in [1, 4, 17, 40] {
            let mut observed = load(name);
            let mut stepped = load(name);
            let mut allocations = 0;
            for i in 0..k {
                let s = signals_at(i);
                let before = thread_allocations();
                observed.observe(&s);
                allocations += thread_allocations() - before;
                stepped.step(&s).unwrap();
            }
            assert_eq!(allocations, 0, "{name}: observe allocated");
            let s = signals_at(k);
            let a = output_bits(observed.step(&s).unwrap());
            let b = output_bits(stepped.step(&s).unwrap());
            assert_eq!(a, b, "{name}, k = {k}: outputs differ");
            assert_eq!(
                bits(observed.plan().history()),
                bits(stepped.plan().history()),
                "{name}, k = {k}: history"
            );
            assert_eq!(
                bits(observed.plan().frame()),
                bits(stepped.plan().frame()),
                "{name}, k = {k}: newest frame"
            );
            for m in 0..observed.models().len() {
                assert_eq!(
                    bits(observed.model_input(m)),
                    bits(stepped.model_input(m)),
                    "{name}, k = {k}: model {m} input"
                );
            }
            assert_eq!(
                observed.plan().clock().map(|c| c.phase.to_bits()),
                stepped.plan().clock().map(|c| c.phase.to_bits()),
                "{name}, k = {k}: gait phase"
            );
        }
    }
}

#[test]
fn observe_allocates_nothing_over_many_periods() {
    assert!(counting_active());
    let mut skill = load("loco_rough");
    let signals: Vec<Signals> = (0..64).map(signals_at).collect();
    let before = thread_allocations();
    let started = std::time::Instant::now();
    for i in 0..10_000 {
        skill.observe(&signals[i % signals.len()]);
    }
    let per_call_ns = started.elapsed().as_nanos() / 10_000;
    assert_eq!(thread_allocations() - before, 0);
    println!("loco_rough observe (70 × 30 history): {per_call_ns} ns per period, 0 allocations");
    // 10,000 periods at 3 Hz / 50 Hz: phase 0.06 · 10,000 mod 1 (f64 rounding aside).
    let phase = skill.plan().clock().unwrap().phase;
    assert!(!(1e-6..=1.0 - 1e-6).contains(&phase), "phase {phase}");
}

#[test]
fn a_new_version_adopts_the_history_of_the_same_layout_only() {
    let mut running = load("dribble_1");
    for i in 0..9 {
        running.step(&signals_at(i)).unwrap();
    }
    let mut new_version = load("dribble_1");
    let before = thread_allocations();
    assert!(new_version.adopt_history(&running));
    assert_eq!(thread_allocations() - before, 0, "adopt_history allocated");
    let s = signals_at(9);
    let a = output_bits(running.step(&s).unwrap());
    let b = output_bits(new_version.step(&s).unwrap());
    assert_eq!(a, b, "a same-weights version continues bit for bit");
    // dribble_2 shares DribbleBot's layout; loco_fast does not.
    assert!(load("dribble_2").adopt_history(&running));
    let mut loco = load("loco_fast");
    assert!(!loco.adopt_history(&running));
    assert_eq!(
        loco.plan().history().iter().filter(|&&x| x != 0.0).count(),
        0
    );
}
