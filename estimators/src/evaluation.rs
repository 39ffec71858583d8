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
/// settled, s. Right after the first detection at 3 m the velocity is barely observable (see
/// the crate docs), so velocity is reported over all reported periods and over settled ones.
pub const VELOCITY_SETTLE_S: f64 = 0.5;

/// Width of the range bins of the breakdown, m: [`FAR_RANGE_M`] in six.
pub const RANGE_BIN_M: f64 = 0.5;
/// Range bins of the breakdown.
pub const RANGE_BINS: usize = 6;
/// Width of the time-since-acquisition bins of the breakdown, s.
pub const AGE_BIN_S: f64 = 0.1;
/// Time-since-acquisition bins: ten of [`AGE_BIN_S`], the last one open-ended.
pub const AGE_BINS: usize = 11;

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

/// Signed errors along the ball's bearing from the robot (horizontal, away from the robot
/// positive): a bias in range shows here, and a range bias that changes with range shows as a
/// radial velocity bias.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RadialBias {
    /// Sum of the radial position errors, m.
    pub position_sum_m: f64,
    /// Sum of the radial velocity errors, m/s.
    pub velocity_sum_m_s: f64,
    /// Number of samples.
    pub count: u64,
}

impl RadialBias {
    fn add(&mut self, truth: &SceneTruth, estimate: &BallEstimate) {
        let [x, y, _] = truth.ball_position_base_m;
        let range = x.hypot(y);
        if range <= 0.0 {
            return;
        }
        let (ux, uy) = (x / range, y / range);
        let p = estimate.position_base_m;
        let v = estimate.velocity_base_m_s;
        let tv = truth.ball_velocity_base_m_s;
        self.position_sum_m += ux * (p[0] - x) + uy * (p[1] - y);
        self.velocity_sum_m_s += ux * (v[0] - tv[0]) + uy * (v[1] - tv[1]);
        self.count += 1;
    }

    /// Mean radial position error, m (NaN with no samples).
    pub fn position_m(&self) -> f64 {
        self.position_sum_m / self.count as f64
    }

    /// Mean radial velocity error, m/s (NaN with no samples).
    pub fn velocity_m_s(&self) -> f64 {
        self.velocity_sum_m_s / self.count as f64
    }

    fn merge(&mut self, other: &Self) {
        self.position_sum_m += other.position_sum_m;
        self.velocity_sum_m_s += other.velocity_sum_m_s;
        self.count += other.count;
    }
}

/// A tracker's errors over a scenario, binned by the ball's true horizontal range, with a finer
/// breakdown by range and by time since acquisition ([`format_breakdown`]).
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
    /// Position errors per [`RANGE_BIN_M`] of true range.
    pub position_by_range: [SquaredErrorSum; RANGE_BINS],
    /// Velocity errors per [`RANGE_BIN_M`] of true range.
    pub velocity_by_range: [SquaredErrorSum; RANGE_BINS],
    /// Radial biases per [`RANGE_BIN_M`] of true range.
    pub radial_bias_by_range: [RadialBias; RANGE_BINS],
    /// Velocity errors per [`AGE_BIN_S`] since acquisition.
    pub velocity_by_age: [SquaredErrorSum; AGE_BINS],
    /// Periods with the ball within [`FAR_RANGE_M`].
    pub periods: u64,
    /// Of those, the periods the tracker reported the ball as seen (only these are scored).
    pub seen_periods: u64,
    /// Of those, periods after the first detection arrived but before the tracker first
    /// reported the ball: what a tentative-track rule withholds.
    pub withheld_periods: u64,
    /// Scenes in which the tracker reported the ball.
    pub acquisitions: u64,
    /// Sum over scenes of the time from the first detection's arrival to the first report, s.
    pub acquisition_delay_sum_s: f64,
    /// The longest of those delays, s.
    pub acquisition_delay_max_s: f64,
}

/// Where a tracker stands in a scene, for [`TrackingErrors::record`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Acquisition {
    /// Some detection has arrived in this scene.
    pub detections_arrived: bool,
    /// Time since the tracker first reported the ball in this scene, s, once it has.
    pub since_s: Option<f64>,
}

impl TrackingErrors {
    /// Score one period.
    pub fn record(
        &mut self,
        truth: &SceneTruth,
        estimate: &BallEstimate,
        acquisition: Acquisition,
    ) {
        let [x, y, _] = truth.ball_position_base_m;
        let range_m = x.hypot(y);
        if range_m > FAR_RANGE_M {
            return;
        }
        self.periods += 1;
        if !estimate.ball_seen {
            if acquisition.detections_arrived && acquisition.since_s.is_none() {
                self.withheld_periods += 1;
            }
            return;
        }
        self.seen_periods += 1;
        let since_acquisition_s = acquisition.since_s.unwrap_or(0.0);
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
        let range_bin = ((range_m / RANGE_BIN_M) as usize).min(RANGE_BINS - 1);
        self.position_by_range[range_bin]
            .add(&estimate.position_base_m, &truth.ball_position_base_m);
        self.velocity_by_range[range_bin]
            .add(&estimate.velocity_base_m_s, &truth.ball_velocity_base_m_s);
        self.radial_bias_by_range[range_bin].add(truth, estimate);
        let age_bin = ((since_acquisition_s / AGE_BIN_S) as usize).min(AGE_BINS - 1);
        self.velocity_by_age[age_bin]
            .add(&estimate.velocity_base_m_s, &truth.ball_velocity_base_m_s);
    }

    /// Count one scene's acquisition, `delay_s` after its first detection arrived.
    pub fn record_acquisition(&mut self, delay_s: f64) {
        self.acquisitions += 1;
        self.acquisition_delay_sum_s += delay_s;
        self.acquisition_delay_max_s = self.acquisition_delay_max_s.max(delay_s);
    }

    /// Add another scenario's errors.
    pub fn merge(&mut self, other: &Self) {
        self.position_near.merge(&other.position_near);
        self.position_far.merge(&other.position_far);
        self.velocity_near.merge(&other.velocity_near);
        self.velocity_far.merge(&other.velocity_far);
        self.velocity_settled.merge(&other.velocity_settled);
        for k in 0..RANGE_BINS {
            self.position_by_range[k].merge(&other.position_by_range[k]);
            self.velocity_by_range[k].merge(&other.velocity_by_range[k]);
            self.radial_bias_by_range[k].merge(&other.radial_bias_by_range[k]);
        }
        for k in 0..AGE_BINS {
            self.velocity_by_age[k].merge(&other.velocity_by_age[k]);
        }
        self.periods += other.periods;
        self.seen_periods += other.seen_periods;
        self.withheld_periods += other.withheld_periods;
        self.acquisitions += other.acquisitions;
        self.acquisition_delay_sum_s += other.acquisition_delay_sum_s;
        self.acquisition_delay_max_s = self
            .acquisition_delay_max_s
            .max(other.acquisition_delay_max_s);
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

    /// Fraction of scored periods with the ball reported seen, not counting the periods
    /// withheld before acquisition: whether a tracker keeps the ball once it reports it.
    pub fn coverage_after_acquisition(&self) -> f64 {
        let periods = self.periods - self.withheld_periods;
        if periods == 0 {
            0.0
        } else {
            self.seen_periods as f64 / periods as f64
        }
    }

    /// Mean time from a scene's first detection to the tracker's first report, s.
    pub fn mean_acquisition_delay_s(&self) -> f64 {
        self.acquisition_delay_sum_s / self.acquisitions as f64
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
    let mut first_arrival_ns = None;
    let mut arrived = Vec::new();
    let mut now_ns = start_ns;
    loop {
        arrived.clear();
        let Some(truth) = scene.advance(now_ns, &mut arrived) else {
            break;
        };
        if !arrived.is_empty() && first_arrival_ns.is_none() {
            first_arrival_ns = Some(now_ns);
        }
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
                let first_ns = first_arrival_ns.unwrap_or(now_ns);
                score.record_acquisition((now_ns - first_ns) as f64 * 1e-9);
            }
            let acquisition = Acquisition {
                detections_arrived: first_arrival_ns.is_some(),
                since_s: acquired.map(|t| (now_ns - t) as f64 * 1e-9),
            };
            score.record(&truth, &estimate, acquisition);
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

/// Each tracker's RMSEs divided by the first row's (the fused filter's), column by column, with
/// its coverage: how much the fusion and the filter buy. Each tracker is scored over the
/// periods it reports the ball, so trackers with different tentative-track delays are scored
/// over different periods (the seen % column says how many).
pub fn format_ratios(rows: &[(&str, TrackingErrors)]) -> String {
    let Some((reference_name, reference)) = rows.first() else {
        return String::new();
    };
    let columns = |e: &TrackingErrors| {
        [
            e.position_near.rmse(),
            e.position_far.rmse(),
            e.velocity_near.rmse(),
            e.velocity_far.rmse(),
            e.velocity().rmse(),
            e.velocity_settled.rmse(),
        ]
    };
    let base = columns(reference);
    let mut out = format!(
        "RMSE / {reference_name}\n{:<22} {:>10} {:>12} {:>10} {:>12} {:>10} {:>12} {:>7}\n",
        "tracker", "pos<1.5", "pos1.5-3", "vel<1.5", "vel1.5-3", "vel", "vel settled", "seen %"
    );
    for (name, e) in &rows[1..] {
        let c = columns(e);
        out += &format!(
            "{:<22} {:>10.2} {:>12.2} {:>10.2} {:>12.2} {:>10.2} {:>12.2} {:>7.1}\n",
            name,
            c[0] / base[0],
            c[1] / base[1],
            c[2] / base[2],
            c[3] / base[3],
            c[4] / base[4],
            c[5] / base[5],
            100.0 * e.coverage()
        );
    }
    out
}

/// One tracker's errors by range bin (RMSE, mean radial bias) and by time since acquisition
/// (velocity RMSE), and its acquisition delays: where the errors come from.
pub fn format_breakdown(name: &str, e: &TrackingErrors) -> String {
    let mut out = format!(
        "{name}: by true range\n{:<10} {:>8} {:>10} {:>12} {:>10} {:>12}\n",
        "range m", "periods", "pos cm", "radial cm", "vel m/s", "radial m/s"
    );
    for k in 0..RANGE_BINS {
        let lo = k as f64 * RANGE_BIN_M;
        out += &format!(
            "{:<10} {:>8} {:>10.2} {:>+12.2} {:>10.3} {:>+12.3}\n",
            format!("{lo:.1}-{:.1}", lo + RANGE_BIN_M),
            e.position_by_range[k].count,
            100.0 * e.position_by_range[k].rmse(),
            100.0 * e.radial_bias_by_range[k].position_m(),
            e.velocity_by_range[k].rmse(),
            e.radial_bias_by_range[k].velocity_m_s(),
        );
    }
    out += &format!(
        "{name}: velocity by time since acquisition\n{:<10} {:>8} {:>10}\n",
        "since s", "periods", "vel m/s"
    );
    for k in 0..AGE_BINS {
        let lo = k as f64 * AGE_BIN_S;
        let label = if k + 1 == AGE_BINS {
            format!(">={lo:.1}")
        } else {
            format!("{lo:.1}-{:.1}", lo + AGE_BIN_S)
        };
        out += &format!(
            "{label:<10} {:>8} {:>10.3}\n",
            e.velocity_by_age[k].count,
            e.velocity_by_age[k].rmse()
        );
    }
    out += &format!(
        "{name}: {} acquisitions, {:.3} s mean / {:.3} s worst from the first detection to the \
         first report; {} of {} periods withheld before acquisition; coverage {:.1} %, {:.1} % \
         after acquisition\n",
        e.acquisitions,
        e.mean_acquisition_delay_s(),
        e.acquisition_delay_max_s,
        e.withheld_periods,
        e.periods,
        100.0 * e.coverage(),
        100.0 * e.coverage_after_acquisition()
    );
    out
}

/// Longest mean time from a scene's first detection to the tracker's first report, s: a
/// track first seen 3 m away is confirmed once its velocity is known (the crate docs).
pub const MAX_MEAN_ACQUISITION_DELAY_S: f64 = 0.75;
/// Longest time from a scene's first detection to the tracker's first report, s.
pub const MAX_ACQUISITION_DELAY_S: f64 = 1.0;

/// The perception issue's targets for a fused tracker, checked against a baseline (normally
/// hold-last-value): position RMSE ≤ 4 cm within [`NEAR_RANGE_M`] and ≤ 10 cm beyond it;
/// velocity RMSE ≤ 0.15 m/s over every period the tracker reports the ball, within
/// [`NEAR_RANGE_M`], and once settled ([`VELOCITY_SETTLE_S`] after acquisition); better than
/// the baseline in position and velocity; once the ball is reported, coverage above 95 %; the
/// periods a tentative track withholds bounded by the time from the first detection to the
/// first report, [`MAX_MEAN_ACQUISITION_DELAY_S`] on average and [`MAX_ACQUISITION_DELAY_S`] at
/// worst. Returns one line per missed target, so the synthetic and the simulator scenario tests
/// assert exactly the same.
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
            "velocity over all reported periods ≤ 0.15 m/s",
            fused.velocity().rmse(),
            fused.velocity().rmse() <= 0.15,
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
        (
            "coverage after acquisition > 0.95",
            fused.coverage_after_acquisition(),
            fused.coverage_after_acquisition() > 0.95,
        ),
        (
            "mean time to the first report ≤ 0.75 s",
            fused.mean_acquisition_delay_s(),
            fused.mean_acquisition_delay_s() <= MAX_MEAN_ACQUISITION_DELAY_S,
        ),
        (
            "worst time to the first report ≤ 1.0 s",
            fused.acquisition_delay_max_s,
            fused.acquisition_delay_max_s <= MAX_ACQUISITION_DELAY_S,
        ),
    ];
    checks
        .iter()
        .filter(|(_, _, met)| !met)
        .map(|(target, value, _)| format!("{target}: got {value}"))
        .collect()
}
