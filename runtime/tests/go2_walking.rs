//! The trained Go2 `loco_fast` (skills/go2) from the command line, as a user runs it: one skill
//! with a fixed command and no high level. It walks at the commanded speed, and the body state
//! estimator (what the unitree backend feeds the skills and the ball filter on the robot)
//! tracks the simulator's ground truth while it does.

use dribble_estimators::{BodyEstimator, BodyEstimatorConfig};
use dribble_hal::robot::GO2;
use dribble_runtime::telemetry::read_log_file;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// Run loco_fast at `vx_m_s` on flat for 10 s with telemetry; the summary and the log's path.
fn walk(vx_m_s: f64) -> (Value, std::path::PathBuf) {
    let skills = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/go2");
    let log = std::env::temp_dir().join(format!(
        "dribble-go2-walk-{vx_m_s}-{}.tlm",
        std::process::id()
    ));
    let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(["run", "--telemetry"])
        .arg(&log)
        .args(["--terrain", "flat", "--skills"])
        .arg(&skills)
        .args(["--skill", "loco_fast", "--command"])
        .arg(format!("{vx_m_s},0,0"))
        .args(["--duration", "10", "--seed", "2", "--json"])
        .output()
        .expect("dribble-rt runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = serde_json::from_slice(&output.stdout).expect("JSON summary");
    (summary, log)
}

#[test]
fn the_body_estimator_tracks_the_trained_go2_walking_at_half_and_full_speed() {
    for vx in [0.5, 1.0] {
        let (summary, log) = walk(vx);
        assert_eq!(summary["mode_at_stop"], "Running", "{summary}");
        let records = read_log_file(&log).expect("log").records;
        let running: Vec<_> = records.iter().filter(|r| r.mode == 2).collect();
        let from_ns = running[0].stamp_ns + 1_000_000_000;
        // It walks: the mean forward speed after the first second is near the command.
        let (first, last) = (
            running.iter().find(|r| r.stamp_ns >= from_ns).unwrap(),
            running.last().unwrap(),
        );
        let dt_s = (last.stamp_ns - first.stamp_ns) as f64 / 1e9;
        let [x0, y0, _] = first.truth.base_position_m;
        let [x1, y1, _] = last.truth.base_position_m;
        let speed = (x1 - x0).hypot(y1 - y0) / dt_s;
        assert!(
            (speed - vx).abs() < 0.2,
            "{speed:.2} m/s at {vx} m/s commanded"
        );
        // The estimator fed every logged state (with the simulator's sensor noise) at 500 Hz,
        // scored in Running after 1 s.
        let mut body = BodyEstimator::new(&GO2, BodyEstimatorConfig::default());
        let (mut velocity_sq, mut height_sq, mut n) = (0.0, 0.0, 0.0);
        for r in &records {
            let e = body.update(&r.state, r.state.foot_contact.unwrap_or([true; 4]));
            if r.mode == 2 && r.stamp_ns >= from_ns {
                let truth = r.truth.base_linear_velocity_m_s;
                velocity_sq += (0..3)
                    .map(|k| (e.velocity_world_m_s[k] - truth[k]).powi(2))
                    .sum::<f64>();
                height_sq += (e.base_height_m - r.truth.base_position_m[2]).powi(2);
                n += 1.0;
            }
        }
        let (velocity_rmse, height_rmse) = ((velocity_sq / n).sqrt(), (height_sq / n).sqrt());
        eprintln!(
            "Go2 loco_fast at {vx} m/s (measured {speed:.2} m/s): velocity RMSE \
             {velocity_rmse:.3} m/s, height RMSE {:.1} mm over {n} periods",
            height_rmse * 1e3
        );
        assert!(velocity_rmse <= 0.1, "{velocity_rmse} m/s");
        assert!(height_rmse <= 0.02, "{height_rmse} m");
        std::fs::remove_file(&log).unwrap();
    }
}
