//! Deterministic mutation fuzzing of the parsers that read operator and file input: the
//! control-socket request line, the skill manifest (`skill.toml`) and the daemon
//! configuration. Seeds are valid inputs (every shipped manifest and config, every request
//! form); mutations are the byte-level ones of the LCM fuzzers. No input may panic; every
//! rejection must be a clear error: one line naming the file (for files) and saying what is
//! wrong; every accepted input must hold the parser's guarantees.
//!
//! The normal test run does a quick pass (10 000 inputs per target). The full run, 1 000 000
//! inputs per target, is `make fuzz`, or
//! `cargo test -p dribble-runtime --test parser_fuzz -- --ignored --nocapture`
//! (`DRIBBLE_FUZZ_ITERATIONS=N` changes the count); it prints the counts and times.

use dribble_runtime::config::DaemonConfig;
use dribble_runtime::control::{Request, UserCommandLimits, parse_request};
use dribble_skills::manifest::Manifest;
use dribble_test_support::fuzz::{Rng, Target, iterations, mutate, run_targets};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Longest error message accepted as "clear" (a message quoting a whole input is not).
const MAX_ERROR_CHARS: usize = 600;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// An error message is one line, non-empty, and not unbounded.
fn assert_clear(target: &str, input: &[u8], message: &str) {
    assert!(
        !message.is_empty()
            && !message.contains('\n')
            && message.chars().count() <= MAX_ERROR_CHARS,
        "{target}: unclear error {message:?} for input {:?}",
        String::from_utf8_lossy(input)
    );
}

/// What a rejected request line's error starts with: JSON, shape or a command's own field.
const REQUEST_ERROR_PREFIXES: [&str; 10] = [
    "malformed JSON: ",
    "a request must be a JSON object",
    "missing field \"cmd\"",
    "field \"cmd\" must be a string",
    "unknown command ",
    "\"status\": ",
    "\"estop\": ",
    "\"mode\": ",
    "\"user_command\": ",
    "\"swap\": ",
];

fn request_seeds() -> Vec<Vec<u8>> {
    [
        r#"{"cmd":"status"}"#,
        r#"{"cmd":"estop"}"#,
        r#"{"cmd":"mode","mode":"stand_up"}"#,
        r#"{"mode":"passive","cmd":"mode"}"#,
        r#"{"cmd":"user_command","vx":1.0,"vy":-0.25,"yaw_rate":0.5}"#,
        r#"{"cmd":"swap","skill":"dribble_1","path":"/opt/skills/dribble_1"}"#,
        r#"{"cmd":"status","x":{"a":[1,2.5e3,"\u00e9",null,true]}}"#,
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect()
}

/// Mutated request lines: accepted ones are within the limits, rejected ones say why.
fn fuzz_requests(n: u64) -> u64 {
    let seeds = request_seeds();
    let limits = UserCommandLimits::DEFAULT;
    let (mut rng, mut input, mut accepted) = (Rng::new(11), Vec::new(), 0);
    for _ in 0..n {
        mutate(&mut rng, &seeds, &mut input);
        match parse_request(&input, &limits) {
            Ok(Request::UserCommand(c)) => {
                assert!(c.vx_m_s.abs() <= limits.max_abs_vx_m_s, "{c:?}");
                assert!(c.vy_m_s.abs() <= limits.max_abs_vy_m_s, "{c:?}");
                assert!(
                    c.yaw_rate_rad_s.abs() <= limits.max_abs_yaw_rate_rad_s,
                    "{c:?}"
                );
                accepted += 1;
            }
            Ok(Request::Swap { skill, path }) => {
                assert!(!skill.is_empty() && !path.as_os_str().is_empty());
                accepted += 1;
            }
            Ok(_) => accepted += 1,
            Err(message) => {
                assert_clear("request", &input, &message);
                assert!(
                    REQUEST_ERROR_PREFIXES
                        .iter()
                        .any(|p| message.starts_with(p)),
                    "request: error {message:?} names nothing known"
                );
            }
        }
    }
    accepted
}

/// Every `*.toml` directly in `dir`'s subdirectories named `file`, or in `dir` itself.
fn seed_files(dir: &Path, file: Option<&str>) -> Vec<Vec<u8>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter_map(|p| match file {
            Some(name) => Some(p.join(name)).filter(|f| f.is_file()),
            None => Some(p).filter(|f| f.extension().is_some_and(|e| e == "toml")),
        })
        .collect();
    paths.sort();
    assert!(!paths.is_empty(), "no seeds in {}", dir.display());
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// Mutated text files through `parse`: every rejection names the file first.
fn fuzz_file<T, E: std::fmt::Display>(
    n: u64,
    target: &str,
    seed: u64,
    seeds: &[Vec<u8>],
    parse: impl Fn(&Path, &str) -> Result<T, E>,
) -> u64 {
    let path = Path::new("/fuzz/input.toml");
    let prefix = format!("{}:", path.display());
    let (mut rng, mut input, mut accepted) = (Rng::new(seed), Vec::new(), 0);
    for _ in 0..n {
        mutate(&mut rng, seeds, &mut input);
        let text = String::from_utf8_lossy(&input);
        match parse(path, &text) {
            Ok(_) => accepted += 1,
            Err(e) => {
                let message = e.to_string();
                assert_clear(target, &input, &message);
                assert!(
                    message.starts_with(&prefix),
                    "{target}: error {message:?} does not name the file"
                );
            }
        }
    }
    accepted
}

fn fuzz_manifests(n: u64) -> u64 {
    let seeds = seed_files(&workspace().join("skills/placeholders"), Some("skill.toml"));
    fuzz_file(n, "manifest", 12, &seeds, Manifest::parse)
}

fn fuzz_daemon_configs(n: u64) -> u64 {
    let seeds = seed_files(&workspace().join("runtime/config"), None);
    fuzz_file(n, "daemon config", 13, &seeds, DaemonConfig::parse)
}

const TARGETS: [Target; 3] = [
    ("control request", fuzz_requests),
    ("skill manifest", fuzz_manifests),
    ("daemon config", fuzz_daemon_configs),
];

fn run(n: u64) -> Vec<(&'static str, u64, Duration)> {
    run_targets(&TARGETS, n)
}

#[test]
fn fuzz_quick_pass() {
    for (name, hits, elapsed) in run(10_000) {
        eprintln!("parser fuzz {name}: 10000 inputs, {hits} accepted, {elapsed:.2?}");
        // Each target must exercise its accepting path too, not only rejections.
        assert!(hits > 50, "{name}: only {hits} accepted inputs");
    }
}

#[test]
#[ignore = "long: run with --ignored (see the file docs)"]
fn fuzz_full_run() {
    let n = iterations(1_000_000);
    for (name, hits, elapsed) in run(n) {
        println!("parser fuzz {name}: {n} inputs, {hits} accepted, {elapsed:.2?}");
    }
}
