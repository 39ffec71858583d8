//! Hot swap through the daemon on the simulated Go2, in virtual time (scheduled swaps are
//! requested at their time and the loop waits for the stager's verdict at that skill
//! boundary, so the runs are bit-reproducible):
//!
//! - 100 consecutive swaps alternating two valid versions of the active skill: 0 deadline
//!   misses, each version active at the boundary it was requested at, resident memory flat;
//! - five bad candidates, each rejected with its reason while the robot runs exactly as
//!   without them (byte-identical telemetry records);
//! - the high-level actor and its context estimator swapped mid-run.

use dribble_onnx::author::{Activation, BatchAxis, LinearStyle, OnnxGraph, WeightStorage};
use dribble_runtime::config::{DaemonConfig, ScheduledSwap};
use dribble_runtime::control::StatusSnapshot;
use dribble_runtime::daemon::{RunControl, RunSummary, run};
use dribble_runtime::telemetry::read_log_file;
use dribble_skills::bundled::{
    CONTEXT_DIMS, HIGH_LEVEL_FRAME, HIGH_LEVEL_HISTORY, write_go2_package_versions,
};
use dribble_skills::sha256_hex;
use dribble_skills::staging::SwapState;
use std::path::{Path, PathBuf};

fn bundled() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/packages")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dribble-swap-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn config(duration_s: f64, log: &Path) -> DaemonConfig {
    let mut config = DaemonConfig::default();
    config.skills_dir = bundled();
    config.telemetry_path = Some(log.to_path_buf());
    config.duration_s = Some(duration_s);
    config.sim.seed = 5;
    config.measure_calls = 50;
    config.force = true;
    config.watch_skills = false;
    config
}

/// Copy of package `name` from `from` into `to/name`.
fn copy_package(from: &Path, name: &str, to: &Path) -> PathBuf {
    let dir = to.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(from.join(name)).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
    }
    dir
}

/// Replace `dir/file` by `bytes`; with `pin`, the manifest's sha256 follows.
fn replace_file(dir: &Path, file: &str, bytes: &[u8], pin: bool) {
    let path = dir.join(file);
    let old = sha256_hex(&std::fs::read(&path).unwrap());
    std::fs::write(&path, bytes).unwrap();
    if pin {
        edit_manifest(dir, &old, &sha256_hex(bytes));
    }
}

fn edit_manifest(dir: &Path, from: &str, to: &str) {
    let path = dir.join("skill.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "manifest lacks {from:?}");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
}

fn graph_bytes(g: &OnnxGraph, dir: &Path) -> Vec<u8> {
    let path = dir.join("scratch.onnx");
    g.write(&path, WeightStorage::Embedded).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    bytes
}

fn resident_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap();
    let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
    pages * 4096
}

fn zero_misses(summary: &RunSummary) {
    for task in &summary.deadline_misses {
        assert_eq!(task.misses, 0, "{task:?}");
    }
}

#[test]
fn a_hundred_swaps_of_the_active_skill_cost_no_deadline_and_no_memory() {
    let dir = scratch("hundred");
    // The bundled actor's argmax always picks loco_rough: the active skill.
    let v1 = write_go2_package_versions(&dir.join("v1"), 1, Some("loco_rough")).unwrap();
    let v0 = copy_package(&bundled(), "loco_rough", &dir.join("v0"));
    let mut cfg = config(13.5, &dir.join("swaps.tlm"));
    cfg.swaps = (0..100)
        .map(|k| ScheduledSwap {
            at_s: 3.0 + 0.1 * k as f64,
            skill: "loco_rough".into(),
            package_dir: if k % 2 == 0 { v1[0].clone() } else { v0.clone() },
        })
        .collect();
    // Resident memory sampled every 100 ms of daemon time, from the status the loop publishes.
    let mut rss: Vec<(u64, u64)> = Vec::with_capacity(200);
    let mut status = |s: &StatusSnapshot| {
        if s.time_ns % 100_000_000 == 0 {
            rss.push((s.time_ns, resident_bytes()));
        }
    };
    let summary = run(
        &cfg,
        None,
        RunControl {
            status: Some(&mut status),
            ..RunControl::default()
        },
    )
    .unwrap();
    zero_misses(&summary);
    assert_eq!(summary.swaps_activated, 100, "{:#?}", summary.swaps);
    assert_eq!(summary.final_mode, "Running");
    let usage: Vec<(&str, u64)> = summary
        .skill_usage
        .iter()
        .map(|u| (u.skill.as_str(), u.invocations))
        .collect();
    assert!(usage.contains(&("loco_rough", 550)), "{usage:?}");
    // The history keeps the last 64: each active from the boundary it was requested at (every
    // request falls on a skill release), hashes alternating.
    let v1_body = sha256_hex(&std::fs::read(v1[0].join("body.onnx")).unwrap());
    let v0_body = sha256_hex(&std::fs::read(v0.join("body.onnx")).unwrap());
    assert_eq!(summary.swaps.len(), 64);
    for r in &summary.swaps {
        assert!(
            matches!(r.state, SwapState::Active | SwapState::Replaced),
            "{r:?}"
        );
        assert_eq!(r.activated_ns, Some(r.requested_ns), "{r:?}");
        let k = r.ticket - 1;
        let body = |hashes: &[dribble_skills::staging::ModelHash]| {
            hashes
                .iter()
                .find(|h| h.model == "body")
                .map(|h| h.sha256.clone())
                .unwrap()
        };
        let (new, old) = if k % 2 == 0 {
            (&v1_body, &v0_body)
        } else {
            (&v0_body, &v1_body)
        };
        assert_eq!(&body(&r.new_sha256), new, "{r:?}");
        assert_eq!(&body(&r.old_sha256), old, "{r:?}");
        assert_eq!(r.requested_ns, 3_000_000_000 + k * 100_000_000, "{r:?}");
    }
    // Telemetry: the swap counter steps at each request time.
    let log = read_log_file(&dir.join("swaps.tlm")).unwrap();
    for rec in &log.records {
        let t = rec.stamp_ns;
        let expected = if t <= 3_000_000_000 {
            0
        } else {
            ((t - 3_000_000_000 - 1) / 100_000_000 + 1).min(100)
        };
        assert_eq!(u64::from(rec.swaps), expected, "record at {t} ns");
    }
    // Resident memory from swap 10 (at 3.9 s) to swap 100 (at 12.9 s).
    let at = |t_ns: u64| rss.iter().find(|(t, _)| *t >= t_ns).unwrap().1;
    let (m10, m100) = (at(3_900_000_000), at(12_900_000_000));
    let growth = m100 as i64 - m10 as i64;
    eprintln!(
        "resident memory: {:.1} MiB at swap 10, {:.1} MiB at swap 100 ({:+.3} MiB)",
        m10 as f64 / 1048576.0,
        m100 as f64 / 1048576.0,
        growth as f64 / 1048576.0
    );
    assert!(growth.abs() < 1 << 20, "{growth} bytes");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// loco_rough's body input: 30 frames of 70 plus the adaptation module's latent of 2.
const LOCO_BODY_INPUT: usize = 70 * 30 + 2;

#[test]
fn bad_candidates_are_rejected_and_the_robot_runs_exactly_as_without_them() {
    let dir = scratch("rejected");
    let bad = dir.join("bad");
    let cases: [(&str, Box<dyn Fn(&Path)>, &str); 5] = [
        (
            "corrupt",
            Box::new(|d| replace_file(d, "body.onnx", b"this is not an onnx model", true)),
            "body.onnx",
        ),
        (
            "observation",
            Box::new(|d| {
                edit_manifest(d, "history = 30", "history = 29");
            }),
            "obs",
        ),
        (
            "nan",
            Box::new(|d| {
                // A diverged training run: one NaN in the output layer's bias.
                let mut g = OnnxGraph::new("body", 9, BatchAxis::Dynamic);
                let x = g.input("obs", LOCO_BODY_INPUT);
                let h = g.mlp(&x, &[32], Activation::Elu, LinearStyle::Gemm);
                let y = g.linear(&h, 12, LinearStyle::Gemm, 0.02);
                g.output("actions", &y);
                let bias = g.layers().last().unwrap().bias[3].to_le_bytes();
                let mut bytes = graph_bytes(&g, d);
                let at = bytes.windows(4).position(|w| w == bias).unwrap();
                bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
                replace_file(d, "body.onnx", &bytes, true);
            }),
            "NaN",
        ),
        (
            "robot",
            Box::new(|d| edit_manifest(d, "robot = \"go2\"", "robot = \"go1\"")),
            "go1",
        ),
        (
            "partial",
            Box::new(|d| {
                let path = d.join("body.onnx");
                let bytes = std::fs::read(&path).unwrap();
                std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
            }),
            "sha256",
        ),
    ];
    let mut swaps = Vec::new();
    for (k, (name, spoil, _)) in cases.iter().enumerate() {
        let candidate = copy_package(&bundled(), "loco_rough", &bad.join(name));
        spoil(&candidate);
        swaps.push(ScheduledSwap {
            at_s: 3.0 + 0.2 * k as f64,
            skill: "loco_rough".into(),
            package_dir: candidate,
        });
    }
    let mut cfg = config(5.0, &dir.join("rejected.tlm"));
    cfg.swaps = swaps;
    let rejected = run(&cfg, None, RunControl::default()).unwrap();
    let clean = run(
        &config(5.0, &dir.join("clean.tlm")),
        None,
        RunControl::default(),
    )
    .unwrap();
    zero_misses(&rejected);
    assert_eq!(rejected.swaps_activated, 0);
    assert_eq!(rejected.swaps.len(), 5);
    for (r, (name, _, needle)) in rejected.swaps.iter().zip(&cases) {
        let reason = r.rejection.as_deref().unwrap_or_default();
        eprintln!("{name}: {reason}");
        assert_eq!(r.state, SwapState::Rejected, "{name}: {r:?}");
        assert!(reason.contains(needle), "{name}: {reason}");
    }
    assert_eq!(rejected.final_mode, "Running");
    // The robot ran exactly as without the candidates: every record is identical.
    let (a, b) = (
        read_log_file(&dir.join("rejected.tlm")).unwrap(),
        read_log_file(&dir.join("clean.tlm")).unwrap(),
    );
    assert_eq!(a.records.len(), 2500);
    assert_eq!(a.records, b.records);
    assert_eq!(rejected.ground_truth, clean.ground_truth);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_high_level_actor_and_its_context_estimator_swap_mid_run() {
    let dir = scratch("high-level");
    // A new actor and estimator (version 1 of the bundled package)...
    let v1 = write_go2_package_versions(&dir.join("v1"), 1, Some("high_level")).unwrap();
    // ... then, on top of it, only a new context estimator.
    let estimator_only = copy_package(&dir.join("v1"), "high_level", &dir.join("estimator"));
    let mut g = OnnxGraph::new("context_estimator", 777, BatchAxis::Dynamic);
    let x = g.input("obs_history", HIGH_LEVEL_FRAME * HIGH_LEVEL_HISTORY);
    let h = g.mlp(&x, &[64, 32], Activation::Elu, LinearStyle::Gemm);
    let z = g.linear(&h, CONTEXT_DIMS, LinearStyle::Gemm, 1.0);
    g.output("z", &z);
    let bytes = graph_bytes(&g, &estimator_only);
    replace_file(&estimator_only, "estimator.onnx", &bytes, true);

    let mut cfg = config(5.0, &dir.join("hl.tlm"));
    cfg.swaps = vec![
        ScheduledSwap {
            at_s: 3.0,
            skill: "high_level".into(),
            package_dir: v1[0].clone(),
        },
        ScheduledSwap {
            at_s: 4.0,
            skill: "high_level".into(),
            package_dir: estimator_only.clone(),
        },
    ];
    let summary = run(&cfg, None, RunControl::default()).unwrap();
    zero_misses(&summary);
    assert_eq!(summary.swaps_activated, 2, "{:#?}", summary.swaps);
    let hash = |r: &dribble_skills::staging::SwapRecord, new: bool, model: &str| {
        let list = if new { &r.new_sha256 } else { &r.old_sha256 };
        list.iter()
            .find(|h| h.model == model)
            .map(|h| h.sha256.clone())
            .unwrap()
    };
    eprintln!("{:#?}", summary.swaps);
    let (first, second) = (&summary.swaps[0], &summary.swaps[1]);
    assert_eq!(first.activated_ns, Some(3_000_000_000));
    assert_eq!(second.activated_ns, Some(4_000_000_000));
    // First swap: both models new. Second: the estimator only.
    assert_ne!(hash(first, true, "actor"), hash(first, false, "actor"));
    assert_ne!(hash(first, true, "estimator"), hash(first, false, "estimator"));
    assert_eq!(hash(second, true, "actor"), hash(first, true, "actor"));
    assert_eq!(hash(second, true, "estimator"), sha256_hex(&bytes));
    assert_ne!(hash(second, true, "estimator"), hash(first, true, "estimator"));
    // The telemetry shows the actor's slot (after the 4 low-level skills) from 3.0 s on.
    let log = read_log_file(&dir.join("hl.tlm")).unwrap();
    for rec in &log.records {
        let (swaps, slot) = match rec.stamp_ns {
            t if t <= 3_000_000_000 => (0, 255),
            t if t <= 4_000_000_000 => (1, 4),
            _ => (2, 4),
        };
        assert_eq!(
            (rec.swaps, rec.swap_slot),
            (swaps, slot),
            "record at {} ns",
            rec.stamp_ns
        );
    }
    assert_eq!(summary.final_mode, "Running");
    std::fs::remove_dir_all(&dir).unwrap();
}
