//! Environment steps per second of the training environment against bare MuJoCo stepping of
//! the same worlds (the same generated Go2 scene, 10 physics steps of 2 ms per policy step,
//! PD torques written straight into `qfrc_applied`), on the same threads; then the whole
//! collection (policy inference, sampling and storage included); then the high level's worlds
//! (the four bundled skills run through tract every skill period, one stepping, three
//! observing), counted in skill periods.
//!
//! Rates are per CPU-second of the process (`CLOCK_PROCESS_CPUTIME_ID`), i.e. per core: on a
//! machine shared with other work the wall-clock rate says more about the neighbours than
//! about this code. The wall-clock rates are printed beside them.
//!
//! `cargo bench -p dribble-train --bench env_throughput [-- WORLDS THREADS STEPS]`

use dribble_hal::{JOINT_COUNT, RobotKind};
use dribble_hal_sim::ball::BallParams;
use dribble_hal_sim::mjcf;
use dribble_hal_sim::terrain::{Terrain, TerrainKind, TerrainParams};
use dribble_train::config::TrainConfig;
use dribble_train::rollout::{Rollout, StepBatch};
use dribble_train::run::{build_high_level_env, build_robot_env};
use dribble_train::trainer::Trainer;
use mujoco_rs::prelude::{MjData, MjModel};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// CPU time of the whole process so far, s.
fn cpu_s() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid out-pointer for clock_gettime.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// (steps per CPU-second, steps per wall second) of `f`, which takes `steps` policy steps.
fn rates(steps: usize, f: impl FnOnce()) -> (f64, f64) {
    let (c0, w0) = (cpu_s(), Instant::now());
    f();
    (
        steps as f64 / (cpu_s() - c0),
        steps as f64 / w0.elapsed().as_secs_f64(),
    )
}

/// The generated scene lists the ball's free joint, then the base's, then the legs (SDK order).
const JOINT_QPOS: usize = 14;
const JOINT_QVEL: usize = 12;

fn bare(worlds: usize, threads: usize, steps: usize) -> (f64, f64) {
    let spec = RobotKind::Go2.spec();
    let terrain = Terrain::build(
        TerrainKind::Flat,
        TerrainParams {
            tile_size_m: 40.0,
            apron_m: 30.0,
            ..TerrainParams::default()
        },
    );
    let xml = mjcf::scene(
        spec,
        &terrain,
        &BallParams::default(),
        0.002,
        [1.0, 0.0, 0.34],
        [-25.0, 20.0, 0.1],
    );
    let model = Arc::new(MjModel::from_xml_string(&xml).expect("scene"));
    let mut datas: Vec<MjData<Arc<MjModel>>> = (0..worlds)
        .map(|_| {
            let mut d = MjData::new(model.clone());
            for i in 0..JOINT_COUNT {
                d.qpos_mut()[JOINT_QPOS + i] = spec.default_position_rad[i];
            }
            d.forward();
            d
        })
        .collect();
    let per = worlds.div_ceil(threads);
    rates(worlds * steps, || {
        std::thread::scope(|s| {
            for chunk in datas.chunks_mut(per) {
                s.spawn(move || {
                    for _ in 0..steps {
                        for d in chunk.iter_mut() {
                            for _ in 0..10 {
                                let torque: [f64; JOINT_COUNT] = core::array::from_fn(|i| {
                                    20.0 * (spec.default_position_rad[i] - d.qpos()[JOINT_QPOS + i])
                                        - 0.5 * d.qvel()[JOINT_QVEL + i]
                                });
                                d.qfrc_applied_mut()[JOINT_QVEL..JOINT_QVEL + JOINT_COUNT]
                                    .copy_from_slice(&torque);
                                d.step();
                            }
                        }
                    }
                });
            }
        })
    })
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let worlds = args.first().copied().unwrap_or(128);
    let threads = args.get(1).copied().unwrap_or(2);
    let steps = args.get(2).copied().unwrap_or(50);
    let config_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/loco_fast.toml");
    let mut config = TrainConfig::load(&config_path).expect("config");
    config.run.worlds = worlds;
    config.run.threads = threads;
    config.run.steps_per_iteration = steps;

    let (bare_cpu, bare_wall) = bare(worlds, threads, steps);
    let mut env = build_robot_env(&config).expect("env");
    let mut batch = StepBatch::new(worlds);
    let zeros = vec![0.0f32; worlds * JOINT_COUNT];
    let (env_cpu, env_wall) = rates(worlds * steps, || {
        for _ in 0..steps {
            env.step(&zeros, &mut batch);
        }
    });
    let hl_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/high_level.toml");
    let mut hl_config = TrainConfig::load(&hl_path).expect("high-level config");
    hl_config.run.worlds = worlds;
    hl_config.run.threads = threads;
    let mut hl = build_high_level_env(&hl_config).expect("high-level env");
    let decisions = steps.div_ceil(5);
    let walk: Vec<f32> = (0..worlds)
        .flat_map(|_| [2.0, 0.0, 0.0, 0.3, 0.0, 0.0])
        .collect();
    let mut hl_batch = StepBatch::new(worlds);
    let (hl_cpu, hl_wall) = rates(worlds * decisions * 5, || {
        for _ in 0..decisions {
            hl.step(&walk, &mut hl_batch);
        }
    });
    let mut trainer =
        Trainer::new(build_robot_env(&config).expect("env"), &config).expect("trainer");
    let c0 = cpu_s();
    let row = trainer.iterate().expect("iteration").clone();
    let iteration_cpu_s = cpu_s() - c0;
    println!(
        "worlds {worlds}, threads {threads}, {steps} policy steps each (10 physics steps of 2 ms per policy step)"
    );
    println!("                          per CPU-second (per core)   wall clock");
    println!(
        "bare MuJoCo stepping      {bare_cpu:>10.0} steps/s            {bare_wall:>8.0} steps/s"
    );
    println!(
        "training environment      {env_cpu:>10.0} steps/s  ratio {:.2}  {env_wall:>8.0} steps/s",
        env_cpu / bare_cpu
    );
    println!(
        "high level's worlds       {hl_cpu:>10.0} periods/s ratio {:.2}  {hl_wall:>8.0} periods/s",
        hl_cpu / bare_cpu
    );
    println!(
        "one PPO iteration (collect {:.2} s + update {:.2} s wall): {iteration_cpu_s:.2} CPU-s for {} steps",
        row.collect_s,
        row.learn_s,
        worlds * steps
    );
}
