//! 100 consecutive hot swaps alternating two valid versions of the active skill, through the
//! daemon on the simulated Go2 in virtual time: 0 deadline misses, each version active at the
//! boundary it was requested at, and resident memory flat from swap 10 to swap 100 (alone in
//! this test binary, so the process's resident memory is this run's).

mod swap_support;

use dribble_bench::run;
use dribble_runtime::config::ScheduledSwap;
use dribble_runtime::control::StatusSnapshot;
use dribble_runtime::daemon::RunControl;
use dribble_runtime::supervisor::Mode;
use dribble_runtime::telemetry::read_log_file;
use dribble_skills::bundled::write_go2_package_versions;
use dribble_skills::sha256_hex;
use dribble_skills::staging::SwapState;
use dribble_test_support::{CountingAllocator, live_heap_bytes};
use swap_support::{config, copy_package, placeholder_set, resident_bytes, scratch, zero_misses};

/// Live heap bytes of the whole process: what resident memory would be without the
/// allocator's own arenas and fragmentation, so a leak shows here and nowhere else.
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn a_hundred_swaps_of_the_active_skill_cost_no_deadline_and_no_memory() {
    let dir = scratch("hundred");
    // The placeholder actor's argmax always picks loco_rough: the active skill.
    let v1 = write_go2_package_versions(&dir.join("v1"), 1, Some("loco_rough")).unwrap();
    let v0 = copy_package(&placeholder_set(), "loco_rough", &dir.join("v0"));
    let mut cfg = config(13.5, &dir.join("swaps.tlm"));
    cfg.bench.swaps = (0..100)
        .map(|k| ScheduledSwap {
            at_s: 3.0 + 0.1 * k as f64,
            skill: "loco_rough".into(),
            package_dir: if k % 2 == 0 {
                v1[0].clone()
            } else {
                v0.clone()
            },
        })
        .collect();
    // Resident memory sampled every 100 ms of daemon time, at the IO period before each swap
    // request (scheduled swaps in virtual time wait until the replaced version is dropped, so
    // every sample sees one version of each skill).
    let mut rss: Vec<(u64, u64)> = Vec::with_capacity(200);
    let mut live: Vec<(u64, i64)> = Vec::with_capacity(200);
    let mut status = |s: &StatusSnapshot| {
        if s.time_ns % 100_000_000 == 98_000_000 {
            rss.push((s.time_ns, resident_bytes()));
            live.push((s.time_ns, live_heap_bytes()));
        }
    };
    let summary = run(
        &cfg,
        RunControl {
            status: Some(&mut status),
            ..RunControl::default()
        },
    )
    .unwrap();
    zero_misses(&summary);
    assert_eq!(summary.swaps_activated, 100, "{:#?}", summary.swaps);
    assert_eq!(summary.mode_at_stop, Mode::Running);
    let usage: Vec<(&str, u64)> = summary
        .skill_usage
        .iter()
        .map(|u| (u.skill.as_str(), u.invocations))
        .collect();
    // Skill releases 2.52 s ..= 13.48 s read a Running snapshot (see daemon_sim.rs).
    assert!(usage.contains(&("loco_rough", 549)), "{usage:?}");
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
    // Resident memory from swap 10 to swap 100: sampled just before the next request.
    let settled = |k: u64| {
        let at = 3_000_000_000 + k * 100_000_000 - 2_000_000;
        rss.iter().find(|(t, _)| *t == at).unwrap().1
    };
    let live_at = |k: u64| {
        let at = 3_000_000_000 + k * 100_000_000 - 2_000_000;
        live.iter().find(|(t, _)| *t == at).unwrap().1
    };
    for k in (10..=100).step_by(10) {
        eprintln!(
            "after swap {k}: resident {:.3} MiB, live heap {:.3} MiB",
            settled(k) as f64 / 1048576.0,
            live_at(k) as f64 / 1048576.0
        );
    }
    let live_growth = live_at(100) - live_at(10);
    eprintln!("live heap growth from swap 10 to 100: {live_growth:+} bytes");
    assert!(live_growth.abs() < 64 << 10, "a leak: {live_growth} bytes");
    // The level around swap 10 and around swap 100: the lowest of ten samples each — the
    // allocator's arenas lift single samples by a MiB or two (a candidate's load buffers not yet
    // returned), never lower them below what the process really holds.
    let level = |ks: std::ops::RangeInclusive<u64>| ks.map(settled).min().unwrap();
    let (m10, m100) = (level(10..=19), level(91..=100));
    let growth = m100 as i64 - m10 as i64;
    eprintln!(
        "resident memory (lowest of 10 samples): {:.3} MiB at swaps 10-19, {:.3} MiB at swaps 91-100 ({:+.3} MiB)",
        m10 as f64 / 1048576.0,
        m100 as f64 / 1048576.0,
        growth as f64 / 1048576.0
    );
    assert!(growth.abs() < 1 << 20, "{growth} bytes");
}
