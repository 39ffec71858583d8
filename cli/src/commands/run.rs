//! `dribble-rt run`: the daemon, configured by a TOML file (`--config`, see
//! `dribble_runtime::config`) and command-line overrides; without a file (builds with the
//! simulator only), the simulated Go2 on the cross-terrain course.

use super::status::{LiveStatus, StatusOptions};
use dribble_hal::RobotKind;
use dribble_runtime::config::{HalKind, RunLength, StandUpTrigger};
use dribble_runtime::daemon::{DaemonConfig, DaemonError, RunControl, RunSummary, run};
use dribble_runtime::fixed_skill::FixedSkill;
use dribble_runtime::shutdown::ShutdownSignals;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

#[cfg(feature = "sim")]
mod sim_run;

/// Arguments of `dribble-rt run`. Flags given override the file's values.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The daemon configuration (TOML; examples in runtime/config/) [default: the simulated Go2
    /// on the course, the values below].
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Robot: go2 or go1 [default: go2].
    #[arg(long, value_parser = super::parse_robot)]
    pub robot: Option<RobotKind>,
    /// Directory of skill packages [default: skills/go2].
    #[arg(long)]
    pub skills: Option<PathBuf>,
    /// Telemetry log to write [default: out/telemetry.log without --config, none with one
    /// that sets no `telemetry_path`].
    #[arg(long)]
    pub telemetry: Option<PathBuf>,
    /// Duration, s of the daemon's clock, or `until_stopped` [default: 30 s on the simulator,
    /// until stopped on hardware].
    #[arg(long, value_parser = parse_run_length, allow_hyphen_values = true)]
    pub duration: Option<RunLength>,
    /// Seconds in Passive before the daemon stands the robot up, or `operator` to wait for
    /// the remote controller or the control socket [default: 0.5 s on the simulator, the
    /// operator on hardware].
    #[arg(long, value_parser = parse_stand_up, allow_hyphen_values = true)]
    pub stand_up_after: Option<StandUpTrigger>,
    /// Start even when the response-time analysis finds a deadline that cannot be met.
    #[arg(long)]
    pub force: bool,
    /// Open the control socket here (Unix domain socket, mode 0600, line-delimited JSON)
    /// [default: none].
    #[arg(long)]
    pub control_socket: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Print a one-line status every second on stderr [default: when stderr is a terminal].
    #[arg(long)]
    pub status: bool,
    /// On the wall clock, do not lock memory (the baseline of `make bench-memory`).
    #[arg(long)]
    pub no_lock_memory: bool,
    /// Run this one low-level skill with `--command` instead of the high-level actor.
    #[arg(long, requires = "command")]
    pub skill: Option<String>,
    /// The fixed skill's command, one value per dim of its `[command] dims` (a dribbling
    /// skill: ball vx,vy in m/s).
    #[arg(long, requires = "skill", value_parser = parse_command, allow_hyphen_values = true)]
    pub command: Option<CommandValues>,
    /// The simulator behind the backend.
    #[cfg(feature = "sim")]
    #[command(flatten)]
    pub sim: sim_run::SimRunArgs,
}

/// `--command` values.
#[derive(Clone, Debug)]
pub struct CommandValues(pub Vec<f32>);

/// Parse `--command 1.0,0.0` for clap.
pub fn parse_command(text: &str) -> Result<CommandValues, String> {
    FixedSkill::parse_command(text).map(CommandValues)
}

/// The fixed skill `--skill` and `--command` name, if given.
pub fn fixed_skill(skill: &Option<String>, command: &Option<CommandValues>) -> Option<FixedSkill> {
    skill
        .as_ref()
        .zip(command.as_ref())
        .map(|(skill, command)| FixedSkill {
            skill: skill.clone(),
            command: command.0.clone(),
            schedule: Vec::new(),
        })
}

/// The configuration `args` describe: the file (or the built-in demo configuration) with the
/// flags applied.
pub fn resolve(args: &RunArgs) -> Result<DaemonConfig, Box<dyn std::error::Error>> {
    let mut config = match &args.config {
        Some(path) => DaemonConfig::load(path)?,
        None => default_config()?,
    };
    if let Some(robot) = args.robot {
        config.robot = robot;
    }
    #[cfg(feature = "sim")]
    args.sim.apply(&mut config);
    if let Some(skills) = &args.skills {
        config.skills_dir = skills.clone();
    }
    if let Some(telemetry) = &args.telemetry {
        config.telemetry_path = Some(telemetry.clone());
    }
    if let Some(duration) = args.duration {
        config.duration_s = Some(duration);
    }
    if let Some(trigger) = args.stand_up_after {
        config.passive_s = Some(trigger);
    }
    if let Some(socket) = &args.control_socket {
        config.control_socket = Some(socket.clone());
    }
    if let Some(fixed) = fixed_skill(&args.skill, &args.command) {
        config.fixed_skill = Some(fixed);
    }
    config.force |= args.force;
    Ok(config)
}

/// The configuration without `--config`: the simulated Go2 on the course.
#[cfg(feature = "sim")]
fn default_config() -> Result<DaemonConfig, Box<dyn std::error::Error>> {
    Ok(sim_run::course_config())
}

/// An onboard build has no simulator to default to: the robot's configuration must be named.
#[cfg(not(feature = "sim"))]
fn default_config() -> Result<DaemonConfig, Box<dyn std::error::Error>> {
    Err(
        "--config: this dribble-rt is built without the simulator, so it needs the robot's \
         configuration (examples: runtime/config/lcm.toml, can.toml, unitree.toml)"
            .into(),
    )
}

/// `--duration`: seconds or `until_stopped` (ranges are checked with the configuration's).
fn parse_run_length(text: &str) -> Result<RunLength, String> {
    match text {
        "until_stopped" => Ok(RunLength::UntilStopped),
        _ => text
            .parse()
            .map(RunLength::Seconds)
            .map_err(|_| format!("'{text}' is neither a number of seconds nor until_stopped")),
    }
}

/// `--stand-up-after`: seconds or `operator`.
fn parse_stand_up(text: &str) -> Result<StandUpTrigger, String> {
    match text {
        "operator" => Ok(StandUpTrigger::Operator),
        _ => text
            .parse()
            .map(StandUpTrigger::AfterSeconds)
            .map_err(|_| format!("'{text}' is neither a number of seconds nor operator")),
    }
}

/// When the live status prints, and what the no-state warning names.
fn status_options(config: &DaemonConfig, args: &RunArgs, skills: Vec<String>) -> StatusOptions {
    let backend = match config.hal {
        HalKind::Sim => None,
        HalKind::Lcm => Some(format!("the LCM bridge ({})", config.lcm.url)),
        HalKind::Can => Some("the CAN motors".to_string()),
        HalKind::Unitree => Some("the Go2's rt/lowstate (DDS)".to_string()),
    };
    // The daemon asks to stand up after this; half a second later (and at least a second into
    // the run) a robot still in Passive has sent no state.
    let due = config
        .stand_up()
        .after_s()
        .map(|p| Duration::from_secs_f64((p + 0.5).max(1.0)));
    StatusOptions {
        lines: args.status || std::io::stderr().is_terminal(),
        no_state_warning: backend.zip(due).map(|(b, d)| (d, b)),
        skills,
    }
}

/// Create the parent folder of a file the daemon writes.
pub fn create_parent(path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    Ok(())
}

/// Run the daemon and print what it did. SIGINT / SIGTERM damp the robot, let the logs catch
/// up and end the run with exit status 0; SIGHUP rescans the skills directory. On the wall
/// clock the process locks its memory first (a warning when not permitted).
pub fn run_command(args: RunArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let config = resolve(&args)?;
    if let Some(path) = &config.telemetry_path {
        create_parent(path)?;
    }
    if let Some(path) = &config.control_socket {
        create_parent(path)?;
    }
    if let Some(path) = &config.lcm.traffic_log {
        create_parent(path)?;
    }
    if !config.virtual_time() && !args.no_lock_memory {
        let locked = dribble_runtime::realtime::lock_memory();
        if !locked.applied() {
            eprintln!("dribble-rt: warning: {locked}");
        }
    }
    let mut skills = dribble_runtime::export::RunInfo::default();
    skills.read_skills(&config.skills_dir);
    let placeholder_note = skills.placeholder_note();
    if let Some(note) = &placeholder_note {
        eprintln!("dribble-rt: note: {note}");
    }
    let signals = ShutdownSignals::install()?;
    let stop = || signals.stop_requested();
    let rescan = || signals.take_rescan();
    let options = status_options(&config, &args, skills.skills);
    let watched = options.lines || options.no_state_warning.is_some();
    let live = LiveStatus::start(options);
    let mut consume = live.consumer();
    #[cfg(feature = "sim")]
    let mut view = sim_run::SimView::start(&args.sim, &config, &live, watched)?;
    #[cfg(feature = "sim")]
    let observed = view.wanted();
    #[cfg(feature = "sim")]
    let mut observe = |period: &dribble_bench::PeriodView<'_>| view.observe(period);
    // The bench's simulated robots behind a configuration that names one; the onboard build
    // has none (its configuration refuses them).
    #[cfg(feature = "sim")]
    let simulator: Option<Box<dyn dribble_runtime::plant::Simulator<'_>>> =
        Some(Box::new(if observed {
            dribble_bench::SimulatedRobots::observed(&mut observe)
        } else {
            dribble_bench::SimulatedRobots::default()
        }));
    #[cfg(not(feature = "sim"))]
    let simulator = None;
    let result = run(
        &config,
        RunControl {
            stop_requested: Some(&stop),
            rescan_requested: Some(&rescan),
            status: watched.then_some(&mut consume as _),
            simulator,
            ..RunControl::default()
        },
    );
    live.finish();
    let summary = match result {
        Err(DaemonError::StoppedDuringStartUp) => {
            eprintln!("dribble-rt: stopped during start-up; no command was sent");
            return Ok(ExitCode::SUCCESS);
        }
        result => result?,
    };
    #[cfg(feature = "sim")]
    view.finish(&summary)?;
    for warning in &summary.hygiene_warnings {
        eprintln!("dribble-rt: warning: {warning}");
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        // The note first: the report's last line is the run's result (`make demo` prints it).
        if let Some(note) = &placeholder_note {
            println!("note: {note}");
        }
        print_report(&summary);
    }
    Ok(ExitCode::SUCCESS)
}

/// The human-readable summary.
pub fn print_report(s: &RunSummary) {
    println!("schedulability (measured at start-up):\n{}", s.rta_table);
    println!("mode transitions:");
    for t in &s.transitions {
        println!(
            "  {:7.3} s  {:?} -> {:?}  ({})",
            t.time_s, t.from, t.to, t.cause
        );
    }
    println!("final mode: {:?}", s.final_mode);
    println!("skill usage (skill-period invocations):");
    for u in &s.skill_usage {
        println!("  {:12} {}", u.skill, u.invocations);
    }
    println!("skill switches: {}", s.skill_switches);
    if !s.swaps.is_empty() {
        println!("skill swaps ({} activated):", s.swaps_activated);
        for r in &s.swaps {
            let short = |h: &[dribble_skills::staging::ModelHash]| {
                h.iter()
                    .map(|m| format!("{} {}", m.model, &m.sha256[..m.sha256.len().min(12)]))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let when = match (r.activated_ns, &r.rejection) {
                (Some(at), _) => format!(
                    "requested {:.3} s, active {:.3} s",
                    r.requested_ns as f64 / 1e9,
                    at as f64 / 1e9
                ),
                (None, Some(why)) => format!("rejected: {why}"),
                (None, None) => format!("{:?}", r.state),
            };
            println!(
                "  #{} {}: [{}] -> [{}]; {when}",
                r.ticket,
                r.slot,
                short(&r.old_sha256),
                short(&r.new_sha256)
            );
        }
    }
    let clock = if s.virtual_time {
        "virtual time"
    } else {
        "wall clock"
    };
    println!("deadline misses ({clock}):");
    for m in &s.deadline_misses {
        println!(
            "  {:12} {} of {} releases ({} skipped)",
            m.task, m.misses, m.releases, m.skipped_releases
        );
    }
    if !s.virtual_time {
        println!("start lateness per task (release -> job start):");
        for t in &s.start_lateness {
            println!("  {:12} {}", t.task, t.jitter);
        }
        println!("loop wake-up lateness {}", s.loop_jitter);
    }
    println!("longest execution per task (wall clock, each task's first, cold job left out):");
    for t in &s.max_execution_wall {
        println!("  {:12} {:.1} us", t.task, t.ns as f64 / 1e3);
    }
    let robot = s.ground_truth.as_ref().map_or(String::new(), |g| {
        format!(
            "; base height {:.3} m at the end (min while running {}), {:.2} m travelled, the ball {}",
            g.final_base_height_m,
            g.min_base_height_running_m
                .map_or("-".to_string(), |h| format!("{h:.3} m")),
            g.distance_travelled_m,
            g.ball_distance_travelled_m
                .map_or("-".to_string(), |d| format!("{d:.2} m")),
        ) + &g
            .ball_course_tiles_crossed
            .zip(g.course_tiles)
            .map_or(String::new(), |(k, n)| {
                format!(", the ball past {k} of the course's {n} tiles")
            })
    });
    let terrain = s
        .terrain
        .as_ref()
        .map_or(String::new(), |t| format!(" on {t}"));
    println!(
        "{} via {}{terrain}: {:.1} s in {:.2} s wall ({:.1}x real time){robot}; telemetry {} records to {} ({} dropped)",
        s.robot,
        s.hal,
        s.simulated_s,
        s.wall_s,
        s.real_time_factor,
        s.telemetry_records_written,
        if s.telemetry_path.is_empty() {
            "nowhere"
        } else {
            &s.telemetry_path
        },
        s.telemetry_records_dropped
    );
    if let Some(l) = &s.link {
        println!(
            "link: {} datagrams received, {} dropped, {} malformed, {} from foreign senders",
            l.received, l.dropped, l.malformed, l.foreign
        );
    }
}
