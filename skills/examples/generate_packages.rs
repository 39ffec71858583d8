//! Rewrite the bundled Go2 placeholder skill packages:
//! `cargo run -p dribble-skills --example generate_packages -- skills/packages`.

fn main() -> std::process::ExitCode {
    let Some(root) = std::env::args_os().nth(1) else {
        eprintln!("usage: generate_packages DIR");
        return std::process::ExitCode::FAILURE;
    };
    match dribble_skills::bundled::write_go2_packages(std::path::Path::new(&root)) {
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
