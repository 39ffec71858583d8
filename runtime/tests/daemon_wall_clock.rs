//! The daemon on the wall clock against the real-time sim (the hardware-in-the-loop mode):
//! 10 s with one injected 60 ms stall of the IO task. This machine is shared and its
//! hypervisor stalls for milliseconds, so the test does not demand zero misses; it checks that
//! the injected overrun is detected, counted, skipped over in whole periods and handled by the
//! supervisor, and it prints the per-task jitter.

use dribble_bench::run;
use dribble_runtime::config::{BenchSection, DaemonConfig, TaskStall};
use dribble_runtime::daemon::RunControl;
use dribble_runtime::supervisor::{Cause, Fault, Mode};
use std::path::Path;

#[test]
fn a_stalled_io_task_is_counted_skipped_and_damped_on_the_wall_clock() {
    let mut config = DaemonConfig {
        skills_dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders"),
        duration_s: Some(10.0.into()),
        realtime: true,
        measure_calls: 50,
        force: true,
        bench: BenchSection {
            stall: Some(TaskStall {
                task: "io".into(),
                at_s: 6.0,
                duration_s: 0.060,
            }),
            ..BenchSection::default()
        },
        ..DaemonConfig::default()
    };
    config.sim.seed = 2;
    let summary = run(&config, RunControl::default()).unwrap();
    assert!(!summary.virtual_time);
    println!("loop wake-up lateness {}", summary.loop_jitter);
    for t in &summary.start_lateness {
        println!("{:10} start lateness: {}", t.task, t.jitter);
    }
    for m in &summary.deadline_misses {
        println!(
            "{:10} {} misses of {} releases, {} skipped",
            m.task, m.misses, m.releases, m.skipped_releases
        );
    }
    // 10 s of wall time on a 2 ms tick and the stop sequence (0.5 s of damping, one passive
    // period): 5251 ticks, released or skipped (a stall across the end skips past it, and
    // those periods count too).
    let io = &summary.deadline_misses[0];
    assert_eq!(io.task, "io");
    assert!(
        io.releases >= 5251 && io.releases - 5251 <= io.skipped_releases,
        "{io:?}"
    );
    // The 60 ms stall skips at least 29 whole periods (more when the host adds its own).
    assert!(io.skipped_releases >= 29, "{io:?}");
    assert!(summary.skipped_ticks >= 29);
    assert!(
        io.misses > io.skipped_releases,
        "the stalled job itself missed: {io:?}"
    );
    assert!(
        summary.loop_jitter.max_ns >= 58_000_000,
        "{}",
        summary.loop_jitter
    );
    // The supervisor damps on the consecutive misses: at the first IO job after the injected
    // stall, or earlier when a host stall of 10 ms or more came first (same handling).
    let damping = summary
        .transitions
        .iter()
        .find(|t| t.to == Mode::Damping)
        .unwrap_or_else(|| panic!("{summary:#?}"));
    assert!(
        matches!(damping.cause, Cause::Fault(Fault::DeadlineMisses { .. })),
        "{damping:?}"
    );
    println!("damped at {:.3} s: {}", damping.time_s, damping.cause);
    assert!(damping.time_s < 6.2, "damped at {} s", damping.time_s);
    if damping.time_s >= 6.0 {
        assert!(
            damping.time_s <= 6.0 + 0.060 + 0.004,
            "damped at {} s",
            damping.time_s
        );
    }
    assert_eq!(summary.mode_at_stop, Mode::Damping);
    assert_eq!(summary.final_mode, Mode::Passive);
    assert!(summary.simulated_s >= 9.99, "{}", summary.simulated_s);
}
