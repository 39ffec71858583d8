//! Same seed and thread count → identical training: curves and weights, for the point-mass
//! task and for a few iterations of the MuJoCo locomotion environment.

mod common;

use dribble_train::point_mass::PointMassEnv;
use dribble_train::rollout::Rollout;
use dribble_train::run::build_locomotion;
use dribble_train::trainer::Trainer;

fn weights<R: Rollout>(t: &Trainer<R>) -> Vec<f32> {
    t.model
        .named_vars()
        .iter()
        .flat_map(|(_, v)| {
            v.as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect()
}

fn returns<R: Rollout>(t: &mut Trainer<R>, iterations: usize) -> Vec<(f64, f64)> {
    (0..iterations)
        .map(|_| {
            let r = t.iterate().unwrap();
            (r.mean_step_reward, r.update.value)
        })
        .collect()
}

#[test]
fn point_mass_runs_repeat_exactly() {
    let config = common::point_mass(5);
    let run = || {
        let env = PointMassEnv::new(config.run.worlds, config.run.seed);
        let mut t = Trainer::new(env, &config).unwrap();
        let r = returns(&mut t, 3);
        (r, weights(&t))
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    let other = common::point_mass(6);
    let env = PointMassEnv::new(other.run.worlds, other.run.seed);
    let mut t = Trainer::new(env, &other).unwrap();
    assert_ne!(returns(&mut t, 3), a.0, "another seed gives another run");
}

#[test]
fn locomotion_runs_repeat_exactly() {
    let config = common::loco_fast(6, 8, 2);
    let run = || {
        let env = build_locomotion(&config).unwrap();
        let mut t = Trainer::new(env, &config).unwrap();
        let r = returns(&mut t, 2);
        let steps = t.env.physics_steps();
        (r, weights(&t), steps)
    };
    let (a, b) = (run(), run());
    assert!(a.2 >= 6 * 8 * 2 * 10, "physics steps {}", a.2);
    assert_eq!(a, b);
}
