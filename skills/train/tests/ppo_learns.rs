//! A short seeded PPO run on the point-mass task learns: the mean return of the last
//! iterations clearly exceeds the first iteration's and an absolute threshold.

mod common;

use dribble_train::point_mass::PointMassEnv;
use dribble_train::trainer::Trainer;

#[test]
fn ppo_learns_the_point_mass_task() {
    let config = common::point_mass(1);
    let env = PointMassEnv::new(config.run.worlds, config.run.seed);
    let mut trainer = Trainer::new(env, &config).unwrap();
    let mut returns = Vec::new();
    for _ in 0..config.run.iterations {
        returns.push(trainer.iterate().unwrap().mean_return);
    }
    let first = returns[0];
    let last = returns[returns.len() - 5..].iter().sum::<f64>() / 5.0;
    println!("point mass: first return {first:.2}, last five {last:.2}");
    // Holding at the origin from a start in ±1 m earns about 35 of 50 per episode; a
    // random policy about 15.
    assert!(last > first + 8.0, "first {first:.2}, last {last:.2}");
    assert!(last > 28.0, "last five iterations' mean return {last:.2}");
}
