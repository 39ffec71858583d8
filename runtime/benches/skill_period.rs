//! One skill period as the runtime runs it — observation (signals from the state, the
//! manifest's copy-and-scale plan), inference, decode, and the supervisor's step with the
//! decoded targets — against bare inference of the same models on the same input, for the
//! bundled `dribble_1`, `loco_fast` and `high_level` packages. Prints p50/p99 of both and their
//! ratio.
//!
//! `cargo bench -p dribble-runtime --bench skill_period`
//!
//! The bare side loads each of the skill's model files a second time (same tensors, same
//! concrete shapes, its own reused tract state) and runs them in the skill's order on the
//! inputs the skill fed them on its last step: the same work tract does inside
//! [`Skill::step`], without anything around it. For `high_level` there are no joint targets, so
//! its period's supervisor step holds the last target, as the IO task does.
//!
//! The host is shared and noisy: the two sides are measured in interleaved rounds (their order
//! alternating), each round's p50/p99 is taken, and the medians over the rounds are printed; the
//! ratios are medians of the per-round ratios.

use dribble_hal::robot::GO2;
use dribble_hal::{LowState, RobotSpec};
use dribble_onnx::{LatencySummary, Model};
use dribble_runtime::pd::Gains;
use dribble_runtime::supervisor::{CycleInput, Mode, OperatorSource, SkillOutput as Target};
use dribble_runtime::supervisor::{Supervisor, SupervisorConfig};
use dribble_skills::{Signals, Skill, SkillOutput};
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

/// Interleaved measurement rounds per skill, and timed calls per side and round (`cargo
/// bench` passes `--bench`; without it, e.g. under `cargo test --benches`, one short round
/// checks that the bench runs).
fn rounds_and_calls() -> (usize, usize) {
    if std::env::args().any(|a| a == "--bench") {
        (15, 400)
    } else {
        (1, 20)
    }
}
/// Un-timed calls per side before the first round.
const WARM_UP: usize = 100;
/// The IO period, ns (the supervisor's clock advances by a skill period per call).
const IO_PERIOD_NS: u64 = 2_000_000;
/// The skill period, ns.
const SKILL_PERIOD_NS: u64 = 20_000_000;

/// A standing robot with a little joint motion, stamped `now_ns`.
fn state(spec: &RobotSpec, now_ns: u64) -> LowState {
    let mut s = LowState::zeroed(now_ns);
    s.joint_position_rad = spec.default_position_rad;
    for (j, v) in s.joint_velocity_rad_s.iter_mut().enumerate() {
        *v = (j as f64 * 0.3 + now_ns as f64 * 1e-9).sin() * 0.2;
    }
    s
}

/// A supervisor brought to `Running` the way the daemon does it; returns it and the time.
fn running_supervisor(spec: &RobotSpec) -> (Supervisor, u64) {
    let mut sup = Supervisor::new(spec, SupervisorConfig::default());
    let hold = Target {
        position_rad: spec.default_position_rad,
        gains: Gains::STAND_UP,
    };
    let mut now_ns = 0;
    let step = |sup: &mut Supervisor, now_ns: u64| {
        let s = state(spec, now_ns);
        sup.step(&CycleInput {
            now_ns,
            state: Some(&s),
            skill: &hold,
            misses: dribble_runtime::supervisor::MissStreak::NONE,
        })
    };
    step(&mut sup, now_ns);
    sup.request(now_ns, Mode::StandUp, OperatorSource::Runtime)
        .expect("stand up");
    while !sup.stand_up_complete(now_ns) {
        now_ns += IO_PERIOD_NS;
        step(&mut sup, now_ns);
    }
    sup.request(now_ns, Mode::Running, OperatorSource::Runtime)
        .expect("run");
    (sup, now_ns)
}

/// One skill with its bare models and the supervisor it feeds.
struct Bench {
    skill: Skill,
    bare: Vec<Model>,
    supervisor: Supervisor,
    signals: Signals,
    target: Target,
    now_ns: u64,
}

impl Bench {
    fn new(dir: &Path) -> Self {
        let skill = Skill::load(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let bare = skill
            .model_summaries()
            .iter()
            .map(|m| {
                Model::load(&m.path, std::slice::from_ref(&m.input), &m.outputs)
                    .unwrap_or_else(|e| panic!("{e}"))
            })
            .collect();
        let (supervisor, now_ns) = running_supervisor(&GO2);
        let mut signals = Signals::ZERO;
        signals.ball_position_m = [0.4, -0.1, 0.09];
        signals.user_command = [1.0, 0.0, 0.0];
        signals.high_level_command = [0.8, 0.0, 0.5, 0.0, 0.1];
        Self {
            skill,
            bare,
            supervisor,
            signals,
            target: Target {
                position_rad: GO2.default_position_rad,
                gains: Gains::STAND_UP,
            },
            now_ns,
        }
    }

    /// One skill period; returns its duration, ns.
    fn period(&mut self) -> u64 {
        self.now_ns += SKILL_PERIOD_NS;
        let s = state(&GO2, self.now_ns);
        let started = Instant::now();
        self.signals.update_from_low_state(&s);
        match self.skill.step(&self.signals) {
            Ok(SkillOutput::Action(a)) => {
                self.signals.push_action(&a.raw_sdk);
                self.target = Target {
                    position_rad: a.position_rad,
                    gains: Gains {
                        kp_nm_rad: a.kp_nm_rad[0],
                        kd_nm_s_rad: a.kd_nm_s_rad[0],
                    },
                };
            }
            Ok(other) => {
                black_box(other);
            }
            Err(e) => panic!("{}: {e}", self.skill.name()),
        }
        let command = self.supervisor.step(&CycleInput {
            now_ns: self.now_ns,
            state: Some(&s),
            skill: &self.target,
            misses: dribble_runtime::supervisor::MissStreak::NONE,
        });
        black_box(command);
        started.elapsed().as_nanos() as u64
    }

    /// Feed the bare models the inputs the skill's models saw on its last step.
    fn copy_inputs(&mut self) {
        for (i, model) in self.bare.iter_mut().enumerate() {
            model
                .input_mut(0)
                .copy_from_slice(self.skill.model_input(i));
        }
    }

    /// The skill's models alone, in order; returns the duration, ns.
    fn bare(&mut self) -> u64 {
        let started = Instant::now();
        for model in &mut self.bare {
            model.run().unwrap_or_else(|e| panic!("{e}"));
        }
        black_box(self.bare.last().map(|m| m.output(0)[0]));
        started.elapsed().as_nanos() as u64
    }
}

/// Median of `values` (sorted in place).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// Per-round percentiles of both sides.
struct Rounds {
    period: Vec<LatencySummary>,
    bare: Vec<LatencySummary>,
}

fn measure(bench: &mut Bench, rounds_n: usize, calls: usize) -> Rounds {
    for _ in 0..WARM_UP {
        bench.period();
    }
    bench.copy_inputs();
    for _ in 0..WARM_UP {
        bench.bare();
    }
    let mut rounds = Rounds {
        period: Vec::with_capacity(rounds_n),
        bare: Vec::with_capacity(rounds_n),
    };
    let mut samples = vec![0u64; calls];
    for round in 0..rounds_n {
        let run_period = |bench: &mut Bench, samples: &mut [u64]| {
            samples.iter_mut().for_each(|s| *s = bench.period());
            LatencySummary::from_samples(samples)
        };
        let run_bare = |bench: &mut Bench, samples: &mut [u64]| {
            bench.copy_inputs();
            samples.iter_mut().for_each(|s| *s = bench.bare());
            LatencySummary::from_samples(samples)
        };
        if round % 2 == 0 {
            rounds.period.push(run_period(bench, &mut samples));
            rounds.bare.push(run_bare(bench, &mut samples));
        } else {
            rounds.bare.push(run_bare(bench, &mut samples));
            rounds.period.push(run_period(bench, &mut samples));
        }
    }
    assert_eq!(
        bench.supervisor.mode(),
        Mode::Running,
        "the supervisor faulted"
    );
    rounds
}

fn main() {
    let packages = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders");
    let (rounds_n, calls) = rounds_and_calls();
    println!(
        "one skill period (observation + inference + decode + supervisor) vs bare inference of the same models"
    );
    println!(
        "medians over {rounds_n} interleaved rounds of {calls} calls; ratio = period / bare (median of per-round ratios)"
    );
    println!(
        "{:<12} {:>13} {:>13} {:>11} {:>11} {:>9} {:>9}",
        "skill",
        "period_p50_us",
        "period_p99_us",
        "bare_p50_us",
        "bare_p99_us",
        "ratio_p50",
        "ratio_p99"
    );
    for name in ["dribble_1", "loco_fast", "high_level"] {
        let mut bench = Bench::new(&packages.join(name));
        let rounds = measure(&mut bench, rounds_n, calls);
        let us = |f: &dyn Fn(&LatencySummary) -> u64, side: &[LatencySummary]| {
            median(&mut side.iter().map(|s| f(s) as f64 / 1e3).collect::<Vec<_>>())
        };
        let ratio = |f: &dyn Fn(&LatencySummary) -> u64| {
            median(
                &mut rounds
                    .period
                    .iter()
                    .zip(&rounds.bare)
                    .map(|(p, b)| f(p) as f64 / f(b).max(1) as f64)
                    .collect::<Vec<_>>(),
            )
        };
        let p50 = |s: &LatencySummary| s.p50_ns;
        let p99 = |s: &LatencySummary| s.p99_ns;
        println!(
            "{:<12} {:>13.1} {:>13.1} {:>11.1} {:>11.1} {:>9.3} {:>9.3}",
            name,
            us(&p50, &rounds.period),
            us(&p99, &rounds.period),
            us(&p50, &rounds.bare),
            us(&p99, &rounds.bare),
            ratio(&p50),
            ratio(&p99),
        );
    }
}
