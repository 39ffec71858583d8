//! Scenario evaluation: run ball trackers side by side on one detection source and score them
//! against the truth. The synthetic scenes of the tests and the MuJoCo bench's simulated cameras
//! both plug in through [`BallScene`], so the same runner and the same error bins serve both.
//!
//! Not real-time code: the runner allocates freely.

use crate::estimator::{BallEstimate, BallEstimator, BallEstimatorConfig, RobotMotion};
use dribble_hal::types::BallDetection;

/// Horizontal range below which errors count as "near", m.
pub const NEAR_RANGE_M: f64 = 1.5;
/// Horizontal range up to which errors are scored at all ("far" from [`NEAR_RANGE_M`]), m.
pub const FAR_RANGE_M: f64 = 3.0;

/// Time after a tracker first reports the ball in a scene from which its velocity counts as
/// settled, s. Right after acquisition at 3 m the velocity is unobservable (see the crate docs),
/// so velocity is reported over all periods and over settled ones.
pub const VELOCITY_SETTLE_S: f64 = 0.5;

/// The truth at one skill period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneTruth {
    /// The robot's motion as the runtime would report it.
    pub motion: RobotMotion,
    /// Ball centre in the base frame, m.
    pub ball_position_base_m: [f64; 3],
    /// Ball velocity over the ground in base-frame axes, m/s.
    pub ball_velocity_base_m_s: [f64; 3],
}

/// A world that produces ball detections: a synthetic camera model or the simulator.
pub trait BallScene {
    /// Advance the world to `now_ns` and append every detection that *arrived* since the
    /// previous call (capture time plus latency elapsed), in arrival order. `None` ends the scene.
    fn advance(&mut self, now_ns: u64, arrived: &mut Vec<BallDetection>) -> Option<SceneTruth>;
}

/// Anything that turns detections into a per-period ball estimate.
pub trait BallTracker {
    /// A detection has arrived.
    fn push_detection(&mut self, detection: &BallDetection);
    /// One skill period.
    fn step(&mut self, now_ns: u64, motion: &RobotMotion) -> BallEstimate;
}

impl BallTracker for BallEstimator {
    fn push_detection(&mut self, detection: &BallDetection) {
        BallEstimator::push_detection(self, detection);
    }
    fn step(&mut self, now_ns: u64, motion: &RobotMotion) -> BallEstimate {
        BallEstimator::step(self, now_ns, motion)
    }
}

/// The no-filter baseline: the latest raw measurement (both range models fused per detection,
/// as the estimator does) held until the next, in the base frame at the time it arrived, with
/// the attitude at arrival and no latency or ego-motion compensation; the convention the
/// published dribbling policies were trained with. Velocity is the difference of the last two
/// measurements over their capture interval.
#[derive(Clone, Debug)]
pub struct HoldLastValue {
    config: BallEstimatorConfig,
    pending: Vec<BallDetection>,
    latest: Option<(u64, [f64; 3])>,
    velocity_m_s: [f64; 3],
}

impl HoldLastValue {
    /// A baseline measuring with `config`'s cameras, noise and range models.
    pub fn new(config: BallEstimatorConfig) -> Self {
        Self {
            config,
            pending: Vec::new(),
            latest: None,
            velocity_m_s: [0.0; 3],
        }
    }
}

impl BallTracker for HoldLastValue {
    fn push_detection(&mut self, detection: &BallDetection) {
        if detection.confidence >= self.config.min_confidence {
            self.pending.push(*detection);
        }
    }

    fn step(&mut self, now_ns: u64, motion: &RobotMotion) -> BallEstimate {
        let [roll, pitch, _] = motion.imu.roll_pitch_yaw();
        let height = motion
            .base_height_m
            .unwrap_or(self.config.nominal_base_height_m);
        for detection in self.pending.drain(..) {
            let Ok(m) = self
                .config
                .measure_detection(&detection, roll, pitch, height)
            else {
                continue;
            };
            let position: [f64; 3] = m.position_m.into();
            if let Some((t, previous)) = self.latest {
                let dt = detection.capture_stamp_ns.saturating_sub(t) as f64 * 1e-9;
                if dt > 0.0 {
                    self.velocity_m_s = core::array::from_fn(|k| (position[k] - previous[k]) / dt);
                }
            }
            self.latest = Some((detection.capture_stamp_ns, position));
        }
        let timeout_ns = (self.config.filter.lost_timeout_s * 1e9) as u64;
        let (position, seen) = match self.latest {
            Some((t, p)) => (p, now_ns.saturating_sub(t) <= timeout_ns),
            None => ([0.0; 3], false),
        };
        BallEstimate {
            stamp_ns: now_ns,
            position_base_m: position,
            velocity_base_m_s: self.velocity_m_s,
            position_covariance_base_m2: [[0.0; 3]; 3],
            ball_seen: seen,
        }
    }
}

/// A running sum of squared errors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SquaredErrorSum {
    /// Sum of squared error norms.
    pub sum_m2: f64,
    /// Number of samples.
    pub count: u64,
}

impl SquaredErrorSum {
    fn add(&mut self, a: &[f64; 3], b: &[f64; 3]) {
        self.sum_m2 += (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
        self.count += 1;
    }

    /// Root mean square of the error norm (NaN with no samples).
    pub fn rmse(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            (self.sum_m2 / self.count as f64).sqrt()
        }
    }

    fn merge(&mut self, other: &Self) {
        self.sum_m2 += other.sum_m2;
        self.count += other.count;
    }
}

/// A tracker's errors over a scenario, binned by the ball's true horizontal range.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackingErrors {
    /// Position errors with the ball within [`NEAR_RANGE_M`].
    pub position_near: SquaredErrorSum,
    /// Position errors with the ball from [`NEAR_RANGE_M`] to [`FAR_RANGE_M`].
    pub position_far: SquaredErrorSum,
    /// Velocity errors with the ball within [`NEAR_RANGE_M`].
    pub velocity_near: SquaredErrorSum,
    /// Velocity errors with the ball from [`NEAR_RANGE_M`] to [`FAR_RANGE_M`].
    pub velocity_far: SquaredErrorSum,
    /// Velocity errors within [`FAR_RANGE_M`], from [`VELOCITY_SETTLE_S`] after acquisition.
    pub velocity_settled: SquaredErrorSum,
    /// Periods with the ball within [`FAR_RANGE_M`].
    pub periods: u64,
    /// Of those, the periods the tracker reported the ball as seen (only these are scored).
    pub seen_periods: u64,
}

impl TrackingErrors {
    /// Score one period; `since_acquisition_s` is the time since the tracker first reported the
    /// ball in this scene.
    pub fn record(
        &mut self,
        truth: &SceneTruth,
        estimate: &BallEstimate,
        since_acquisition_s: f64,
    ) {
        let [x, y, _] = truth.ball_position_base_m;
        let range_m = x.hypot(y);
        if range_m > FAR_RANGE_M {
            return;
        }
        self.periods += 1;
        if !estimate.ball_seen {
            return;
        }
        self.seen_periods += 1;
        let (position, velocity) = if range_m < NEAR_RANGE_M {
            (&mut self.position_near, &mut self.velocity_near)
        } else {
            (&mut self.position_far, &mut self.velocity_far)
        };
        position.add(&estimate.position_base_m, &truth.ball_position_base_m);
        velocity.add(&estimate.velocity_base_m_s, &truth.ball_velocity_base_m_s);
        if since_acquisition_s >= VELOCITY_SETTLE_S {
            self.velocity_settled
                .add(&estimate.velocity_base_m_s, &truth.ball_velocity_base_m_s);
        }
    }

    /// Add another scenario's errors.
    pub fn merge(&mut self, other: &Self) {
        self.position_near.merge(&other.position_near);
        self.position_far.merge(&other.position_far);
        self.velocity_near.merge(&other.velocity_near);
        self.velocity_far.merge(&other.velocity_far);
        self.velocity_settled.merge(&other.velocity_settled);
        self.periods += other.periods;
        self.seen_periods += other.seen_periods;
    }

    /// Velocity errors over both bins.
    pub fn velocity(&self) -> SquaredErrorSum {
        let mut all = self.velocity_near;
        all.merge(&self.velocity_far);
        all
    }

    /// Fraction of scored periods with the ball reported seen.
    pub fn coverage(&self) -> f64 {
        if self.periods == 0 {
            0.0
        } else {
            self.seen_periods as f64 / self.periods as f64
        }
    }
}

/// Run `trackers` side by side on `scene`, one step every `period_ns` from `start_ns`, until the
/// scene ends. Every tracker sees the same detections in the same order. Returns one
/// [`TrackingErrors`] per tracker.
pub fn run_scene(
    scene: &mut dyn BallScene,
    trackers: &mut [&mut dyn BallTracker],
    start_ns: u64,
    period_ns: u64,
) -> Vec<TrackingErrors> {
    let mut errors = vec![TrackingErrors::default(); trackers.len()];
    let mut acquired_ns: Vec<Option<u64>> = vec![None; trackers.len()];
    let mut arrived = Vec::new();
    let mut now_ns = start_ns;
    loop {
        arrived.clear();
        let Some(truth) = scene.advance(now_ns, &mut arrived) else {
            break;
        };
        for ((tracker, score), acquired) in trackers
            .iter_mut()
            .zip(errors.iter_mut())
            .zip(acquired_ns.iter_mut())
        {
            for detection in &arrived {
                tracker.push_detection(detection);
            }
            let estimate = tracker.step(now_ns, &truth.motion);
            if estimate.ball_seen && acquired.is_none() {
                *acquired = Some(now_ns);
            }
            let since_s = acquired.map_or(0.0, |t| (now_ns - t) as f64 * 1e-9);
            score.record(&truth, &estimate, since_s);
        }
        now_ns += period_ns;
    }
    errors
}

/// The side-by-side table: one row per tracker, RMSEs in cm and m/s.
pub fn format_table(rows: &[(&str, TrackingErrors)]) -> String {
    let mut out = format!(
        "{:<22} {:>10} {:>12} {:>10} {:>12} {:>10} {:>12} {:>7}\n",
        "tracker",
        "pos<1.5 cm",
        "pos1.5-3 cm",
        "vel<1.5",
        "vel1.5-3 m/s",
        "vel m/s",
        "vel settled",
        "seen %"
    );
    for (name, e) in rows {
        out += &format!(
            "{:<22} {:>10.2} {:>12.2} {:>10.3} {:>12.3} {:>10.3} {:>12.3} {:>7.1}\n",
            name,
            100.0 * e.position_near.rmse(),
            100.0 * e.position_far.rmse(),
            e.velocity_near.rmse(),
            e.velocity_far.rmse(),
            e.velocity().rmse(),
            e.velocity_settled.rmse(),
            100.0 * e.coverage()
        );
    }
    out
}

/// The perception issue's targets for a fused tracker, checked against a baseline (normally
/// hold-last-value): position RMSE ≤ 4 cm within [`NEAR_RANGE_M`] and ≤ 10 cm beyond it;
/// velocity RMSE ≤ 0.15 m/s within [`NEAR_RANGE_M`] and once settled ([`VELOCITY_SETTLE_S`]
/// after acquisition — over all periods the first half second after acquiring a ball 3 m away
/// dominates, and velocity is not observable from a few detections there, for any estimator);
/// better than the baseline in position and velocity; coverage above 95 %. Returns one line per
/// missed target, so the synthetic and the simulator scenario tests assert exactly the same.
pub fn missed_targets(fused: &TrackingErrors, baseline: &TrackingErrors) -> Vec<String> {
    let checks = [
        (
            "position within 1.5 m ≤ 0.04 m",
            fused.position_near.rmse(),
            fused.position_near.rmse() <= 0.04,
        ),
        (
            "position 1.5–3 m ≤ 0.10 m",
            fused.position_far.rmse(),
            fused.position_far.rmse() <= 0.10,
        ),
        (
            "velocity within 1.5 m ≤ 0.15 m/s",
            fused.velocity_near.rmse(),
            fused.velocity_near.rmse() <= 0.15,
        ),
        (
            "velocity settled ≤ 0.15 m/s",
            fused.velocity_settled.rmse(),
            fused.velocity_settled.rmse() <= 0.15,
        ),
        (
            "position within 1.5 m below the baseline",
            fused.position_near.rmse(),
            fused.position_near.rmse() < baseline.position_near.rmse(),
        ),
        (
            "position 1.5–3 m below the baseline",
            fused.position_far.rmse(),
            fused.position_far.rmse() < baseline.position_far.rmse(),
        ),
        (
            "velocity below the baseline",
            fused.velocity().rmse(),
            fused.velocity().rmse() < baseline.velocity().rmse(),
        ),
        ("coverage > 0.95", fused.coverage(), fused.coverage() > 0.95),
    ];
    checks
        .iter()
        .filter(|(_, _, met)| !met)
        .map(|(target, value, _)| format!("{target}: got {value}"))
        .collect()
}
