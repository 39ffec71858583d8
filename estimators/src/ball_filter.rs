//! The ball Kalman filter in the odometry frame, with measurements applied at their capture
//! time.
//!
//! **State**: ball position and velocity `[p; v]` (m, m/s) in the gravity-aligned odometry frame
//! ([`crate::frames::PlanarPose`]), so the robot's own motion never enters the ball dynamics.
//!
//! **Dynamics**: constant velocity with rolling decay, `ṗ = v`, `v̇ = −k v + w`, with `w` white
//! acceleration noise of spectral density `q` (horizontal and vertical separately). The
//! transition and process noise are the exact discretisation of that linear SDE for any step
//! `Δ` (series expansions when `kΔ` is tiny), so prediction through dropouts of any length is
//! the model's own answer: the velocity decays, the covariance grows.
//!
//! **Updates**: a 3-D position measurement with its covariance; Joseph-form update. Each is
//! gated by its Mahalanobis distance against the chi-square quantile for 3 degrees of freedom
//! at `gate_probability`. A measurement after more than `lost_timeout_s` without an accepted
//! one (or the very first) re-initialises the track instead, and so does the
//! `reacquire_after_rejections`-th consecutive gated-out measurement, so a ball that was kicked
//! out of the gate is picked up again in a few frames instead of after the timeout.
//!
//! **Tentative and confirmed tracks**: a (re)started track begins tentative with the
//! `initial_velocity_sigma_m_s` prior and becomes confirmed after the first accepted update
//! that brings the standard deviation of its horizontal velocity, along its worst direction,
//! to `confirm_velocity_sigma_m_s`; it stays confirmed until it restarts. Only a confirmed track
//! counts as seen ([`BallFilter::seen`]). The test is the filter's own covariance, so it adapts
//! to range and to the detection rate: a ball 3 m away takes about 0.5 s, one 1.5 m away 0.2 s.
//!
//! **Late measurements, exactly**: the filter keeps a ring of its state and covariance at each
//! of the last [`HISTORY_STEPS`] step times, and a time-sorted buffer of the measurements
//! captured inside that window. When a step brings measurements captured before the latest
//! step, it restores the last snapshot strictly before the earliest of them and re-runs every
//! buffered measurement in capture order, rewriting the later snapshots on the way. The result
//! is bit-for-bit what a filter would give had every measurement arrived at its capture time
//! (gating decisions included). Measurements captured at or before the oldest snapshot are
//! refused as too late and counted. Nothing allocates: the ring and the buffer are `heapless`
//! and the matrices are nalgebra's static ones.

use crate::chi_square::chi_square_quantile;
use crate::range::PositionMeasurement;
use heapless::{Deque, Vec};
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Steps of history kept for late measurements: 16 skill periods (320 ms at 50 Hz).
pub const HISTORY_STEPS: usize = 16;

/// Measurements the late-measurement buffer holds: two cameras at 60 Hz over the history
/// window need 39.
pub const MEASUREMENT_CAPACITY: usize = 64;

/// Tuning of the ball filter. The defaults and their reasoning are in the crate documentation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BallFilterConfig {
    /// Rolling decay rate `k` of the ball's velocity, 1/s (0 for pure constant velocity).
    pub decay_rate_per_s: f64,
    /// Horizontal white-acceleration spectral density `q`, m²/s³.
    pub horizontal_acceleration_psd_m2_s3: f64,
    /// Vertical white-acceleration spectral density, m²/s³ (the ball mostly stays on the ground).
    pub vertical_acceleration_psd_m2_s3: f64,
    /// Velocity standard deviation a new track starts with, m/s.
    pub initial_velocity_sigma_m_s: f64,
    /// Probability mass of the 3-dof chi-square gate.
    pub gate_probability: f64,
    /// Time without an accepted measurement after which the ball is lost, s.
    pub lost_timeout_s: f64,
    /// Consecutive gated-out measurements after which the track restarts from the latest.
    pub reacquire_after_rejections: u32,
    /// A new track is tentative (not reported as seen) until the standard deviation of its
    /// horizontal velocity, along its worst direction, is at most this, m/s.
    pub confirm_velocity_sigma_m_s: f64,
}

impl Default for BallFilterConfig {
    fn default() -> Self {
        Self {
            decay_rate_per_s: 0.3,
            horizontal_acceleration_psd_m2_s3: 0.3,
            vertical_acceleration_psd_m2_s3: 0.01,
            initial_velocity_sigma_m_s: 1.5,
            gate_probability: 0.995,
            lost_timeout_s: 0.5,
            reacquire_after_rejections: 5,
            confirm_velocity_sigma_m_s: 0.3,
        }
    }
}

impl BallFilterConfig {
    /// Check every field; the error names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        let non_negative = [
            ("decay_rate_per_s", self.decay_rate_per_s),
            (
                "horizontal_acceleration_psd_m2_s3",
                self.horizontal_acceleration_psd_m2_s3,
            ),
            (
                "vertical_acceleration_psd_m2_s3",
                self.vertical_acceleration_psd_m2_s3,
            ),
        ];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("{name}: must be finite and >= 0, got {value}"));
            }
        }
        let positive = [
            (
                "initial_velocity_sigma_m_s",
                self.initial_velocity_sigma_m_s,
            ),
            ("lost_timeout_s", self.lost_timeout_s),
            (
                "confirm_velocity_sigma_m_s",
                self.confirm_velocity_sigma_m_s,
            ),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("{name}: must be finite and > 0, got {value}"));
            }
        }
        if !(self.gate_probability > 0.0 && self.gate_probability < 1.0) {
            return Err(format!(
                "gate_probability: must be in (0, 1), got {}",
                self.gate_probability
            ));
        }
        if self.reacquire_after_rejections == 0 {
            return Err("reacquire_after_rejections: must be >= 1, got 0".to_string());
        }
        Ok(())
    }
}

/// The filter's belief at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// Time of this belief, ns.
    pub time_ns: u64,
    /// `[p; v]` in the odometry frame, m and m/s. Meaningless until `initialised`.
    pub state: Vector6<f64>,
    /// Covariance of `state`.
    pub covariance: Matrix6<f64>,
    /// Whether any measurement has started the track.
    pub initialised: bool,
    /// Whether the track's horizontal velocity has become known to
    /// `confirm_velocity_sigma_m_s` since it started; a tentative track is not reported seen.
    pub confirmed: bool,
    /// Capture time of the last accepted measurement, ns.
    pub last_accepted_ns: Option<u64>,
    /// Gated-out measurements since the last accepted one.
    pub consecutive_rejections: u32,
    /// Measurements accepted since the track (re)started, saturating.
    pub support: u32,
    /// While the track rests on one measurement, the last measurement that disagreed with it
    /// (capture time, measurement): if the next one agrees with it instead, the track moves there.
    pub candidate: Option<(u64, PositionMeasurement)>,
}

impl Track {
    fn empty(time_ns: u64) -> Self {
        Self {
            time_ns,
            state: Vector6::zeros(),
            covariance: Matrix6::zeros(),
            initialised: false,
            confirmed: false,
            last_accepted_ns: None,
            consecutive_rejections: 0,
            support: 0,
            candidate: None,
        }
    }

    /// Whether an accepted measurement is at most `timeout_ns` older than `time_ns`.
    pub fn seen_at(&self, time_ns: u64, timeout_ns: u64) -> bool {
        self.last_accepted_ns
            .is_some_and(|t| time_ns.saturating_sub(t) <= timeout_ns)
    }

    /// Whether the track is reported as seen at `time_ns`: confirmed, and seen within
    /// `timeout_ns`.
    pub fn reported_at(&self, time_ns: u64, timeout_ns: u64) -> bool {
        self.confirmed && self.seen_at(time_ns, timeout_ns)
    }

    /// Variance of the horizontal velocity along its worst direction, m²/s²: the largest
    /// eigenvalue of the 2 × 2 velocity block of the covariance.
    pub fn horizontal_velocity_variance_m2_s2(&self) -> f64 {
        let (a, b, c) = (
            self.covariance[(3, 3)],
            self.covariance[(3, 4)],
            self.covariance[(4, 4)],
        );
        0.5 * (a + c) + (0.25 * (a - c).powi(2) + b * b).sqrt()
    }
}

/// What became of the measurements that left the late-measurement window (final decisions).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FilterCounters {
    /// Measurements that were accepted (including those that started a track).
    pub accepted: u64,
    /// Measurements the gate rejected.
    pub gated_out: u64,
    /// Measurements captured before the history window, never applied.
    pub too_late: u64,
    /// Measurements pushed out of a full buffer before their window closed (applied, but no
    /// longer replayable).
    pub buffer_overflow: u64,
}

#[derive(Clone, Copy, Debug)]
struct Buffered {
    capture_ns: u64,
    measurement: PositionMeasurement,
    accepted: bool,
}

/// Why a measurement was refused on insertion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("measurement captured before the filter's history window")]
pub struct TooLate;

/// The ball Kalman filter (see the module documentation).
#[derive(Clone, Debug)]
pub struct BallFilter {
    config: BallFilterConfig,
    gate_threshold: f64,
    timeout_ns: u64,
    history: Deque<Track, HISTORY_STEPS>,
    buffer: Vec<Buffered, MEASUREMENT_CAPACITY>,
    earliest_fresh_ns: Option<u64>,
    counters: FilterCounters,
}

/// Seconds between two clock readings.
fn seconds_between(from_ns: u64, to_ns: u64) -> f64 {
    to_ns.saturating_sub(from_ns) as f64 * 1e-9
}

/// Transition `F` and process noise `Q` over `dt` seconds for decay `k` and densities `q`
/// (horizontal on x, y; vertical on z).
fn transition(dt: f64, config: &BallFilterConfig) -> (Matrix6<f64>, Matrix6<f64>) {
    let k = config.decay_rate_per_s;
    let kd = k * dt;
    // Velocity factor, position gain of velocity, and the three noise integrals per unit q.
    let (decay, gain, q_pp, q_pv, q_vv) = if kd < 1e-4 {
        (
            1.0 - kd,
            dt - 0.5 * k * dt * dt,
            dt.powi(3) / 3.0 - k * dt.powi(4) / 4.0,
            dt * dt / 2.0 - k * dt.powi(3) / 2.0,
            dt - k * dt * dt,
        )
    } else {
        let e1 = (-kd).exp();
        let e2 = (-2.0 * kd).exp();
        let one = (1.0 - e1) / k;
        let two = (1.0 - e2) / (2.0 * k);
        (
            e1,
            one,
            (dt - 2.0 * one + two) / (k * k),
            (one - two) / k,
            two,
        )
    };
    let mut f = Matrix6::identity();
    let mut q = Matrix6::zeros();
    for axis in 0..3 {
        let psd = if axis < 2 {
            config.horizontal_acceleration_psd_m2_s3
        } else {
            config.vertical_acceleration_psd_m2_s3
        };
        f[(axis, axis + 3)] = gain;
        f[(axis + 3, axis + 3)] = decay;
        q[(axis, axis)] = psd * q_pp;
        q[(axis, axis + 3)] = psd * q_pv;
        q[(axis + 3, axis)] = psd * q_pv;
        q[(axis + 3, axis + 3)] = psd * q_vv;
    }
    (f, q)
}

impl BallFilter {
    /// A filter with no track yet. Fails on an invalid configuration.
    pub fn new(config: BallFilterConfig) -> Result<Self, String> {
        config.validate()?;
        let gate_threshold = chi_square_quantile(3, config.gate_probability).ok_or_else(|| {
            format!(
                "gate_probability: {} has no quantile",
                config.gate_probability
            )
        })?;
        Ok(Self {
            config,
            gate_threshold,
            timeout_ns: (config.lost_timeout_s * 1e9) as u64,
            history: Deque::new(),
            buffer: Vec::new(),
            earliest_fresh_ns: None,
            counters: FilterCounters::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &BallFilterConfig {
        &self.config
    }

    /// The gate on the squared Mahalanobis distance (chi-square, 3 dof).
    pub fn gate_threshold(&self) -> f64 {
        self.gate_threshold
    }

    /// Final decisions on the measurements so far.
    pub fn counters(&self) -> FilterCounters {
        self.counters
    }

    /// The belief at the latest step, if any step was taken.
    pub fn latest(&self) -> Option<&Track> {
        self.history.back()
    }

    /// Whether the ball counts as seen at the latest step: a confirmed track with an accepted
    /// measurement within `lost_timeout_s`.
    pub fn seen(&self) -> bool {
        self.history
            .back()
            .is_some_and(|t| t.reported_at(t.time_ns, self.timeout_ns))
    }

    /// Queue a measurement (odometry frame) captured at `capture_ns`; it takes effect at the
    /// next [`Self::advance_to`]. Refused when captured at or before the oldest snapshot.
    pub fn insert(
        &mut self,
        capture_ns: u64,
        measurement: PositionMeasurement,
    ) -> Result<(), TooLate> {
        if self.history.front().is_none_or(|t| capture_ns <= t.time_ns) {
            self.counters.too_late += 1;
            return Err(TooLate);
        }
        if self.buffer.is_full() {
            self.buffer.remove(0);
            self.counters.buffer_overflow += 1;
        }
        // Stable: after any measurement with the same capture time.
        let index = self.buffer.partition_point(|b| b.capture_ns <= capture_ns);
        // Cannot fail: one slot was freed above if needed.
        let _ = self.buffer.insert(
            index,
            Buffered {
                capture_ns,
                measurement,
                accepted: false,
            },
        );
        self.earliest_fresh_ns = Some(
            self.earliest_fresh_ns
                .map_or(capture_ns, |t| t.min(capture_ns)),
        );
        Ok(())
    }

    /// Bring the filter to `now_ns`: apply every queued measurement at its capture time (re-running
    /// from the history as needed), predict to `now_ns` and record the snapshot. A `now_ns`
    /// before the latest step is treated as the latest step.
    pub fn advance_to(&mut self, now_ns: u64) -> &Track {
        let Some(last) = self.history.back() else {
            // The first step starts the history; nothing could be buffered before it.
            let _ = self.history.push_back(Track::empty(now_ns));
            return self.history.back().expect("just pushed");
        };
        let now_ns = now_ns.max(last.time_ns);
        let len = self.history.len();
        let restart = match self.earliest_fresh_ns.take() {
            // `insert` guarantees the first snapshot is earlier than any fresh measurement.
            Some(t) => self
                .history
                .iter()
                .rposition(|snapshot| snapshot.time_ns < t)
                .unwrap_or(0),
            None => len - 1,
        };
        let mut track = *last;
        if let Some(snapshot) = self.history.get(restart) {
            track = *snapshot;
        }
        let mut cursor = self
            .buffer
            .partition_point(|b| b.capture_ns <= track.time_ns);
        for i in restart + 1..len {
            let Some(until) = self.history.get(i).map(|t| t.time_ns) else {
                break;
            };
            self.replay_until(&mut track, &mut cursor, until);
            if let Some(snapshot) = self.history.get_mut(i) {
                *snapshot = track;
            }
        }
        if now_ns > track.time_ns {
            self.replay_until(&mut track, &mut cursor, now_ns);
            if self.history.is_full() {
                self.history.pop_front();
            }
            let _ = self.history.push_back(track);
            self.retire_old_measurements();
        }
        self.history.back().expect("history is never empty here")
    }

    /// Apply buffered measurements from `cursor` captured up to `until_ns`, then predict there.
    fn replay_until(&mut self, track: &mut Track, cursor: &mut usize, until_ns: u64) {
        while *cursor < self.buffer.len() && self.buffer[*cursor].capture_ns <= until_ns {
            let b = self.buffer[*cursor];
            self.predict(track, b.capture_ns);
            self.buffer[*cursor].accepted = self.update(track, b.capture_ns, &b.measurement);
            *cursor += 1;
        }
        self.predict(track, until_ns);
    }

    /// Drop measurements at or before the oldest snapshot: their decisions are final.
    fn retire_old_measurements(&mut self) {
        let Some(oldest) = self.history.front().map(|t| t.time_ns) else {
            return;
        };
        let done = self.buffer.partition_point(|b| b.capture_ns <= oldest);
        for b in &self.buffer[..done] {
            if b.accepted {
                self.counters.accepted += 1;
            } else {
                self.counters.gated_out += 1;
            }
        }
        let remaining = self.buffer.len() - done;
        for i in 0..remaining {
            self.buffer[i] = self.buffer[i + done];
        }
        self.buffer.truncate(remaining);
    }

    fn predict(&self, track: &mut Track, to_ns: u64) {
        if track.initialised && to_ns > track.time_ns {
            let (f, q) = transition(seconds_between(track.time_ns, to_ns), &self.config);
            track.state = f * track.state;
            let p = f * track.covariance * f.transpose() + q;
            track.covariance = 0.5 * (p + p.transpose());
        }
        track.time_ns = track.time_ns.max(to_ns);
    }

    fn start(&self, track: &mut Track, capture_ns: u64, m: &PositionMeasurement) {
        track.state = Vector6::zeros();
        track.state.fixed_rows_mut::<3>(0).copy_from(&m.position_m);
        track.covariance = Matrix6::zeros();
        track
            .covariance
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&m.covariance_m2);
        let velocity_variance = self.config.initial_velocity_sigma_m_s.powi(2);
        track
            .covariance
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * velocity_variance));
        track.initialised = true;
        track.confirmed = false;
        track.last_accepted_ns = Some(capture_ns);
        track.consecutive_rejections = 0;
        track.support = 1;
        track.candidate = None;
        self.confirm_if_known(track);
    }

    /// Confirm a tentative track once its horizontal velocity is known well enough.
    fn confirm_if_known(&self, track: &mut Track) {
        if !track.confirmed {
            track.confirmed = track.horizontal_velocity_variance_m2_s2()
                <= self.config.confirm_velocity_sigma_m_s.powi(2);
        }
    }

    /// The innovation of `m` against `track`, its Cholesky factor and squared Mahalanobis
    /// distance; `None` when the innovation covariance is not positive definite.
    fn innovation(
        track: &Track,
        m: &PositionMeasurement,
    ) -> Option<(Vector3<f64>, nalgebra::Cholesky<f64, nalgebra::U3>, f64)> {
        let innovation: Vector3<f64> = m.position_m - track.state.fixed_rows::<3>(0);
        let s: Matrix3<f64> = track.covariance.fixed_view::<3, 3>(0, 0) + m.covariance_m2;
        let cholesky = s.cholesky()?;
        let distance2 = innovation.dot(&cholesky.solve(&innovation));
        Some((innovation, cholesky, distance2))
    }

    /// The Kalman correction with an accepted measurement (Joseph form).
    fn correct(
        track: &mut Track,
        capture_ns: u64,
        m: &PositionMeasurement,
        innovation: &Vector3<f64>,
        cholesky: &nalgebra::Cholesky<f64, nalgebra::U3>,
    ) {
        // K = P Hᵀ S⁻¹ with H = [I 0].
        let p_ht: SMatrix<f64, 6, 3> = track.covariance.fixed_view::<6, 3>(0, 0).into_owned();
        let gain: SMatrix<f64, 6, 3> = p_ht * cholesky.inverse();
        track.state += gain * innovation;
        let mut i_kh = Matrix6::identity();
        let mut kh_block = i_kh.fixed_view_mut::<6, 3>(0, 0);
        kh_block -= gain;
        let p =
            i_kh * track.covariance * i_kh.transpose() + gain * m.covariance_m2 * gain.transpose();
        track.covariance = 0.5 * (p + p.transpose());
        track.last_accepted_ns = Some(capture_ns);
        track.consecutive_rejections = 0;
        track.support = track.support.saturating_add(1);
        track.candidate = None;
    }

    /// Gate and apply one measurement at the track's time. Returns whether it was accepted.
    fn update(&self, track: &mut Track, capture_ns: u64, m: &PositionMeasurement) -> bool {
        let lost = !track.initialised || !track.seen_at(capture_ns, self.timeout_ns);
        if lost {
            self.start(track, capture_ns, m);
            return true;
        }
        let Some((innovation, cholesky, distance2)) = Self::innovation(track, m) else {
            return false;
        };
        if distance2 <= self.gate_threshold {
            Self::correct(track, capture_ns, m, &innovation, &cholesky);
            self.confirm_if_known(track);
            return true;
        }
        track.consecutive_rejections += 1;
        if track.support < 2 {
            // The track may have started from an outlier: if this measurement agrees with the
            // earlier dissenter, restart from that one and take this one too.
            if let Some((candidate_ns, candidate)) = track.candidate {
                let mut alternative = Track::empty(candidate_ns);
                self.start(&mut alternative, candidate_ns, &candidate);
                self.predict(&mut alternative, capture_ns);
                if let Some((innovation, cholesky, distance2)) = Self::innovation(&alternative, m)
                    && distance2 <= self.gate_threshold
                {
                    Self::correct(&mut alternative, capture_ns, m, &innovation, &cholesky);
                    self.confirm_if_known(&mut alternative);
                    *track = alternative;
                    return true;
                }
            }
            track.candidate = Some((capture_ns, *m));
            return false;
        }
        if track.consecutive_rejections >= self.config.reacquire_after_rejections {
            self.start(track, capture_ns, m);
            return true;
        }
        false
    }
}
