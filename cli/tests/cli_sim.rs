//! `dribble-rt sim` from the outside: the JSON summary, and clean failures on bad input.

use dribble_test_support::scratch;
use std::process::Command;

fn dribble_rt(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(args)
        .output()
        .expect("binary runs")
}

#[test]
fn sim_prints_a_json_summary() {
    let out = dribble_rt(&[
        "sim",
        "--robot",
        "go2",
        "--terrain",
        "course",
        "--controller",
        "stand",
        "--duration",
        "1",
        "--seed",
        "4",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    for key in [
        "min_base_height_m",
        "max_base_height_m",
        "final_base_height_m",
        "max_abs_roll_rad",
        "max_abs_pitch_rad",
        "final_ball_position_m",
        "simulated_s",
        "wall_s",
        "real_time_factor",
    ] {
        assert!(summary.get(key).is_some(), "summary has {key}: {summary}");
    }
    assert_eq!(summary["simulated_s"].as_f64(), Some(1.0));
    assert_eq!(summary["terrain"], "course");
}

#[test]
fn an_mjcf_missing_joints_fails_cleanly_naming_them() {
    let dir = scratch("cli-mjcf");
    let path = dir.join("missing-joints.xml");
    std::fs::write(
        &path,
        r#"<mujoco><worldbody><geom type="plane" size="5 5 0.1"/>
        <body name="base" pos="0 0 0.4"><freejoint/><geom type="box" size="0.2 0.05 0.05" mass="6"/></body>
        </worldbody></mujoco>"#,
    )
    .unwrap();
    let out = dribble_rt(&["sim", "--mjcf", path.to_str().unwrap(), "--duration", "0.1"]);
    std::fs::remove_file(&path).unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "non-zero exit, not a panic (101)"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(path.to_str().unwrap())
            && stderr.contains("FR_hip_joint")
            && stderr.contains("RL_calf_joint"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_missing_mjcf_file_fails_cleanly() {
    let out = dribble_rt(&["sim", "--mjcf", "/nonexistent/robot.xml"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/robot.xml"));
}
