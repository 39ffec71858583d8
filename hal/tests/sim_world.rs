//! The simulated world as built: terrain geometry measured by ray casts on the compiled MuJoCo
//! model, the ball's rolling physics, determinism, and bad model files.

use dribble_hal::sim::ball::BallParams;
use dribble_hal::sim::terrain::TerrainKind;
use dribble_hal::sim::{BallPlacement, SimConfig, SimRobot};
use dribble_hal::{Hal, HalError, LowCommand, RobotKind};

fn sim(terrain: TerrainKind) -> SimRobot {
    SimRobot::new(SimConfig {
        terrain,
        ..SimConfig::default()
    })
    .expect("scene builds")
}

/// Least-squares slope of ray-cast heights along the centre line of a tile.
fn measured_slope(robot: &mut SimRobot, x0: f64, x1: f64) -> f64 {
    let samples: Vec<(f64, f64)> = (0..=40)
        .map(|k| {
            let x = x0 + (x1 - x0) * f64::from(k) / 40.0;
            (
                x,
                robot.ray_height_m(x, 1.0).expect("ground under the ramp"),
            )
        })
        .collect();
    let n = samples.len() as f64;
    let (sx, sz) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, z)| (a + x, b + z));
    let (mx, mz) = (sx / n, sz / n);
    let (num, den) = samples.iter().fold((0.0, 0.0), |(a, b), (x, z)| {
        (a + (x - mx) * (z - mz), b + (x - mx) * (x - mx))
    });
    num / den
}

#[test]
fn ramps_have_the_papers_slope() {
    let mut up = sim(TerrainKind::RampUp);
    let slope = measured_slope(&mut up, 0.5, 9.5);
    assert!((slope - 0.1).abs() <= 0.005, "ramp up slope {slope}");
    let mut down = sim(TerrainKind::RampDown);
    let slope = measured_slope(&mut down, 0.5, 9.5);
    assert!((slope + 0.1).abs() <= 0.005, "ramp down slope {slope}");
}

#[test]
fn stairs_descend_in_five_centimetre_steps_half_a_metre_deep() {
    let mut robot = sim(TerrainKind::Stairs);
    // Sample every 1 cm and find the edges where the height drops.
    let mut edges = Vec::new();
    let mut previous = robot.ray_height_m(-0.5, 0.0).unwrap();
    for k in 0..1000 {
        let x = f64::from(k) * 0.01 + 0.005;
        let h = robot.ray_height_m(x, 0.0).unwrap();
        if (previous - h).abs() > 1e-6 {
            edges.push((x, previous - h));
        }
        previous = h;
    }
    assert_eq!(edges.len(), 19, "19 edges between 20 steps: {edges:?}");
    for (i, (_, drop)) in edges.iter().enumerate() {
        assert!((drop - 0.05).abs() < 1e-9, "step {i} height {drop}");
    }
    for pair in edges.windows(2) {
        let tread = pair[1].0 - pair[0].0;
        assert!((tread - 0.5).abs() < 0.011, "tread {tread}");
    }
}

#[test]
fn rough_terrain_spans_a_tenth_of_a_metre() {
    let mut robot = sim(TerrainKind::Rough);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for i in 0..200 {
        for j in 0..200 {
            let (x, y) = (0.05 * f64::from(i) + 0.01, 0.05 * f64::from(j) - 4.99);
            let h = robot.ray_height_m(x, y).unwrap();
            lo = lo.min(h);
            hi = hi.max(h);
        }
    }
    let range = hi - lo;
    assert!((range - 0.1).abs() <= 0.01, "rough elevation range {range}");
    // At the grid nodes the analytic height (used for placement and out-of-bounds checks)
    // equals the collision surface: same grid orientation, same scale.
    for i in 1..40 {
        for j in 1..40 {
            let (x, y) = (0.25 * f64::from(i), 0.25 * f64::from(j) - 5.0);
            let (h, analytic) = (
                robot.ray_height_m(x, y).unwrap(),
                robot.terrain().height_at(x, y),
            );
            assert!(
                (h - analytic).abs() < 1e-3,
                "({x}, {y}): ray {h} vs analytic {analytic}"
            );
        }
    }
}

#[test]
fn course_chains_the_five_terrains() {
    let robot = sim(TerrainKind::Course);
    let kinds: Vec<TerrainKind> = robot.terrain().tiles.iter().map(|t| t.kind).collect();
    assert_eq!(
        kinds,
        [
            TerrainKind::Stairs,
            TerrainKind::RampDown,
            TerrainKind::Rough,
            TerrainKind::RampUp,
            TerrainKind::Flat
        ]
    );
    assert_eq!(robot.terrain().end_x_m(), 50.0);
    // Heights join: each tile starts where the previous one ended.
    for pair in robot.terrain().tiles.windows(2) {
        assert!((pair[0].z_end_m - pair[1].z_start_m).abs() < 1e-12);
    }
}

/// A robot standing passively far from the ball, so only the ball moves.
fn ball_world(terrain: TerrainKind, ball: BallParams) -> SimRobot {
    SimRobot::new(SimConfig {
        terrain,
        ball,
        ball_placement: BallPlacement::At([3.0, 2.0]),
        ..SimConfig::default()
    })
    .expect("scene builds")
}

#[test]
fn ball_at_rest_on_the_downhill_ramp_rolls_downhill() {
    let mut robot = ball_world(TerrainKind::RampDown, BallParams::default());
    let start = robot.ball_state().unwrap().position_m;
    robot.step_to(3_000_000_000);
    let end = robot.ball_state().unwrap();
    assert!(
        end.position_m[0] > start[0] + 1.0,
        "ball moved downhill along +x: {start:?} -> {:?}",
        end.position_m
    );
    assert!(end.position_m[2] < start[2] - 0.1, "and lost height");
    // Net acceleration along the slope: 0.6 g (sin a − c_rr cos a) for a rolling shell.
    let a = (0.1f64).atan();
    let expected = 0.6 * 9.81 * (a.sin() - 0.05 * a.cos());
    let travelled =
        ((end.position_m[0] - start[0]).powi(2) + (end.position_m[2] - start[2]).powi(2)).sqrt();
    let predicted = 0.5 * expected * 9.0;
    assert!(
        (travelled - predicted).abs() / predicted < 0.15,
        "travelled {travelled} m, predicted {predicted} m"
    );
}

#[test]
fn ball_rolled_on_flat_stops_after_the_rolling_resistance_distance() {
    let params = BallParams {
        drag_coefficient_kg_m: 0.0,
        ..BallParams::default()
    };
    let mut robot = ball_world(TerrainKind::Flat, params);
    robot.step_to(200_000_000);
    let p = robot.ball_state().unwrap().position_m;
    robot.set_ball(p, [1.0, 0.0, 0.0]);
    robot.step_to(6_000_000_000);
    let end = robot.ball_state().unwrap();
    let distance = end.position_m[0] - p[0];
    // 1 m/s with c_rr = 0.05: v^2 / (1.2 c_rr g) = 1.699 m.
    let expected = params.rolling_stop_distance_m(1.0);
    assert!((expected - 1.699).abs() < 1e-3);
    assert!(
        (distance - expected).abs() / expected < 0.05,
        "stopped after {distance} m, expected {expected} m"
    );
    let speed = end
        .linear_velocity_m_s
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt();
    assert!(speed < 0.01, "ball came to rest: {speed} m/s");
}

fn trajectory(seed: u64) -> Vec<u64> {
    let mut robot = SimRobot::new(SimConfig {
        terrain: TerrainKind::Rough,
        seed,
        ..SimConfig::default()
    })
    .unwrap();
    let command = LowCommand::hold(robot.spec().default_position_rad, 20.0, 0.5);
    let mut bits = Vec::new();
    for k in 1..=500u64 {
        let state = robot.read_state().unwrap();
        bits.extend(state.joint_position_rad.iter().map(|v| v.to_bits()));
        bits.extend(state.imu.quaternion_wxyz.iter().map(|v| v.to_bits()));
        while let Some(d) = robot.poll_detection() {
            bits.push(d.center_px[0].to_bits());
        }
        robot.write_command(&command).unwrap();
        robot.step_to(k * 2_000_000);
        bits.extend(robot.base_state().position_m.iter().map(|v| v.to_bits()));
    }
    bits
}

#[test]
fn same_seed_is_bit_identical_and_another_seed_changes_the_noise() {
    let a = trajectory(11);
    let b = trajectory(11);
    assert_eq!(a, b, "same seed, same bits");
    let c = trajectory(12);
    assert_ne!(a, c, "another seed changes the noisy channels");
}

#[test]
fn go1_scene_builds_with_its_own_masses() {
    let robot = SimRobot::new(SimConfig {
        robot: RobotKind::Go1,
        ..SimConfig::default()
    })
    .unwrap();
    assert_eq!(robot.spec().kind, RobotKind::Go1);
}

fn expect_file_error(result: Result<SimRobot, HalError>, path_part: &str, message_parts: &[&str]) {
    let error = result.err().expect("must fail");
    let text = error.to_string();
    assert!(text.contains(path_part), "error names the file: {text}");
    for part in message_parts {
        assert!(text.contains(part), "error mentions {part}: {text}");
    }
}

#[test]
fn bad_mjcf_files_give_errors_naming_file_and_joints() {
    let dir = std::env::temp_dir().join(format!("dribble-mjcf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("nope.xml");
    expect_file_error(
        SimRobot::new(SimConfig {
            mjcf: Some(missing),
            ..SimConfig::default()
        }),
        "nope.xml",
        &["not found"],
    );
    let malformed = dir.join("malformed.xml");
    std::fs::write(&malformed, "<mujoco><worldbody><body></mujoco>").unwrap();
    expect_file_error(
        SimRobot::new(SimConfig {
            mjcf: Some(malformed),
            ..SimConfig::default()
        }),
        "malformed.xml",
        &["failed to load"],
    );
    let partial = dir.join("partial.xml");
    std::fs::write(
        &partial,
        r#"<mujoco><worldbody><geom type="plane" size="5 5 0.1"/>
        <body name="base" pos="0 0 0.4"><freejoint/><geom type="box" size="0.2 0.05 0.05" mass="6"/>
          <body name="FR_hip"><joint name="FR_hip_joint" axis="1 0 0"/><geom type="sphere" size="0.03" mass="0.5"/></body>
        </body></worldbody></mujoco>"#,
    )
    .unwrap();
    expect_file_error(
        SimRobot::new(SimConfig {
            mjcf: Some(partial),
            ..SimConfig::default()
        }),
        "partial.xml",
        &["missing joints", "FR_thigh_joint", "RL_calf_joint"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
