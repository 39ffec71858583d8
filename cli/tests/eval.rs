//! `dribble-rt eval` end to end on a small run (one trial on each terrain and on the course,
//! 3 s per tile): the same command gives a byte-identical `results.json` whatever the number
//! of workers, and every number of the report and the figures is one `results.json` holds.

use dribble_bench::evaluation::figures::{skill_usage_cells, success_table_cells};
use dribble_bench::evaluation::outcome::Outcome;
use dribble_bench::evaluation::{EvalResults, Z_95, wilson_interval};
use dribble_test_support::{Scratch, scratch};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// Run the small evaluation into `out` with `jobs` workers.
fn eval(out: &Path, jobs: usize) {
    eval_with(out, &["--terrain", "all", "--jobs", &jobs.to_string()]);
}

/// `dribble-rt eval` with the bundled Go2 packages, one trial per terrain, 3 s per tile, seed
/// 7, and `args`.
fn eval_with(out: &Path, args: &[&str]) -> String {
    let packages = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders");
    let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(["eval", "--skills"])
        .arg(&packages)
        .args([
            "--robot",
            "go2",
            "--trials",
            "1",
            "--course-trials",
            "1",
            "--time-limit",
            "3",
            "--seed",
            "7",
        ])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("dribble-rt runs");
    dribble_test_support::stdout_of_success(&output)
}

#[test]
fn sharded_runs_merged_equal_the_unsharded_run_byte_for_byte() {
    let whole = scratch("shard-whole");
    let args = ["--terrain", "flat,rough,stairs,course", "--jobs", "1"];
    eval_with(&whole, &args);
    let shards: Vec<Scratch> = (0..3)
        .map(|i| {
            let dir = scratch(&format!("shard-{i}"));
            let shard = format!("{i}/3");
            let mut with_shard = args.to_vec();
            with_shard.extend(["--shard", &shard]);
            eval_with(&dir, &with_shard);
            dir
        })
        .collect();
    // Each shard holds its share of the 4 trials (k mod 3 = i).
    let counts: Vec<usize> = shards
        .iter()
        .map(|d| {
            let r: EvalResults =
                serde_json::from_str(&std::fs::read_to_string(d.join("results.json")).unwrap())
                    .unwrap();
            r.trials.len()
        })
        .collect();
    assert_eq!(counts, [2, 1, 1]);
    let merged = scratch("shard-merged");
    let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(["eval", "merge"])
        .args(shards.iter().rev())
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    dribble_test_support::stdout_of_success(&output);
    let a = std::fs::read(whole.join("results.json")).unwrap();
    let b = std::fs::read(merged.join("results.json")).unwrap();
    assert!(
        a == b,
        "merged results.json differs from the unsharded run's"
    );
    // A missing shard is an error naming it.
    let incomplete = scratch("shard-incomplete");
    let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .args(["eval", "merge"])
        .args(&shards[..2])
        .arg("--out")
        .arg(&incomplete)
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("shard 2/3 is missing"), "{stderr}");
}

#[test]
fn the_same_command_gives_identical_results_with_any_number_of_workers() {
    let (a, b) = (scratch("seed-a"), scratch("seed-b"));
    eval(&a, 2);
    eval(&b, 1);
    let ra = std::fs::read(a.join("results.json")).unwrap();
    let rb = std::fs::read(b.join("results.json")).unwrap();
    assert!(!ra.is_empty());
    assert!(
        ra == rb,
        "results.json differs between two runs of one seed"
    );
    // The report is made from results.json alone, so it is identical too.
    assert_eq!(
        std::fs::read(a.join("report.md")).unwrap(),
        std::fs::read(b.join("report.md")).unwrap()
    );
}

/// The numeric tokens of a text: runs of `[0-9A-Za-z_.]` starting with a digit (with a `-`
/// sign when one stands right before them after a non-word character), trailing dots cut.
fn numbers(text: &str) -> Vec<f64> {
    let chars: Vec<char> = text.chars().collect();
    let word = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '.';
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        if !word(chars[i]) {
            i += 1;
            continue;
        }
        let start = i;
        while i < chars.len() && word(chars[i]) {
            i += 1;
        }
        let token: String = chars[start..i].iter().collect();
        let token = token.trim_end_matches('.');
        if !token.starts_with(|c: char| c.is_ascii_digit()) {
            continue;
        }
        let Ok(value) = token.parse::<f64>() else {
            continue;
        };
        let signed =
            start >= 1 && chars[start - 1] == '-' && (start < 2 || !word(chars[start - 2]));
        out.push(if signed { -value } else { value });
    }
    out
}

/// The cells of the Markdown table row starting with `| {first} |`.
fn row<'a>(md: &'a str, first: &str) -> Vec<&'a str> {
    let prefix = format!("| {first} |");
    let line = md
        .lines()
        .find(|l| l.starts_with(&prefix))
        .unwrap_or_else(|| panic!("no row '{first}' in the report"));
    line.trim_matches('|').split('|').map(str::trim).collect()
}

fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    // A drawn figure compresses to well over a blank page's few hundred bytes.
    assert!(
        bytes.len() > 10_000,
        "{}: {} bytes",
        path.display(),
        bytes.len()
    );
    (be(16), be(20))
}

#[test]
fn every_number_of_the_report_and_the_figures_is_in_results_json() {
    let out = scratch("report");
    eval(&out, 2);
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    let json: Value = serde_json::from_str(&text).unwrap();
    let results: EvalResults = serde_json::from_str(&text).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();

    // Every number in the report is one results.json holds.
    let known = numbers(&text);
    let stated = numbers(&md);
    // Protocol, tables and causes: dozens of numbers.
    assert!(stated.len() > 80, "{} numbers in the report", stated.len());
    for n in stated {
        assert!(
            known.contains(&n),
            "report number {n} is not in results.json"
        );
    }

    // The tables, cell by cell, against the raw JSON.
    let terrains = json["terrains"].as_array().unwrap();
    assert_eq!(terrains.len(), 6);
    let rates = row(&md, "success %");
    let intervals = row(&md, "95 % interval");
    let trials = row(&md, "trials");
    for (k, t) in terrains.iter().enumerate() {
        let num = |key: &str| t[key].as_f64().unwrap();
        assert_eq!(
            rates[k + 1].parse::<f64>().unwrap(),
            num("success_rate_pct")
        );
        assert_eq!(
            intervals[k + 1],
            format!("{}–{}", num("ci95_low_pct"), num("ci95_high_pct"))
        );
        assert_eq!(trials[k + 1].parse::<f64>().unwrap(), num("trials"));
        let name = t["terrain"].as_str().unwrap();
        let outcomes = row(&md, name);
        // | terrain | boundary | limit | 4 outcomes | mean time | mean progress | speed | drift |
        assert_eq!(outcomes[1].parse::<f64>().unwrap(), num("boundary_x_m"));
        assert_eq!(outcomes[2].parse::<f64>().unwrap(), num("time_limit_s"));
        for (j, o) in Outcome::ALL.iter().enumerate() {
            assert_eq!(
                outcomes[3 + j].parse::<u64>().unwrap(),
                t["outcomes"][o.name()].as_u64().unwrap()
            );
        }
        assert_eq!(outcomes[7].parse::<f64>().unwrap(), num("mean_time_s"));
        assert_eq!(outcomes[8].parse::<f64>().unwrap(), num("mean_progress_m"));
        assert_eq!(
            outcomes[9].parse::<f64>().unwrap(),
            num("mean_success_speed_m_s")
        );
        // The success rate and its interval follow from the counts.
        let n = t["trials"].as_u64().unwrap() as usize;
        let s = t["outcomes"]["success"].as_u64().unwrap() as usize;
        let (lo, hi) = wilson_interval(s, n, Z_95);
        assert_eq!(num("ci95_low_pct"), (lo * 1000.0).round() / 10.0);
        assert_eq!(num("ci95_high_pct"), (hi * 1000.0).round() / 10.0);
        let counted: u64 = Outcome::ALL
            .iter()
            .map(|o| t["outcomes"][o.name()].as_u64().unwrap())
            .sum();
        assert_eq!(counted as usize, n);
        // Heat-map row: the report's cells and the figure's cells are the JSON fractions.
        let heat = &t["heat_map"];
        let fractions: Vec<f64> = heat["fractions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_f64().unwrap())
            .collect();
        let usage = md
            .lines()
            .filter(|l| l.starts_with(&format!("| {name} |")))
            .nth(1)
            .expect("a skill-usage row");
        let cells: Vec<f64> = usage
            .trim_matches('|')
            .split('|')
            .skip(3)
            .map(|c| c.trim().parse().unwrap())
            .collect();
        assert_eq!(cells, fractions);
        assert_eq!(skill_usage_cells(&results)[k], fractions);
        let steps: u64 = heat["counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum();
        assert_eq!(steps, heat["steps"].as_u64().unwrap());
    }
    // The success-table figure shows the report's table.
    let cells = success_table_cells(&results);
    assert_eq!(cells[1], rates);
    assert_eq!(cells[2], intervals);
    assert_eq!(cells[3], row(&md, "with the ball within 1 m %"));
    let paper = row(&md, "paper: DribbleBot %");
    assert_eq!(&paper[1..6], ["100", "89", "90", "53", "61"]);
    assert_eq!(cells[4][1..], paper[1..]);
    assert_eq!(cells[5], trials);

    // Trials: one record per trial, outcomes and skill steps consistent with the summaries.
    let records = json["trials"].as_array().unwrap();
    assert_eq!(records.len(), 6);
    for r in records {
        let outcome = r["outcome"].as_str().unwrap();
        assert!(
            Outcome::ALL.iter().any(|o| o.name() == outcome),
            "{outcome}"
        );
        assert_eq!(r["skill_steps"].as_array().unwrap().len(), 4);
        // Running time never exceeds the terrain's limit (3 s per tile).
        let limit = if r["terrain"] == "course" { 15.0 } else { 3.0 };
        assert!(r["time_s"].as_f64().unwrap() <= limit + 1e-9, "{r}");
    }
    // The course trace covers Running every 0.1 s up to the decision.
    let course = results.course.as_ref().expect("the course was run");
    let decided = results
        .trials
        .iter()
        .find(|t| t.terrain == "course")
        .unwrap();
    let expected = (decided.time_s / 0.1).floor() as usize + 1;
    assert!(
        course.points.len().abs_diff(expected) <= 1,
        "{} points for {} s",
        course.points.len(),
        decided.time_s
    );
    assert_eq!(course.tiles.len(), 5);

    // The figures exist, are PNGs of the sizes drawn (and the placeholder strip under each: the
    // bundled skills are placeholders) and are linked from the report.
    assert!(!results.placeholder_skills.is_empty());
    let strip = dribble_bench::evaluation::figures::BANNER_HEIGHT;
    for (file, (w, h)) in [
        ("success_table.png", (190 + 200 * 6, 70 + 6 * 44 + 20)),
        ("skill_usage.png", (240 + 150 * 4, 90 + 56 * 6 + 50)),
        ("course.png", (1400, 900)),
    ] {
        assert_eq!(png_size(&out.join(file)), (w, h + strip), "{file}");
        assert!(md.contains(&format!("]({file})")), "{file} not linked");
    }
}

#[test]
fn bad_arguments_fail_clearly_before_any_trial() {
    let out = scratch("bad");
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
            .arg("eval")
            .args(args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let missing = run(&["--skills", "/nonexistent/skills"]);
    assert!(missing.contains("/nonexistent/skills"), "{missing}");
    let terrain = run(&["--terrain", "flat,moon"]);
    assert!(terrain.contains("unknown terrain 'moon'"), "{terrain}");
    let trials = run(&["--terrain", "flat", "--trials", "0"]);
    assert!(
        trials.contains("trials: must be ≥ 1 to run flat"),
        "{trials}"
    );
    // Nothing was written.
    assert!(!out.join("results.json").exists());
}

#[test]
fn locomotion_task_tracks_the_protocols_commands_and_reports_what_it_measured() {
    let out = scratch("eval-locomotion");
    let stdout = locomotion_eval(&["--task", "locomotion"], "placeholders", "3", &out);
    let r = json_file(&out.join("locomotion.json"));
    let trials = r["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    let mean = |key: &str| trials.iter().map(|t| t[key].as_f64().unwrap()).sum::<f64>() / 2.0;
    assert!((r["lin_error_m_s"].as_f64().unwrap() - mean("lin_error_m_s")).abs() < 1e-12);
    let falls = trials.iter().filter(|t| t["fell"] == true).count();
    assert_eq!(r["falls"].as_u64(), Some(falls as u64));
    // Trial 0's trace: 25 samples a second of running; its command is the protocol's, a new
    // one every 5 s; its errors, recomputed from the samples after 1 s of settling, agree with
    // the trial's (which averages every 2 ms period).
    let trace = r["trace"].as_array().unwrap();
    let t0 = &trials[0];
    if t0["fell"] == false {
        assert_eq!(trace.len(), 500);
    }
    let commands = t0["commands"].as_array().unwrap();
    assert_eq!(commands.len(), 4);
    let (mut lin, mut yaw, mut n) = (0.0, 0.0, 0);
    for s in trace {
        let t = s["t_s"].as_f64().unwrap();
        let k = (t / 5.0) as usize;
        assert_eq!(s["command"], commands[k.min(3)], "at {t} s");
        let c: Vec<f64> = serde_json::from_value(s["command"].clone()).unwrap();
        let m: Vec<f64> = serde_json::from_value(s["measured"].clone()).unwrap();
        if t - 5.0 * k as f64 > 1.0 {
            lin += (c[0] - m[0]).hypot(c[1] - m[1]);
            yaw += (c[2] - m[2]).abs();
            n += 1;
        }
    }
    let (lin, yaw) = (lin / n as f64, yaw / n as f64);
    let (lin0, yaw0) = (
        t0["lin_error_m_s"].as_f64().unwrap(),
        t0["yaw_error_rad_s"].as_f64().unwrap(),
    );
    assert!((lin - lin0).abs() < 0.05, "trace {lin} vs trial {lin0} m/s");
    assert!(
        (yaw - yaw0).abs() < 0.05,
        "trace {yaw} vs trial {yaw0} rad/s"
    );
    // The table says what the JSON holds.
    let table = std::fs::read_to_string(out.join("locomotion.md")).unwrap();
    let line = format!(
        "| 2 | {:.3} | {:.3} | {falls} |",
        r["lin_error_m_s"].as_f64().unwrap(),
        r["yaw_error_rad_s"].as_f64().unwrap()
    );
    assert!(table.contains(&line), "{line} in {table}");
    assert!(stdout.contains(&line), "{stdout}");
    assert_eq!(png_size(&out.join("locomotion.png")), (1200, 800));
}

#[test]
fn crossing_task_counts_a_trial_crossed_where_the_base_is_five_metres_out() {
    let out = scratch("eval-crossing");
    // The trained flat skill, on flat: it walks, so the trials cross.
    let args = [
        "--task",
        "crossing",
        "--skill",
        "loco_fast",
        "--terrain",
        "flat",
    ];
    let stdout = locomotion_eval(&args, "go2", "5", &out);
    let r = json_file(&out.join("flat/locomotion.json"));
    assert_eq!(r["protocol"]["tile_size_m"].as_f64(), Some(10.0));
    let trials = r["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    for t in trials {
        let vx = t["commands"][0][0].as_f64().unwrap();
        assert!((0.5..1.0).contains(&vx), "command {vx} m/s");
        assert_eq!(t["commands"][0][1].as_f64(), Some(0.0));
        let at_s = t["crossed_at_s"]
            .as_f64()
            .expect("a walking skill crosses flat ground");
        // The trial ends at the crossing: the base is 5 m out (one 2 ms period past it at
        // most), at about the commanded speed after the first second's acceleration.
        let d = t["distance_m"].as_f64().unwrap();
        assert!((5.0..5.01).contains(&d), "distance {d} m");
        assert!((at_s - t["running_s"].as_f64().unwrap()).abs() < 0.01);
        let speed = 5.0 / (at_s - 0.5);
        assert!((speed - vx).abs() < 0.3, "{speed} m/s against {vx} m/s");
    }
    assert_eq!(r["crossed"].as_u64(), Some(2));
    // The base's mean height while running: between a lying robot's (0.12 m) and a standing
    // Go2's (0.28 m), and the table's last column.
    let height = trials
        .iter()
        .map(|t| t["mean_base_height_m"].as_f64().unwrap())
        .sum::<f64>()
        / 2.0;
    assert!(
        (0.12..0.32).contains(&height),
        "mean base height {height} m"
    );
    let table = std::fs::read_to_string(out.join("crossing.md")).unwrap();
    assert!(table.contains(&format!("| {height:.3} |")), "{table}");
    assert!(
        table.contains("| flat | 2 | 2 | 100.0 | 34.2–100.0 | 0 |"),
        "{table}"
    );
    assert!(stdout.contains("| flat | 2 | 2 |"), "{stdout}");
}

/// `dribble-rt eval ARGS --skills skills/<skills> --trials 2 --jobs 2 --seed SEED --out OUT`;
/// its stdout (it must succeed).
fn locomotion_eval(args: &[&str], skills: &str, seed: &str, out: &Path) -> String {
    let packages = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../skills")
        .join(skills);
    let output = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .arg("eval")
        .args(args)
        .arg("--skills")
        .arg(&packages)
        .args(["--trials", "2", "--jobs", "2", "--seed", seed, "--out"])
        .arg(out)
        .output()
        .expect("dribble-rt runs");
    dribble_test_support::stdout_of_success(&output)
}

fn json_file(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
