//! Filter behaviour on synthetic tracks: consistency (NEES), gating, ego-motion, the lost flag,
//! and late measurements.

mod common;

use common::{CameraSim, Draws, PERIOD_NS, SyntheticScene, ideal_detection};
use dribble_estimators::ball_filter::BallFilter;
use dribble_estimators::chi_square::chi_square_quantile;
use dribble_estimators::evaluation::{BallScene, BallTracker, SceneTruth};
use dribble_estimators::{
    BallEstimate, BallEstimator, BallEstimatorConfig, BallFilterConfig, DetectionNoise,
    PositionMeasurement, RobotMotion,
};
use dribble_hal::camera::CameraModel;
use dribble_hal::types::BallDetection;
use nalgebra::{Matrix3, Matrix4, Matrix6, Vector3, Vector4, Vector6};

const RADIUS: f64 = 0.0889;

/// Step `tracker` through `scene`, returning (truth, estimate) per period.
fn collect(
    scene: &mut dyn BallScene,
    tracker: &mut dyn BallTracker,
) -> Vec<(SceneTruth, BallEstimate)> {
    let mut out = Vec::new();
    let mut arrived = Vec::new();
    let mut now = 0;
    loop {
        arrived.clear();
        let Some(truth) = scene.advance(now, &mut arrived) else {
            break;
        };
        for d in &arrived {
            tracker.push_detection(d);
        }
        out.push((truth, tracker.step(now, &truth.motion)));
        now += PERIOD_NS;
    }
    out
}

fn position_error(truth: &SceneTruth, estimate: &BallEstimate) -> f64 {
    (Vector3::from(truth.ball_position_base_m) - Vector3::from(estimate.position_base_m)).norm()
}

fn rmse_seen(samples: &[(SceneTruth, BallEstimate)]) -> f64 {
    let seen: Vec<f64> = samples
        .iter()
        .filter(|(_, e)| e.ball_seen)
        .map(|(t, e)| position_error(t, e).powi(2))
        .collect();
    (seen.iter().sum::<f64>() / seen.len() as f64).sqrt()
}

/// A ball rolling straight from `from` to `to` (world, on the ground) at `speed`, then resting.
fn rolling(from: [f64; 2], to: [f64; 2], speed: f64) -> common::BallPath {
    let length = (to[0] - from[0]).hypot(to[1] - from[1]);
    let dir = [(to[0] - from[0]) / length, (to[1] - from[1]) / length];
    Box::new(move |t: f64| {
        let s = (speed * t).min(length);
        let v = if speed * t < length { speed } else { 0.0 };
        Some((
            [from[0] + s * dir[0], from[1] + s * dir[1], RADIUS],
            [v * dir[0], v * dir[1], 0.0],
        ))
    })
}

fn standing() -> common::Heading {
    Box::new(|_| (0.0, 0.0))
}

/// Monte-Carlo NEES of the horizontal state (x, y, vx, vy) on tracks drawn from the filter's
/// own process model: the per-period average over runs stays inside the two-sided 95 % band.
#[test]
fn nees_stays_in_the_95_percent_band() {
    let decay: f64 = 0.5;
    let psd: f64 = 0.05;
    let stationary_sigma = (psd / (2.0 * decay)).sqrt();
    let config = BallEstimatorConfig {
        noise: DetectionNoise {
            pixel_sigma_px: 2.0,
            diameter_sigma_rel: 0.08,
            // The synthetic robot's height and attitude are exact.
            base_height_sigma_m: 1e-4,
            attitude_sigma_rad: 1e-5,
            ..DetectionNoise::default()
        },
        filter: BallFilterConfig {
            decay_rate_per_s: decay,
            horizontal_acceleration_psd_m2_s3: psd,
            vertical_acceleration_psd_m2_s3: 1e-6,
            initial_velocity_sigma_m_s: stationary_sigma,
            gate_probability: 0.9999,
            ..BallFilterConfig::default()
        },
        ..BallEstimatorConfig::default()
    };
    let runs = 40usize;
    let steps = 200usize; // 4 s
    let mut nees_sum = vec![0.0; steps];
    let mut nees_count = vec![0usize; steps];
    let sim = CameraSim {
        frame_rate_hz: 25.0,
        latency_ns: 2 * PERIOD_NS,
        ..CameraSim::default()
    };
    for run in 0..runs {
        // Truth: the exact discretisation of the filter's model at 1 ms, horizontal only.
        let mut draws = Draws::new(1000 + run as u64);
        let dt = 1e-3;
        let a = (-decay * dt).exp();
        let (q_pp, q_pv, q_vv) = {
            let one = (1.0 - a) / decay;
            let two = (1.0 - a * a) / (2.0 * decay);
            (
                psd * (dt - 2.0 * one + two) / (decay * decay),
                psd * (one - two) / decay,
                psd * two,
            )
        };
        // Cholesky of [[q_pp, q_pv], [q_pv, q_vv]].
        let l11 = q_pp.sqrt();
        let l21 = q_pv / l11;
        let l22 = (q_vv - l21 * l21).sqrt();
        let mut p = [draws.uniform_in(1.2, 2.0), draws.uniform_in(-0.4, 0.4)];
        let mut v = [
            draws.gaussian(stationary_sigma),
            draws.gaussian(stationary_sigma),
        ];
        let mut table = Vec::with_capacity(4200);
        for _ in 0..4200 {
            table.push(([p[0], p[1], RADIUS], [v[0], v[1], 0.0]));
            for k in 0..2 {
                let (n1, n2) = (draws.gaussian(1.0), draws.gaussian(1.0));
                p[k] += (1.0 - a) / decay * v[k] + l11 * n1;
                v[k] = a * v[k] + l21 * n1 + l22 * n2;
            }
        }
        let path: common::BallPath =
            Box::new(move |t: f64| table.get((t * 1000.0).round() as usize).copied());
        let mut scene = SyntheticScene::new(sim, 77 + run as u64, 3.99, path, standing());
        let mut estimator = BallEstimator::new(config).unwrap();
        let mut arrived = Vec::new();
        for k in 0..steps {
            let now = k as u64 * PERIOD_NS;
            arrived.clear();
            let truth = scene.advance(now, &mut arrived).unwrap();
            for d in &arrived {
                estimator.push_detection(d);
            }
            estimator.step(now, &truth.motion);
            let track = estimator.filter().latest().unwrap();
            if !track.initialised {
                continue;
            }
            // Robot at the origin facing +x: odometry frame = world frame, z from the ground.
            let truth_state = {
                let (tp, tv) = (scene.ball)(now as f64 * 1e-9).unwrap();
                Vector6::new(tp[0], tp[1], tp[2], tv[0], tv[1], tv[2])
            };
            let e = track.state - truth_state;
            let idx = [0, 1, 3, 4];
            let e4 = Vector4::from_fn(|r, _| e[idx[r]]);
            let p4 = Matrix4::from_fn(|r, c| track.covariance[(idx[r], idx[c])]);
            let nees = e4.dot(&(p4.try_inverse().unwrap() * e4));
            nees_sum[k] += nees;
            nees_count[k] += 1;
        }
    }
    let lo = chi_square_quantile(4 * runs as u32, 0.025).unwrap() / runs as f64;
    let hi = chi_square_quantile(4 * runs as u32, 0.975).unwrap() / runs as f64;
    let mut inside = 0;
    let mut scored = 0;
    let mut total = 0.0;
    for k in 0..steps {
        if nees_count[k] == runs {
            let anees = nees_sum[k] / runs as f64;
            scored += 1;
            total += anees;
            if (lo..=hi).contains(&anees) {
                inside += 1;
            }
        }
    }
    let fraction = f64::from(inside) / f64::from(scored);
    println!(
        "ANEES band [{lo:.3}, {hi:.3}]; mean {:.3}; {inside}/{scored} periods inside ({:.1} %)",
        total / f64::from(scored),
        100.0 * fraction
    );
    assert!(
        scored > 180,
        "only {scored} periods with every run tracking"
    );
    assert!(
        fraction >= 0.9,
        "{:.1} % of periods inside the band",
        100.0 * fraction
    );
}

fn gating_scene(outliers: f64, seed: u64) -> SyntheticScene {
    let sim = CameraSim {
        outlier_probability: outliers,
        dropout_probability: 0.1,
        latency_ns: PERIOD_NS,
        ..CameraSim::default()
    };
    SyntheticScene::new(
        sim,
        seed,
        3.0,
        rolling([2.6, -0.6], [0.8, 0.5], 0.7),
        standing(),
    )
}

#[test]
fn gating_keeps_one_metre_outliers_out() {
    let mut worst: f64 = 0.0;
    for seed in 0..5 {
        let clean = collect(
            &mut gating_scene(0.0, seed),
            &mut BallEstimator::new(BallEstimatorConfig::default()).unwrap(),
        );
        let mut scene = gating_scene(0.1, seed);
        let mut estimator = BallEstimator::new(BallEstimatorConfig::default()).unwrap();
        let dirty = collect(&mut scene, &mut estimator);
        // Scored from 0.2 s after each run first reports the ball: a track that starts from an
        // outlier is dropped by the candidate rule within a few frames, which is track
        // initiation, not gating (reported below).
        let settle = |s: &[(SceneTruth, BallEstimate)]| {
            s.iter().position(|(_, e)| e.ball_seen).unwrap() + 10
        };
        let (c, d) = (
            rmse_seen(&clean[settle(&clean)..]),
            rmse_seen(&dirty[settle(&dirty)..]),
        );
        let initiation_errors = dirty[..settle(&dirty)]
            .iter()
            .filter(|(t, e)| e.ball_seen && position_error(t, e) > 0.5)
            .count();
        println!(
            "seed {seed}: clean {:.2} cm, 10 % outliers {:.2} cm ({} of {} detections displaced; \
             {initiation_errors} periods on an outlier-started track; {:?})",
            100.0 * c,
            100.0 * d,
            scene.outliers_emitted,
            scene.detections_emitted,
            estimator.counters().filter
        );
        assert!(scene.outliers_emitted > 10);
        assert!(initiation_errors <= 5);
        worst = worst.max(d - c);
    }
    assert!(
        worst <= 0.01,
        "outliers raised the RMSE by {:.2} cm",
        100.0 * worst
    );
}

fn turning_scene(sim: CameraSim) -> SyntheticScene {
    let ball: common::BallPath = Box::new(|_| Some(([1.2, 0.3, RADIUS], [0.0; 3])));
    let heading: common::Heading = Box::new(|t| (t, 1.0));
    SyntheticScene::new(sim, 3, 5.0, ball, heading)
}

/// Robot turning in place at 1 rad/s for 5 s, ball at rest 1.24 m away, 30 % dropouts and two
/// periods of latency. The ball is behind the body (hidden) for about 2.7 s of the turn.
#[test]
fn turning_in_place_does_not_drag_a_resting_ball() {
    // Noise-free detections: ego-motion and latency compensation must be exact, through the
    // occlusion too (the estimated velocity is exactly zero).
    let exact = CameraSim {
        pixel_sigma_px: 0.0,
        diameter_sigma_rel: 0.0,
        dropout_probability: 0.3,
        latency_ns: 2 * PERIOD_NS,
        ..CameraSim::default()
    };
    let samples = collect(
        &mut turning_scene(exact),
        &mut BallEstimator::new(BallEstimatorConfig::default()).unwrap(),
    );
    let first_seen = samples.iter().position(|(_, e)| e.ball_seen).unwrap();
    let worst_exact = samples[first_seen..]
        .iter()
        .map(|(t, e)| position_error(t, e))
        .fold(0.0, f64::max);
    assert!(worst_exact < 1e-6, "noise-free error {worst_exact}");

    // Default noise.
    let noisy = CameraSim {
        dropout_probability: 0.3,
        latency_ns: 2 * PERIOD_NS,
        ..CameraSim::default()
    };
    let samples = collect(
        &mut turning_scene(noisy),
        &mut BallEstimator::new(BallEstimatorConfig::default()).unwrap(),
    );
    // Scored while tracked, from 0.2 s after each (re)acquisition.
    let mut tracked_for = 0;
    let mut worst_seen: f64 = 0.0;
    let mut worst_blind: f64 = 0.0;
    let mut seen = 0;
    let mut speed: f64 = 0.0;
    let mut bias = Vector3::zeros();
    let mut tracked = 0;
    for (k, (t, e)) in samples.iter().enumerate() {
        tracked_for = if e.ball_seen { tracked_for + 1 } else { 0 };
        seen += usize::from(e.ball_seen);
        if tracked_for > 10 {
            // The error in the world (odometry) frame, where the ball rests: its mean is drift.
            let yaw = k as f64 * PERIOD_NS as f64 * 1e-9;
            let error_base =
                Vector3::from(e.position_base_m) - Vector3::from(t.ball_position_base_m);
            bias += nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw) * error_base;
            tracked += 1;
            worst_seen = worst_seen.max(position_error(t, e));
            speed = speed.max(Vector3::from(e.velocity_base_m_s).norm());
        } else if !e.ball_seen && e.position_base_m != [0.0; 3] {
            worst_blind = worst_blind.max(position_error(t, e));
        }
    }
    let drift = (bias / f64::from(tracked)).norm();
    println!(
        "turning 1 rad/s for 5 s: mean error (drift) {:.2} cm, worst error while tracked {:.2} cm, \
         worst after 2.7 s hidden {:.2} cm, worst speed {speed:.3} m/s, seen {seen}/{} periods",
        100.0 * drift,
        100.0 * worst_seen,
        100.0 * worst_blind,
        samples.len()
    );
    // The ball really leaves the view for part of the turn.
    assert!(seen < samples.len() - 100 && seen > 100);
    assert!(drift <= 0.05, "estimate drifted {:.2} cm", 100.0 * drift);
    // Instantaneous errors are the bottom camera's noise at large incidence angles (about 7 cm
    // per detection at this range), filtered.
    assert!(
        worst_seen <= 0.08,
        "worst error {:.2} cm while tracked",
        100.0 * worst_seen
    );
    assert!(speed < 0.3, "resting ball estimated at {speed} m/s");
    // Prediction through the occlusion integrates the residual velocity noise.
    assert!(
        worst_blind <= 0.25,
        "drifted {:.2} cm while hidden",
        100.0 * worst_blind
    );
}

#[test]
fn ball_seen_times_out_and_returns_once_the_new_track_is_confirmed() {
    let config = BallEstimatorConfig::default();
    let camera = config.cameras[0];
    let mut estimator = BallEstimator::new(config).unwrap();
    let truth = [1.5, 0.0, RADIUS - config.nominal_base_height_m];
    let mut seen = Vec::new();
    for k in 0..=110u64 {
        let now = k * PERIOD_NS;
        // Detections every period before 1 s and from 2 s on.
        if !(50..100).contains(&k) {
            estimator.push_detection(&ideal_detection(&camera, truth, RADIUS, now).unwrap());
        }
        seen.push(estimator.step(now, &RobotMotion::STANDING).ball_seen);
    }
    // The detection captured at the very first step predates the history and is refused; the
    // track starts on the next one and stays tentative until its velocity is known to
    // `confirm_velocity_sigma_m_s`.
    let confirmed = seen.iter().position(|s| *s).unwrap();
    let back = 100 + seen[100..].iter().position(|s| *s).unwrap();
    println!("confirmed at period {confirmed}, again at period {back} after the gap");
    assert!(seen[confirmed..=74].iter().all(|s| *s));
    // The last detection before the gap is captured at 0.98 s; with the 0.5 s timeout the ball
    // is still seen at 1.48 s and lost at 1.50 s; the detection at 2.00 s starts a new track,
    // reported once confirmed and from then on.
    assert!(seen[75..back].iter().all(|s| !*s));
    assert!(seen[back..].iter().all(|s| *s));
    // Ten periods (0.2 s) of noise-free detections at 1.5 m, weighted by the default noise
    // model (about 5 cm per detection there), bring the velocity to 0.3 m/s.
    assert_eq!((confirmed, back), (11, 110));
    assert_eq!(
        estimator.counters().before_history + estimator.counters().filter.too_late,
        1
    );
}

/// Wraps the estimator and stamps every detection with its arrival time instead of its
/// capture time: what a filter without latency handling does.
struct AppliedOnArrival(BallEstimator, Vec<BallDetection>);

impl BallTracker for AppliedOnArrival {
    fn push_detection(&mut self, detection: &BallDetection) {
        self.1.push(*detection);
    }
    fn step(&mut self, now_ns: u64, motion: &RobotMotion) -> BallEstimate {
        for mut d in self.1.drain(..) {
            d.capture_stamp_ns = now_ns;
            self.0.push_detection(&d);
        }
        self.0.step(now_ns, motion)
    }
}

#[test]
fn late_measurements_at_capture_time_beat_applying_them_on_arrival() {
    let sim = CameraSim {
        latency_ns: 2 * PERIOD_NS,
        dropout_probability: 0.3,
        ..CameraSim::default()
    };
    let mut at_capture_total = 0.0;
    let mut on_arrival_total = 0.0;
    for seed in 0..4 {
        let scene = || {
            SyntheticScene::new(
                sim,
                seed,
                2.5,
                rolling([2.5, 0.8], [0.4, -0.8], 1.2),
                standing(),
            )
        };
        let at_capture = rmse_seen(&collect(
            &mut scene(),
            &mut BallEstimator::new(BallEstimatorConfig::default()).unwrap(),
        ));
        let on_arrival = rmse_seen(&collect(
            &mut scene(),
            &mut AppliedOnArrival(
                BallEstimator::new(BallEstimatorConfig::default()).unwrap(),
                Vec::new(),
            ),
        ));
        println!(
            "seed {seed}: at capture {:.2} cm, on arrival {:.2} cm",
            100.0 * at_capture,
            100.0 * on_arrival
        );
        assert!(at_capture < on_arrival);
        at_capture_total += at_capture;
        on_arrival_total += on_arrival;
    }
    // 40 ms at 1.2 m/s is a 4.8 cm lag: applying on arrival costs centimetres.
    assert!(on_arrival_total - at_capture_total > 4.0 * 0.01);
}

/// Measurements inserted up to five steps late give exactly the track that in-order insertion
/// gives, gating decisions included.
#[test]
fn out_of_order_insertion_replays_exactly() {
    let config = BallFilterConfig::default();
    let mut in_order = BallFilter::new(config).unwrap();
    let mut late = BallFilter::new(config).unwrap();
    let mut draws = Draws::new(5);
    let mut queued: Vec<(u64, u64, PositionMeasurement)> = Vec::new();
    let covariance = Matrix3::from_diagonal_element(0.02f64.powi(2));
    for k in 0..300u64 {
        let now = k * PERIOD_NS;
        if k > 0 {
            for c in 0..3u64 {
                let capture = now - PERIOD_NS + c * 6_000_000 + 1;
                let t = capture as f64 * 1e-9;
                let mut p = Vector3::new(1.0 + 0.5 * t, 0.3 * t.sin(), RADIUS);
                // Every tenth measurement is a 1 m outlier the gate must reject in both.
                if draws.uniform() < 0.1 {
                    p.x += 1.0;
                }
                p += Vector3::new(
                    draws.gaussian(0.02),
                    draws.gaussian(0.02),
                    draws.gaussian(0.02),
                );
                let m = PositionMeasurement {
                    position_m: p,
                    covariance_m2: covariance,
                };
                let delay = (draws.uniform() * 6.0) as u64;
                queued.push((capture + delay * PERIOD_NS, capture, m));
                in_order.insert(capture, m).unwrap();
            }
        }
        queued.sort_by_key(|q| q.0);
        while queued.first().is_some_and(|q| q.0 <= now) {
            let (_, capture, m) = queued.remove(0);
            late.insert(capture, m).unwrap();
        }
        in_order.advance_to(now);
        late.advance_to(now);
    }
    // After the last arrivals, both filters have seen the same measurements up to 0.9 s before
    // the end; compare the snapshot 10 steps back, which every late measurement has reached.
    for k in 300u64..310 {
        while queued.first().is_some_and(|q| q.0 <= k * PERIOD_NS) {
            let (_, capture, m) = queued.remove(0);
            late.insert(capture, m).unwrap();
        }
        in_order.advance_to(k * PERIOD_NS);
        late.advance_to(k * PERIOD_NS);
    }
    let (a, b) = (in_order.latest().unwrap(), late.latest().unwrap());
    assert_eq!(a.state, b.state);
    assert_eq!(a.covariance, b.covariance);
    assert_eq!(in_order.counters(), late.counters());
    assert!(
        in_order.counters().gated_out > 50,
        "{:?}",
        in_order.counters()
    );
    let _: Matrix6<f64> = a.covariance;
}

#[test]
fn configuration_round_trips_and_errors_name_the_field() {
    let config = BallEstimatorConfig::default();
    let text = toml::to_string(&config).unwrap();
    let back: BallEstimatorConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, config);
    // A partial table keeps the defaults for everything else.
    let partial: BallEstimatorConfig =
        toml::from_str("[filter]\ndecay_rate_per_s = 0.7\n").unwrap();
    assert_eq!(partial.filter.decay_rate_per_s, 0.7);
    assert_eq!(partial.cameras, CameraModel::head_cameras());
    let bad = BallEstimatorConfig {
        noise: DetectionNoise {
            pixel_sigma_px: -1.0,
            ..DetectionNoise::default()
        },
        ..config
    };
    assert_eq!(
        BallEstimator::new(bad).unwrap_err().to_string(),
        "ball_estimator.noise.pixel_sigma_px: must be finite and > 0, got -1"
    );
    let mut swapped = config;
    swapped.cameras.swap(0, 1);
    assert_eq!(
        BallEstimator::new(swapped).unwrap_err().to_string(),
        "ball_estimator.cameras[0].id: must be Front (cameras are listed in id order), got Bottom"
    );
    let gate = BallFilterConfig {
        gate_probability: 1.0,
        ..BallFilterConfig::default()
    };
    assert_eq!(
        BallEstimator::new(BallEstimatorConfig {
            filter: gate,
            ..config
        })
        .unwrap_err()
        .to_string(),
        "ball_estimator.filter.gate_probability: must be in (0, 1), got 1"
    );
}
