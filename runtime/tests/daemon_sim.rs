//! The daemon loop on the simulated Go2 in virtual time: modes, staying up, deadlines,
//! arbitration and byte-identical telemetry for one seed.

use dribble_bench::run_sim;
use dribble_hal_sim::SimConfig;
use dribble_hal_sim::terrain::TerrainKind;
use dribble_runtime::daemon::{DaemonConfig, RunSummary};
use dribble_runtime::supervisor::{Cause, Mode, OperatorSource};
use dribble_runtime::telemetry::{LogComparison, compare_files, read_log_file};
use dribble_test_support::scratch;
use std::path::{Path, PathBuf};

fn packages() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders")
}

fn config(terrain: TerrainKind, seed: u64, duration_s: f64, log: PathBuf) -> DaemonConfig {
    let sim = SimConfig {
        terrain,
        seed,
        ..SimConfig::default()
    };
    let mut config = DaemonConfig::new(sim, packages(), Some(log), duration_s);
    // Enough for a max on a warm model; the default 300 is for the real start-up.
    config.measure_calls = 100;
    // Tests run in parallel on a shared host, where a preemption during the start-up
    // measurement can exceed a deadline; the refusal itself is tested below.
    config.force = true;
    config
}

const SKILLS: [&str; 4] = ["dribble_1", "dribble_2", "loco_fast", "loco_rough"];

fn check_run(summary: &RunSummary) {
    let modes: Vec<(Mode, Mode, Cause)> = summary
        .transitions
        .iter()
        .map(|t| (t.from, t.to, t.cause))
        .collect();
    let (runtime, duration) = (
        Cause::Operator(OperatorSource::Runtime),
        Cause::Operator(OperatorSource::Duration),
    );
    assert_eq!(
        modes,
        [
            (Mode::Passive, Mode::StandUp, runtime),
            (Mode::StandUp, Mode::Running, runtime),
            (Mode::Running, Mode::Damping, duration),
            (Mode::Damping, Mode::Passive, duration)
        ],
        "{summary:#?}"
    );
    // StandUp at the first tick at or after 0.5 s; the 2 s stand-up starts with that tick's
    // IO job, so Running is requested at the tick of 2.5 s.
    assert_eq!(summary.transitions[0].time_s, 0.5);
    assert_eq!(summary.transitions[1].time_s, 2.5);
    assert_eq!(summary.mode_at_stop, Mode::Running);
    let truth = summary.ground_truth.as_ref().expect("sim ground truth");
    let min_h = truth.min_base_height_running_m.expect("was Running");
    assert!(min_h > 0.2, "base height fell to {min_h} m while Running");
    for task in &summary.deadline_misses {
        assert_eq!(task.misses, 0, "{task:?}");
    }
    let releases: Vec<u64> = summary.deadline_misses.iter().map(|t| t.releases).collect();
    // 5 s and the stop sequence (0.502 s): 2751 IO ticks, 276 estimator and skill jobs, 56
    // high-level and telemetry jobs.
    assert_eq!(releases, [2751, 276, 276, 56, 56]);
    let names: Vec<&str> = summary
        .skill_usage
        .iter()
        .map(|u| u.skill.as_str())
        .collect();
    assert_eq!(names, SKILLS);
    // Skill jobs run only in Running: releases at 2.52 s ..= 4.98 s read a Running snapshot
    // (the IO job of 2.5 s is the first in Running; its snapshot is visible from 2.502 s).
    let invocations: u64 = summary.skill_usage.iter().map(|u| u.invocations).sum();
    assert_eq!(invocations, 124, "{summary:#?}");
    for s in &summary.switch_log {
        assert!(SKILLS.contains(&s.from.as_str()) && SKILLS.contains(&s.to.as_str()));
    }
    assert_eq!(summary.step_errors, 0);
    assert!(
        summary.rta_table.starts_with("task "),
        "{}",
        summary.rta_table
    );
    assert_eq!(summary.telemetry_records_written, 2751);
    assert_eq!(summary.telemetry_records_dropped, 0);
}

#[test]
fn five_seconds_on_flat_ground_stand_up_run_and_reproduce() {
    let dir = scratch("flat");
    let (a, b) = (dir.join("a.tlm"), dir.join("b.tlm"));
    let first = run_sim(config(TerrainKind::Flat, 7, 5.0, a.clone())).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&first).unwrap());
    check_run(&first);
    let second = run_sim(config(TerrainKind::Flat, 7, 5.0, b.clone())).unwrap();
    check_run(&second);
    assert_eq!(compare_files(&a, &b).unwrap(), LogComparison::Identical);
    assert_eq!(first.skill_usage, second.skill_usage);
    assert_eq!(first.ground_truth, second.ground_truth);

    let log = read_log_file(&a).unwrap();
    assert_eq!(log.records.len(), 2751);
    for (k, rec) in log.records.iter().enumerate() {
        assert_eq!((rec.tick, rec.stamp_ns), (k as u64, k as u64 * 2_000_000));
        // Native skill outside Running; one of the four inside.
        if rec.mode == 2 {
            assert!(
                rec.skill < 4 || rec.skill == 255,
                "record {k}: skill {}",
                rec.skill
            );
        } else {
            assert_eq!(rec.skill, 255, "record {k}");
        }
    }
    // The first Running record commands the default-pose placeholder target (skill 255 until
    // the first skill output is visible at 2.54 s), then the skill's output.
    let first_skill = log
        .records
        .iter()
        .position(|r| r.skill != 255)
        .expect("a skill drove the robot");
    assert_eq!(log.records[first_skill].stamp_ns, 2_540_000_000);
    assert_eq!(log.records[first_skill].observation_len, 16);
}

/// A copy of the bundled packages whose high-level actor samples its skill (seeded) instead of
/// taking the argmax, so arbitration really switches (the placeholder actor's argmax is always
/// the same skill). Only the manifest changes; the model hashes still match.
fn sampling_packages(dir: &Path) -> PathBuf {
    let out = dir.join("packages");
    for entry in std::fs::read_dir(packages()).unwrap() {
        let from = entry.unwrap().path();
        let to = out.join(from.file_name().unwrap());
        std::fs::create_dir_all(&to).unwrap();
        for file in std::fs::read_dir(&from).unwrap() {
            let file = file.unwrap().path();
            std::fs::copy(&file, to.join(file.file_name().unwrap())).unwrap();
        }
    }
    let manifest = out.join("high_level/skill.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    assert!(text.contains("selection = \"argmax\""));
    std::fs::write(
        &manifest,
        text.replace("selection = \"argmax\"", "selection = \"sample\""),
    )
    .unwrap();
    out
}

#[test]
fn sampled_skill_choices_switch_at_skill_boundaries_and_reproduce() {
    let dir = scratch("sample");
    let skills_dir = sampling_packages(&dir);
    let run = |log: &str| {
        let mut cfg = config(TerrainKind::Flat, 3, 5.0, dir.join(log));
        cfg.skills_dir = skills_dir.clone();
        run_sim(cfg).unwrap()
    };
    let first = run("a.tlm");
    eprintln!(
        "usage {:?}, switches {}, min height {:?}",
        first.skill_usage, first.skill_switches, first.ground_truth
    );
    check_run(&first);
    assert!(first.skill_switches > 0, "{first:#?}");
    let used = first
        .skill_usage
        .iter()
        .filter(|u| u.invocations > 0)
        .count();
    assert!(used >= 2, "{:?}", first.skill_usage);
    for s in &first.switch_log {
        assert_ne!(s.from, s.to);
        // Switches happen at skill releases: multiples of 20 ms.
        let ms = (s.time_s * 1e3).round() as u64;
        assert_eq!(ms % 20, 0, "{s:?}");
        assert!((s.time_s * 1e3 - ms as f64).abs() < 1e-6, "{s:?}");
    }
    let second = run("b.tlm");
    assert_eq!(first.skill_usage, second.skill_usage);
    assert_eq!(first.switch_log, second.switch_log);
    assert_eq!(
        compare_files(&dir.join("a.tlm"), &dir.join("b.tlm")).unwrap(),
        LogComparison::Identical
    );
}

#[test]
fn an_unschedulable_task_set_refuses_the_wall_clock_and_is_reported_in_virtual_time() {
    let dir = scratch("unsched");
    let log = dir.join("run.tlm");
    let mut cfg = config(TerrainKind::Flat, 0, 0.1, log.clone());
    cfg.measure_calls = 5;
    // Every measured time × 1000 (the largest margin allowed): the high level's ≥ 100 µs step
    // becomes ≥ 100 ms, beyond its 100 ms deadline with the rest of the set.
    cfg.wcet_margin = 1000.0;
    cfg.force = false;
    // On the wall clock deadlines are real: refused (before the loop starts).
    cfg.realtime = true;
    let err = run_sim(cfg.clone()).unwrap_err().to_string();
    assert!(err.contains("not schedulable"), "{err}");
    assert!(err.contains("NO"), "{err}");
    // In virtual time no job can miss: the run goes ahead and the summary says so.
    cfg.realtime = false;
    let summary = run_sim(cfg).unwrap();
    assert!(!summary.schedulable);
    assert!(summary.rta_table.contains("NO"), "{}", summary.rta_table);
    // 0.1 s, then the stop sequence: 0.5 s of damping and one passive period.
    assert_eq!(summary.telemetry_records_written, 50 + 251);
}

#[test]
fn a_missing_package_directory_is_a_clear_error() {
    let mut cfg = config(
        TerrainKind::Flat,
        0,
        1.0,
        std::env::temp_dir().join("unused.tlm"),
    );
    cfg.skills_dir = PathBuf::from("/nonexistent/skills");
    let err = run_sim(cfg).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/skills"), "{err}");
    let mut cfg = config(
        TerrainKind::Flat,
        0,
        f64::NAN,
        std::env::temp_dir().join("unused.tlm"),
    );
    cfg.duration_s = Some(f64::NAN.into());
    let err = run_sim(cfg).unwrap_err().to_string();
    assert!(err.contains("duration_s"), "{err}");
}

/// The daemon links no simulator: without the bench's robots behind it, every configuration
/// that names a simulated robot is refused by name before anything moves; with them, the same
/// configuration runs.
#[test]
fn the_bare_daemon_refuses_simulated_robots_by_name_and_the_bench_runs_them() {
    use dribble_runtime::config::{BridgeKind, CanTransportKind, HalKind, UnitreeRobot};
    use dribble_runtime::daemon::{DaemonError, RunControl, run};
    let base = config(TerrainKind::Flat, 0, 3.0, PathBuf::from("unused.tlm"));
    let base = DaemonConfig {
        telemetry_path: None,
        ..base
    };
    let mut lcm = base.clone();
    lcm.hal = HalKind::Lcm;
    lcm.lcm.bridge = BridgeKind::Emulated;
    let mut can = base.clone();
    can.hal = HalKind::Can;
    can.can.transport = CanTransportKind::Simulated;
    let mut go2 = base.clone();
    go2.hal = HalKind::Unitree;
    go2.unitree.robot = UnitreeRobot::Emulated;
    for (cfg, option) in [
        (&base, "hal: \"sim\""),
        (&lcm, "lcm.bridge: \"emulated\""),
        (&can, "can.transport: \"simulated\""),
        (&go2, "unitree.robot: \"emulated\""),
    ] {
        let err = run(cfg, RunControl::default()).unwrap_err();
        assert!(matches!(err, DaemonError::Backend(_)), "{err:?}");
        let text = err.to_string();
        assert!(text.contains(option), "{text}");
        assert!(text.contains("needs a simulated robot"), "{text}");
    }
    let summary = run_sim(base).unwrap();
    assert_eq!(summary.mode_at_stop, Mode::Running, "{summary:#?}");
    assert!(summary.ground_truth.is_some(), "{summary:#?}");
}

/// The 30 s cross-terrain course with the bundled packages and with the sampling actor,
/// printing both summaries (a few seconds each):
/// `cargo test -p dribble-runtime --test daemon_sim -- --ignored --nocapture course_30_s`.
#[test]
#[ignore]
fn course_30_s() {
    let dir = scratch("course");
    let summary = run_sim(config(TerrainKind::Course, 1, 30.0, dir.join("course.tlm"))).unwrap();
    println!("{}", summary.rta_table);
    println!("{}", serde_json::to_string_pretty(&summary).unwrap());
    assert_eq!(summary.telemetry_records_written, 15_000);
    // The same course with the sampling actor, so the summary shows arbitration at work.
    let mut cfg = config(TerrainKind::Course, 1, 30.0, dir.join("course-sampled.tlm"));
    cfg.skills_dir = sampling_packages(&dir);
    let sampled = run_sim(cfg).unwrap();
    println!("{}", serde_json::to_string_pretty(&sampled).unwrap());
    assert_eq!(sampled.telemetry_records_written, 15_000);
}
