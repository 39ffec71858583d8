//! What the hot-swap tests share: a daemon configuration on the placeholder packages, package
//! copies and edits, and the checks.

#![allow(dead_code)]

use dribble_onnx::author::{OnnxGraph, WeightStorage};
use dribble_runtime::config::DaemonConfig;
use dribble_runtime::daemon::RunSummary;
use dribble_skills::sha256_hex;
pub use dribble_test_support::scratch;
use std::path::{Path, PathBuf};

pub fn placeholder_set() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders")
}

pub fn config(duration_s: f64, log: &Path) -> DaemonConfig {
    let mut config = DaemonConfig {
        skills_dir: placeholder_set(),
        telemetry_path: Some(log.to_path_buf()),
        duration_s: Some(duration_s.into()),
        measure_calls: 50,
        force: true,
        watch_skills: false,
        ..DaemonConfig::default()
    };
    config.sim.seed = 5;
    config
}

/// Copy of package `name` from `from` into `to/name`.
pub fn copy_package(from: &Path, name: &str, to: &Path) -> PathBuf {
    let dir = to.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(from.join(name)).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
    }
    dir
}

/// Replace `dir/file` by `bytes`; with `pin`, the manifest's sha256 follows.
pub fn replace_file(dir: &Path, file: &str, bytes: &[u8], pin: bool) {
    let path = dir.join(file);
    let old = sha256_hex(&std::fs::read(&path).unwrap());
    std::fs::write(&path, bytes).unwrap();
    if pin {
        edit_manifest(dir, &old, &sha256_hex(bytes));
    }
}

pub fn edit_manifest(dir: &Path, from: &str, to: &str) {
    let path = dir.join("skill.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "manifest lacks {from:?}");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
}

pub fn graph_bytes(g: &OnnxGraph, dir: &Path) -> Vec<u8> {
    let path = dir.join("scratch.onnx");
    g.write(&path, WeightStorage::Embedded).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    bytes
}

pub fn resident_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap();
    let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
    pages * 4096
}

pub fn zero_misses(summary: &RunSummary) {
    for task in &summary.deadline_misses {
        assert_eq!(task.misses, 0, "{task:?}");
    }
}
