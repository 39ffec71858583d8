//! Records the commit this training binary is built from as `DRIBBLE_TRAIN_COMMIT`, with
//! `-dirty` when the sources it is built from differ from that commit. A package's provenance
//! then names the code that trained it, not what is checked out when a long run ends.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace paths the training binary is built from (this crate and its path
/// dependencies, the lock file): a change in any of them is a change of the trained code.
const SOURCES: [&str; 5] = ["skills", "hal", "onnx", "Cargo.toml", "Cargo.lock"];

fn git(root: &Path, args: &[&str]) -> Option<std::process::Output> {
    Command::new("git")
        .args(args)
        .current_dir(root)
        .output()
        .ok()
}

fn stdout_line(out: std::process::Output) -> Option<String> {
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    for source in SOURCES {
        println!("cargo:rerun-if-changed={}", root.join(source).display());
    }
    // A commit, checkout or reset moves HEAD's reflog (worktrees have their own).
    for git_path in ["HEAD", "logs/HEAD"] {
        let path = git(&root, &["rev-parse", "--git-path", git_path]).and_then(stdout_line);
        if let Some(path) = path.map(|p| root.join(p)).filter(|p| p.exists()) {
            println!("cargo:rerun-if-changed={}", path.display());
        }
    }
    let commit = git(&root, &["rev-parse", "HEAD"]).and_then(stdout_line);
    let commit = match commit {
        Some(sha) => {
            let mut diff = vec!["diff", "--quiet", "HEAD", "--"];
            diff.extend(SOURCES);
            let clean = git(&root, &diff).is_some_and(|o| o.status.success());
            if clean { sha } else { format!("{sha}-dirty") }
        }
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=DRIBBLE_TRAIN_COMMIT={commit}");
}
