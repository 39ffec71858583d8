//! The terrain curriculum's rule for one finished episode (legged_gym's, with demotion measured
//! on the walked path).
//!
//! legged_gym promotes a world whose robot got far from its start and demotes one whose robot
//! got less far than half its commanded distance. Its commands rarely change within an episode,
//! so net displacement and path agree there. Here a command changes direction every
//! `command_resample_s` (5 s of a 20 s episode), so a robot that tracks every command perfectly
//! ends far less than its path from the start: comparing *net* displacement with the commanded
//! *path* demoted good walkers, and training stayed on a mean level of 0.64 of 0–4. The rule
//! therefore compares like with like: the walked path (the base's horizontal position sampled
//! every [`SAMPLE_S`]) against the commanded path. Promotion still needs net displacement, so a
//! world moves up only when its robot really crossed ground. A fall demotes.

use crate::config::{LevelRule, TerrainCurriculum};
use rand::RngExt;

/// Seconds between the odometer's position samples: long against the gait's sway (a trot's
/// period is about 0.4 s), short against a turn at 1 rad/s, so the sampled path is the walked
/// one and not the body's wobble.
pub const SAMPLE_S: f64 = 0.5;

/// What an episode walked, in the ground plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Odometer {
    start_xy_m: [f64; 2],
    last_sample_xy_m: [f64; 2],
    since_sample_s: f64,
    path_m: f64,
    commanded_path_m: f64,
}

impl Odometer {
    /// An odometer for an episode starting at `xy_m`.
    pub fn start(xy_m: [f64; 2]) -> Self {
        Self {
            start_xy_m: xy_m,
            last_sample_xy_m: xy_m,
            since_sample_s: 0.0,
            path_m: 0.0,
            commanded_path_m: 0.0,
        }
    }

    /// One policy period of `dt_s` ended with the base at `xy_m` under a commanded planar speed.
    pub fn advance(&mut self, xy_m: [f64; 2], commanded_speed_m_s: f64, dt_s: f64) {
        self.commanded_path_m += commanded_speed_m_s * dt_s;
        self.since_sample_s += dt_s;
        if self.since_sample_s >= SAMPLE_S - 1e-9 {
            self.sample(xy_m);
        }
    }

    fn sample(&mut self, xy_m: [f64; 2]) {
        self.path_m += distance_m(self.last_sample_xy_m, xy_m);
        self.last_sample_xy_m = xy_m;
        self.since_sample_s = 0.0;
    }

    /// The episode ended with the base at `xy_m`: the level's next move.
    pub fn judge(mut self, xy_m: [f64; 2], fell: bool, rule: &TerrainCurriculum) -> LevelMove {
        self.sample(xy_m);
        if fell || self.path_m < 0.5 * self.commanded_path_m {
            LevelMove::Down
        } else if distance_m(self.start_xy_m, xy_m) > rule.promote_distance_m {
            LevelMove::Up
        } else {
            LevelMove::Stay
        }
    }

    /// The walked path so far (to the last sample), m.
    pub fn path_m(&self) -> f64 {
        self.path_m
    }
}

/// A finished episode's effect on its world's terrain level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LevelMove {
    /// Harder terrain (past the top: a random level, as legged_gym).
    Up,
    /// The same level.
    Stay,
    /// Easier terrain.
    Down,
}

impl LevelMove {
    /// The level after this move from `level` under `rule` (the fixed rule keeps every level).
    pub fn apply(self, level: usize, rule: &TerrainCurriculum, rng: &mut impl RngExt) -> usize {
        match (rule.level_rule, self) {
            (LevelRule::Fixed, _) | (LevelRule::Curriculum, LevelMove::Stay) => level,
            (LevelRule::Curriculum, LevelMove::Up) if level + 1 >= rule.levels => {
                rng.random_range(0..rule.levels)
            }
            (LevelRule::Curriculum, LevelMove::Up) => level + 1,
            (LevelRule::Curriculum, LevelMove::Down) => level.saturating_sub(1),
        }
    }
}

fn distance_m(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule() -> TerrainCurriculum {
        TerrainCurriculum {
            kinds: vec!["flat".into()],
            levels: 5,
            start_level: 1,
            promote_distance_m: 4.0,
            level_rule: LevelRule::Curriculum,
        }
    }

    #[test]
    fn the_curriculum_moves_levels_and_the_fixed_rule_keeps_them() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let curriculum = TerrainCurriculum {
            levels: 5,
            ..rule()
        };
        assert_eq!(LevelMove::Up.apply(2, &curriculum, &mut rng), 3);
        assert_eq!(LevelMove::Down.apply(2, &curriculum, &mut rng), 1);
        assert_eq!(LevelMove::Down.apply(0, &curriculum, &mut rng), 0);
        assert_eq!(LevelMove::Stay.apply(2, &curriculum, &mut rng), 2);
        // Past the top: a random level, and over many draws every one of them.
        let mut seen = [false; 5];
        for _ in 0..200 {
            seen[LevelMove::Up.apply(4, &curriculum, &mut rng)] = true;
        }
        assert_eq!(seen, [true; 5]);
        let fixed = TerrainCurriculum {
            level_rule: LevelRule::Fixed,
            ..curriculum
        };
        for level in 0..5 {
            for judged in [LevelMove::Up, LevelMove::Down, LevelMove::Stay] {
                assert_eq!(judged.apply(level, &fixed, &mut rng), level);
            }
        }
    }

    /// Walk `legs` straight segments of `leg_s` at `speed_m_s`, each turned by `turn_rad`
    /// from the last, with the command tracked exactly (50 Hz periods). Returns the end.
    fn walk(
        odo: &mut Odometer,
        speed_m_s: f64,
        legs: usize,
        leg_s: f64,
        turn_rad: f64,
    ) -> [f64; 2] {
        let dt = 0.02;
        let mut xy = [0.0, 0.0];
        for leg in 0..legs {
            let heading = leg as f64 * turn_rad;
            for _ in 0..(leg_s / dt).round() as usize {
                xy[0] += speed_m_s * heading.cos() * dt;
                xy[1] += speed_m_s * heading.sin() * dt;
                odo.advance(xy, speed_m_s, dt);
            }
        }
        xy
    }

    #[test]
    fn a_robot_that_tracks_commands_that_turn_back_is_not_demoted() {
        // Four 5 s commands at 0.6 m/s, each reversing the last: 12 m walked, ~0 m net. The
        // old rule (net displacement against half the commanded path) demoted exactly this.
        let mut odo = Odometer::start([0.0, 0.0]);
        let end = walk(&mut odo, 0.6, 4, 5.0, std::f64::consts::PI);
        assert!(distance_m([0.0, 0.0], end) < 1e-6);
        assert!((odo.path_m() - 12.0).abs() < 1e-6, "{}", odo.path_m());
        assert_eq!(odo.judge(end, false, &rule()), LevelMove::Stay);
    }

    #[test]
    fn a_robot_that_crosses_ground_is_promoted() {
        let mut odo = Odometer::start([0.0, 0.0]);
        let end = walk(&mut odo, 0.6, 4, 5.0, 0.3);
        assert!(distance_m([0.0, 0.0], end) > 4.0);
        assert_eq!(odo.judge(end, false, &rule()), LevelMove::Up);
    }

    #[test]
    fn a_robot_that_walks_less_than_half_its_command_or_falls_is_demoted() {
        // Commanded 0.6 m/s for 20 s (12 m) but walking at 0.25 m/s: 5 m < 6 m.
        let mut odo = Odometer::start([0.0, 0.0]);
        let dt = 0.02;
        let mut xy = [0.0, 0.0];
        for _ in 0..1000 {
            xy[0] += 0.25 * dt;
            odo.advance(xy, 0.6, dt);
        }
        assert!((odo.path_m() - 5.0).abs() < 1e-6);
        assert_eq!(odo.judge(xy, false, &rule()), LevelMove::Down);

        let mut fallen = Odometer::start([0.0, 0.0]);
        let end = walk(&mut fallen, 0.6, 1, 3.0, 0.0);
        assert_eq!(fallen.judge(end, true, &rule()), LevelMove::Down);
    }

    #[test]
    fn standing_on_a_zero_command_keeps_the_level() {
        let mut odo = Odometer::start([1.0, 2.0]);
        for _ in 0..1000 {
            odo.advance([1.0, 2.0], 0.0, 0.02);
        }
        assert_eq!(odo.judge([1.0, 2.0], false, &rule()), LevelMove::Stay);
    }

    #[test]
    fn the_sampled_path_ignores_sway_within_a_sample() {
        // A ±2 cm sideways sway at 2.5 Hz on a straight 0.5 m/s walk: the sampled path stays
        // within 1 % of the 10 m walked, where summing every 20 ms step would add the sway.
        let mut odo = Odometer::start([0.0, 0.0]);
        let dt = 0.02;
        let mut end = [0.0, 0.0];
        for k in 1..=1000 {
            let t = k as f64 * dt;
            end = [0.5 * t, 0.02 * (2.0 * std::f64::consts::PI * 2.5 * t).sin()];
            odo.advance(end, 0.5, dt);
        }
        odo.sample(end);
        assert!((odo.path_m() - 10.0).abs() < 0.1, "{}", odo.path_m());
    }
}
