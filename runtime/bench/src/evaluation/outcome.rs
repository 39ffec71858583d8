//! The outcome of one evaluation trial, decided from a trajectory of per-period samples.
//!
//! The classifier is a pure state machine over [`Sample`]s: [`Classifier::push`] decides as
//! soon as the trajectory so far fixes the outcome (so a trial can stop there), and
//! [`classify`] folds a whole trajectory. The trial runner and the unit tests use the same
//! function, so the rules tested here are the rules the bench applies.
//!
//! # Rules, checked on every sample in this order
//!
//! 1. **Fall**: the supervisor is in Damping (a fault: tilt, stale state, non-finite model
//!    output, deadline misses, joint limits; the robot then sinks down), at any time.
//! 2. The remaining rules apply only while Running (after the stand-up); time is counted from
//!    the first Running sample.
//! 3. **Fall**: |roll| or |pitch| beyond [`Criteria::tilt_limit_rad`], or the base lower than
//!    [`Criteria::fall_height_m`] above the terrain beneath it.
//! 4. **Boundary**, a **success** (the paper's definition: the boundary reached without a
//!    fall): on a single tile ([`Geometry::every_edge_is_boundary`]) the base reaches any edge
//!    of the tile; on the course, its far edge ([`Geometry::boundary_x_m`]).
//! 5. **Out of bounds** (the course only): the base leaves it sideways (|y| beyond the
//!    half-width) or walks back off the start apron (x below [`Geometry::back_x_m`]).
//! 6. **Timeout**: Running for [`Criteria::time_limit_s`] (or the trajectory ends) undecided.
//!
//! The verdict's sample carries the base–ball distance at the boundary: the stricter rate
//! reported beside the paper's counts the successes with the ball within
//! [`Criteria::control_radius_m`] there ([`Verdict::with_ball`]).

use dribble_runtime::supervisor::Mode;
use serde::{Deserialize, Serialize};

/// Slack on time comparisons, s: sample times are ns / 1e9 and their differences may miss a
/// whole number of seconds by an ulp, which must not delay a decision by a sample.
const TIME_EPSILON_S: f64 = 1e-9;

/// How a trial ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The boundary reached without a fall.
    Success,
    /// Damping, tilt beyond the limit or the base too low.
    Fall,
    /// The time limit reached undecided.
    Timeout,
    /// The robot left the terrain sideways or backwards.
    OutOfBounds,
}

impl Outcome {
    /// All outcomes, in the order reports list them.
    pub const ALL: [Outcome; 4] = [
        Outcome::Success,
        Outcome::Fall,
        Outcome::OutOfBounds,
        Outcome::Timeout,
    ];

    /// The name used in results and reports.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Fall => "fall",
            Outcome::Timeout => "timeout",
            Outcome::OutOfBounds => "out_of_bounds",
        }
    }
}

/// Thresholds of the classifier (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Criteria {
    /// A success counts "with the ball" when the ball is within this planar distance of the
    /// base at the boundary, m.
    pub control_radius_m: f64,
    /// A base lower than this above the terrain is a fall, m (a Go2 stands near 0.25–0.28 m,
    /// a Go1 near 0.26–0.285 m; a lying robot's base is below 0.12 m).
    pub fall_height_m: f64,
    /// |roll| or |pitch| beyond this is a fall, rad (the supervisor's default limit).
    pub tilt_limit_rad: f64,
    /// Running time after which an undecided trial times out, s.
    pub time_limit_s: f64,
}

impl Criteria {
    /// The bench's thresholds with a time limit: ball within 1 m, fall below 0.15 m or beyond
    /// 0.8 rad.
    pub fn with_time_limit(time_limit_s: f64) -> Self {
        Self {
            control_radius_m: 1.0,
            fall_height_m: 0.15,
            tilt_limit_rad: 0.8,
            time_limit_s,
        }
    }
}

/// Where the terrain ends, in the world frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    /// The +x edge: reaching it is the boundary, m.
    pub boundary_x_m: f64,
    /// Half-width of the terrain along y, m.
    pub half_width_m: f64,
    /// The −x edge (the tile's, or the back of the course's start apron), m.
    pub back_x_m: f64,
    /// A single tile, left in any direction: every edge is the boundary. The course is walked
    /// along +x: its other edges are out of bounds.
    pub every_edge_is_boundary: bool,
}

/// One sample of a trial (ground truth from the simulator, plus the supervisor's mode).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Virtual time since the trial started, s.
    pub time_s: f64,
    /// The supervisor's mode.
    pub mode: Mode,
    /// The low-level skill driving the robot (index in the high-level actor's order).
    pub active_skill: Option<u8>,
    /// Base position (world), m.
    pub base_position_m: [f64; 3],
    /// Base roll, rad.
    pub roll_rad: f64,
    /// Base pitch, rad.
    pub pitch_rad: f64,
    /// Base height above the terrain beneath it, m.
    pub base_height_m: f64,
    /// Ball position (world), m.
    pub ball_position_m: [f64; 3],
    /// Ball velocity (world), m/s.
    pub ball_velocity_m_s: [f64; 3],
}

impl Sample {
    /// Planar distance between the base and the ball, m.
    pub fn ball_distance_m(&self) -> f64 {
        let dx = self.ball_position_m[0] - self.base_position_m[0];
        let dy = self.ball_position_m[1] - self.base_position_m[1];
        (dx * dx + dy * dy).sqrt()
    }
}

/// The decision on a trial.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// How it ended.
    pub outcome: Outcome,
    /// Why, in words with the numbers that decided it.
    pub cause: String,
    /// Running time at the decision, s (0 if never Running).
    pub time_s: f64,
    /// The sample the decision was made on (the last one for a timeout), if any.
    pub at: Option<Sample>,
}

impl Verdict {
    /// A success with the ball within `control_radius_m` of the base at the boundary (the
    /// stricter rate reported beside the paper's).
    pub fn with_ball(&self, control_radius_m: f64) -> bool {
        self.outcome == Outcome::Success
            && self
                .at
                .is_some_and(|s| s.ball_distance_m() <= control_radius_m)
    }
}

/// The classifier's state over a trajectory (see the module docs).
#[derive(Clone, Debug)]
pub struct Classifier {
    criteria: Criteria,
    geometry: Geometry,
    running_since_s: Option<f64>,
    last: Option<Sample>,
    verdict: Option<Verdict>,
}

impl Classifier {
    /// A classifier for one trial.
    pub fn new(criteria: Criteria, geometry: Geometry) -> Self {
        Self {
            criteria,
            geometry,
            running_since_s: None,
            last: None,
            verdict: None,
        }
    }

    /// Take the next sample; the verdict once one is reached (samples after it are ignored).
    pub fn push(&mut self, sample: &Sample) -> Option<&Verdict> {
        if self.verdict.is_none() {
            self.last = Some(*sample);
            self.verdict = self.decide(sample).map(|(outcome, cause, time_s)| Verdict {
                outcome,
                cause,
                time_s,
                at: Some(*sample),
            });
        }
        self.verdict.as_ref()
    }

    fn decide(&mut self, s: &Sample) -> Option<(Outcome, String, f64)> {
        let c = self.criteria;
        let g = self.geometry;
        let running_time = |since: Option<f64>| since.map_or(0.0, |t0| s.time_s - t0);
        if s.mode == Mode::Damping {
            return Some((
                Outcome::Fall,
                "supervisor entered Damping (a fault)".into(),
                running_time(self.running_since_s),
            ));
        }
        if s.mode != Mode::Running {
            return None;
        }
        let since = *self.running_since_s.get_or_insert(s.time_s);
        let t = s.time_s - since;
        let tilt = s.roll_rad.abs().max(s.pitch_rad.abs());
        if tilt > c.tilt_limit_rad {
            let cause = format!(
                "tilt {:.2} rad beyond {} rad (roll {:.2}, pitch {:.2})",
                tilt, c.tilt_limit_rad, s.roll_rad, s.pitch_rad
            );
            return Some((Outcome::Fall, cause, t));
        }
        if s.base_height_m < c.fall_height_m {
            let cause = format!(
                "base {:.3} m above the terrain, below {} m",
                s.base_height_m, c.fall_height_m
            );
            return Some((Outcome::Fall, cause, t));
        }
        let [x, y, _] = s.base_position_m;
        let ball = s.ball_distance_m();
        if g.every_edge_is_boundary
            && (x >= g.boundary_x_m || x <= g.back_x_m || y.abs() >= g.half_width_m)
        {
            let cause =
                format!("tile edge reached at ({x:.2}, {y:.2}) m, the ball {ball:.2} m away");
            return Some((Outcome::Success, cause, t));
        }
        if y.abs() > g.half_width_m {
            let cause = format!("base at y = {y:.2} m, beyond ±{} m", g.half_width_m);
            return Some((Outcome::OutOfBounds, cause, t));
        }
        if x < g.back_x_m {
            let cause = format!(
                "base at x = {x:.2} m, behind the apron edge {} m",
                g.back_x_m
            );
            return Some((Outcome::OutOfBounds, cause, t));
        }
        if x >= g.boundary_x_m {
            let cause = format!(
                "boundary x = {} m reached with the ball {ball:.2} m away",
                g.boundary_x_m
            );
            return Some((Outcome::Success, cause, t));
        }
        if t >= c.time_limit_s - TIME_EPSILON_S {
            return Some((
                Outcome::Timeout,
                format!("{} s limit reached", c.time_limit_s),
                t,
            ));
        }
        None
    }

    /// The verdict, whether decided or not yet.
    pub fn verdict(&self) -> Option<&Verdict> {
        self.verdict.as_ref()
    }

    /// End of the trajectory: the verdict, or a timeout when none was reached.
    pub fn finish(self) -> Verdict {
        if let Some(v) = self.verdict {
            return v;
        }
        let (time_s, cause) = match (self.running_since_s, self.last) {
            (Some(t0), Some(last)) => (
                last.time_s - t0,
                format!("trial ended after {:.2} s Running", last.time_s - t0),
            ),
            _ => (0.0, "trial ended before Running".to_string()),
        };
        Verdict {
            outcome: Outcome::Timeout,
            cause,
            time_s,
            at: self.last,
        }
    }
}

/// Classify a whole trajectory (see the module docs).
pub fn classify(samples: &[Sample], criteria: Criteria, geometry: Geometry) -> Verdict {
    let mut classifier = Classifier::new(criteria, geometry);
    for s in samples {
        if classifier.push(s).is_some() {
            break;
        }
    }
    classifier.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GEOMETRY: Geometry = Geometry {
        boundary_x_m: 10.0,
        half_width_m: 5.0,
        back_x_m: -4.0,
        every_edge_is_boundary: false,
    };

    /// A 5 m tile around the start at x = −1 m.
    const TILE: Geometry = Geometry {
        boundary_x_m: 1.5,
        half_width_m: 2.5,
        back_x_m: -3.5,
        every_edge_is_boundary: true,
    };

    fn criteria() -> Criteria {
        Criteria::with_time_limit(20.0)
    }

    /// A robot standing up for 2.5 s, then walking at `speed` along +x from x = −1 m with the
    /// ball `ball_ahead_m` in front, sampled every 20 ms for `duration_s`.
    fn walk(speed_m_s: f64, ball_ahead_m: f64, duration_s: f64) -> Vec<Sample> {
        // k / 50 is exact for the times the tests name (2.5 s is k = 125).
        (0..=(duration_s * 50.0).round() as usize)
            .map(|k| {
                let time_s = k as f64 / 50.0;
                let running = k >= 125;
                let x = -1.0
                    + if running {
                        speed_m_s * (time_s - 2.5)
                    } else {
                        0.0
                    };
                Sample {
                    time_s,
                    mode: if running {
                        Mode::Running
                    } else {
                        Mode::StandUp
                    },
                    active_skill: running.then_some(0),
                    base_position_m: [x, 0.0, 0.27],
                    roll_rad: 0.0,
                    pitch_rad: 0.0,
                    base_height_m: if running { 0.27 } else { 0.1 },
                    ball_position_m: [x + ball_ahead_m, 0.1, 0.0889],
                    ball_velocity_m_s: [speed_m_s, 0.0, 0.0],
                }
            })
            .collect()
    }

    #[test]
    fn dribbling_across_the_boundary_is_a_success() {
        let v = classify(&walk(1.0, 0.4, 22.5), criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Success, "{v:?}");
        // x = −1 + (t − 2.5) reaches 10 at t = 13.5 s: 11 s of Running.
        assert!((v.time_s - 11.0).abs() < 1e-9, "{}", v.time_s);
        assert_eq!(
            v.cause,
            "boundary x = 10 m reached with the ball 0.41 m away"
        );
        assert!((v.at.unwrap().base_position_m[0] - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_tilted_or_low_base_or_damping_is_a_fall() {
        let mut samples = walk(1.0, 0.4, 22.5);
        samples[300].pitch_rad = -0.9;
        let v = classify(&samples, criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Fall);
        assert_eq!(
            v.cause,
            "tilt 0.90 rad beyond 0.8 rad (roll 0.00, pitch -0.90)"
        );
        // Sample 300 is at 6 s: 3.5 s of Running.
        assert!((v.time_s - 3.5).abs() < 1e-9);

        let mut samples = walk(1.0, 0.4, 22.5);
        samples[200].base_height_m = 0.1;
        let v = classify(&samples, criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Fall);
        assert_eq!(v.cause, "base 0.100 m above the terrain, below 0.15 m");

        let mut samples = walk(1.0, 0.4, 22.5);
        for s in &mut samples[400..] {
            s.mode = Mode::Damping;
        }
        let v = classify(&samples, criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Fall);
        assert_eq!(v.cause, "supervisor entered Damping (a fault)");
        assert!((v.time_s - 5.5).abs() < 1e-9);
    }

    #[test]
    fn the_stand_up_is_not_judged() {
        // Before Running the base is 0.1 m high in `walk`, which would be a fall.
        let v = classify(&walk(1.0, 0.4, 2.48), criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Timeout);
        assert_eq!(v.cause, "trial ended before Running");
        assert_eq!(v.time_s, 0.0);
    }

    #[test]
    fn the_boundary_without_the_ball_is_a_success_but_not_with_the_ball() {
        // Ball 2.5 m ahead from x = 8 m on: the paper's success, not the stricter one.
        let mut samples = walk(1.0, 0.4, 22.5);
        for s in &mut samples {
            if s.base_position_m[0] >= 8.0 {
                s.ball_position_m[0] = s.base_position_m[0] + 2.5;
            }
        }
        let v = classify(&samples, criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Success);
        assert!(!v.with_ball(criteria().control_radius_m));
        assert_eq!(
            v.cause,
            "boundary x = 10 m reached with the ball 2.50 m away"
        );
        let v = classify(&walk(1.0, 0.4, 22.5), criteria(), GEOMETRY);
        assert!(v.with_ball(criteria().control_radius_m));
    }

    #[test]
    fn any_edge_of_a_single_tile_is_the_boundary() {
        // Forward: x = −1 + (t − 2.5) reaches 1.5 at t = 5 s, 2.5 s of Running.
        let v = classify(&walk(1.0, 0.4, 22.5), criteria(), TILE);
        assert_eq!(v.outcome, Outcome::Success, "{v:?}");
        assert!((v.time_s - 2.5).abs() < 1e-9, "{}", v.time_s);
        // Backwards, where the course would call it out of bounds.
        let v = classify(&walk(-1.0, -0.4, 22.5), criteria(), TILE);
        assert_eq!(v.outcome, Outcome::Success, "{v:?}");
        assert_eq!(
            v.cause,
            "tile edge reached at (-3.50, 0.00) m, the ball 0.41 m away"
        );
        // Sideways.
        let mut samples = walk(0.0, 0.4, 22.5);
        for (k, s) in samples.iter_mut().enumerate().skip(125) {
            s.base_position_m[1] = -((k - 125) as f64) / 50.0;
        }
        let v = classify(&samples, criteria(), TILE);
        assert_eq!(v.outcome, Outcome::Success);
        assert!((v.time_s - 2.5).abs() < 1e-9, "{}", v.time_s);
    }

    #[test]
    fn standing_still_times_out() {
        let v = classify(&walk(0.0, 0.4, 30.0), criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Timeout);
        assert_eq!(v.cause, "20 s limit reached");
        assert!((v.time_s - 20.0).abs() < 1e-9, "{}", v.time_s);
        // A trajectory that ends early is a timeout too, with its Running time.
        let v = classify(&walk(0.0, 0.4, 12.5), criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::Timeout);
        assert_eq!(v.cause, "trial ended after 10.00 s Running");
    }

    #[test]
    fn leaving_the_terrain_is_out_of_bounds() {
        let mut samples = walk(1.0, 0.4, 22.5);
        for (k, s) in samples.iter_mut().enumerate().skip(125) {
            // Drifting left at 1 m/s from t = 2.5 s.
            s.base_position_m[1] = (k - 125) as f64 / 50.0;
            s.ball_position_m[1] = s.base_position_m[1];
        }
        let v = classify(&samples, criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::OutOfBounds);
        assert_eq!(v.cause, "base at y = 5.02 m, beyond ±5 m");
        let v = classify(&walk(-1.0, -0.4, 22.5), criteria(), GEOMETRY);
        assert_eq!(v.outcome, Outcome::OutOfBounds);
        assert_eq!(v.cause, "base at x = -4.02 m, behind the apron edge -4 m");
    }

    #[test]
    fn samples_after_the_verdict_are_ignored() {
        let mut c = Classifier::new(criteria(), GEOMETRY);
        let samples = walk(1.0, 0.4, 22.5);
        let mut decided_at = None;
        for (k, s) in samples.iter().enumerate() {
            if c.push(s).is_some() && decided_at.is_none() {
                decided_at = Some(k);
            }
        }
        // t = 13.5 s is sample 675.
        assert_eq!(decided_at, Some(675));
        assert_eq!(c.verdict().unwrap().outcome, Outcome::Success);
        assert_eq!(c.finish().at.unwrap().time_s, samples[675].time_s);
    }
}
