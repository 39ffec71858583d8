//! DribbleBot's public Go1 policy (skills/go1/dribblebot) from the command line, as a user
//! runs it: one skill with a fixed command and no high level, in `run` and in `eval`.

use dribble_estimators::{BodyEstimator, BodyEstimatorConfig};
use dribble_hal::robot::GO1;
use dribble_runtime::telemetry::read_log_file;
use dribble_test_support::scratch;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn go1_skills() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/go1")
}

fn dribble_rt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(args)
        .output()
        .expect("dribble-rt runs")
}

#[test]
fn the_go1_dribbles_the_ball_with_a_fixed_skill_and_command() {
    let skills = go1_skills();
    let dir = scratch("go1");
    let log = dir.join("run.tlm");
    let output = dribble_rt(&[
        "run",
        "--telemetry",
        log.to_str().unwrap(),
        "--robot",
        "go1",
        "--terrain",
        "flat",
        "--skills",
        skills.to_str().unwrap(),
        "--skill",
        "dribblebot",
        "--command",
        "1.0,0.0",
        "--duration",
        "10",
        "--seed",
        "1",
        "--json",
    ]);
    let summary: Value = serde_json::from_str(&dribble_test_support::stdout_of_success(&output))
        .expect("JSON summary");
    assert_eq!(summary["mode_at_stop"], "Running", "{summary}");
    assert_eq!(summary["skill_usage"][0]["skill"], "dribblebot");
    // 7.5 s of Running: 375 skill steps at 50 Hz.
    let steps = summary["skill_usage"][0]["invocations"].as_u64().unwrap();
    assert!((370..=380).contains(&steps), "{steps} skill steps");
    let truth = &summary["ground_truth"];
    let base = truth["distance_travelled_m"].as_f64().unwrap();
    let ball = truth["ball_distance_travelled_m"].as_f64().unwrap();
    let lowest = truth["min_base_height_running_m"].as_f64().unwrap();
    eprintln!("base {base:.2} m, ball {ball:.2} m, lowest base {lowest:.3} m");
    // Dribbling at about 0.8 m/s: the ball and the robot both travel metres, upright.
    assert!(ball > 3.0 && base > 3.0, "ball {ball} m, base {base} m");
    assert!(lowest > 0.2, "base dipped to {lowest} m");

    // The log carries the ground truth beside what the skill was fed.
    let records = read_log_file(&log).expect("log").records;
    let last = records.last().unwrap();
    assert!(last.truth.known && last.truth.has_ball);
    let end = truth["final_base_position_m"].as_array().unwrap();
    // The summary's final position is taken after the last period's physics.
    for (logged, summary) in last.truth.base_position_m.iter().zip(end) {
        assert!((logged - summary.as_f64().unwrap()).abs() < 0.01);
    }
    let running: Vec<_> = records.iter().filter(|r| r.mode == 2).collect();
    assert!(
        running
            .iter()
            .all(|r| r.estimate.high_level_command[..2] == [1.0, 0.0])
    );
    // The ball estimate (robot frame) against the truth rotated into the robot frame, where
    // the ball is seen: within a few decimetres on average.
    let errors: Vec<f64> = running
        .iter()
        .filter(|r| r.estimate.ball_seen)
        .map(|r| {
            let t = &r.truth;
            let d: [f64; 3] = core::array::from_fn(|k| t.ball_position_m[k] - t.base_position_m[k]);
            let local = dribble_hal_sim::rotate_inverse(t.base_quaternion_wxyz, d);
            let e = r.estimate.ball_position_base_m;
            (f64::from(e[0]) - local[0]).hypot(f64::from(e[1]) - local[1])
        })
        .collect();
    assert!(
        errors.len() > 1000,
        "{} periods with the ball seen",
        errors.len()
    );
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("ball estimate error vs truth: mean {mean:.3} m");
    assert!(mean < 0.3, "mean planar ball error {mean} m");

    // The body state estimator (what the unitree backend feeds the skills) on a trained gait:
    // the logged states, with the sim's sensor noise, replayed at 500 Hz against the truth,
    // scored in Running after 1 s of settling on flat ground (base height = base z).
    let mut body = BodyEstimator::new(&GO1, BodyEstimatorConfig::default());
    let scored_from_ns = running[0].stamp_ns + 1_000_000_000;
    let (mut velocity_sq, mut height_sq, mut speed_sum, mut n) = (0.0, 0.0, 0.0, 0.0);
    for r in &records {
        let e = body.update(&r.state, r.state.foot_contact.unwrap_or([true; 4]));
        if r.mode == 2 && r.stamp_ns >= scored_from_ns {
            let truth = r.truth.base_linear_velocity_m_s;
            velocity_sq += (0..3)
                .map(|k| (e.velocity_world_m_s[k] - truth[k]).powi(2))
                .sum::<f64>();
            height_sq += (e.base_height_m - r.truth.base_position_m[2]).powi(2);
            speed_sum += truth[0].hypot(truth[1]);
            n += 1.0;
        }
    }
    let (velocity_rmse, height_rmse) = ((velocity_sq / n).sqrt(), (height_sq / n).sqrt());
    eprintln!(
        "body estimator, DribbleBot walking: velocity RMSE {velocity_rmse:.3} m/s, height RMSE {:.1} mm (mean planar speed {:.2} m/s)",
        height_rmse * 1e3,
        speed_sum / n
    );
    assert!(velocity_rmse <= 0.1, "{velocity_rmse} m/s");
    assert!(height_rmse <= 0.02, "{height_rmse} m");
}

#[test]
fn a_fixed_skill_eval_runs_dribblebot_on_flat_ground() {
    let skills = go1_skills();
    let scratch = scratch("eval-go1");
    let out = scratch.join("eval");
    let output = dribble_rt(&[
        "eval",
        "--robot",
        "go1",
        "--skills",
        skills.to_str().unwrap(),
        "--skill",
        "dribblebot",
        "--command",
        "1.0,0.0",
        "--terrain",
        "flat",
        "--trials",
        "2",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    dribble_test_support::stdout_of_success(&output);
    let results: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["protocol"]["fixed_skill"]["skill"], "dribblebot");
    assert_eq!(results["skills"], serde_json::json!(["dribblebot"]));
    let flat = &results["terrains"][0];
    assert_eq!(flat["outcomes"]["success"], 2, "{flat}");
    assert_eq!(flat["paper_dribblebot_pct"], 100.0);
    for t in results["trials"].as_array().unwrap() {
        // The tile boundary is 2.5 m from the centre: reached in a few seconds.
        assert!(t["progress_m"].as_f64().unwrap() >= 2.2, "{t}");
        assert!(t["time_s"].as_f64().unwrap() < 10.0, "{t}");
    }
}

#[test]
fn fixed_skill_mistakes_are_named() {
    let skills = go1_skills();
    let skills = skills.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            "--robot",
            "go1",
            "--skills",
            skills,
            "--duration",
            "1",
        ];
        args.extend_from_slice(extra);
        let output = dribble_rt(&args);
        assert!(!output.status.success(), "{extra:?} succeeded");
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    let missing = run(&["--skill", "dribble_9", "--command", "1,0"]);
    assert!(
        missing.contains("fixed_skill.skill 'dribble_9' is not loaded"),
        "{missing}"
    );
    let short = run(&["--skill", "dribblebot", "--command", "1.0"]);
    assert!(
        short.contains("'dribblebot' takes 2 command values (dims [0, 1]), got 1"),
        "{short}"
    );
    let bad = run(&["--skill", "dribblebot", "--command", "1.0,fast"]);
    assert!(bad.contains("'fast' in --command"), "{bad}");
    let none = run(&[]);
    assert!(none.contains("no high_level package"), "{none}");
}
