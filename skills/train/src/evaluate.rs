//! Locomotion evaluation of an exported package: the package loaded by the skills crate and
//! run by tract on the MuJoCo robot at its rate, seeded trials in parallel, with the
//! acceptance protocol of loco_fast: 20 s trials on flat ground, a command drawn every 5 s
//! (vx ∈ [−1.0, 1.5] m/s, vy ∈ [−0.5, 0.5] m/s, yaw rate ∈ [−1, 1] rad/s), a 50 N push for
//! 0.2 s every 4 s in a random horizontal direction; tracking errors (body-frame ground truth)
//! after 1 s of settling per command; falls (base below 0.12 m or tilt beyond 1 rad).

use crate::env::Contract;
use dribble_hal::sim::faults::{FaultPlan, Push};
use dribble_hal::sim::terrain::{TerrainKind, TerrainParams};
use dribble_hal::sim::{BallPlacement, SimConfig, SimRobot, rotate_inverse};
use dribble_hal::{Hal, JOINT_COUNT, LowCommand};
use dribble_skills::{Signals, Skill, SkillOutput};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The protocol.
#[derive(Clone, Debug, Serialize)]
pub struct Protocol {
    /// Trials.
    pub trials: usize,
    /// Seed.
    pub seed: u64,
    /// Trial length, s.
    pub duration_s: f64,
    /// Command ranges: vx, vy (m/s), yaw rate (rad/s).
    pub ranges: [[f64; 2]; 3],
    /// A new command every this many seconds.
    pub command_period_s: f64,
    /// Push force, N (0: none).
    pub push_force_n: f64,
    /// Push duration, s.
    pub push_duration_s: f64,
    /// A push every this many seconds.
    pub push_period_s: f64,
    /// Settling after each command change, s.
    pub settle_s: f64,
    /// Terrain.
    pub terrain: String,
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            trials: 50,
            seed: 1,
            duration_s: 20.0,
            ranges: [[-1.0, 1.5], [-0.5, 0.5], [-1.0, 1.0]],
            command_period_s: 5.0,
            push_force_n: 50.0,
            push_duration_s: 0.2,
            push_period_s: 4.0,
            settle_s: 1.0,
            terrain: "flat".into(),
        }
    }
}

/// One trial's result.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    /// Index.
    pub index: usize,
    /// Mean |commanded − measured| of the horizontal velocity (norm), m/s.
    pub lin_error_m_s: f64,
    /// Mean |commanded − measured| yaw rate, rad/s.
    pub yaw_error_rad_s: f64,
    /// Fell.
    pub fell: bool,
    /// Seconds survived.
    pub survived_s: f64,
    /// Distance from the start, m.
    pub distance_m: f64,
}

/// The summary.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The protocol.
    pub protocol: Protocol,
    /// Mean of the trials' linear errors, m/s.
    pub lin_error_m_s: f64,
    /// Mean of the trials' yaw errors, rad/s.
    pub yaw_error_rad_s: f64,
    /// Falls.
    pub falls: usize,
    /// Every trial.
    pub trials: Vec<Trial>,
}

fn trial(package: &Path, p: &Protocol, index: usize) -> Result<Trial, String> {
    let mut skill = Skill::load(package).map_err(|e| e.to_string())?;
    let contract = Contract::compile(skill.manifest()).map_err(|e| e.to_string())?;
    let mut rng =
        ChaCha8Rng::seed_from_u64(p.seed.wrapping_mul(1_000_003).wrapping_add(index as u64));
    let mut pushes = Vec::new();
    let mut t = p.push_period_s;
    while p.push_force_n > 0.0 && t < p.duration_s {
        let heading: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        pushes.push(Push {
            at_s: t,
            duration_s: p.push_duration_s,
            force_n: [
                p.push_force_n * heading.cos(),
                p.push_force_n * heading.sin(),
                0.0,
            ],
        });
        t += p.push_period_s;
    }
    let terrain =
        TerrainKind::from_name(&p.terrain).ok_or(format!("unknown terrain {}", p.terrain))?;
    let mut robot = SimRobot::new(SimConfig {
        robot: contract.robot,
        terrain,
        terrain_params: TerrainParams {
            tile_size_m: 40.0,
            apron_m: 30.0,
            ..TerrainParams::default()
        },
        ball_placement: BallPlacement::At([-25.0, 15.0]),
        seed: rng.random(),
        faults: FaultPlan {
            pushes,
            ..FaultPlan::default()
        },
        start_offset_m: [0.0, 0.0],
        ..SimConfig::default()
    })
    .map_err(|e| e.to_string())?;
    let start = robot.base_state().position_m;
    let period_ns = (contract.period_s * 1e9).round() as u64;
    let steps = (p.duration_s / contract.period_s).round() as usize;
    let mut signals = Signals::ZERO;
    let mut command = [0.0; 3];
    let mut age_s = f64::INFINITY;
    let (mut lin, mut yaw, mut n) = (0.0, 0.0, 0usize);
    let mut fell = false;
    let mut survived = 0.0;
    for k in 0..steps {
        if age_s >= p.command_period_s {
            command = core::array::from_fn(|d| rng.random_range(p.ranges[d][0]..p.ranges[d][1]));
            age_s = 0.0;
        }
        let state = robot.read_state().map_err(|e| e.to_string())?;
        signals.update_from_low_state(&state);
        for (d, &dim) in contract.command_dims.iter().enumerate() {
            signals.high_level_command[dim] = command[d] as f32;
        }
        let SkillOutput::Action(action) = skill.step(&signals).map_err(|e| e.to_string())? else {
            return Err("not a low-level skill".into());
        };
        let action = *action;
        signals.push_action(&action.raw_sdk);
        let _ = robot.write_command(&LowCommand {
            position_rad: action.position_rad,
            velocity_rad_s: [0.0; JOINT_COUNT],
            kp_nm_rad: action.kp_nm_rad,
            kd_nm_s_rad: action.kd_nm_s_rad,
            torque_ff_nm: [0.0; JOINT_COUNT],
        });
        robot.step_to((k as u64 + 1) * period_ns);
        age_s += contract.period_s;
        survived = (k + 1) as f64 * contract.period_s;
        let base = robot.base_state();
        let v = rotate_inverse(base.quaternion_wxyz, base.linear_velocity_m_s);
        if age_s > p.settle_s {
            lin += (command[0] - v[0]).hypot(command[1] - v[1]);
            yaw += (command[2] - base.angular_velocity_rad_s[2]).abs();
            n += 1;
        }
        let g = dribble_hal::ImuSample {
            quaternion_wxyz: base.quaternion_wxyz,
            gyro_rad_s: [0.0; 3],
            accel_m_s2: [0.0; 3],
        }
        .projected_gravity();
        if robot.base_height_m() < 0.12 || g[2] > -(1.0f64).cos() {
            fell = true;
            break;
        }
    }
    let end = robot.base_state().position_m;
    Ok(Trial {
        index,
        lin_error_m_s: lin / n.max(1) as f64,
        yaw_error_rad_s: yaw / n.max(1) as f64,
        fell,
        survived_s: survived,
        distance_m: (end[0] - start[0]).hypot(end[1] - start[1]),
    })
}

/// Run `protocol` on the package in `package` with `threads` workers.
pub fn evaluate(package: &Path, protocol: &Protocol, threads: usize) -> Result<Summary, String> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Result<Trial, String>>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= protocol.trials {
                        break;
                    }
                    let r = trial(package, protocol, i);
                    results.lock().unwrap_or_else(|e| e.into_inner()).push(r);
                }
            });
        }
    });
    let mut trials = results
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    trials.sort_by_key(|t| t.index);
    let n = trials.len().max(1) as f64;
    Ok(Summary {
        protocol: protocol.clone(),
        lin_error_m_s: trials.iter().map(|t| t.lin_error_m_s).sum::<f64>() / n,
        yaw_error_rad_s: trials.iter().map(|t| t.yaw_error_rad_s).sum::<f64>() / n,
        falls: trials.iter().filter(|t| t.fell).count(),
        trials,
    })
}
