//! The simulated world as built: terrain geometry measured by ray casts on the compiled MuJoCo
//! model, the ball's rolling physics, determinism, and bad model files.

use dribble_hal::{DetectionSource, HalError, LowCommand, RobotIo, RobotKind};
use dribble_hal_sim::ball::BallParams;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_hal_sim::{BallPlacement, SimConfig, SimRobot};

fn sim(terrain: TerrainKind) -> SimRobot {
    SimRobot::new(SimConfig {
        terrain,
        ..SimConfig::default()
    })
    .expect("scene builds")
}

/// Least-squares slope of ray-cast heights from `from` to `to` (x, y), per metre travelled.
fn measured_slope(robot: &mut SimRobot, from: [f64; 2], to: [f64; 2]) -> f64 {
    let length = (to[0] - from[0]).hypot(to[1] - from[1]);
    let samples: Vec<(f64, f64)> = (0..=40)
        .map(|k| {
            let f = f64::from(k) / 40.0;
            let (x, y) = (
                from[0] + (to[0] - from[0]) * f,
                from[1] + (to[1] - from[1]) * f,
            );
            (
                f * length,
                robot.ray_height_m(x, y).expect("ground under the ramp"),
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
fn ramps_have_the_papers_slope_in_every_direction_from_the_centre() {
    let mut up = sim(TerrainKind::RampUp);
    let mut down = sim(TerrainKind::RampDown);
    // Outward along +x, −y and −x (the faces of the pyramid, past the 1 m platform).
    for (from, to) in [
        ([0.6, 0.0], [2.4, 0.0]),
        ([0.0, -0.6], [0.0, -2.4]),
        ([-0.6, 0.3], [-2.4, 0.3]),
    ] {
        let slope = measured_slope(&mut up, from, to);
        assert!(
            (slope - 0.1).abs() <= 0.005,
            "ramp up {from:?}->{to:?}: {slope}"
        );
        let slope = measured_slope(&mut down, from, to);
        assert!(
            (slope + 0.1).abs() <= 0.005,
            "ramp down {from:?}->{to:?}: {slope}"
        );
    }
    // The platform is level, and beyond the tile the ground stays at the edge height.
    for robot in [&mut up, &mut down] {
        let centre = robot.ray_height_m(0.0, 0.0).unwrap();
        assert!((robot.ray_height_m(0.4, -0.4).unwrap() - centre).abs() < 1e-3);
        let edge = robot.ray_height_m(2.5, 0.0).unwrap();
        assert!((edge - centre).abs() > 0.19, "2 m of slope: 0.2 m rise");
        assert!((robot.ray_height_m(10.0, -30.0).unwrap() - edge).abs() < 1e-6);
    }
}

#[test]
fn stairs_descend_outward_in_five_centimetre_steps_half_a_metre_deep() {
    let mut robot = sim(TerrainKind::Stairs);
    // Sample every 1 cm from the centre outward along +y and find the edges.
    let mut edges = Vec::new();
    let mut previous = robot.ray_height_m(0.0, 0.0).unwrap();
    for k in 0..400 {
        let y = f64::from(k) * 0.01 + 0.005;
        let h = robot.ray_height_m(0.2, y).unwrap();
        if (previous - h).abs() > 1e-6 {
            edges.push((y, previous - h));
        }
        previous = h;
    }
    assert_eq!(
        edges.len(),
        4,
        "four steps down from the platform: {edges:?}"
    );
    for (i, (_, drop)) in edges.iter().enumerate() {
        assert!((drop - 0.05).abs() < 1e-9, "step {i} height {drop}");
    }
    assert!((edges[0].0 - 0.5).abs() < 0.011, "platform edge {edges:?}");
    for pair in edges.windows(2) {
        let tread = pair[1].0 - pair[0].0;
        assert!((tread - 0.5).abs() < 0.011, "tread {tread}");
    }
    // The analytic height agrees with the collision surface.
    for (x, y) in [(0.1, 0.2), (0.7, -0.3), (-1.2, 1.7), (2.2, 0.0), (3.0, 3.0)] {
        let h = robot.ray_height_m(x, y).unwrap();
        assert!(
            (h - robot.terrain().height_at(x, y)).abs() < 1e-9,
            "({x}, {y})"
        );
    }
}

#[test]
fn rough_terrain_spans_a_tenth_of_a_metre() {
    let mut robot = sim(TerrainKind::Rough);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for i in 0..100 {
        for j in 0..100 {
            let (x, y) = (0.05 * f64::from(i) - 2.49, 0.05 * f64::from(j) - 2.49);
            let h = robot.ray_height_m(x, y).unwrap();
            lo = lo.min(h);
            hi = hi.max(h);
        }
    }
    let range = hi - lo;
    assert!((range - 0.1).abs() <= 0.01, "rough elevation range {range}");
    // At the grid nodes the analytic height (used for placement and fall checks) equals the
    // collision surface: same grid orientation, same scale.
    for i in 1..20 {
        for j in 1..20 {
            let (x, y) = (0.25 * f64::from(i) - 2.5, 0.25 * f64::from(j) - 2.5);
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
fn the_flat_world_holds_a_twenty_second_run_at_two_metres_per_second() {
    let mut robot = sim(TerrainKind::Flat);
    for (x, y) in [
        (40.0, 0.0),
        (-40.0, 0.0),
        (0.0, 40.0),
        (-28.3, -28.3),
        (45.0, -45.0),
    ] {
        let h = robot.ray_height_m(x, y).expect("ground");
        assert!(h.abs() < 1e-9, "({x}, {y}): ground at {h}");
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
    assert_eq!(robot.terrain().end_x_m(), 25.0);
    assert_eq!(robot.terrain().start_xy_m(), [-1.0, 0.0]);
    // Tiles crossed: none on the apron or inside the first tile, all five on the run-out.
    let crossed = |x| robot.terrain().course_tiles_behind(x);
    assert_eq!(
        [-1.0, 4.99, 5.0, 14.9, 15.0, 24.99, 30.0].map(crossed),
        [0, 0, 1, 2, 3, 4, 5].map(Some)
    );
    assert_eq!(
        sim(TerrainKind::Flat).terrain().course_tiles_behind(3.0),
        None
    );
    // Heights join: each tile starts where the previous one ended.
    for pair in robot.terrain().tiles.windows(2) {
        assert!((pair[0].z_end_m - pair[1].z_start_m).abs() < 1e-12);
    }
}

/// A passive robot away from the ball, so only the ball moves.
fn ball_world_at(terrain: TerrainKind, ball: BallParams, at: [f64; 2]) -> SimRobot {
    SimRobot::new(SimConfig {
        terrain,
        ball,
        ball_placement: BallPlacement::At(at),
        ..SimConfig::default()
    })
    .expect("scene builds")
}

#[test]
fn ball_at_rest_on_the_downhill_ramp_rolls_downhill() {
    let mut robot = ball_world_at(TerrainKind::RampDown, BallParams::default(), [1.0, 0.0]);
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
    let mut robot = ball_world_at(TerrainKind::Flat, params, [3.0, 2.0]);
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
    let dir = dribble_test_support::scratch("mjcf");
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
}

/// Hold `q` at kp 40 / kd 1 for `seconds` (what the stand-up gains do).
fn hold(robot: &mut SimRobot, q: [f64; 12], seconds: f64) {
    let command = LowCommand {
        position_rad: q,
        velocity_rad_s: [0.0; 12],
        kp_nm_rad: [40.0; 12],
        kd_nm_s_rad: [1.0; 12],
        torque_ff_nm: [0.0; 12],
    };
    robot.write_command(&command).expect("command");
    let end_ns = robot.now_ns() + (seconds * 1e9) as u64;
    robot.step_to(end_ns);
}

#[test]
fn a_randomised_start_puts_the_lowest_foot_a_centimetre_above_the_ground() {
    let spec = RobotKind::Go2.spec();
    let default = spec.default_position_rad;
    // Falling 1 cm takes 45 ms: no foot touches at 30 ms, one has by 60 ms.
    let touching = |robot: &mut SimRobot| {
        let contact = robot.read_state().expect("state").foot_contact;
        contact.expect("foot contact").iter().any(|&c| c)
    };
    let mut robot = sim(TerrainKind::Flat);
    let start_z = robot.base_state().position_m[2];
    for scale in [0.6, 1.0, 1.4] {
        let q: [f64; 12] = core::array::from_fn(|i| default[i] * scale);
        robot
            .set_start_state(&q, [0.0; 3], [0.0; 3])
            .expect("start");
        assert!(
            !touching(&mut robot),
            "scale {scale}: a foot starts in contact"
        );
        hold(&mut robot, q, 0.03);
        assert!(!touching(&mut robot), "scale {scale}: touched within 30 ms");
        hold(&mut robot, q, 0.03);
        assert!(
            touching(&mut robot),
            "scale {scale}: no contact after 60 ms"
        );
    }
    // Straighter legs stand taller, bent ones lower; joints out of range are clamped.
    let scaled = |s: f64| -> [f64; 12] { core::array::from_fn(|i| default[i] * s) };
    robot
        .set_start_state(&scaled(0.6), [0.0; 3], [0.0; 3])
        .expect("start");
    let tall = robot.base_state().position_m[2];
    robot
        .set_start_state(&scaled(1.4), [0.0; 3], [0.0; 3])
        .expect("start");
    let low = robot.base_state().position_m[2];
    assert!(
        tall > start_z + 0.02 && low < start_z - 0.02,
        "{tall} {start_z} {low}"
    );
    robot
        .set_start_state(&scaled(3.0), [0.0; 3], [0.0; 3])
        .expect("start");
    let q = robot.read_state().expect("state").joint_position_rad;
    let clamped = spec.clamp_position(&scaled(3.0));
    let noise_rad = SimConfig::default().sensor_noise.joint_position_rad;
    for i in 0..12 {
        assert!(
            (q[i] - clamped[i]).abs() <= 5.0 * noise_rad + 1e-9,
            "joint {i}: {}",
            q[i]
        );
    }
    // On rough ground, a moving start is read back and lands without being launched: a foot
    // started inside the ground would throw the base up at metres per second.
    let mut robot = sim(TerrainKind::Rough);
    let v = [0.4, -0.3, 0.2];
    let w = [0.3, -0.2, 0.5];
    robot.set_start_state(&scaled(0.6), v, w).expect("start");
    let base = robot.base_state();
    for k in 0..3 {
        assert!((base.linear_velocity_m_s[k] - v[k]).abs() < 1e-9);
        assert!((base.angular_velocity_rad_s[k] - w[k]).abs() < 1e-9);
    }
    hold(&mut robot, scaled(0.6), 0.05);
    let vz = robot.base_state().linear_velocity_m_s[2];
    assert!(vz.abs() < 1.0, "launched at {vz} m/s");
    hold(&mut robot, default, 1.0);
    let h = robot.base_height_m();
    assert!((0.2..0.4).contains(&h), "standing at {h} m after the start");
}

/// A 40 m ramp tile builds: its height field is capped at 201 points a side (MuJoCo's XML
/// reader rejected the 801 × 801 field of 5 cm cells), and its slope is still the configured one.
#[test]
fn a_forty_metre_ramp_tile_loads_with_a_coarser_height_field() {
    let params = dribble_hal_sim::terrain::TerrainParams {
        tile_size_m: 40.0,
        ..Default::default()
    };
    let mut robot = SimRobot::new(SimConfig {
        terrain: TerrainKind::RampUp,
        terrain_params: params,
        ..SimConfig::default()
    })
    .expect("a 40 m ramp tile builds");
    let slope = measured_slope(&mut robot, [4.0, 0.0], [16.0, 0.0]);
    assert!((slope - params.ramp_slope).abs() < 0.01, "slope {slope}");
}
