//! Hot swap through the daemon on the simulated Go2, in virtual time (scheduled swaps are
//! requested at their time and the loop waits for the stager's verdict at that skill
//! boundary, so the runs are bit-reproducible): five bad candidates, each rejected with its
//! reason while the robot runs exactly as without them (byte-identical telemetry records), and
//! the high-level actor and its context estimator swapped mid-run. The 100-swap run is in
//! `daemon_swap_hundred.rs`, alone in its binary so its resident-memory samples are its own.

mod swap_support;

use dribble_bench::run;
use dribble_onnx::author::{Activation, BatchAxis, LinearStyle, OnnxGraph};
use dribble_runtime::config::ScheduledSwap;
use dribble_runtime::daemon::RunControl;
use dribble_runtime::supervisor::Mode;
use dribble_runtime::telemetry::read_log_file;
use dribble_skills::bundled::{
    CONTEXT_DIMS, HIGH_LEVEL_FRAME, HIGH_LEVEL_HISTORY, write_go2_package_versions,
};
use dribble_skills::sha256_hex;
use dribble_skills::staging::SwapState;
use std::path::Path;
use swap_support::{
    config, copy_package, edit_manifest, graph_bytes, placeholder_set, replace_file, scratch,
    zero_misses,
};

/// A bad candidate: its name, how a copy of loco_rough is spoiled, what the rejection names.
type Case = (&'static str, Box<dyn Fn(&Path)>, &'static str);

/// loco_rough's body input: 30 frames of 70 plus the adaptation module's latent of 2.
const LOCO_BODY_INPUT: usize = 70 * 30 + 2;

#[test]
fn bad_candidates_are_rejected_and_the_robot_runs_exactly_as_without_them() {
    let dir = scratch("rejected");
    let bad = dir.join("bad");
    let cases: [Case; 5] = [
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
        let candidate = copy_package(&placeholder_set(), "loco_rough", &bad.join(name));
        spoil(&candidate);
        swaps.push(ScheduledSwap {
            at_s: 3.0 + 0.2 * k as f64,
            skill: "loco_rough".into(),
            package_dir: candidate,
        });
    }
    let mut cfg = config(5.0, &dir.join("rejected.tlm"));
    cfg.bench.swaps = swaps;
    let rejected = run(&cfg, RunControl::default()).unwrap();
    let clean = run(&config(5.0, &dir.join("clean.tlm")), RunControl::default()).unwrap();
    zero_misses(&rejected);
    assert_eq!(rejected.swaps_activated, 0);
    assert_eq!(rejected.swaps.len(), 5);
    for (r, (name, _, needle)) in rejected.swaps.iter().zip(&cases) {
        let reason = r.rejection.as_deref().unwrap_or_default();
        eprintln!("{name}: {reason}");
        assert_eq!(r.state, SwapState::Rejected, "{name}: {r:?}");
        assert!(reason.contains(needle), "{name}: {reason}");
    }
    assert_eq!(rejected.mode_at_stop, Mode::Running);
    // The robot ran exactly as without the candidates: every record is identical.
    let (a, b) = (
        read_log_file(&dir.join("rejected.tlm")).unwrap(),
        read_log_file(&dir.join("clean.tlm")).unwrap(),
    );
    // 5 s, then the stop sequence (0.5 s of damping, one passive period).
    assert_eq!(a.records.len(), 2500 + 251);
    assert_eq!(a.records, b.records);
    assert_eq!(rejected.ground_truth, clean.ground_truth);
}

#[test]
fn the_high_level_actor_and_its_context_estimator_swap_mid_run() {
    let dir = scratch("high-level");
    // A new actor and estimator (version 1 of the placeholder package)...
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
    cfg.bench.swaps = vec![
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
    let summary = run(&cfg, RunControl::default()).unwrap();
    zero_misses(&summary);
    assert_eq!(summary.swaps_activated, 2, "{:#?}", summary.swaps);
    let hash = |r: &dribble_skills::staging::SwapRecord, new: bool, model: &str| {
        let list = if new { &r.new_sha256 } else { &r.old_sha256 };
        list.iter()
            .find(|h| h.model == model)
            .map(|h| h.sha256.clone())
            .unwrap()
    };
    let (first, second) = (&summary.swaps[0], &summary.swaps[1]);
    assert_eq!(first.activated_ns, Some(3_000_000_000));
    assert_eq!(second.activated_ns, Some(4_000_000_000));
    // First swap: both models new. Second: the estimator only.
    assert_ne!(hash(first, true, "actor"), hash(first, false, "actor"));
    assert_ne!(
        hash(first, true, "estimator"),
        hash(first, false, "estimator")
    );
    assert_eq!(hash(second, true, "actor"), hash(first, true, "actor"));
    assert_eq!(hash(second, true, "estimator"), sha256_hex(&bytes));
    assert_ne!(
        hash(second, true, "estimator"),
        hash(first, true, "estimator")
    );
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
    assert_eq!(summary.mode_at_stop, Mode::Running);
}
