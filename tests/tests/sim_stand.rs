//! The PD path drives the simulated robot: PD to the default pose holds it up, stiffer PD
//! sags less, zero torque lets it collapse. Go2 and Go1, 10 s on flat ground.

use dribble_bench::builtin::{BenchSummary, BuiltinController, run_builtin};
use dribble_hal::RobotKind;
use dribble_hal_sim::SimConfig;

fn run(robot: RobotKind, controller: BuiltinController) -> BenchSummary {
    run_builtin(
        SimConfig {
            robot,
            seed: 3,
            ..SimConfig::default()
        },
        controller,
        10.0,
    )
    .expect("runs")
}

const SOFT: BuiltinController = BuiltinController::Stand {
    kp_nm_rad: 20.0,
    kd_nm_s_rad: 0.5,
};
const STIFF: BuiltinController = BuiltinController::Stand {
    kp_nm_rad: 40.0,
    kd_nm_s_rad: 1.0,
};

fn check_stand(robot: RobotKind) {
    let soft = run(robot, SOFT);
    assert!(
        soft.min_base_height_m >= 0.22 && soft.max_base_height_m <= 0.36,
        "{robot} kp 20: base height {}..{}",
        soft.min_base_height_m,
        soft.max_base_height_m
    );
    assert!(
        soft.max_abs_roll_rad < 0.1 && soft.max_abs_pitch_rad < 0.1,
        "{robot} kp 20 stays level: {soft:?}"
    );
    let stiff = run(robot, STIFF);
    assert!(
        stiff.min_base_height_m >= 0.26,
        "{robot} kp 40: {}",
        stiff.min_base_height_m
    );
    assert!(
        stiff.final_base_height_m > soft.final_base_height_m + 0.02,
        "stiffer PD sags less"
    );
    assert!(stiff.max_abs_roll_rad < 0.1 && stiff.max_abs_pitch_rad < 0.1);
    let passive = run(robot, BuiltinController::Passive);
    assert!(
        passive.final_base_height_m < 0.15,
        "{robot} passive collapses: {}",
        passive.final_base_height_m
    );
    eprintln!(
        "{robot}: kp20 {:.3} m, kp40 {:.3} m, passive {:.3} m",
        soft.final_base_height_m, stiff.final_base_height_m, passive.final_base_height_m
    );
}

#[test]
fn go2_stands_with_pd_and_collapses_without() {
    check_stand(RobotKind::Go2);
}

#[test]
fn go1_stands_with_pd_and_collapses_without() {
    check_stand(RobotKind::Go1);
}

/// The Go1 on DribbleBot's actuator network (5 ms grid, 1 ms physics, 30 ms action delay),
/// commanded to the default pose at DribbleBot's kp 20 / kd 0.5, stands within the same bounds
/// as with the ideal PD, and the two standing heights are close (the network was identified on
/// the Go1's motors at those gains).
#[test]
fn go1_stands_on_the_actuator_network() {
    use dribble_hal_sim::actuation::Actuation;
    let actuation = Actuation::go1_network(0.03);
    let config = SimConfig {
        robot: RobotKind::Go1,
        seed: 3,
        physics_dt_s: actuation.physics_dt_s(0.002),
        actuation,
        ..SimConfig::default()
    };
    let net = run_builtin(config, SOFT, 10.0).expect("runs");
    assert!(
        net.min_base_height_m >= 0.22 && net.max_base_height_m <= 0.36,
        "actuator network: base height {}..{}",
        net.min_base_height_m,
        net.max_base_height_m
    );
    assert!(
        net.max_abs_roll_rad < 0.1 && net.max_abs_pitch_rad < 0.1,
        "stays level: {net:?}"
    );
    let pd = run(RobotKind::Go1, SOFT);
    eprintln!(
        "go1 kp20: actuator network {:.3} m, ideal PD {:.3} m",
        net.final_base_height_m, pd.final_base_height_m
    );
    assert!(
        (net.final_base_height_m - pd.final_base_height_m).abs() < 0.05,
        "network {:.3} m vs PD {:.3} m",
        net.final_base_height_m,
        pd.final_base_height_m
    );
}
