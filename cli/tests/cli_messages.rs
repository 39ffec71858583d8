//! What a new user reads first on the command line — placeholder
//! skills announced, the cold first job left out of the longest execution, durations refused
//! with the reason, `eval --out` naming a file in the way, `placeholders --only` listing the
//! names, defaults in `run --help`, the Makefile and README agreeing, and the LCM daemon
//! warning when no bridge answers.

use dribble_test_support::scratch;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn dribble_rt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .current_dir(root())
        .args(args)
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `dribble-rt run` for 1 s on flat ground with `extra` flags, logging into scratch `name`.
fn run_one_second_on_flat(name: &str, extra: &[&str]) -> Output {
    let log = scratch(name).join("run.tlm");
    let mut args = vec!["run", "--terrain", "flat", "--duration", "1", "--force"];
    args.extend(extra);
    args.extend(["--telemetry", log.to_str().unwrap()]);
    dribble_rt(&args)
}

#[test]
fn run_announces_placeholder_skills_and_leaves_the_cold_job_out() {
    let out = run_one_second_on_flat("run", &["--skills", "skills/placeholders"]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    let note = "placeholder skills (untrained weights, `placeholder = true` in their manifests): dribble_1, dribble_2, high_level, loco_fast, loco_rough; the robot is not expected to walk or dribble";
    assert!(
        stderr.contains(&format!("dribble-rt: note: {note}")),
        "{stderr}"
    );
    assert!(
        stdout.contains(&format!("note: {note}")),
        "summary: {stdout}"
    );
    assert!(
        stdout.contains(
            "longest execution per task (wall clock, each task's first, cold job left out):"
        ),
        "{stdout}"
    );
}

#[test]
fn the_default_skill_set_is_the_trained_one() {
    let out = run_one_second_on_flat("run-default", &[]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // skills/go2: trained, but for a skill still linked to its placeholder (named if so).
    let note = stderr
        .lines()
        .find(|l| l.contains("note: placeholder skills"))
        .unwrap_or("");
    for trained in ["high_level", "loco_fast", "loco_rough", "dribble_1"] {
        assert!(!note.contains(trained), "{trained} in {note}");
    }
}

#[test]
fn sim_and_run_refuse_durations_that_are_not_positive_with_the_reason() {
    for value in ["0", "-1", "NaN", "inf"] {
        let out = dribble_rt(&["sim", "--duration", value]);
        let stderr = text(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "sim --duration {value}: {stderr}"
        );
        assert!(
            stderr.contains(&format!("invalid value '{value}' for '--duration <DURATION>': must be a positive, finite number of seconds")),
            "sim --duration {value}: {stderr}"
        );
    }
    // `run` takes seconds or `until_stopped`, range-checked with the configuration.
    for value in ["0", "-1", "NaN"] {
        let out = dribble_rt(&["run", "--duration", value]);
        let stderr = text(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(1),
            "run --duration {value}: {stderr}"
        );
        assert!(
            stderr.contains(&format!("duration_s: {value} is outside the allowed range")),
            "run --duration {value}: {stderr}"
        );
    }
    let out = dribble_rt(&["sim", "--duration", "ten"]);
    assert!(
        text(&out.stderr)
            .contains("invalid value 'ten' for '--duration <DURATION>': not a number of seconds")
    );
}

#[test]
fn eval_out_naming_a_file_is_refused_before_any_trial() {
    let dir = scratch("eval");
    let file = dir.join("results");
    std::fs::write(&file, "not a directory").unwrap();
    let out = dribble_rt(&[
        "eval",
        "--terrain",
        "flat",
        "--trials",
        "1",
        "--course-trials",
        "0",
        "--out",
        file.to_str().unwrap(),
    ]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "--out {}: exists and is not a directory",
            file.display()
        )),
        "{stderr}"
    );
    assert!(text(&out.stdout).is_empty(), "no trial ran");
}

#[test]
fn placeholders_only_an_unknown_name_lists_the_valid_ones() {
    let dir = scratch("placeholders");
    let out = dribble_rt(&["placeholders", dir.to_str().unwrap(), "--only", "loco_slow"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("--only \"loco_slow\": no bundled package has that name; the packages are dribble_1, dribble_2, loco_fast, loco_rough, high_level"),
        "{stderr}"
    );
}

#[test]
fn run_help_shows_the_defaults() {
    let out = dribble_rt(&["run", "--help"]);
    let help = text(&out.stdout)
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    for default in [
        "[default: go2]",
        "[default: course]",
        "[default: skills/go2]",
        "[default: out/telemetry.log",
        "[default: 0]",
        "[default: 30 s on the simulator",
    ] {
        assert!(help.contains(default), "{default} in {help}");
    }
}

#[test]
fn makefile_and_readme_agree_on_the_physics_step_and_the_debian_packages() {
    let makefile = std::fs::read_to_string(root().join("Makefile")).unwrap();
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let one_line = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    let (makefile, readme) = (one_line(&makefile), one_line(&readme));
    assert_eq!(dribble_hal_sim::SimConfig::default().physics_dt_s, 0.002);
    assert!(makefile.contains("the 1 ms physics step is printed beside the default 2 ms one"));
    assert!(readme.contains("default step 2 ms") && readme.contains("| 2 ms (default"));
    assert!(!makefile.contains("default 1 ms") && !readme.contains("1 ms (default"));
    assert!(makefile.contains("apt-get install -y -qq fonts-dejavu-core"));
    // Every Debian package `make setup` installs is named in the README.
    let gl = makefile
        .split("GL_PACKAGES := ")
        .nth(1)
        .and_then(|rest| rest.split(" GL_STAMP").next())
        .expect("GL_PACKAGES in the Makefile");
    for package in std::iter::once("fonts-dejavu-core").chain(gl.split_whitespace()) {
        assert!(
            readme.contains(&format!("`{package}`")),
            "README names {package}, which make setup installs"
        );
    }
    assert!(readme.contains("Debian packages with `apt-get`"));
}

#[test]
fn the_lcm_daemon_without_a_bridge_warns_after_a_second() {
    let dir = scratch("lcm");
    let config = dir.join("lcm.toml");
    let skills = root().join("skills/placeholders");
    let [target, bind] = dribble_test_support::free_loopback_ports::<2>();
    std::fs::write(
        &config,
        format!(
            "hal = \"lcm\"\nskills_dir = {skills:?}\nduration_s = 2.0\npassive_s = 0.5\nforce = true\nmeasure_calls = 50\n\n[lcm]\nbridge = \"external\"\nurl = \"udp://127.0.0.1:{target}?bind=127.0.0.1:{bind}\"\n",
        ),
    )
    .unwrap();
    let out = dribble_rt(&["run", "--config", config.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr
            .contains("dribble-rt: warning: no robot state from the LCM bridge (udp://127.0.0.1:")
            && stderr.contains("after 1.0 s"),
        "{stderr}"
    );
    assert!(
        text(&out.stdout).contains("final mode: Passive"),
        "{}",
        text(&out.stdout)
    );
}

#[test]
fn a_bridge_that_answers_gets_no_warning_even_when_the_run_ends_in_passive() {
    let out = dribble_rt(&[
        "run",
        "--config",
        "runtime/config/lcm_emulated.toml",
        "--duration",
        "1.5",
        "--force",
        "--telemetry",
        scratch("lcm-answers").join("t.log").to_str().unwrap(),
    ]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = text(&out.stdout);
    // The robot stood up (its state arrived), and the stop sequence ended in Passive.
    assert!(stdout.contains("Passive -> StandUp"), "{stdout}");
    assert!(stdout.contains("final mode: Passive"), "{stdout}");
    assert!(!stderr.contains("no robot state"), "{stderr}");
}
