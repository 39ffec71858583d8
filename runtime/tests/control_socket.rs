//! The control socket end to end over a real Unix socket: permissions, status, requests
//! reaching the real-time port with exact values, error replies, oversized lines, abrupt
//! disconnects, a connection storm, the supervisor's verdict in mode replies, and
//! allocation-free real-time calls.

#[path = "../src/alloc_probe.rs"]
mod alloc_probe;

use dribble_hal::LowState;
use dribble_hal::robot::GO2;
use dribble_runtime::control::{
    ControlError, ControlHandlers, ControlPort, ControlServer, MAX_CONNECTIONS, MAX_LINE_BYTES,
    NATIVE_SKILL_INDEX, OperatorRequest, StatusSnapshot, TaskStatus, UserCommand,
};
use dribble_runtime::pd::Gains;
use dribble_runtime::supervisor::{
    CycleInput, Mode, OperatorSource, SkillOutput as Target, Supervisor, SupervisorConfig,
};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// A path in a fresh directory under the system temp dir, removed with the directory when
/// dropped.
struct Scratch {
    path: PathBuf,
    dir: PathBuf,
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `control.sock` in a fresh directory for one test.
fn scratch(name: &str) -> Scratch {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "dribble-ctl-{name}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch {
        path: dir.join("control.sock"),
        dir,
    }
}

fn server(name: &str, handlers: ControlHandlers) -> (ControlServer, ControlPort, Scratch) {
    let path = scratch(name);
    let (server, port) = ControlServer::bind(&path, handlers).unwrap();
    (server, port, path)
}

struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    fn connect(path: &Path) -> Self {
        let stream = UnixStream::connect(path).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        Self {
            writer: stream.try_clone().unwrap(),
            reader: BufReader::new(stream),
        }
    }

    /// Send one line (a newline is added) and read one reply line.
    fn ask(&mut self, line: &str) -> Value {
        self.writer.write_all(line.as_bytes()).unwrap();
        self.writer.write_all(b"\n").unwrap();
        self.reply()
    }

    fn reply(&mut self) -> Value {
        let mut text = String::new();
        let n = self.reader.read_line(&mut text).unwrap();
        assert!(n > 0, "connection closed without a reply");
        assert!(text.ends_with('\n'), "{text:?}");
        serde_json::from_str(&text).unwrap()
    }

    /// True when the server closed the connection (EOF, or a reset from unread data).
    fn closed(&mut self) -> bool {
        let mut rest = Vec::new();
        match self.reader.read_to_end(&mut rest) {
            Ok(_) => rest.is_empty(),
            Err(e) => e.kind() == ErrorKind::ConnectionReset,
        }
    }
}

/// Ask on a fresh connection, retrying (up to 5 s) while every slot is still held by
/// connections whose threads have not ended yet.
fn ask_fresh(path: &Path, line: &str) -> Value {
    let refused = format!("too many connections (at most {MAX_CONNECTIONS}); try again later");
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let mut client = Client::connect(path);
        let _ = client.writer.write_all(format!("{line}\n").as_bytes());
        let reply = client.reply();
        if reply["error"] != json!(refused) || Instant::now() >= until {
            return reply;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn error_of(reply: &Value) -> &str {
    assert_eq!(reply["ok"], json!(false), "{reply}");
    reply["error"].as_str().unwrap()
}

/// `try_request` until something arrives (the server queues before it replies, so this
/// normally returns at once; the bound only keeps a broken build from hanging).
fn next_request(port: &mut ControlPort) -> OperatorRequest {
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(r) = port.try_request() {
            return r;
        }
        assert!(Instant::now() < until, "no request arrived");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn the_socket_is_owner_only_and_removed_on_shutdown() {
    let (server, _port, path) = server("mode", ControlHandlers::without_swap());
    let meta = std::fs::symlink_metadata(&path).unwrap();
    assert!(meta.file_type().is_socket());
    assert_eq!(meta.permissions().mode() & 0o7777, 0o600);
    server.shutdown();
    assert!(!path.exists());
}

#[test]
fn shutdown_leaves_a_successors_socket_alone() {
    let (first, _port, path) = server("successor", ControlHandlers::without_swap());
    // Someone removed our file and a new daemon bound the same path.
    std::fs::remove_file(&path).unwrap();
    let (second, _port2) = ControlServer::bind(&path, ControlHandlers::without_swap()).unwrap();
    first.shutdown();
    assert_eq!(
        Client::connect(&path).ask(r#"{"cmd":"status"}"#)["ok"],
        json!(true)
    );
    drop(second);
    assert!(!path.exists());
}

#[test]
fn a_stale_socket_is_replaced_and_a_live_one_refused() {
    let path = scratch("stale");
    // A socket file nobody listens on: what a killed daemon leaves behind.
    drop(UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let (server, _port) = ControlServer::bind(&path, ControlHandlers::without_swap()).unwrap();
    let meta = std::fs::symlink_metadata(&path).unwrap();
    assert_eq!(meta.permissions().mode() & 0o7777, 0o600);
    // A second daemon on the same path is refused, and the first keeps serving.
    match ControlServer::bind(&path, ControlHandlers::without_swap()) {
        Err(ControlError::InUse { path: p }) => assert_eq!(p, path.to_path_buf()),
        Err(other) => panic!("expected InUse, got {other}"),
        Ok(_) => panic!("expected InUse, got a second server"),
    }
    assert_eq!(
        Client::connect(&path).ask(r#"{"cmd":"status"}"#)["ok"],
        json!(true)
    );
    drop(server);
    assert!(!path.exists());
    // A regular file is never removed.
    std::fs::write(&path, b"not a socket").unwrap();
    let err = ControlServer::bind(&path, ControlHandlers::without_swap())
        .err()
        .unwrap();
    assert_eq!(
        err.to_string(),
        format!(
            "{}: exists and is not a socket (refusing to remove it)",
            path.display()
        )
    );
    assert_eq!(std::fs::read(&path).unwrap(), b"not a socket");
}

#[test]
fn status_reflects_the_published_snapshot_and_extra() {
    let handlers = ControlHandlers::new(
        Box::new(|_, _| Err("unused".into())),
        Box::new(|| json!({"swaps": [{"skill": "dribble_1", "generation": 2}]})),
    );
    let (_server, mut port, path) = server("status", handlers);
    let mut client = Client::connect(&path);
    // Before the first publication.
    let reply = client.ask(r#"{"cmd":"status"}"#);
    assert_eq!(
        reply,
        json!({"ok": true, "status": null, "extra": {"swaps": [{"skill": "dribble_1", "generation": 2}]}})
    );
    let mut snapshot = StatusSnapshot::EMPTY;
    snapshot.time_ns = 12_345_678_901;
    snapshot.mode = Mode::Running;
    snapshot.last_fault_code = 4;
    snapshot.active_skill = 2;
    snapshot.user_command = UserCommand {
        vx_m_s: 1.0,
        vy_m_s: -0.1,
        yaw_rate_rad_s: 0.5,
    };
    snapshot.task_count = 2;
    snapshot.tasks[0] = TaskStatus {
        name: "io",
        releases: 6000,
        misses: 3,
    };
    snapshot.tasks[1] = TaskStatus {
        name: "skill",
        releases: 600,
        misses: 0,
    };
    snapshot.skill_switches = 7;
    snapshot.telemetry_dropped = 11;
    port.publish_status(&snapshot);
    let reply = client.ask(r#"{"cmd":"status"}"#);
    assert_eq!(
        reply,
        json!({
            "ok": true,
            "status": {
                "time_ns": 12_345_678_901u64,
                "mode": "running",
                "last_fault_code": 4,
                "active_skill": 2,
                "user_command": {"vx": 1.0, "vy": -0.1, "yaw_rate": 0.5},
                "tasks": [
                    {"name": "io", "releases": 6000, "misses": 3},
                    {"name": "skill", "releases": 600, "misses": 0}
                ],
                "skill_switches": 7,
                "telemetry_dropped": 11
            },
            "extra": {"swaps": [{"skill": "dribble_1", "generation": 2}]}
        })
    );
    // f32 values print in their shortest form.
    snapshot.mode = Mode::Damping;
    snapshot.active_skill = NATIVE_SKILL_INDEX;
    port.publish_status(&snapshot);
    let mut raw = String::new();
    client
        .writer
        .write_all(b"{\"cmd\":\"status\"}\r\n")
        .unwrap();
    client.reader.read_line(&mut raw).unwrap();
    assert!(
        raw.contains(r#""mode":"damping","last_fault_code":4,"active_skill":null,"user_command":{"vx":1.0,"vy":-0.1,"yaw_rate":0.5}"#),
        "{raw}"
    );
}

/// Handlers whose mode replies do not wait for a verdict (for tests that take requests by
/// hand and never report).
fn no_wait() -> ControlHandlers {
    let mut handlers = ControlHandlers::without_swap();
    handlers.mode_ack_timeout = Duration::ZERO;
    handlers
}

#[test]
fn mode_estop_and_user_command_reach_the_port_exactly() {
    let (_server, mut port, path) = server("requests", no_wait());
    let mut client = Client::connect(&path);
    assert_eq!(port.try_request(), None);
    for (line, mode, name) in [
        (
            r#"{"cmd":"mode","mode":"stand_up"}"#,
            Mode::StandUp,
            "stand_up",
        ),
        (
            r#"{"cmd":"mode","mode":"running"}"#,
            Mode::Running,
            "running",
        ),
        (
            r#"{"cmd":"mode","mode":"passive"}"#,
            Mode::Passive,
            "passive",
        ),
        (
            r#"{"cmd":"mode","mode":"damping"}"#,
            Mode::Damping,
            "damping",
        ),
        (r#"{"cmd":"estop"}"#, Mode::Damping, "damping"),
    ] {
        // Nobody reports a verdict here: queued, applied unknown.
        assert_eq!(
            client.ask(line),
            json!({"ok": true, "queued": "mode", "mode": name, "applied": null})
        );
        assert_eq!(next_request(&mut port), OperatorRequest::Mode(mode));
    }
    let reply = client.ask(r#"{"cmd":"user_command","vx":1.25,"vy":-0.75,"yaw_rate":0.1}"#);
    assert_eq!(
        reply,
        json!({"ok": true, "queued": "user_command", "user_command": {"vx": 1.25, "vy": -0.75, "yaw_rate": 0.1}})
    );
    assert_eq!(
        next_request(&mut port),
        OperatorRequest::UserCommand(UserCommand {
            vx_m_s: 1.25,
            vy_m_s: -0.75,
            yaw_rate_rad_s: 0.1f64 as f32,
        })
    );
    assert_eq!(port.try_request(), None);
}

/// What the fake IO task took from the port.
#[derive(Debug, PartialEq)]
enum Taken {
    Mode(Mode),
    UserCommand(UserCommand),
}

#[test]
fn mode_replies_carry_the_supervisors_verdict() {
    let mut handlers = ControlHandlers::without_swap();
    // Generous for a loaded host: the verdict normally arrives within a millisecond or two.
    handlers.mode_ack_timeout = Duration::from_secs(5);
    let (_server, mut port, path) = server("verdict", handlers);
    let stop = Arc::new(AtomicBool::new(false));
    let io_stop = Arc::clone(&stop);
    // A fake IO task: 2 ms of virtual time per 1 ms of wall time, a real supervisor, a
    // standing robot (the stand-up takes 2 s virtual, so it never completes here).
    let io = std::thread::spawn(move || {
        let mut sup = Supervisor::new(&GO2, SupervisorConfig::default());
        let target = Target {
            position_rad: GO2.default_position_rad,
            gains: Gains::STAND_UP,
        };
        let mut taken = Vec::new();
        let mut now_ns = 0u64;
        while !io_stop.load(Ordering::Acquire) {
            while let Some(request) = port.try_request() {
                match request {
                    OperatorRequest::Mode(mode) => {
                        taken.push(Taken::Mode(mode));
                        let verdict = sup.request(now_ns, mode, OperatorSource::ControlSocket);
                        port.report_mode_result(verdict);
                    }
                    OperatorRequest::UserCommand(c) => taken.push(Taken::UserCommand(c)),
                }
            }
            let mut state = LowState::zeroed(now_ns);
            state.joint_position_rad = GO2.default_position_rad;
            sup.step(&CycleInput {
                now_ns,
                state: Some(&state),
                skill: &target,
                consecutive_misses: 0,
            });
            let mut snapshot = StatusSnapshot::EMPTY;
            snapshot.time_ns = now_ns;
            snapshot.mode = sup.mode();
            port.publish_status(&snapshot);
            now_ns += 2_000_000;
            std::thread::sleep(Duration::from_millis(1));
        }
        taken
    });
    let mut client = Client::connect(&path);
    let applied = |mode: &str| json!({"ok": true, "queued": "mode", "mode": mode, "applied": true});
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"mode","mode":"running"}"#)),
        "supervisor refused \"running\": cannot go from Passive to Running"
    );
    assert_eq!(
        client.ask(r#"{"cmd":"mode","mode":"stand_up"}"#),
        applied("stand_up")
    );
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"mode","mode":"running"}"#)),
        "supervisor refused \"running\": cannot go from StandUp to Running: stand-up not complete"
    );
    assert_eq!(client.ask(r#"{"cmd":"estop"}"#), applied("damping"));
    assert_eq!(
        client.ask(r#"{"cmd":"mode","mode":"damping"}"#),
        applied("damping")
    );
    assert_eq!(
        client.ask(r#"{"cmd":"user_command","vx":0.5,"vy":0.25,"yaw_rate":-1}"#)["ok"],
        json!(true)
    );
    assert_eq!(
        client.ask(r#"{"cmd":"mode","mode":"passive"}"#),
        applied("passive")
    );
    // The published mode follows.
    let until = Instant::now() + Duration::from_secs(5);
    while client.ask(r#"{"cmd":"status"}"#)["status"]["mode"] != json!("passive") {
        assert!(Instant::now() < until);
    }
    stop.store(true, Ordering::Release);
    let taken = io.join().unwrap();
    assert_eq!(
        taken,
        [
            Taken::Mode(Mode::Running),
            Taken::Mode(Mode::StandUp),
            Taken::Mode(Mode::Running),
            Taken::Mode(Mode::Damping),
            Taken::Mode(Mode::Damping),
            Taken::UserCommand(UserCommand {
                vx_m_s: 0.5,
                vy_m_s: 0.25,
                yaw_rate_rad_s: -1.0
            }),
            Taken::Mode(Mode::Passive),
        ]
    );
}

#[test]
fn a_full_queue_and_a_stopped_runtime_are_errors() {
    let (_server, port, path) = server("queue", no_wait());
    let mut client = Client::connect(&path);
    for _ in 0..dribble_runtime::control::REQUEST_QUEUE_LEN {
        assert_eq!(client.ask(r#"{"cmd":"estop"}"#)["ok"], json!(true));
    }
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"estop"}"#)),
        "request queue full (16 pending): the real-time loop is not taking requests"
    );
    drop(port);
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"mode","mode":"passive"}"#)),
        "the runtime has stopped taking requests"
    );
    // Status is the server's own business and still works.
    assert_eq!(client.ask(r#"{"cmd":"status"}"#)["ok"], json!(true));
}

#[test]
fn swap_goes_to_the_handler_and_its_result_is_the_reply() {
    let handlers = ControlHandlers::new(
        Box::new(|skill: &str, path: &Path| {
            if path.ends_with("good") {
                Ok(json!({"skill": skill, "staged": path.display().to_string()}))
            } else if path.ends_with("boom") {
                panic!("handler bug");
            } else {
                Err(format!("{}: no skill.toml", path.display()))
            }
        }),
        Box::new(|| Value::Null),
    );
    let (_server, _port, path) = server("swap", handlers);
    let mut client = Client::connect(&path);
    assert_eq!(
        client.ask(r#"{"cmd":"swap","skill":"dribble_1","path":"/pkgs/good"}"#),
        json!({"ok": true, "swap": {"skill": "dribble_1", "staged": "/pkgs/good"}})
    );
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"swap","skill":"dribble_1","path":"/pkgs/bad"}"#)),
        "/pkgs/bad: no skill.toml"
    );
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"swap","skill":"loco_fast","path":"/pkgs/boom"}"#)),
        "swap of \"loco_fast\": the handler panicked"
    );
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"swap","path":"/pkgs/good"}"#)),
        "\"swap\": missing field \"skill\""
    );
    // The connection survived all of it.
    assert_eq!(client.ask(r#"{"cmd":"status"}"#)["ok"], json!(true));
}

#[test]
fn bad_requests_get_one_error_line_each_and_the_connection_stays() {
    let (_server, mut port, path) = server("errors", ControlHandlers::without_swap());
    let mut client = Client::connect(&path);
    let cases = [
        (
            "{\"cmd\":\"status\",}",
            "malformed JSON: trailing comma at line 1 column 17",
        ),
        (
            "not json",
            "malformed JSON: expected ident at line 1 column 2",
        ),
        (
            r#"{"cmd":"fly"}"#,
            "unknown command \"fly\" (one of \"status\", \"mode\", \"estop\", \"user_command\", \"swap\")",
        ),
        (
            r#"{"cmd":"mode","mode":"sprint"}"#,
            "\"mode\": unknown mode \"sprint\" (one of \"passive\", \"stand_up\", \"running\", \"damping\")",
        ),
        (
            r#"{"cmd":"mode","mode":3}"#,
            "\"mode\": field \"mode\" must be a string, got 3",
        ),
        (
            r#"{"cmd":"user_command","vx":0.5,"vy":1.5,"yaw_rate":0}"#,
            "\"user_command\": field \"vy\" = 1.5 m/s is outside [-1, 1]",
        ),
        (
            r#"{"cmd":"user_command","vx":0.5,"vy":0,"yaw_rate":-2.01}"#,
            "\"user_command\": field \"yaw_rate\" = -2.01 rad/s is outside [-2, 2]",
        ),
        (
            r#"{"cmd":"user_command","vx":null,"vy":0,"yaw_rate":0}"#,
            "\"user_command\": field \"vx\" must be a number (m/s), got null",
        ),
    ];
    for (line, expected) in cases {
        assert_eq!(error_of(&client.ask(line)), expected, "for {line}");
    }
    // Blank lines are not requests: no reply, and the next request is answered in order.
    client.writer.write_all(b"\n  \n\r\n").unwrap();
    assert_eq!(client.ask(r#"{"cmd":"status"}"#)["ok"], json!(true));
    // Nothing invalid reached the real-time side.
    assert_eq!(port.try_request(), None);
}

#[test]
fn a_one_mebibyte_line_is_refused_and_the_connection_closed() {
    let (_server, _port, path) = server("long", ControlHandlers::without_swap());
    let mut client = Client::connect(&path);
    let line = vec![b'x'; 1 << 20];
    // The server stops reading after 64 KiB: the write fails once it has closed.
    let written = client.writer.write_all(&line);
    assert!(
        matches!(&written, Err(e) if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset)),
        "{written:?}"
    );
    let reply = client.reply();
    assert_eq!(
        error_of(&reply),
        format!("request line longer than {MAX_LINE_BYTES} bytes; closing the connection")
    );
    assert!(client.closed());
    // The server is fine.
    assert_eq!(ask_fresh(&path, r#"{"cmd":"status"}"#)["ok"], json!(true));
}

#[test]
fn an_abrupt_disconnect_mid_line_is_harmless() {
    let (_server, mut port, path) = server("abrupt", no_wait());
    for _ in 0..20 {
        let mut s = UnixStream::connect(&path).unwrap();
        s.write_all(br#"{"cmd":"mode","mode":"dam"#).unwrap();
        drop(s);
    }
    // Half-sent requests never reach the real-time side; the server answers the next client.
    assert_eq!(ask_fresh(&path, r#"{"cmd":"estop"}"#)["ok"], json!(true));
    assert_eq!(
        next_request(&mut port),
        OperatorRequest::Mode(Mode::Damping)
    );
    assert_eq!(port.try_request(), None);
}

#[test]
fn a_hundred_connections_at_once_each_get_a_reply_or_a_clean_close() {
    let (_server, _port, path) = server("storm", ControlHandlers::without_swap());
    let handles: Vec<_> = (0..100)
        .map(|_| {
            let path = path.to_path_buf();
            std::thread::spawn(move || {
                let mut stream = UnixStream::connect(&path).unwrap();
                stream
                    .set_read_timeout(Some(Duration::from_secs(5)))
                    .unwrap();
                // A refused connection may already be closed: a failed write is fine.
                let _ = stream.write_all(b"{\"cmd\":\"status\"}\n");
                let mut reader = BufReader::new(stream);
                let mut line = String::new();
                match reader.read_line(&mut line) {
                    Ok(0) | Err(_) if line.is_empty() => "closed".to_string(),
                    Ok(_) => {
                        let reply: Value = serde_json::from_str(&line).unwrap();
                        if reply["ok"] == json!(true) {
                            "served".to_string()
                        } else {
                            reply["error"].as_str().unwrap().to_string()
                        }
                    }
                    Err(e) => panic!("{e}"),
                }
            })
        })
        .collect();
    let outcomes: Vec<String> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    let served = outcomes.iter().filter(|o| *o == "served").count();
    let refused = format!("too many connections (at most {MAX_CONNECTIONS}); try again later");
    for o in &outcomes {
        assert!(o == "served" || *o == refused || o == "closed", "{o}");
    }
    eprintln!(
        "100 connections: {served} served, {} refused, {} closed",
        outcomes.iter().filter(|o| **o == refused).count(),
        outcomes.iter().filter(|o| *o == "closed").count()
    );
    assert!(served >= 1);
    // Afterwards the server answers again (the slots are free once the threads end).
    assert_eq!(ask_fresh(&path, r#"{"cmd":"status"}"#)["ok"], json!(true));
}

#[test]
fn a_hundred_open_connections_get_exactly_the_cap_served_and_the_rest_refused() {
    let (_server, _port, path) = server("cap", ControlHandlers::without_swap());
    // All 100 open at once and kept open: the first MAX_CONNECTIONS hold every slot.
    let mut clients: Vec<Client> = (0..100).map(|_| Client::connect(&path)).collect();
    let refused = format!("too many connections (at most {MAX_CONNECTIONS}); try again later");
    let mut served = 0;
    for client in &mut clients {
        // A refused connection may be closed already: the write may fail, the line is there.
        let _ = client.writer.write_all(b"{\"cmd\":\"status\"}\n");
        let reply = client.reply();
        if reply["ok"] == json!(true) {
            served += 1;
        } else {
            assert_eq!(error_of(&reply), refused);
            assert!(client.closed());
        }
    }
    assert_eq!(served, MAX_CONNECTIONS);
    // The served ones still work; closing one frees its slot for a newcomer.
    assert_eq!(clients[3].ask(r#"{"cmd":"status"}"#)["ok"], json!(true));
    clients.truncate(MAX_CONNECTIONS - 1);
    assert_eq!(ask_fresh(&path, r#"{"cmd":"status"}"#)["ok"], json!(true));
}

#[test]
fn the_real_time_calls_allocate_nothing() {
    let (_server, mut port, path) = server("alloc", no_wait());
    let mut client = Client::connect(&path);
    assert_eq!(client.ask(r#"{"cmd":"estop"}"#)["ok"], json!(true));
    // Warm up: the first receive and report may touch lazily initialised state.
    assert_eq!(
        next_request(&mut port),
        OperatorRequest::Mode(Mode::Damping)
    );
    port.report_mode_result(Ok(()));
    let mut snapshot = StatusSnapshot::EMPTY;
    snapshot.task_count = 5;
    let (allocations, taken) = alloc_probe::allocations_during(|| {
        let mut taken = 0u32;
        for k in 0..10_000u64 {
            snapshot.time_ns = k * 2_000_000;
            port.publish_status(&snapshot);
            taken += u32::from(port.try_request().is_some());
            port.report_mode_result(Ok(()));
        }
        taken
    });
    assert_eq!((allocations, taken), (0, 0));
    // With requests queued too: 4 user commands and 4 mode requests, each mode verdict
    // reported (a refusal carries its reason, still without allocating).
    for k in 0..8 {
        let line = if k % 2 == 0 {
            r#"{"cmd":"user_command","vx":0.5,"vy":0,"yaw_rate":0}"#
        } else {
            r#"{"cmd":"mode","mode":"running"}"#
        };
        assert_eq!(client.ask(line)["ok"], json!(true));
    }
    let refused = Err(dribble_runtime::supervisor::TransitionRefused {
        from: Mode::Passive,
        to: Mode::Running,
        reason: "",
    });
    let (allocations, (commands, modes)) = alloc_probe::allocations_during(|| {
        let (mut commands, mut modes) = (0, 0);
        for _ in 0..10_000 {
            match port.try_request() {
                Some(OperatorRequest::UserCommand(_)) => commands += 1,
                Some(OperatorRequest::Mode(_)) => {
                    modes += 1;
                    port.report_mode_result(refused);
                }
                None => {}
            }
            port.publish_status(&snapshot);
        }
        (commands, modes)
    });
    assert_eq!((allocations, commands, modes), (0, 4, 4));
    let reply = client.ask(r#"{"cmd":"status"}"#);
    assert_eq!(reply["status"]["time_ns"], json!(9_999u64 * 2_000_000));
}
