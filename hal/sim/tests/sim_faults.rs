//! Fault injection hooks act as scheduled, and a user's MJCF with the same joint names runs.

use dribble_hal::{LowCommand, RobotIo, RobotKind};
use dribble_hal_sim::faults::{FaultPlan, Push, Window};
use dribble_hal_sim::terrain::{Terrain, TerrainKind};
use dribble_hal_sim::{SimConfig, SimRobot, ball::BallParams, mjcf};

const MS: u64 = 1_000_000;

fn standing(faults: FaultPlan) -> SimRobot {
    let mut robot = SimRobot::new(SimConfig {
        faults,
        ..SimConfig::default()
    })
    .unwrap();
    let hold = LowCommand::hold(robot.spec().default_position_rad, 20.0, 0.5);
    robot.write_command(&hold).unwrap();
    robot
}

#[test]
fn state_delay_delivers_old_states() {
    let mut robot = standing(FaultPlan {
        state_delay_s: 0.010,
        ..FaultPlan::default()
    });
    robot.step_to(100 * MS);
    assert_eq!(robot.read_state().unwrap().stamp_ns, 90 * MS);
}

#[test]
fn state_loss_freezes_the_stamp_for_the_window() {
    let window = Window {
        start_s: 0.2,
        end_s: 0.3,
    };
    let mut robot = standing(FaultPlan {
        state_loss: Some(window),
        ..FaultPlan::default()
    });
    let mut stamps = Vec::new();
    for k in 1..=200 {
        robot.step_to(k * 2 * MS);
        stamps.push((robot.now_ns(), robot.read_state().unwrap().stamp_ns));
    }
    for (now, stamp) in stamps {
        if (200 * MS..300 * MS).contains(&now) {
            assert_eq!(stamp, 200 * MS, "frozen at the window's start (now {now})");
        } else {
            assert_eq!(stamp, now, "fresh outside the window");
        }
    }
}

#[test]
fn command_loss_keeps_the_last_command() {
    let window = Window {
        start_s: 0.0,
        end_s: 1.0,
    };
    let mut robot = standing(FaultPlan {
        command_loss: Some(window),
        ..FaultPlan::default()
    });
    // The hold command above was written at t = 0, inside the window: dropped, the motors stay
    // passive and the robot collapses.
    for k in 1..=400 {
        robot
            .write_command(&LowCommand::hold(
                robot.spec().default_position_rad,
                20.0,
                0.5,
            ))
            .unwrap();
        robot.step_to(k * 2 * MS);
    }
    let stats = robot.stats();
    assert_eq!(stats.commands_applied, 0);
    assert_eq!(stats.commands_dropped, 401);
    assert!(
        robot.base_height_m() < 0.15,
        "no command ever reached the motors"
    );
}

#[test]
fn a_push_moves_the_base() {
    let push = Push {
        at_s: 1.0,
        duration_s: 0.1,
        force_n: [0.0, 60.0, 0.0],
    };
    let mut pushed = standing(FaultPlan {
        pushes: vec![push],
        ..FaultPlan::default()
    });
    let mut still = standing(FaultPlan::default());
    pushed.step_to(1_200 * MS);
    still.step_to(1_200 * MS);
    let dy = pushed.base_state().position_m[1] - still.base_state().position_m[1];
    // 6 N·s of impulse on 15.2 kg: about 0.4 m/s sideways, resisted by the feet.
    assert!(dy > 0.01, "pushed sideways by {dy} m");
    assert!(still.base_state().position_m[1].abs() < 1e-3);
}

#[test]
fn a_user_mjcf_with_the_same_joint_names_runs() {
    let spec = RobotKind::Go2.spec();
    let terrain = Terrain::build(TerrainKind::Flat, Default::default());
    let xml = mjcf::scene(
        spec,
        &terrain,
        &BallParams::default(),
        0.001,
        [0.0, 0.0, 0.4],
        [1.0, 0.0, 0.1],
    );
    let path = std::env::temp_dir().join(format!("dribble-user-{}.xml", std::process::id()));
    std::fs::write(&path, xml).unwrap();
    let mut robot = SimRobot::new(SimConfig {
        mjcf: Some(path.clone()),
        ..SimConfig::default()
    })
    .unwrap();
    std::fs::remove_file(&path).unwrap();
    let hold = LowCommand::hold(spec.default_position_rad, 20.0, 0.5);
    for k in 1..=1000 {
        robot.write_command(&hold).unwrap();
        robot.step_to(k * 2 * MS);
    }
    let h = robot.base_height_m();
    assert!(
        (0.22..0.36).contains(&h),
        "stands on the user's model: {h} m"
    );
    assert!(
        robot.ball_state().is_some(),
        "the user's 'ball' body is the ball"
    );
}

/// The generated scene with its foot geoms renamed as `rename` says, written to a user file.
fn user_scene_with_feet(tag: &str, rename: impl Fn(&str) -> String) -> std::path::PathBuf {
    let spec = RobotKind::Go2.spec();
    let terrain = Terrain::build(TerrainKind::Flat, Default::default());
    let mut xml = mjcf::scene(
        spec,
        &terrain,
        &BallParams::default(),
        0.002,
        [0.0, 0.0, 0.4],
        [1.0, 0.0, 0.1],
    );
    for leg in ["FR", "FL", "RR", "RL"] {
        xml = xml.replace(
            &format!("name=\"{leg}_foot\""),
            &format!("name=\"{}\"", rename(leg)),
        );
    }
    let path = std::env::temp_dir().join(format!("dribble-{tag}-{}.xml", std::process::id()));
    std::fs::write(&path, xml).unwrap();
    path
}

/// Foot contact after 1 s standing on `config`'s user model.
fn contact_after_standing(config: SimConfig) -> Option<[bool; 4]> {
    let spec = RobotKind::Go2.spec();
    let mut robot = SimRobot::new(config).unwrap();
    let hold = LowCommand::hold(spec.default_position_rad, 20.0, 0.5);
    for k in 1..=500 {
        robot.write_command(&hold).unwrap();
        robot.step_to(k * 2 * MS);
    }
    robot.read_state().unwrap().foot_contact
}

#[test]
fn menagerie_foot_names_report_contact_and_others_can_be_named() {
    // MuJoCo Menagerie's Go2 names its foot geoms FR, FL, RR, RL.
    let menagerie = user_scene_with_feet("menagerie", |leg| leg.to_string());
    let contact = contact_after_standing(SimConfig {
        mjcf: Some(menagerie.clone()),
        ..SimConfig::default()
    });
    assert_eq!(
        contact,
        Some([true; 4]),
        "menagerie-named feet on the ground"
    );
    // Names no pattern knows: reported once named in the config; a wrong name is an error.
    let odd = user_scene_with_feet("odd-feet", |leg| format!("toe_{leg}"));
    let named = ["toe_FR", "toe_FL", "toe_RR", "toe_RL"].map(String::from);
    let contact = contact_after_standing(SimConfig {
        mjcf: Some(odd.clone()),
        foot_geoms: Some(named),
        ..SimConfig::default()
    });
    assert_eq!(contact, Some([true; 4]), "configured feet on the ground");
    let unnamed = contact_after_standing(SimConfig {
        mjcf: Some(odd.clone()),
        ..SimConfig::default()
    });
    assert_eq!(unnamed, None, "no foot geom found: no contact claimed");
    let err = SimRobot::new(SimConfig {
        mjcf: Some(odd.clone()),
        foot_geoms: Some(["toe_FR", "toe_FL", "toe_RR", "nope"].map(String::from)),
        ..SimConfig::default()
    })
    .err()
    .expect("a missing configured foot geom is an error")
    .to_string();
    assert!(err.contains("no geom named 'nope'"), "{err}");
    for path in [menagerie, odd] {
        std::fs::remove_file(path).unwrap();
    }
}
