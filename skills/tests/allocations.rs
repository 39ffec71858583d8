//! Observation building and decoding allocate nothing; tract's own allocations per step are
//! reported separately and are constant across 10,000 steps.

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

/// Steps `skill` `steps` times with a changing state; returns (allocations outside tract,
/// tract allocations per step).
fn run(skill: &mut Skill, steps: usize) -> (u64, Vec<u64>) {
    let mut signals = Signals::ZERO;
    let mut outside = 0;
    let mut tract = Vec::with_capacity(steps);
    for step in 0..steps {
        let before = thread_allocations();
        signals.joint_velocity_rad_s[step % 12] = (step as f32 * 0.01).sin();
        signals.ball_position_m[0] = 0.3 + (step as f32 * 0.02).cos() * 0.1;
        let output = skill.step(&signals).unwrap();
        if let SkillOutput::Action(action) = output {
            let raw = action.raw_sdk;
            signals.push_action(&raw);
        } else if let SkillOutput::HighLevel(decision) = output {
            signals.high_level_command = decision.command;
        }
        let total = thread_allocations() - before;
        let inside: u64 = skill
            .models()
            .iter()
            .map(|m| m.stats().last_allocations)
            .sum();
        outside += total - inside;
        tract.push(inside);
    }
    (outside, tract)
}

#[test]
fn observation_plan_alone_allocates_nothing() {
    assert!(counting_active());
    let mut skill = load("loco_rough");
    let mut plan = skill.plan().clone();
    let signals = Signals::ZERO;
    let before = thread_allocations();
    for _ in 0..1000 {
        plan.step(&signals);
    }
    plan.reset();
    assert_eq!(thread_allocations() - before, 0);
    // Keep the skill alive to show the clone is independent.
    skill.reset();
}

#[test]
fn skill_steps_allocate_only_inside_tract_and_constantly() {
    assert!(counting_active());
    for name in ["dribble_1", "loco_fast", "high_level"] {
        let mut skill = load(name);
        run(&mut skill, 3); // warm-up: tract sizes its scratch space on the first calls
        let (outside, tract) = run(&mut skill, 10_000);
        assert_eq!(
            outside, 0,
            "{name}: observation build or decoding allocated"
        );
        let first = tract[0];
        assert!(
            tract.iter().all(|&n| n == first),
            "{name}: tract allocations vary between {} and {}",
            tract.iter().min().unwrap(),
            tract.iter().max().unwrap()
        );
        println!("{name}: tract allocations per step {first} (constant over 10,000 steps)");
    }
}
