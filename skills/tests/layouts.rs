//! The manifests express the published layouts: the observation vectors are compared element by
//! element against values computed by hand from a known robot state.

use dribble_skills::manifest::Manifest;
use dribble_skills::{JointMap, ObservationPlan, Signals, Skill, SkillOutput};
use std::f32::consts::PI;
use std::path::{Path, PathBuf};

fn package(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("placeholders")
        .join(name)
}

/// Isaac Gym index k reads SDK joint P[k] (walk-these-ways `joint_idxs`).
const P: [usize; 12] = [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8];
/// Default pose in SDK order (FR, FL, RR, RL).
const DEFAULT_SDK: [f32; 12] = [
    -0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5,
];

fn known_state() -> Signals {
    let mut s = Signals::ZERO;
    s.joint_position_rad = core::array::from_fn(|i| DEFAULT_SDK[i] + 0.01 * (i as f32 + 1.0));
    s.joint_velocity_rad_s = core::array::from_fn(|i| 0.5 * (i as f32 + 1.0) - 3.0);
    s.last_action = core::array::from_fn(|i| 0.1 * i as f32 - 0.5);
    s.previous_action = core::array::from_fn(|i| -0.05 * i as f32);
    s.projected_gravity = [0.1, -0.2, -0.97];
    s.yaw_rad = [0.7];
    s.ball_position_m = [0.4, -0.15, 0.09];
    s.high_level_command = [0.8, -0.3, 1.2, 0.1, -0.5];
    s.user_command = [1.0, 0.2, 0.3];
    s
}

/// The 48 proprioceptive elements every legged_gym layout shares, in Isaac order.
fn proprio(s: &Signals, out: &mut Vec<f32>, with_previous: bool) {
    // q - default: the state puts joint j at default + 0.01 (j + 1).
    out.extend(P.iter().map(|&j| 0.01 * (j as f32 + 1.0)));
    out.extend(P.iter().map(|&j| s.joint_velocity_rad_s[j] * 0.05));
    out.extend(P.iter().map(|&j| s.last_action[j]));
    if with_previous {
        out.extend(P.iter().map(|&j| s.previous_action[j]));
    }
}

/// Trot clock after `steps` at 3 Hz / 50 Hz: FL and RR half a cycle from FR and RL.
fn clock(steps: usize) -> [f32; 4] {
    let g = (steps as f64 * 3.0 / 50.0).rem_euclid(1.0) as f32;
    let s = |p: f32| (2.0 * PI * p).sin();
    [s(g + 0.5), s(g), s(g), s(g + 0.5)]
}

fn assert_elements(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= 1e-5, "{what}[{i}]: built {g}, by hand {w}");
    }
}

fn plan_for(name: &str) -> (Manifest, ObservationPlan) {
    let manifest = Manifest::load(&package(name).join("skill.toml")).unwrap();
    let map = JointMap::by_name(
        &manifest.joints.as_ref().unwrap().policy_order,
        dribble_hal::RobotKind::Go2.spec(),
    )
    .unwrap();
    let plan = ObservationPlan::compile(&manifest, Some(&map)).unwrap();
    (manifest, plan)
}

fn dribblebot_frame(s: &Signals, steps: usize) -> Vec<f32> {
    let mut f = Vec::new();
    // The ball in the body frame with z forced to 0, as DribbleBot observes it.
    f.extend_from_slice(&[s.ball_position_m[0], s.ball_position_m[1], 0.0]);
    f.extend_from_slice(&s.projected_gravity);
    // 15 commands × commands_scale: ball vx, vy (×2), yaw rate 0 (×0.25), body height 0 (×2),
    // frequency 3, phase 0.5, offset 0, bound 0, duration 0.5, footswing 0.09 (×0.15),
    // pitch 0 (×0.3), roll 0 (×0.3), stance width 0, stance length 0, aux 0 (DribbleBot's
    // training ranges for stance are [0, 0.1]).
    f.extend_from_slice(&[s.high_level_command[0] * 2.0, s.high_level_command[1] * 2.0]);
    f.extend_from_slice(&[
        0.0,
        0.0,
        3.0,
        0.5,
        0.0,
        0.0,
        0.5,
        0.09 * 0.15,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ]);
    proprio(s, &mut f, true);
    f.extend_from_slice(&clock(steps));
    f.push(s.yaw_rad[0]);
    f.push((steps as f32 * 3.0 / 50.0).rem_euclid(1.0));
    f
}

#[test]
fn dribblebot_layout_75_per_step_15_frames_oldest_first_zeros_on_reset() {
    let (manifest, mut plan) = plan_for("dribble_1");
    assert_eq!(manifest.frame_len(), 75);
    assert_eq!(plan.history_len(), 15);
    let first = known_state();
    plan.step(&first);
    let want1 = dribblebot_frame(&first, 1);
    assert_eq!(want1.len(), 75);
    assert_elements(plan.frame(), &want1, "frame");
    let history = plan.history();
    assert_eq!(history.len(), 1125);
    assert!(
        history[..14 * 75].iter().all(|&v| v == 0.0),
        "zeros on reset"
    );
    assert_elements(&history[14 * 75..], &want1, "newest frame");

    let mut second = first;
    second.ball_position_m = [0.5, 0.0, 0.09];
    plan.step(&second);
    let want2 = dribblebot_frame(&second, 2);
    let history = plan.history();
    assert!(history[..13 * 75].iter().all(|&v| v == 0.0));
    assert_elements(
        &history[13 * 75..14 * 75],
        &want1,
        "oldest-first: previous frame",
    );
    assert_elements(&history[14 * 75..], &want2, "oldest-first: newest frame");

    plan.reset();
    plan.step(&second);
    assert!(plan.history()[..14 * 75].iter().all(|&v| v == 0.0));
    assert_elements(
        &plan.history()[14 * 75..],
        &dribblebot_frame(&second, 1),
        "after reset",
    );
}

#[test]
fn dribblebot_adaptation_module_is_appended_and_actions_decode_with_hip_scale() {
    let mut skill = Skill::load(&package("dribble_1")).unwrap();
    let s = known_state();
    let SkillOutput::Action(action) = skill.step(&s).unwrap() else {
        panic!("a dribble skill outputs an action")
    };
    let action = *action;
    let history: Vec<f32> = skill.plan().history().to_vec();
    assert_eq!(
        skill.model_input(0),
        &history[..],
        "adaptation module reads the 1125 history"
    );
    let latent = skill.models()[0].output(0).to_vec();
    assert_eq!(latent.len(), 6);
    let body_input = skill.model_input(1);
    assert_eq!(body_input.len(), 1131);
    assert_eq!(&body_input[..1125], &history[..]);
    assert_eq!(
        &body_input[1125..],
        &latent[..],
        "latent appended after the history"
    );
    // Decoding: q = default + scale · clip(a), scale 0.25, hips 0.125, into SDK order.
    let raw = skill.models()[1].output(0).to_vec();
    for k in 0..12 {
        let scale = if k % 3 == 0 { 0.125 } else { 0.25 };
        let sdk = P[k];
        let want = DEFAULT_SDK[sdk] as f64 + f64::from(scale * raw[k].clamp(-10.0, 10.0));
        assert!(
            (action.position_rad[sdk] - want).abs() < 1e-6,
            "joint {sdk}"
        );
        assert_eq!(action.raw_sdk[sdk], raw[k]);
        assert_eq!(action.kp_nm_rad[sdk], 20.0);
        assert_eq!(action.kd_nm_s_rad[sdk], 0.5);
        // Placeholder weights stay within a few hundredths of a radian.
        assert!(
            (action.position_rad[sdk] - DEFAULT_SDK[sdk] as f64).abs() < 0.05,
            "{raw:?}"
        );
    }
}

#[test]
fn action_decoder_maps_policy_order_to_sdk_by_name() {
    let manifest = Manifest::load(&package("loco_rough").join("skill.toml")).unwrap();
    let joints = manifest.joints.as_ref().unwrap();
    let map = JointMap::by_name(&joints.policy_order, dribble_hal::RobotKind::Go2.spec()).unwrap();
    let default: [f64; 12] =
        core::array::from_fn(|k| joints.default_position_rad[&joints.policy_order[k]]);
    let decoder = dribble_skills::ActionDecoder::new(
        manifest.action.as_ref().unwrap(),
        map,
        &joints.policy_order,
        &default,
    );
    let policy: Vec<f32> = (0..12).map(|k| 0.1 * (k as f32 + 1.0)).collect();
    let mut out = dribble_skills::JointAction::ZERO;
    decoder.decode(&policy, &mut out).unwrap();
    // SDK joint 0 is FR_hip = policy 3 (a hip: 0.125 · 0.4); SDK 4 is FL_thigh = policy 1.
    assert!((out.position_rad[0] - (-0.1 + 0.125 * 0.4f32 as f64)).abs() < 1e-6);
    assert!((out.position_rad[4] - (0.8 + f64::from(0.25 * 0.2f32))).abs() < 1e-6);
    // SDK joint j holds policy element P[j] (P is its own inverse): policy elements 4,5,6,1,2,3,…
    let want: [f32; 12] = core::array::from_fn(|j| policy[P[j]]);
    assert_eq!(out.raw_sdk, want);
    assert_eq!(out.raw_sdk[0], policy[3]);
    assert_eq!(out.raw_sdk[9], policy[6]);
    assert_eq!(out.kp_nm_rad, [40.0; 12]);
    assert_eq!(out.kd_nm_s_rad, [1.0; 12]);
    let mut nan = policy.clone();
    nan[7] = f32::NAN;
    assert_eq!(decoder.decode(&nan, &mut out), Err(7));
}

#[test]
fn walk_these_ways_layout_70_per_step_30_frames() {
    let (manifest, mut plan) = plan_for("loco_fast");
    assert_eq!(manifest.frame_len(), 70);
    assert_eq!(plan.history_len(), 30);
    let s = known_state();
    plan.step(&s);
    plan.step(&s);
    plan.step(&s);
    let mut want = Vec::new();
    want.extend_from_slice(&s.projected_gravity);
    // body vx, vy (×2), yaw rate (×0.25) from command dims 2–4, then the 12 gait commands.
    want.extend_from_slice(&[1.2 * 2.0, 0.1 * 2.0, -0.5 * 0.25]);
    want.extend_from_slice(&[
        0.0,
        3.0,
        0.5,
        0.0,
        0.0,
        0.5,
        0.09 * 0.15,
        0.0,
        0.0,
        0.25,
        0.45,
        0.0,
    ]);
    proprio(&s, &mut want, true);
    want.extend_from_slice(&clock(3));
    assert_eq!(want.len(), 70);
    assert_elements(plan.frame(), &want, "frame");
    let history = plan.history();
    assert_eq!(history.len(), 2100);
    assert!(history[..27 * 70].iter().all(|&v| v == 0.0));
    assert_elements(&history[29 * 70..], &want, "newest last");
    let mut at_two = want.clone();
    at_two[66..70].copy_from_slice(&clock(2));
    assert_elements(&history[28 * 70..29 * 70], &at_two, "one step older");
}

#[test]
fn paper_high_level_actor_layout_and_decoding() {
    let mut skill = Skill::load(&package("high_level")).unwrap();
    let s = known_state();
    let decision = match skill.step(&s).unwrap() {
        SkillOutput::HighLevel(d) => *d,
        _ => panic!("high level outputs a decision"),
    };
    let mut frame = Vec::new();
    frame.extend_from_slice(&s.projected_gravity);
    proprio(&s, &mut frame, false);
    frame.push(s.yaw_rad[0]);
    frame.extend_from_slice(&s.ball_position_m);
    frame.extend_from_slice(&s.user_command[..2]);
    assert_eq!(frame.len(), 45);
    assert_elements(skill.plan().frame(), &frame, "high-level frame");
    // The estimator reads 5 frames, all repeats of the first after a reset.
    let estimator_input = skill.model_input(0);
    assert_eq!(estimator_input.len(), 225);
    for k in 0..5 {
        assert_elements(
            &estimator_input[k * 45..(k + 1) * 45],
            &frame,
            "repeat fill",
        );
    }
    // The actor reads the newest frame and z.
    let z = skill.models()[0].output(0).to_vec();
    let actor_input = skill.model_input(1);
    assert_eq!(actor_input.len(), 53);
    assert_elements(&actor_input[..45], &frame, "actor frame");
    assert_eq!(&actor_input[45..], &z[..]);
    // Decoding: probabilities as output, argmax, command = tanh · scale.
    let probs = skill.models()[1].output(0).to_vec();
    let command = skill.models()[1].output(1).to_vec();
    assert_eq!(decision.skill_count, 4);
    assert_elements(&decision.probabilities[..4], &probs, "probabilities");
    let best = (0..4).fold(0, |b, i| if probs[i] > probs[b] { i } else { b });
    assert_eq!(decision.skill_index, best);
    let scale = [1.5, 1.0, 1.5, 0.6, 1.0];
    let want: Vec<f32> = command.iter().zip(scale).map(|(c, s)| c * s).collect();
    assert_elements(&decision.command, &want, "command");
    assert_eq!(skill.skill_name(2), Some("loco_fast"));
}

#[test]
fn seeded_sampling_repeats_and_argmax_of_logits() {
    use dribble_skills::manifest::{DistributionKind, HighLevel, Selection};
    let config = |kind, selection| HighLevel {
        distribution: "a.p".into(),
        distribution_kind: kind,
        command: "a.c".into(),
        command_scale: [1.0, 2.0, 3.0, 4.0, 5.0],
        skills: vec!["a".into(), "b".into(), "c".into(), "d".into()],
        selection,
        seed: 42,
    };
    let mut out = dribble_skills::HighLevelDecision::NONE;
    let mut argmax =
        dribble_skills::HighLevelDecoder::new(&config(DistributionKind::Logits, Selection::Argmax));
    argmax
        .decode(&[0.0, 2.0, 1.0, -1.0], &[0.5; 5], &mut out)
        .unwrap();
    assert_eq!(out.skill_index, 1);
    let e: Vec<f32> = [0.0f32, 2.0, 1.0, -1.0]
        .iter()
        .map(|v| (v - 2.0).exp())
        .collect();
    let sum: f32 = e.iter().sum();
    assert_elements(
        &out.probabilities[..4],
        &e.iter().map(|v| v / sum).collect::<Vec<_>>(),
        "softmax",
    );
    assert_eq!(out.command, [0.5, 1.0, 1.5, 2.0, 2.5]);
    let draws = |seed| {
        let mut out = dribble_skills::HighLevelDecision::NONE;
        let mut d = dribble_skills::HighLevelDecoder::new(&config(
            DistributionKind::Probabilities,
            Selection::Sample,
        ));
        d.reseed(seed);
        let mut counts = [0usize; 4];
        let mut seq = Vec::new();
        for _ in 0..1000 {
            d.decode(&[0.1, 0.2, 0.3, 0.4], &[0.0; 5], &mut out)
                .unwrap();
            counts[out.skill_index] += 1;
            seq.push(out.skill_index);
        }
        (counts, seq)
    };
    let (counts, a) = draws(7);
    assert_eq!(draws(7).1, a, "same seed, same draws");
    assert_ne!(draws(8).1, a);
    // Frequencies follow the probabilities (±5 % of 1000).
    for (c, p) in counts.iter().zip([100, 200, 300, 400]) {
        assert!((*c as i64 - p).abs() < 50, "{counts:?}");
    }
}

#[test]
fn bundled_packages_are_reproducible_and_load_together() {
    let dir = dribble_test_support::scratch("skills-bundled");
    dribble_skills::bundled::write_go2_packages(&dir).unwrap();
    for name in [
        "high_level",
        "dribble_1",
        "dribble_2",
        "loco_fast",
        "loco_rough",
    ] {
        for entry in std::fs::read_dir(package(name)).unwrap() {
            let path = entry.unwrap().path();
            let file = path.file_name().unwrap();
            let regenerated = std::fs::read(dir.join(name).join(file))
                .unwrap_or_else(|_| panic!("{} is not generated", path.display()));
            assert!(
                std::fs::read(&path).unwrap() == regenerated,
                "{} differs from the generator: rerun `dribble-rt placeholders skills/placeholders`",
                path.display()
            );
        }
    }
    let registry = dribble_skills::Registry::load(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("placeholders")
            .as_path(),
        dribble_hal::RobotKind::Go2,
    )
    .unwrap();
    let names: Vec<&str> = registry.skills().iter().map(|s| s.name()).collect();
    assert_eq!(
        names,
        [
            "dribble_1",
            "dribble_2",
            "high_level",
            "loco_fast",
            "loco_rough"
        ]
    );
    assert_eq!(
        registry
            .get("loco_rough")
            .unwrap()
            .manifest()
            .action
            .as_ref()
            .unwrap()
            .kp,
        40.0
    );
    assert_eq!(registry.get("dribble_2").unwrap().command_dims(), [0, 1]);
    assert_eq!(registry.get("loco_fast").unwrap().command_dims(), [2, 3, 4]);
}

/// `command_slice_heading` turns the world-frame ball command into the heading frame by −yaw:
/// the bundled dribble_1 manifest with its command term switched over, at yaw 0.7 and π/2, and
/// refused with a command of other than two dims.
#[test]
fn command_slice_heading_is_the_command_turned_by_minus_yaw() {
    let path = package("dribble_1").join("skill.toml");
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "signal = \"command_slice\"",
        "signal = \"command_slice_heading\"",
    );
    let manifest = Manifest::parse(&path, &text).unwrap();
    let map = JointMap::by_name(
        &manifest.joints.as_ref().unwrap().policy_order,
        dribble_hal::RobotKind::Go2.spec(),
    )
    .unwrap();
    let mut plan = ObservationPlan::compile(&manifest, Some(&map)).unwrap();
    let (_, mut original) = plan_for("dribble_1");
    assert_eq!(plan.frame_len(), original.frame_len());
    for yaw in [0.7f32, PI / 2.0] {
        let mut s = known_state();
        s.yaw_rad = [yaw];
        plan.step(&s);
        original.step(&s);
        let [vx, vy] = [s.high_level_command[0], s.high_level_command[1]];
        // The command sits after the ball (3) and gravity (3), scaled by 2.
        let want = [
            2.0 * (yaw.cos() * vx + yaw.sin() * vy),
            2.0 * (-yaw.sin() * vx + yaw.cos() * vy),
        ];
        assert_elements(&plan.frame()[6..8], &want, "heading-frame command");
        // Everything else is the original layout's.
        assert_elements(
            &plan.frame()[..6],
            &original.frame()[..6],
            "before the command",
        );
        assert_elements(
            &plan.frame()[8..],
            &original.frame()[8..],
            "after the command",
        );
    }
    // At yaw π/2 a command along world +x is the body's right: (0, −1) before scaling.
    let mut s = known_state();
    s.yaw_rad = [PI / 2.0];
    s.high_level_command[..2].copy_from_slice(&[1.0, 0.0]);
    plan.step(&s);
    assert_elements(&plan.frame()[6..8], &[0.0, -2.0], "world +x at yaw π/2");

    let three = text.replace("dims = [0, 1]", "dims = [0, 1, 2]");
    let err = Manifest::parse(&path, &three).unwrap_err().to_string();
    assert!(err.contains("command_slice_heading"), "{err}");
}
