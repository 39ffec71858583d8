//! The control socket end to end over a real Unix socket: permissions, status, requests
//! reaching the real-time port with exact values, error replies, oversized lines, abrupt
//! disconnects, a connection storm, the supervisor's verdict in mode replies, and
//! allocation-free real-time calls.

#[global_allocator]
static ALLOCATOR: dribble_test_support::CountingAllocator = dribble_test_support::CountingAllocator;

use dribble_hal::LowState;
use dribble_hal::robot::GO2;
use dribble_runtime::control::{
    ControlError, ControlHandlers, ControlPort, ControlServer, LinkCounts, MAX_CONNECTIONS,
    MAX_LINE_BYTES, NATIVE_SKILL_INDEX, OperatorRequest, StatusSnapshot, TaskStatus, UserCommand,
};
use dribble_runtime::pd::Gains;
use dribble_runtime::supervisor::{
    Cause, CycleInput, Mode, OperatorSource, SkillOutput as Target, Supervisor, SupervisorConfig,
};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// `control.sock` in a fresh directory for one test; the directory goes when this drops.
struct SocketPath {
    path: PathBuf,
    _dir: dribble_test_support::Scratch,
}

impl std::ops::Deref for SocketPath {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for SocketPath {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

fn socket_path(name: &str) -> SocketPath {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let dir = dribble_test_support::scratch(&format!(
        "ctl-{name}-{}",
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    SocketPath {
        path: dir.join("control.sock"),
        _dir: dir,
    }
}

fn server(name: &str, handlers: ControlHandlers) -> (ControlServer, ControlPort, SocketPath) {
    let path = socket_path(name);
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
    let refused = format!(
        "too many connections (at most {MAX_CONNECTIONS}); only \"estop\" is served until one closes"
    );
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
    let path = socket_path("stale");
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
    snapshot.link = Some(LinkCounts {
        received: 5,
        dropped: 4,
        malformed: 3,
        foreign: 2,
    });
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
                "telemetry_dropped": 11,
                "link": {"received": 5, "dropped": 4, "malformed": 3, "foreign": 2}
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
                misses: dribble_runtime::supervisor::MissStreak::NONE,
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
        assert_eq!(
            client.ask(r#"{"cmd":"mode","mode":"stand_up"}"#)["ok"],
            json!(true)
        );
    }
    assert_eq!(
        error_of(&client.ask(r#"{"cmd":"mode","mode":"stand_up"}"#)),
        "request queue full (16 pending): the real-time loop is not taking requests"
    );
    // An e-stop never waits behind the queue.
    assert_eq!(client.ask(r#"{"cmd":"estop"}"#)["ok"], json!(true));
    drop(port);
    for line in [r#"{"cmd":"mode","mode":"passive"}"#, r#"{"cmd":"estop"}"#] {
        assert_eq!(
            error_of(&client.ask(line)),
            "the runtime has stopped taking requests"
        );
    }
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
    let refused = format!(
        "too many connections (at most {MAX_CONNECTIONS}); only \"estop\" is served until one closes"
    );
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
    let refused = format!(
        "too many connections (at most {MAX_CONNECTIONS}); only \"estop\" is served until one closes"
    );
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
    let (allocations, taken) = dribble_test_support::allocations_during(|| {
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
    let (allocations, (commands, modes)) = dribble_test_support::allocations_during(|| {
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

/// The uid and gid of `nobody` on Debian-like systems.
const NOBODY: u32 = 65534;

/// Run `job` on a thread whose credentials are `nobody`'s (raw `setresuid` changes only the
/// calling thread; glibc's wrapper would change every thread of the test process). `None`
/// when this process is not root and cannot change credentials.
fn as_nobody<T: Send + 'static>(job: impl FnOnce() -> T + Send + 'static) -> Option<T> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("not root: skipping the part that needs another uid");
        return None;
    }
    std::thread::spawn(move || {
        let id = NOBODY as libc::c_long;
        // SAFETY: raw credential syscalls on this thread only; the thread ends after `job`.
        unsafe {
            assert_eq!(
                libc::syscall(libc::SYS_setgroups, 0, std::ptr::null::<u32>()),
                0
            );
            assert_eq!(libc::syscall(libc::SYS_setresgid, id, id, id), 0);
            assert_eq!(libc::syscall(libc::SYS_setresuid, id, id, id), 0);
        }
        job()
    })
    .join()
    .ok()
}

/// Connect as `nobody`, send `status`, and return the one line the server sent back.
fn ask_as_nobody(path: &Path) -> Option<String> {
    let path = path.to_path_buf();
    as_nobody(move || {
        let mut stream = UnixStream::connect(&path).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let _ = stream.write_all(b"{\"cmd\":\"status\"}\n");
        let mut reply = String::new();
        let _ = BufReader::new(stream).read_line(&mut reply);
        reply
    })
}

#[test]
fn a_peer_with_another_uid_is_refused_and_a_group_member_is_served() {
    let (first, mut port, path) = server("peer", no_wait());
    // Widen the file so only the credential check stands between nobody and the daemon.
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o666)).unwrap();
    let Some(reply) = ask_as_nobody(&path) else {
        return;
    };
    let reply: Value = serde_json::from_str(&reply).unwrap();
    let own = unsafe { libc::geteuid() };
    let message = error_of(&reply);
    assert!(
        message.starts_with(&format!("peer uid {NOBODY} (pid ")),
        "{message}"
    );
    assert!(
        message.ends_with(&format!(
            "may not use this control socket: only uid {own} may"
        )),
        "{message}"
    );
    assert_eq!(first.refused_peers(), 1);
    assert_eq!(port.try_request(), None);
    // The daemon's own uid is served as before.
    assert_eq!(
        Client::connect(&path).ask(r#"{"cmd":"status"}"#)["ok"],
        json!(true)
    );
    drop(first);

    // With nobody's group configured, nobody is served, and the socket is 0660 in that group.
    let mut handlers = no_wait();
    handlers.access.group = Some(NOBODY);
    let (server, _port, path) = server("group", handlers);
    let meta = std::fs::symlink_metadata(&path).unwrap();
    assert_eq!(meta.permissions().mode() & 0o7777, 0o660);
    assert_eq!(std::os::unix::fs::MetadataExt::gid(&meta), NOBODY);
    let reply: Value = serde_json::from_str(&ask_as_nobody(&path).unwrap()).unwrap();
    assert_eq!(reply["ok"], json!(true), "{reply}");
    assert_eq!(server.refused_peers(), 0);
}

#[test]
fn an_impostor_socket_under_a_foreign_writable_directory_is_refused_at_start() {
    let path = socket_path("impostor");
    let dir = path.parent().unwrap().to_path_buf();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    // Another user's socket, live or left behind: neither replaced nor trusted.
    let impostor = UnixListener::bind(&path).unwrap();
    let expected = format!(
        "{}: mode 0777 lets group or others write the socket's directory; refusing to serve a control socket there (another user could put an impostor in its place)",
        dir.display()
    );
    let refused = |p: &Path| match ControlServer::bind(p, ControlHandlers::without_swap()) {
        Err(e @ ControlError::UnsafeDirectory { .. }) => e.to_string(),
        Err(other) => panic!("expected UnsafeDirectory, got {other}"),
        Ok(_) => panic!("a control socket was served from a world-writable directory"),
    };
    assert_eq!(refused(&path), expected);
    drop(impostor);
    assert_eq!(refused(&path), expected);
    assert!(
        std::fs::symlink_metadata(&path)
            .unwrap()
            .file_type()
            .is_socket()
    );
    // Group-writable is refused too; sticky does not help the socket's own directory.
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o1770)).unwrap();
    assert!(refused(&path).contains("mode 1770 lets group or others write"));
    // A directory owned by another (non-root) user.
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        std::os::unix::fs::chown(&dir, Some(NOBODY), None).unwrap();
        assert_eq!(
            refused(&path),
            format!(
                "{}: owned by uid {NOBODY}, neither this daemon's uid 0 nor root; refusing to serve a control socket there (another user could put an impostor in its place)",
                dir.display()
            )
        );
        std::os::unix::fs::chown(&dir, Some(0), None).unwrap();
    }
    // The same directory made private serves.
    let (server, _port) = ControlServer::bind(&path, ControlHandlers::without_swap()).unwrap();
    drop(server);
}

#[test]
fn the_client_refuses_an_impostor_server_and_an_unsafe_directory() {
    let path = socket_path("client");
    let (server, _port) = ControlServer::bind(&path, ControlHandlers::without_swap()).unwrap();
    // The genuine daemon: served.
    let mut stream = dribble_runtime::control::connect(&path).unwrap();
    stream.write_all(b"{\"cmd\":\"status\"}\n").unwrap();
    let mut reply = String::new();
    BufReader::new(stream).read_line(&mut reply).unwrap();
    assert!(reply.starts_with("{\"ok\":true"), "{reply}");
    drop(server);
    // A socket bound in the daemon's place by a process running as nobody (bound as root,
    // then listening as nobody: the kernel records the listener's credentials at listen).
    let bound = UnixListener::bind(&path).unwrap();
    let fd = std::os::fd::AsRawFd::as_raw_fd(&bound);
    let Some(rc) = as_nobody(move || unsafe { libc::listen(fd, 8) }) else {
        return;
    };
    assert_eq!(rc, 0);
    let err = dribble_runtime::control::connect(&path).unwrap_err();
    let message = err.to_string();
    assert!(
        message.starts_with(&format!(
            "{}: the server is uid {NOBODY} (pid ",
            path.display()
        )),
        "{message}"
    );
    assert!(message.ends_with("neither this user's uid 0 nor root: not talking to an impostor"));
    drop(bound);
    let dir = path.parent().unwrap();
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    assert!(matches!(
        dribble_runtime::control::connect(&path),
        Err(ControlError::UnsafeDirectory { .. })
    ));
}

#[test]
fn duplicate_keys_are_refused_at_any_depth() {
    let (_server, mut port, path) = server("duplicates", no_wait());
    let mut client = Client::connect(&path);
    for (line, expected) in [
        (
            r#"{"cmd":"status","cmd":"estop"}"#,
            "malformed JSON: duplicate key \"cmd\" at line 1 column 21",
        ),
        (
            r#"{"cmd":"estop","cmd":"status"}"#,
            "malformed JSON: duplicate key \"cmd\" at line 1 column 20",
        ),
        (
            r#"{"cmd":"user_command","vx":0.5,"vy":0,"vx":2,"yaw_rate":0}"#,
            "malformed JSON: duplicate key \"vx\" at line 1 column 42",
        ),
        (
            r#"{"cmd":"status","x":{"a":[{"b":1,"b":2}]}}"#,
            "malformed JSON: duplicate key \"b\" at line 1 column 36",
        ),
    ] {
        assert_eq!(error_of(&client.ask(line)), expected, "for {line}");
    }
    assert_eq!(port.try_request(), None);
}

#[test]
fn idle_connections_are_closed_after_the_idle_timeout_and_free_their_slots() {
    let mut handlers = ControlHandlers::without_swap();
    handlers.idle_timeout = Duration::from_millis(300);
    let (_server, _port, path) = server("idle", handlers);
    let started = Instant::now();
    let mut idle: Vec<Client> = (0..MAX_CONNECTIONS)
        .map(|_| Client::connect(&path))
        .collect();
    for client in &mut idle {
        assert_eq!(
            error_of(&client.reply()),
            "no request for 0.3 s, closing the connection"
        );
        assert!(client.closed());
    }
    let took = started.elapsed();
    assert!(took < Duration::from_secs(3), "{took:?}");
    assert_eq!(
        Client::connect(&path).ask(r#"{"cmd":"status"}"#)["ok"],
        json!(true)
    );
}

#[test]
fn estop_is_served_with_every_slot_taken_and_the_queue_full_and_undoes_nothing() {
    let (_server, mut port, path) = server("estop-lane", no_wait());
    // A full queue of mode requests nobody has taken yet.
    let mut busy = Client::connect(&path);
    for _ in 0..dribble_runtime::control::REQUEST_QUEUE_LEN {
        assert_eq!(
            busy.ask(r#"{"cmd":"mode","mode":"passive"}"#)["ok"],
            json!(true)
        );
    }
    assert!(
        error_of(&busy.ask(r#"{"cmd":"mode","mode":"passive"}"#)).starts_with("request queue full")
    );
    // 100 idle connections on top: every slot is taken.
    let idle: Vec<UnixStream> = (0..100)
        .map(|_| UnixStream::connect(&path).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(100));
    let mut operator = Client::connect(&path);
    assert_eq!(
        operator.ask(r#"{"cmd":"estop"}"#),
        json!({"ok": true, "queued": "mode", "mode": "damping", "applied": null})
    );
    // The e-stop comes first, and the passive requests queued before it never come.
    assert_eq!(
        port.try_request(),
        Some(OperatorRequest::Mode(Mode::Damping))
    );
    port.report_mode_result(Ok(()));
    assert_eq!(port.try_request(), None);
    // A status on a connection beyond the slots is refused with the reason.
    let mut late = Client::connect(&path);
    assert_eq!(
        error_of(&late.ask(r#"{"cmd":"status"}"#)),
        format!(
            "too many connections (at most {MAX_CONNECTIONS}); only \"estop\" is served until one closes"
        )
    );
    drop(idle);
}

#[test]
fn with_a_hundred_idle_connections_estop_reaches_damping_within_one_io_period() {
    use dribble_bench::run_sim_observed;
    use dribble_runtime::daemon::DaemonConfig;
    use std::ops::ControlFlow;
    let path = socket_path("daemon-estop");
    let config = DaemonConfig {
        skills_dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../skills/placeholders"),
        duration_s: Some(20.0.into()),
        passive_s: Some(0.2.into()),
        control_socket: Some(path.to_path_buf()),
        force: true,
        measure_calls: 20,
        watch_skills: false,
        ..DaemonConfig::default()
    };
    let mut idle: Vec<UnixStream> = Vec::new();
    let mut estop_at: Option<(u64, Mode, Value)> = None;
    let mut damped_at: Option<u64> = None;
    let mut observer = |view: &dribble_bench::PeriodView<'_>| {
        if let Some((at_ns, _, _)) = &estop_at {
            // The first IO period after the request was queued.
            assert!(view.now_ns > *at_ns);
            damped_at = Some(view.now_ns).filter(|_| view.mode == Mode::Damping);
            return ControlFlow::Break(());
        }
        if view.now_ns < 3_000_000_000 {
            return ControlFlow::Continue(());
        }
        // Virtual time stands still while the observer runs: 100 idle connections, then the
        // operator's estop; its reply (after the ack timeout, the loop being held here) means
        // the request is queued.
        idle = (0..100)
            .map(|_| UnixStream::connect(&path).unwrap())
            .collect();
        std::thread::sleep(Duration::from_millis(200));
        let reply = Client::connect(&path).ask(r#"{"cmd":"estop"}"#);
        estop_at = Some((view.now_ns, view.mode, reply));
        ControlFlow::Continue(())
    };
    let summary = run_sim_observed(config, &mut observer).unwrap();
    drop(idle);
    let (at_ns, mode_before, reply) = estop_at.expect("the run reached 3 s");
    assert_eq!(mode_before, Mode::Running, "{summary:?}");
    assert_eq!(
        reply,
        json!({"ok": true, "queued": "mode", "mode": "damping", "applied": null})
    );
    assert_eq!(
        damped_at,
        Some(at_ns + 2_000_000),
        "{:?}",
        summary.transitions
    );
    let damping = summary
        .transitions
        .iter()
        .find(|t| t.to == Mode::Damping)
        .unwrap();
    assert_eq!(
        damping.cause,
        Cause::Operator(OperatorSource::ControlSocket)
    );
}
