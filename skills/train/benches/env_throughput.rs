//! Environment steps per second of the training environment against bare MuJoCo stepping of
//! the same worlds (the same generated Go2 scene, 10 physics steps of 2 ms per policy step,
//! PD torques written straight into `qfrc_applied`), on the same threads; then the whole
//! collection (policy inference, sampling and storage included).
//!
//! `cargo bench -p dribble-train --bench env_throughput [-- WORLDS THREADS STEPS]`

use dribble_hal::sim::mjcf;
use dribble_hal::sim::ball::BallParams;
use dribble_hal::sim::terrain::{Terrain, TerrainKind, TerrainParams};
use dribble_hal::{JOINT_COUNT, RobotKind};
use dribble_train::config::TrainConfig;
use dribble_train::rollout::{Rollout, StepBatch};
use dribble_train::run::build_locomotion;
use dribble_train::trainer::Trainer;
use mujoco_rs::prelude::{MjData, MjModel};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

fn bare(worlds: usize, threads: usize, steps: usize) -> f64 {
    let spec = RobotKind::Go2.spec();
    let terrain = Terrain::build(TerrainKind::Flat, TerrainParams { tile_size_m: 40.0, apron_m: 30.0, ..TerrainParams::default() });
    let xml = mjcf::scene(spec, &terrain, &BallParams::default(), 0.002, [1.0, 0.0, 0.34], [-25.0, 20.0, 0.1]);
    let model = Arc::new(MjModel::from_xml_string(&xml).expect("scene"));
    let mut datas: Vec<MjData<Arc<MjModel>>> = (0..worlds)
        .map(|_| {
            let mut d = MjData::new(model.clone());
            for i in 0..JOINT_COUNT {
                d.qpos_mut()[7 + i] = spec.default_position_rad[i];
            }
            d.forward();
            d
        })
        .collect();
    let per = worlds.div_ceil(threads);
    let started = Instant::now();
    std::thread::scope(|s| {
        for chunk in datas.chunks_mut(per) {
            s.spawn(move || {
                for _ in 0..steps {
                    for d in chunk.iter_mut() {
                        for _ in 0..10 {
                            let torque: [f64; JOINT_COUNT] = core::array::from_fn(|i| {
                                20.0 * (spec.default_position_rad[i] - d.qpos()[7 + i]) - 0.5 * d.qvel()[6 + i]
                            });
                            d.qfrc_applied_mut()[6..18].copy_from_slice(&torque);
                            d.step();
                        }
                    }
                }
            });
        }
    });
    (worlds * steps) as f64 / started.elapsed().as_secs_f64()
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let worlds = args.first().copied().unwrap_or(128);
    let threads = args.get(1).copied().unwrap_or(2);
    let steps = args.get(2).copied().unwrap_or(50);
    let config_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/loco_fast.toml");
    let mut config = TrainConfig::load(&config_path).expect("config");
    config.run.worlds = worlds;
    config.run.threads = threads;
    config.run.steps_per_iteration = steps;

    let bare_rate = bare(worlds, threads, steps);
    let mut env = build_locomotion(&config).expect("env");
    let mut batch = StepBatch::new(worlds);
    let zeros = vec![0.0f32; worlds * JOINT_COUNT];
    let started = Instant::now();
    for _ in 0..steps {
        env.step(&zeros, &mut batch);
    }
    let env_rate = (worlds * steps) as f64 / started.elapsed().as_secs_f64();
    let mut trainer = Trainer::new(build_locomotion(&config).expect("env"), &config).expect("trainer");
    let row = trainer.iterate().expect("iteration").clone();
    let collect_rate = row.steps_per_s;
    println!("worlds {worlds}, threads {threads}, {steps} policy steps each (10 physics steps of 2 ms per policy step)");
    println!("bare MuJoCo stepping      {:>8.0} policy steps/s  {:>7.0} per thread", bare_rate, bare_rate / threads as f64);
    println!("training environment      {:>8.0} policy steps/s  {:>7.0} per thread  ratio {:.2}", env_rate, env_rate / threads as f64, env_rate / bare_rate);
    println!("collection with policy    {:>8.0} policy steps/s  {:>7.0} per thread  ratio {:.2}", collect_rate, collect_rate / threads as f64, collect_rate / bare_rate);
    println!("PPO update of {} samples: {:.2} s", worlds * steps, row.learn_s);
}
