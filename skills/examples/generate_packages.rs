//! Rewrite the bundled Go2 placeholder skill packages:
//! `cargo run -p dribble-skills --example generate_packages -- skills/packages`.
//!
//! `-- DIR --version N [--only NAME]` writes version N instead (other weights, same layouts):
//! hot-swap candidates for the bundled packages, e.g. `make demo`'s live swap.

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = || {
        eprintln!("usage: generate_packages DIR [--version N] [--only NAME]");
        std::process::ExitCode::FAILURE
    };
    let Some(root) = args.first() else {
        return usage();
    };
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
    };
    let version = match flag("--version").map(|v| v.parse::<u64>()) {
        None => 0,
        Some(Ok(v)) => v,
        Some(Err(_)) => return usage(),
    };
    let only = flag("--only").map(String::as_str);
    match dribble_skills::bundled::write_go2_package_versions(
        std::path::Path::new(root),
        version,
        only,
    ) {
        Ok(dirs) if dirs.is_empty() => {
            eprintln!("generate_packages: no package named {only:?}");
            std::process::ExitCode::FAILURE
        }
        Ok(dirs) => {
            for d in dirs {
                println!("wrote {}", d.display());
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("generate_packages: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
