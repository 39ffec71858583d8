//! The trained Go2 skills (skills/go2) from the command line, as a user runs them: one skill
//! with a fixed command and no high level. `loco_fast` walks on flat at the commanded speed and
//! `loco_rough` crosses rough ground, and the body state estimator (what the unitree backend
//! feeds the skills and the ball filter on the robot) tracks the simulator's ground truth while
//! they do.

use dribble_estimators::body::foot_position_base;
use dribble_estimators::{BodyEstimator, BodyEstimatorConfig};
use dribble_hal::robot::GO2;
use dribble_hal_sim::rotate;
use dribble_hal_sim::terrain::{Terrain, TerrainKind, TerrainParams};
use dribble_runtime::telemetry::{TelemetryLog, read_log_file};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// Run `skill` at `vx_m_s` on `terrain` for 10 s with telemetry; the summary and the decoded
/// log (the file goes with its scratch directory).
fn walk(skill: &str, terrain: &str, vx_m_s: f64) -> (Value, TelemetryLog) {
    let skills = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/go2");
    let dir = dribble_test_support::scratch(&format!("go2-{skill}-{terrain}-{vx_m_s}"));
    let log = dir.join("run.tlm");
    let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(["run", "--telemetry"])
        .arg(&log)
        .args(["--terrain", terrain, "--skills"])
        .arg(&skills)
        .args(["--skill", skill, "--command"])
        .arg(format!("{vx_m_s},0,0"))
        .args(["--duration", "10", "--seed", "2", "--json"])
        .output()
        .expect("dribble-rt runs");
    let stdout = dribble_test_support::stdout_of_success(&output);
    let summary = serde_json::from_str(&stdout).expect("JSON summary");
    (summary, read_log_file(&log).expect("log"))
}

#[test]
fn the_body_estimator_tracks_the_trained_go2_walking_at_half_and_full_speed() {
    // The estimator's noise levels were chosen on loco_fast run 5's 1.0 m/s walk (0.092 m/s
    // there); the committed run 10 gives 0.106 m/s at 1.0 m/s with the same levels, run 8 gave
    // 0.100 and run 7 0.112, so the bound there leaves room for a retrained gait. Run 10 walks
    // 0.38 m/s at a commanded 0.5 (run 8: 0.52), inside the speed check's 0.2 m/s.
    for (vx, bound_m_s) in [(0.5, 0.1), (1.0, 0.12)] {
        let (summary, log) = walk("loco_fast", "flat", vx);
        assert_eq!(summary["mode_at_stop"], "Running", "{summary}");
        let records = log.records;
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
        assert!(velocity_rmse <= bound_m_s, "{velocity_rmse} m/s");
        assert!(height_rmse <= 0.02, "{height_rmse} m");
    }
}

/// The true ground height under the stance feet (all four when none touches): each foot placed
/// by the true base pose and the forward kinematics of the measured joints, the terrain's
/// height there; the estimate is the height above where the feet stand.
fn stance_ground_m(
    terrain: &Terrain,
    quaternion_wxyz: &[f64; 4],
    r: &dribble_runtime::telemetry::TelemetryRecord,
) -> f64 {
    let contacts = r.state.foot_contact.unwrap_or([true; 4]);
    let legs: Vec<usize> = (0..4).filter(|&l| contacts[l]).collect();
    let legs = if legs.is_empty() {
        vec![0, 1, 2, 3]
    } else {
        legs
    };
    let base = r.truth.base_position_m;
    let heights: Vec<f64> = legs
        .iter()
        .map(|&leg| {
            let q = &r.state.joint_position_rad[3 * leg..3 * leg + 3];
            let foot = foot_position_base(&GO2, leg, [q[0], q[1], q[2]]);
            let w = rotate(*quaternion_wxyz, foot);
            terrain.height_at(base[0] + w[0], base[1] + w[1])
        })
        .collect();
    heights.iter().sum::<f64>() / heights.len() as f64
}

#[test]
fn the_body_estimator_tracks_the_trained_go2_on_rough_ground() {
    let vx = 0.5;
    let (summary, log) = walk("loco_rough", "rough", vx);
    assert_eq!(summary["mode_at_stop"], "Running", "{summary}");
    let records = log.records;
    let running: Vec<_> = records.iter().filter(|r| r.mode == 2).collect();
    let from_ns = running[0].stamp_ns + 1_000_000_000;
    // The bench's rough tile (5 m, 0.1 m elevation range, its fixed seed) around the start;
    // scored while the base is over it.
    let terrain = Terrain::build(TerrainKind::Rough, TerrainParams::default());
    let half_m = TerrainParams::default().tile_size_m / 2.0;
    let mut body = BodyEstimator::new(&GO2, BodyEstimatorConfig::default());
    let (mut velocity_sq, mut height_sq, mut n) = (0.0, 0.0, 0.0);
    for r in &records {
        let e = body.update(&r.state, r.state.foot_contact.unwrap_or([true; 4]));
        let [x, y, z] = r.truth.base_position_m;
        if r.mode == 2 && r.stamp_ns >= from_ns && x.abs() < half_m && y.abs() < half_m {
            let truth = r.truth.base_linear_velocity_m_s;
            velocity_sq += (0..3)
                .map(|k| (e.velocity_world_m_s[k] - truth[k]).powi(2))
                .sum::<f64>();
            let ground = stance_ground_m(&terrain, &r.truth.base_quaternion_wxyz, r);
            height_sq += (e.base_height_m - (z - ground)).powi(2);
            n += 1.0;
        }
    }
    let (velocity_rmse, height_rmse) = ((velocity_sq / n).sqrt(), (height_sq / n).sqrt());
    eprintln!(
        "Go2 loco_rough on rough at {vx} m/s: velocity RMSE {velocity_rmse:.3} m/s, height RMSE \
         {:.1} mm over {n} periods on the tile",
        height_rmse * 1e3
    );
    assert!(n > 1000.0, "{n} periods on the tile");
    assert!(velocity_rmse <= 0.15, "{velocity_rmse} m/s");
    assert!(height_rmse <= 0.02, "{height_rmse} m");
}
