//! The daemon's local control socket (ARCHITECTURE.md §5): a Unix domain socket with owner-only
//! permissions speaking line-delimited JSON, for status, mode changes, the user command and
//! skill swaps. No network listener is ever opened.
//!
//! # Two halves
//!
//! [`ControlServer::bind`] returns the server (threads that accept and serve connections, never
//! real-time) and a [`ControlPort`], owned by the daemon's IO task. The port is the only thing
//! the real-time side touches, and all of its calls are non-blocking and allocation-free:
//! - [`ControlPort::try_request`] takes the next queued [`OperatorRequest`] (a mode change or a
//!   user command) from a bounded queue of [`REQUEST_QUEUE_LEN`];
//! - [`ControlPort::report_mode_result`] hands back what the supervisor answered to a mode
//!   request, so the operator's reply says whether it was applied or why it was refused;
//! - [`ControlPort::publish_status`] stores a [`StatusSnapshot`] into a pre-allocated slot with
//!   a `try_lock` (when a server thread is copying the slot at that instant, the publication is
//!   skipped and counted; the next period publishes again).
//!
//! The server answers `status` itself from the last published snapshot plus
//! [`ControlHandlers::status_extra`], so a status request never reaches the real-time loop,
//! and calls [`ControlHandlers::on_swap`] for `swap` on its own thread.
//!
//! # Protocol
//!
//! One JSON object per line (`\n`, an optional `\r` before it is ignored; blank lines are
//! ignored). Every request gets exactly one reply line, `{"ok":true,...}` or
//! `{"ok":false,"error":"..."}`:
//!
//! | request | reply on success |
//! |---|---|
//! | `{"cmd":"status"}` | `{"ok":true,"status":{...} or null before the first publication,"extra":...}` |
//! | `{"cmd":"mode","mode":"passive"\|"stand_up"\|"running"\|"damping"}` | `{"ok":true,"queued":"mode","mode":"...","applied":true}` |
//! | `{"cmd":"estop"}` (= mode damping) | `{"ok":true,"queued":"mode","mode":"damping","applied":true}` |
//! | `{"cmd":"user_command","vx":1.0,"vy":0.0,"yaw_rate":0.0}` | `{"ok":true,"queued":"user_command",...}` |
//! | `{"cmd":"swap","skill":"dribble_1","path":"/dir/of/package"}` | `{"ok":true,"swap":<on_swap's value>}` |
//!
//! A mode reply waits (up to [`ControlHandlers::mode_ack_timeout`], 250 ms by default) for the
//! supervisor's verdict: `"applied":true`, or an error `supervisor refused "running": cannot go
//! from Passive to Running`. When the loop does not answer in time the reply is
//! `"applied":null`: queued, verdict unknown (`status` shows the mode).
//!
//! Errors name what is wrong: malformed JSON (with serde's line and column), a missing or
//! unknown `cmd`, a missing, mistyped, non-finite or out-of-range field, an unknown field, a
//! full queue, a runtime that stopped taking requests.
//!
//! User-command bounds ([`UserCommandLimits::DEFAULT`]): |vx| ≤ 2.0 m/s, |vy| ≤ 1.0 m/s,
//! |yaw_rate| ≤ 2.0 rad/s: the Go2's walking envelope with margin, and beyond anything the
//! dribbling skills were trained on (the paper's terrain protocol holds (1.0, 0.0)).
//!
//! # Limits
//!
//! A line longer than [`MAX_LINE_BYTES`] gets an error reply and the connection is closed at
//! once (the rest is never buffered). At most [`MAX_CONNECTIONS`] connections are served at a
//! time, each by its own thread. A connection beyond that goes to the e-stop lane, one thread
//! that waits up to [`OVERFLOW_WAIT`] for its first line: `estop` (or `mode` `damping`) is
//! served there, anything else gets an error line and the connection is closed; the lane holds
//! at most [`OVERFLOW_PENDING`] connections and closes the oldest when a new one arrives, so an
//! operator's `estop` gets through however many connections are open. A connection with no
//! complete request for [`ControlHandlers::idle_timeout`] ([`IDLE_TIMEOUT`] by default) is
//! closed (with an error line), so forgotten clients cannot hold the slots. Memory is therefore
//! bounded by `MAX_CONNECTIONS × (MAX_LINE_BYTES + read chunk)` plus the threads' stacks and
//! `OVERFLOW_PENDING × OVERFLOW_LINE_BYTES`.
//!
//! An `estop` never waits behind other requests: it raises a flag the real-time side looks at
//! before the queue, so a full queue cannot hold it back, and mode requests queued before it
//! are dropped when it is taken (their replies say they were superseded), so a `passive` sent
//! just before an `estop` cannot undo it.
//!
//! # Who may connect
//!
//! Every accepted connection's peer is checked with `SO_PEERCRED` (and `SO_PEERGROUPS` for its
//! supplementary groups) before it is served: only the daemon's own uid, or members of
//! [`PeerAccess::group`] when one is configured, are; anybody else gets an error line naming
//! their uid and is closed. Duplicate keys in a request (`{"cmd":"status","cmd":"estop"}`, at
//! any depth) are an error, never "the last one wins".
//!
//! # The socket file
//!
//! The socket's directory must be one nobody else can write: owned by the daemon's uid or root,
//! not writable by group or others, and every directory above it owned by the daemon's uid or
//! root and not writable by others unless sticky ([`check_socket_directory`]). Otherwise another
//! user could put an impostor socket in its place, so `bind` refuses such a directory. The
//! socket's mode is set with `fchmod(0600)` on the socket before `bind` (with a group: `chown`
//! to it and `chmod 0660` after, as the umask applies at bind), so the file is created owner-only (Linux takes the file's mode from the
//! socket inode) and never exists with wider permissions; `bind` checks the result with `stat`
//! and fails rather than run with a wider mode. A socket file left by a dead daemon (nobody
//! accepts on it) is removed; one that someone still listens on, or a path that is not a
//! socket, is an error. Shutting down removes the file if it is still the one this server
//! created.
//!
//! # Clients
//!
//! [`connect`] is the client side of the same checks: it refuses a socket in a directory others
//! can write and a server whose uid is neither the client's nor root (an impostor).

mod access;
mod strict_json;

pub use access::{
    PeerAccess, PeerCredentials, check_socket_directory, connect, peer_credentials, resolve_group,
};

use crate::schedule::{MAX_TASKS, Scheduler};
use crate::supervisor::{Mode, TransitionRefused};
use serde::Serialize;
use serde_json::{Map, Value, json};
use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError, TryLockError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest request line, bytes (64 KiB: a swap path is at most 4 KiB; anything longer is a
/// client bug or abuse, and rejecting it bounds each connection's buffer).
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// Connections served at once (16: an operator console, a monitor and a few scripts, with
/// room; each costs one thread and one line buffer).
pub const MAX_CONNECTIONS: usize = 16;

/// Operator requests the real-time loop has not taken yet (16: the IO task drains the queue
/// every 2 ms, so a full queue means the loop has stopped).
pub const REQUEST_QUEUE_LEN: usize = 16;

/// Mode results the real-time side keeps for the server threads waiting on them (twice the
/// queue: a waiting reply looks every millisecond, so its result is overwritten only if 32
/// more mode requests are handled within one; that reply then says `"applied":null`).
const MODE_RESULT_RING: usize = 2 * REQUEST_QUEUE_LEN;

/// How long a `mode` reply waits for the supervisor's verdict by default (250 ms: the IO task
/// takes requests every 2 ms, so only a stalled or not yet running loop takes this long).
pub const MODE_ACK_TIMEOUT: Duration = Duration::from_millis(250);

/// A connection that completes no request for this long is closed by default (10 s: a console
/// that polls `status` asks far more often; a forgotten client frees its slot soon).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(10);

/// Connections the e-stop lane holds while it waits for their first line (64; the oldest is
/// closed when one more arrives).
pub const OVERFLOW_PENDING: usize = 64;

/// How long the e-stop lane waits for a connection's first line (1 s: a client that sends
/// `estop` sends it right after connecting).
pub const OVERFLOW_WAIT: Duration = Duration::from_secs(1);

/// Longest first line the e-stop lane reads (an `estop` request is 16 bytes).
const OVERFLOW_LINE_BYTES: usize = 1024;

/// `listen` backlog: pending connections the kernel queues before the server accepts them.
const LISTEN_BACKLOG: libc::c_int = 128;
/// How often blocked server threads look at the stop flag.
const POLL_INTERVAL: Duration = Duration::from_millis(50);
/// A reply that cannot be written within this long closes the connection (a client that does
/// not read must not hold a thread).
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Bytes read from a connection per `read` call.
const READ_CHUNK_BYTES: usize = 4096;
/// Stack of a connection thread (JSON nesting is capped by serde_json at 128 levels).
const CONNECTION_STACK_BYTES: usize = 256 * 1024;

/// Telemetry and status value of [`StatusSnapshot::active_skill`] when no low-level skill
/// drives the robot (passive, native stand-up, damping).
pub const NATIVE_SKILL_INDEX: u8 = 255;

/// Why the control socket could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Another process accepts connections on the socket (most likely a running daemon).
    #[error("{path}: another daemon is listening on this control socket")]
    InUse {
        /// The socket path.
        path: PathBuf,
    },
    /// The path exists and is not a socket; it is never removed.
    #[error("{path}: exists and is not a socket (refusing to remove it)")]
    NotASocket {
        /// The path.
        path: PathBuf,
    },
    /// The path does not fit a Unix socket address (107 bytes on Linux).
    #[error("{path}: socket path is {len} bytes, longer than the {max} a Unix socket allows")]
    PathTooLong {
        /// The path.
        path: PathBuf,
        /// Its length, bytes.
        len: usize,
        /// The limit, bytes.
        max: usize,
    },
    /// The socket file came out with other permissions than asked (it was removed again).
    #[error("{path}: socket created with mode {mode:04o}, expected {expected:04o} (removed it)")]
    Permissions {
        /// The path.
        path: PathBuf,
        /// The mode found.
        mode: u32,
        /// The mode asked for (0600, or 0660 with a control group).
        expected: u32,
    },
    /// The socket's directory (or one above it) lets another user replace the socket.
    #[error(
        "{dir}: {reason}; refusing to serve a control socket there (another user could put an impostor in its place)"
    )]
    UnsafeDirectory {
        /// The directory.
        dir: PathBuf,
        /// Who can write it, with its owner and mode.
        reason: String,
    },
    /// The process listening on the socket is not the daemon's user (client side).
    #[error(
        "{path}: the server is uid {uid} (pid {pid}), neither this user's uid {own_uid} nor root: not talking to an impostor"
    )]
    Impostor {
        /// The socket path.
        path: PathBuf,
        /// The server's uid.
        uid: u32,
        /// The server's pid.
        pid: i32,
        /// The client's uid.
        own_uid: u32,
    },
    /// The configured access group does not exist.
    #[error("control group \"{name}\": {reason}")]
    Group {
        /// The name as configured.
        name: String,
        /// Why it cannot be used.
        reason: String,
    },
    /// A system call failed.
    #[error("{path}: {operation}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// What was being done.
        operation: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

/// Bounds on the operator's user command; requests outside them are refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UserCommandLimits {
    /// Largest |vx|, m/s.
    pub max_abs_vx_m_s: f32,
    /// Largest |vy|, m/s.
    pub max_abs_vy_m_s: f32,
    /// Largest |yaw rate|, rad/s.
    pub max_abs_yaw_rate_rad_s: f32,
}

impl UserCommandLimits {
    /// 2.0 m/s forward/backward, 1.0 m/s sideways, 2.0 rad/s yaw (see the module docs).
    pub const DEFAULT: Self = Self {
        max_abs_vx_m_s: 2.0,
        max_abs_vy_m_s: 1.0,
        max_abs_yaw_rate_rad_s: 2.0,
    };
}

impl Default for UserCommandLimits {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The operator's command: target (ball or body) velocity in the global frame and yaw rate, as
/// the policies' `user_command` signal takes it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UserCommand {
    /// Forward velocity, m/s.
    pub vx_m_s: f32,
    /// Leftward velocity, m/s.
    pub vy_m_s: f32,
    /// Yaw rate, rad/s (counter-clockwise positive).
    pub yaw_rate_rad_s: f32,
}

impl UserCommand {
    /// `[vx, vy, yaw_rate]`, the layout of `Signals::user_command`.
    pub fn to_array(self) -> [f32; 3] {
        [self.vx_m_s, self.vy_m_s, self.yaw_rate_rad_s]
    }

    /// From `[vx, vy, yaw_rate]`.
    pub fn from_array([vx_m_s, vy_m_s, yaw_rate_rad_s]: [f32; 3]) -> Self {
        Self {
            vx_m_s,
            vy_m_s,
            yaw_rate_rad_s,
        }
    }
}

/// What the control socket asks of the real-time loop. Every request comes from
/// `OperatorSource::ControlSocket`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OperatorRequest {
    /// Ask the supervisor for this mode (`estop` arrives as `Mode(Mode::Damping)`).
    Mode(Mode),
    /// Replace the operator's user command (already checked finite and within the limits).
    UserCommand(UserCommand),
}

/// Deadline bookkeeping of one scheduler task, for the status reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskStatus {
    /// Task name (as in the scheduler).
    pub name: &'static str,
    /// Jobs released, skipped ones included.
    pub releases: u64,
    /// Jobs that missed their deadline, skipped ones included.
    pub misses: u64,
}

impl TaskStatus {
    /// An unused row.
    pub const EMPTY: Self = Self {
        name: "",
        releases: 0,
        misses: 0,
    };
}

/// Datagram counters of a networked backend (LCM) since start, for `status`, the run summary
/// and telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkCounts {
    /// Datagrams received from the configured peer.
    pub received: u64,
    /// Datagrams lost before they were parsed (receive queue overflow, incomplete or evicted
    /// fragmented messages).
    pub dropped: u64,
    /// Datagrams or messages that did not parse or decode.
    pub malformed: u64,
    /// Datagrams from another sender than the configured peer (dropped unread).
    pub foreign: u64,
}

/// What the real-time loop publishes for `status`: fixed size and `Copy`, so publishing is a
/// plain copy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StatusSnapshot {
    /// When, in the IO clock, ns.
    pub time_ns: u64,
    /// The supervisor's mode.
    pub mode: Mode,
    /// `Fault::code` of the most recent fault, 0 when none happened.
    pub last_fault_code: u8,
    /// Index of the active low-level skill in the high-level actor's order, or
    /// [`NATIVE_SKILL_INDEX`].
    pub active_skill: u8,
    /// The user command in force.
    pub user_command: UserCommand,
    /// How many rows of `tasks` are used.
    pub task_count: u8,
    /// Per-task releases and misses, in the scheduler's priority order.
    pub tasks: [TaskStatus; MAX_TASKS],
    /// Arbitration switches between low-level skills since start.
    pub skill_switches: u64,
    /// Telemetry records dropped since start.
    pub telemetry_dropped: u64,
    /// The backend's datagram counters (`None` for backends without a network link).
    pub link: Option<LinkCounts>,
}

impl StatusSnapshot {
    /// A snapshot at time 0 in `Passive`, no tasks, native skill.
    pub const EMPTY: Self = Self {
        time_ns: 0,
        mode: Mode::Passive,
        last_fault_code: 0,
        active_skill: NATIVE_SKILL_INDEX,
        user_command: UserCommand {
            vx_m_s: 0.0,
            vy_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
        },
        task_count: 0,
        tasks: [TaskStatus::EMPTY; MAX_TASKS],
        skill_switches: 0,
        telemetry_dropped: 0,
        link: None,
    };

    /// Copy every task's releases and misses from `scheduler` (allocation-free).
    pub fn set_tasks(&mut self, scheduler: &Scheduler) {
        let tasks = scheduler.tasks();
        let n = tasks.len().min(MAX_TASKS);
        for (i, task) in tasks.iter().take(n).enumerate() {
            let stats = scheduler.stats(i);
            self.tasks[i] = TaskStatus {
                name: task.name,
                releases: stats.releases,
                misses: stats.misses,
            };
        }
        self.tasks[n..].fill(TaskStatus::EMPTY);
        self.task_count = n as u8;
    }
}

/// Handles a `swap` request on a server thread: `(skill name, package folder)` → the reply's
/// `swap` value, or the error text for the operator.
pub type SwapHandler = Box<dyn Fn(&str, &Path) -> Result<Value, String> + Send + Sync>;

/// Adds to every `status` reply (under `extra`), e.g. the swap history.
pub type StatusExtra = Box<dyn Fn() -> Value + Send + Sync>;

/// What the server calls for the requests it answers without the real-time loop.
pub struct ControlHandlers {
    /// Called for `swap` on the connection's thread; may block (staging loads models).
    pub on_swap: SwapHandler,
    /// Called for every `status`.
    pub status_extra: StatusExtra,
    /// Bounds on `user_command`.
    pub user_command_limits: UserCommandLimits,
    /// How long a `mode` reply waits for [`ControlPort::report_mode_result`] before it says
    /// `"applied":null` (queued, verdict unknown).
    pub mode_ack_timeout: Duration,
    /// A connection that completes no request for this long is closed.
    pub idle_timeout: Duration,
    /// Who may connect (checked on every accepted connection).
    pub access: PeerAccess,
}

impl ControlHandlers {
    /// Handlers with the default user-command limits.
    pub fn new(on_swap: SwapHandler, status_extra: StatusExtra) -> Self {
        Self {
            on_swap,
            status_extra,
            user_command_limits: UserCommandLimits::DEFAULT,
            mode_ack_timeout: MODE_ACK_TIMEOUT,
            idle_timeout: IDLE_TIMEOUT,
            access: PeerAccess::own_uid(),
        }
    }

    /// Handlers that refuse swaps and add `null` to status: for daemons without hot-swap and
    /// for tests.
    pub fn without_swap() -> Self {
        Self::new(
            Box::new(|_, _| Err("skill swaps are not available in this daemon".to_string())),
            Box::new(|| Value::Null),
        )
    }
}

/// The slot the real-time side publishes into.
struct StatusSlot {
    latest: Mutex<Option<StatusSnapshot>>,
    published: AtomicU64,
    skipped: AtomicU64,
}

/// The supervisor's verdict on one mode request, by ticket.
type ModeResult = (u64, Result<(), TransitionRefused>);

/// Recent mode results, written by the real-time side only.
type ModeResults = Mutex<[Option<ModeResult>; MODE_RESULT_RING]>;

/// A queued request with the ticket its reply waits on (0 for user commands).
type Ticketed = (u64, OperatorRequest);

/// The e-stop flag, outside the queue so nothing can hold it back.
#[derive(Default)]
struct Estop {
    /// Ticket of the newest `estop` request, 0 before the first.
    requested: AtomicU64,
    /// Ticket of the newest `estop` the supervisor applied.
    applied: AtomicU64,
    /// False once the [`ControlPort`] is dropped (the runtime stopped taking requests).
    port_alive: AtomicBool,
}

/// What every server thread shares.
struct Shared {
    stop: AtomicBool,
    requests: SyncSender<Ticketed>,
    next_ticket: AtomicU64,
    status: Arc<StatusSlot>,
    mode_results: Arc<ModeResults>,
    estop: Arc<Estop>,
    refused_peers: AtomicU64,
    handlers: ControlHandlers,
}

/// The real-time side of the control socket, owned by the IO task.
pub struct ControlPort {
    requests: Receiver<Ticketed>,
    status: Arc<StatusSlot>,
    mode_results: Arc<ModeResults>,
    estop: Arc<Estop>,
    /// Ticket of the newest `estop` taken; queued mode requests with older tickets are dropped.
    estop_taken: u64,
    /// Whether the open ticket is an `estop`.
    open_is_estop: bool,
    /// Ticket of the mode request `try_request` returned last, until its result is reported.
    open_ticket: Option<u64>,
    /// A result not yet stored because a server thread held the ring.
    unsent_result: Option<ModeResult>,
    /// Next ring slot to write.
    result_at: usize,
}

impl ControlPort {
    /// The next operator request, if one is queued. Non-blocking, allocation-free. For a
    /// [`OperatorRequest::Mode`], pass the supervisor's answer to
    /// [`ControlPort::report_mode_result`] so the operator's reply can say it.
    pub fn try_request(&mut self) -> Option<OperatorRequest> {
        self.flush_result();
        let estop = self.estop.requested.load(Ordering::Acquire);
        if estop > self.estop_taken {
            self.estop_taken = estop;
            self.open_ticket = Some(estop);
            self.open_is_estop = true;
            return Some(OperatorRequest::Mode(Mode::Damping));
        }
        loop {
            // Empty, or the server is gone (then no request can ever come): both are "none".
            let (ticket, request) = self.requests.try_recv().ok()?;
            let OperatorRequest::Mode(mode) = request else {
                return Some(request);
            };
            if ticket < self.estop_taken {
                // Asked for before the e-stop that was already applied: never undo it.
                self.store_result((
                    ticket,
                    Err(TransitionRefused {
                        from: Mode::Damping,
                        to: mode,
                        reason: ": superseded by a later estop",
                    }),
                ));
                continue;
            }
            self.open_ticket = Some(ticket);
            self.open_is_estop = false;
            return Some(request);
        }
    }

    /// What `Supervisor::request` answered to the mode request [`ControlPort::try_request`]
    /// returned last. Non-blocking, allocation-free; without a report the reply says
    /// `"applied":null` after [`ControlHandlers::mode_ack_timeout`].
    pub fn report_mode_result(&mut self, result: Result<(), TransitionRefused>) {
        if let Some(ticket) = self.open_ticket.take() {
            if self.open_is_estop && result.is_ok() {
                self.estop.applied.fetch_max(ticket, Ordering::Release);
            }
            self.store_result((ticket, result));
        }
    }

    /// Hand `result` to the waiting reply (a still-unsent older result is superseded; its
    /// reply times out to `"applied":null`).
    fn store_result(&mut self, result: ModeResult) {
        self.flush_result();
        self.unsent_result = Some(result);
        self.flush_result();
    }

    /// Store the unsent result if the ring is free right now.
    fn flush_result(&mut self) {
        let Some(result) = self.unsent_result else {
            return;
        };
        let mut ring = match self.mode_results.try_lock() {
            Ok(ring) => ring,
            Err(TryLockError::Poisoned(poisoned)) => poisoned.into_inner(),
            Err(TryLockError::WouldBlock) => return,
        };
        ring[self.result_at] = Some(result);
        drop(ring);
        self.result_at = (self.result_at + 1) % MODE_RESULT_RING;
        self.unsent_result = None;
    }

    /// Publish `status` for the next `status` replies. Non-blocking and allocation-free: when a
    /// server thread holds the slot at this instant, this publication is skipped (and counted).
    pub fn publish_status(&mut self, status: &StatusSnapshot) {
        self.flush_result();
        let mut slot = match self.status.latest.try_lock() {
            Ok(slot) => slot,
            Err(TryLockError::Poisoned(poisoned)) => poisoned.into_inner(),
            Err(TryLockError::WouldBlock) => {
                self.status.skipped.fetch_add(1, Ordering::Relaxed);
                return;
            }
        };
        *slot = Some(*status);
        drop(slot);
        self.status.published.fetch_add(1, Ordering::Relaxed);
    }
}

impl Drop for ControlPort {
    fn drop(&mut self) {
        self.estop.port_alive.store(false, Ordering::Release);
    }
}

/// The server side: the accepting thread and its connection threads. Dropping it (or
/// [`ControlServer::shutdown`]) stops them and removes the socket file.
pub struct ControlServer {
    path: PathBuf,
    shared: Arc<Shared>,
    acceptor: Option<JoinHandle<()>>,
    lane: Option<JoinHandle<()>>,
    /// Device and inode of the socket file this server created.
    file_id: (u64, u64),
}

fn io_error<'a>(
    path: &'a Path,
    operation: &'static str,
) -> impl FnOnce(io::Error) -> ControlError + 'a {
    move |source| ControlError::Io {
        path: path.to_path_buf(),
        operation,
        source,
    }
}

/// Remove a socket file left by a dead daemon; refuse a live socket or a non-socket.
fn clear_stale_socket(path: &Path) -> Result<(), ControlError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(meta) => meta,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_error(path, "stat the socket path")(e)),
    };
    if !meta.file_type().is_socket() {
        return Err(ControlError::NotASocket {
            path: path.to_path_buf(),
        });
    }
    match UnixStream::connect(path) {
        Ok(_) => Err(ControlError::InUse {
            path: path.to_path_buf(),
        }),
        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => std::fs::remove_file(path)
            .or_else(|e| {
                if e.kind() == io::ErrorKind::NotFound {
                    Ok(())
                } else {
                    Err(e)
                }
            })
            .map_err(io_error(path, "remove the stale socket")),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_error(path, "probe the existing socket")(e)),
    }
}

/// `socket`, `fchmod(mode)`, `bind`, `listen`: the file is created with `mode` (0600 or 0660).
fn bind_with_mode(path: &Path, mode: libc::mode_t) -> Result<UnixListener, ControlError> {
    use std::os::unix::ffi::OsStrExt;
    // SAFETY: plain socket(2) call; the result is checked before use.
    let raw = unsafe { libc::socket(libc::AF_UNIX, libc::SOCK_STREAM | libc::SOCK_CLOEXEC, 0) };
    if raw < 0 {
        return Err(io_error(path, "create the socket")(
            io::Error::last_os_error(),
        ));
    }
    // SAFETY: `raw` is a fresh descriptor owned by nobody else.
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    // SAFETY: fchmod on a valid descriptor.
    if unsafe { libc::fchmod(fd.as_raw_fd(), mode) } != 0 {
        return Err(io_error(path, "fchmod the socket")(
            io::Error::last_os_error(),
        ));
    }
    // SAFETY: sockaddr_un is plain old data; all-zero is a valid value.
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    let bytes = path.as_os_str().as_bytes();
    let max = addr.sun_path.len() - 1;
    if bytes.len() > max || bytes.is_empty() {
        return Err(ControlError::PathTooLong {
            path: path.to_path_buf(),
            len: bytes.len(),
            max,
        });
    }
    for (dst, &src) in addr.sun_path.iter_mut().zip(bytes) {
        *dst = src as libc::c_char;
    }
    let len = (std::mem::size_of::<libc::sa_family_t>() + bytes.len() + 1) as libc::socklen_t;
    // SAFETY: `addr` is a valid sockaddr_un of `len` bytes (NUL-terminated path).
    let rc = unsafe {
        libc::bind(
            fd.as_raw_fd(),
            (&raw const addr).cast::<libc::sockaddr>(),
            len,
        )
    };
    if rc != 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::AddrInUse {
            // Someone bound the path between the stale check and now.
            return Err(ControlError::InUse {
                path: path.to_path_buf(),
            });
        }
        return Err(io_error(path, "bind the socket")(e));
    }
    // SAFETY: listen on the bound descriptor.
    if unsafe { libc::listen(fd.as_raw_fd(), LISTEN_BACKLOG) } != 0 {
        let e = io::Error::last_os_error();
        let _ = std::fs::remove_file(path);
        return Err(io_error(path, "listen on the socket")(e));
    }
    Ok(UnixListener::from(fd))
}

impl ControlServer {
    /// Create the control socket at `path` (see the module docs for permissions and stale
    /// files) and start serving it on non-real-time threads.
    pub fn bind(
        path: &Path,
        handlers: ControlHandlers,
    ) -> Result<(ControlServer, ControlPort), ControlError> {
        check_socket_directory(path, handlers.access.uid)?;
        clear_stale_socket(path)?;
        let expected_mode = if handlers.access.group.is_some() {
            0o660
        } else {
            0o600
        };
        let listener = bind_with_mode(path, expected_mode)?;
        // The umask applies at bind, so the group's bits are set afterwards (the directory is
        // one only this user can write, so the file is still ours).
        if let Some(gid) = handlers.access.group
            && let Err(e) = std::os::unix::fs::lchown(path, None, Some(gid)).and_then(|()| {
                std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
            })
        {
            let _ = std::fs::remove_file(path);
            return Err(io_error(path, "give the socket to the control group")(e));
        }
        let meta = std::fs::symlink_metadata(path).map_err(io_error(path, "stat the socket"))?;
        let mode = meta.permissions().mode() & 0o7777;
        if mode != expected_mode {
            let _ = std::fs::remove_file(path);
            return Err(ControlError::Permissions {
                path: path.to_path_buf(),
                mode,
                expected: expected_mode,
            });
        }
        listener
            .set_nonblocking(true)
            .map_err(io_error(path, "make the listener non-blocking"))?;
        let (tx, rx) = mpsc::sync_channel(REQUEST_QUEUE_LEN);
        let status = Arc::new(StatusSlot {
            latest: Mutex::new(None),
            published: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
        });
        let mode_results = Arc::new(Mutex::new([None; MODE_RESULT_RING]));
        let estop = Arc::new(Estop {
            port_alive: AtomicBool::new(true),
            ..Estop::default()
        });
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            requests: tx,
            next_ticket: AtomicU64::new(1),
            status: Arc::clone(&status),
            mode_results: Arc::clone(&mode_results),
            estop: Arc::clone(&estop),
            refused_peers: AtomicU64::new(0),
            handlers,
        });
        let (lane_tx, lane_rx) = mpsc::sync_channel(OVERFLOW_PENDING);
        let spawn = |name: &str, job: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.into())
                .stack_size(CONNECTION_STACK_BYTES)
                .spawn(job)
        };
        let lane_shared = Arc::clone(&shared);
        let lane = spawn(
            "dribble-ctl-estop",
            Box::new(move || estop_lane(&lane_rx, &lane_shared)),
        );
        let accept_shared = Arc::clone(&shared);
        let threads = lane.and_then(|lane| {
            spawn(
                "dribble-control",
                Box::new(move || accept_loop(&listener, &lane_tx, &accept_shared)),
            )
            .map(|acceptor| (acceptor, lane))
        });
        let (acceptor, lane) = match threads {
            Ok(handles) => handles,
            Err(e) => {
                shared.stop.store(true, Ordering::Release);
                let _ = std::fs::remove_file(path);
                return Err(io_error(path, "spawn the control threads")(e));
            }
        };
        let server = ControlServer {
            path: path.to_path_buf(),
            shared,
            acceptor: Some(acceptor),
            lane: Some(lane),
            file_id: (meta.dev(), meta.ino()),
        };
        let port = ControlPort {
            requests: rx,
            status,
            mode_results,
            estop,
            estop_taken: 0,
            open_is_estop: false,
            open_ticket: None,
            unsent_result: None,
            result_at: 0,
        };
        Ok((server, port))
    }

    /// The socket path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Status snapshots published so far and publications skipped because a server thread
    /// held the slot.
    pub fn publish_counts(&self) -> (u64, u64) {
        (
            self.shared.status.published.load(Ordering::Relaxed),
            self.shared.status.skipped.load(Ordering::Relaxed),
        )
    }

    /// Connections refused because their peer was not allowed ([`PeerAccess`]).
    pub fn refused_peers(&self) -> u64 {
        self.shared.refused_peers.load(Ordering::Relaxed)
    }

    /// Stop accepting, end every connection (within about 50 ms, longer while a swap handler
    /// runs), join the threads and remove the socket file.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        for thread in [self.acceptor.take(), self.lane.take()]
            .into_iter()
            .flatten()
        {
            let _ = thread.join();
        }
        // Remove the file only if it is still ours (not a successor daemon's socket).
        if let Ok(meta) = std::fs::symlink_metadata(&self.path)
            && (meta.dev(), meta.ino()) == self.file_id
        {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        if self.acceptor.is_some() {
            self.stop();
        }
    }
}

/// Wait up to `timeout` for `fd` to become readable.
fn wait_readable(fd: libc::c_int, timeout: Duration) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd.
    let rc = unsafe { libc::poll(&mut pfd, 1, timeout.as_millis() as libc::c_int) };
    rc > 0
}

/// Tell a connection we will not serve it, without ever blocking the accepting thread.
fn refuse(mut stream: UnixStream, message: &str) {
    let _ = stream.set_nonblocking(true);
    let _ = stream.write_all(error_line(message).as_bytes());
}

/// What a connection that finds every slot taken is told when it asks for more than `estop`.
fn slots_full_message() -> String {
    format!(
        "too many connections (at most {MAX_CONNECTIONS}); only \"estop\" is served until one closes"
    )
}

/// Serve the connection only when its peer may use the socket ([`PeerAccess`]).
fn admit(stream: UnixStream, shared: &Shared) -> Option<UnixStream> {
    let verdict = match peer_credentials(&stream) {
        Ok(peer) => shared.handlers.access.check(&peer),
        Err(e) => Err(format!("cannot read the peer's credentials: {e}")),
    };
    match verdict {
        Ok(()) => Some(stream),
        Err(message) => {
            shared.refused_peers.fetch_add(1, Ordering::Relaxed);
            refuse(stream, &message);
            None
        }
    }
}

fn accept_loop(listener: &UnixListener, lane: &SyncSender<UnixStream>, shared: &Arc<Shared>) {
    let mut workers: Vec<JoinHandle<()>> = Vec::with_capacity(MAX_CONNECTIONS);
    while !shared.stop.load(Ordering::Acquire) {
        if !wait_readable(listener.as_raw_fd(), POLL_INTERVAL) {
            continue;
        }
        loop {
            let stream = match listener.accept() {
                Ok((stream, _)) => stream,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                // E.g. EMFILE: the pending connection stays queued; retry after a pause rather
                // than spin on a listener that keeps polling readable.
                Err(_) => {
                    std::thread::sleep(POLL_INTERVAL);
                    break;
                }
            };
            let Some(stream) = admit(stream, shared) else {
                continue;
            };
            let (finished, running): (Vec<_>, Vec<_>) =
                workers.drain(..).partition(JoinHandle::is_finished);
            workers = running;
            for handle in finished {
                let _ = handle.join();
            }
            if workers.len() >= MAX_CONNECTIONS {
                if let Err(TrySendError::Full(stream) | TrySendError::Disconnected(stream)) =
                    lane.try_send(stream)
                {
                    refuse(stream, &slots_full_message());
                }
                continue;
            }
            let conn_shared = Arc::clone(shared);
            let spawned = std::thread::Builder::new()
                .name("dribble-control-conn".into())
                .stack_size(CONNECTION_STACK_BYTES)
                .spawn(move || serve_connection(stream, &conn_shared));
            // On failure the stream moved into the dropped closure and is closed with it.
            if let Ok(handle) = spawned {
                workers.push(handle);
            }
        }
    }
    for handle in workers {
        let _ = handle.join();
    }
}

/// A connection waiting in the e-stop lane for its first line.
struct Pending {
    stream: UnixStream,
    line: Vec<u8>,
    until: Instant,
}

/// What one look at a pending connection found.
enum LaneRead {
    /// Nothing complete yet.
    Waiting,
    /// The first line, complete.
    Line,
    /// Closed, failed, too long or too late: drop it (with an error line when it is alive).
    Done(Option<String>),
}

impl Pending {
    fn read(&mut self, now: Instant) -> LaneRead {
        let mut chunk = [0u8; OVERFLOW_LINE_BYTES];
        loop {
            match self.stream.read(&mut chunk) {
                Ok(0) => return LaneRead::Done(None),
                Ok(n) => {
                    self.line.extend_from_slice(&chunk[..n]);
                    if let Some(at) = self.line.iter().position(|&b| b == b'\n') {
                        self.line.truncate(at);
                        return LaneRead::Line;
                    }
                    if self.line.len() > OVERFLOW_LINE_BYTES {
                        return LaneRead::Done(Some(slots_full_message()));
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    return if now >= self.until {
                        LaneRead::Done(Some(slots_full_message()))
                    } else {
                        LaneRead::Waiting
                    };
                }
                Err(_) => return LaneRead::Done(None),
            }
        }
    }

    /// Answer the first line: an e-stop is served, anything else refused; then close.
    fn answer(mut self, shared: &Shared) {
        let line = self.line.strip_suffix(b"\r").unwrap_or(&self.line);
        let reply = match parse_request(line, &shared.handlers.user_command_limits) {
            Ok(Request::Mode(Mode::Damping)) => answer_line(line, shared),
            Ok(_) => Some(error_line(&slots_full_message())),
            Err(message) => Some(error_line(&message)),
        };
        if let Some(reply) = reply
            && self.stream.set_nonblocking(false).is_ok()
            && self.stream.set_write_timeout(Some(WRITE_TIMEOUT)).is_ok()
        {
            let _ = self.stream.write_all(reply.as_bytes());
        }
    }
}

/// The e-stop lane: connections that found every slot taken wait here (at most
/// [`OVERFLOW_PENDING`], the oldest closed first) up to [`OVERFLOW_WAIT`] for their first line.
fn estop_lane(incoming: &Receiver<UnixStream>, shared: &Shared) {
    let mut pending: VecDeque<Pending> = VecDeque::with_capacity(OVERFLOW_PENDING + 1);
    let mut fds: Vec<libc::pollfd> = Vec::with_capacity(OVERFLOW_PENDING);
    while !shared.stop.load(Ordering::Acquire) {
        let first = if pending.is_empty() {
            incoming.recv_timeout(POLL_INTERVAL).ok()
        } else {
            None
        };
        for stream in first.into_iter().chain(incoming.try_iter()) {
            if stream.set_nonblocking(true).is_err() {
                continue;
            }
            pending.push_back(Pending {
                stream,
                line: Vec::new(),
                until: Instant::now() + OVERFLOW_WAIT,
            });
            if pending.len() > OVERFLOW_PENDING
                && let Some(oldest) = pending.pop_front()
            {
                refuse(oldest.stream, &slots_full_message());
            }
        }
        let now = Instant::now();
        let mut still = VecDeque::with_capacity(OVERFLOW_PENDING + 1);
        for mut p in pending.drain(..) {
            match p.read(now) {
                LaneRead::Waiting => still.push_back(p),
                LaneRead::Line => p.answer(shared),
                LaneRead::Done(Some(message)) => refuse(p.stream, &message),
                LaneRead::Done(None) => {}
            }
        }
        pending = still;
        if !pending.is_empty() {
            fds.clear();
            fds.extend(pending.iter().map(|p| libc::pollfd {
                fd: p.stream.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            }));
            // SAFETY: `fds` holds `fds.len()` valid pollfds.
            unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, 10) };
        }
    }
}

/// Serve one connection until EOF, an error, an oversized line, idleness or shutdown.
fn serve_connection(mut stream: UnixStream, shared: &Shared) {
    if stream.set_nonblocking(false).is_err()
        || stream.set_read_timeout(Some(POLL_INTERVAL)).is_err()
        || stream.set_write_timeout(Some(WRITE_TIMEOUT)).is_err()
    {
        return;
    }
    let mut line: Vec<u8> = Vec::with_capacity(1024);
    let mut chunk = [0u8; READ_CHUNK_BYTES];
    let mut last_request = Instant::now();
    loop {
        if shared.stop.load(Ordering::Acquire) {
            return;
        }
        let n = match stream.read(&mut chunk) {
            // EOF: a partial line of a client that went away is dropped.
            Ok(0) => return,
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                let idle_timeout = shared.handlers.idle_timeout;
                if last_request.elapsed() >= idle_timeout {
                    let message = format!(
                        "no request for {} s, closing the connection",
                        idle_timeout.as_secs_f64()
                    );
                    let _ = stream.write_all(error_line(&message).as_bytes());
                    return;
                }
                continue;
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(_) => return,
        };
        let mut rest = &chunk[..n];
        while !rest.is_empty() {
            let (part, complete) = match rest.iter().position(|&b| b == b'\n') {
                Some(at) => (&rest[..at], true),
                None => (rest, false),
            };
            if line.len() + part.len() > MAX_LINE_BYTES {
                let message = format!(
                    "request line longer than {MAX_LINE_BYTES} bytes; closing the connection"
                );
                let _ = stream.write_all(error_line(&message).as_bytes());
                return;
            }
            line.extend_from_slice(part);
            rest = &rest[(part.len() + usize::from(complete)).min(rest.len())..];
            if complete {
                if let Some(reply) = answer_line(&line, shared) {
                    last_request = Instant::now();
                    if stream.write_all(reply.as_bytes()).is_err() {
                        return;
                    }
                }
                line.clear();
            }
        }
    }
}

/// `{"ok":false,"error":message}` with its newline.
fn error_line(message: &str) -> String {
    let mut text = json!({"ok": false, "error": message}).to_string();
    text.push('\n');
    text
}

/// The reply line to one request line, `None` for a blank line.
fn answer_line(line: &[u8], shared: &Shared) -> Option<String> {
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.iter().all(u8::is_ascii_whitespace) {
        return None;
    }
    let mut text = match handle_request(line, shared) {
        Ok(reply) => reply,
        Err(message) => return Some(error_line(&message)),
    };
    text.push('\n');
    Some(text)
}

/// A parsed request line ([`parse_request`]).
#[derive(Debug, PartialEq)]
pub enum Request {
    /// `status`.
    Status,
    /// `mode` (`estop` is `Mode(Mode::Damping)`).
    Mode(Mode),
    /// `user_command`, finite and within the limits.
    UserCommand(UserCommand),
    /// `swap`.
    Swap {
        /// The running skill to replace.
        skill: String,
        /// The new version's package folder.
        path: PathBuf,
    },
}

/// The control-socket name of a mode.
pub fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Passive => "passive",
        Mode::StandUp => "stand_up",
        Mode::Running => "running",
        Mode::Damping => "damping",
    }
}

const MODE_NAMES: &str = "\"passive\", \"stand_up\", \"running\", \"damping\"";
const COMMANDS: &str = "\"status\", \"mode\", \"estop\", \"user_command\", \"swap\"";

fn parse_mode(text: &str) -> Option<Mode> {
    [Mode::Passive, Mode::StandUp, Mode::Running, Mode::Damping]
        .into_iter()
        .find(|&m| mode_name(m) == text)
}

/// Longest rendering of a request value quoted in an error, characters.
const QUOTED_VALUE_CHARS: usize = 64;

/// `text` cut to [`QUOTED_VALUE_CHARS`] with `…`.
fn cut(text: String) -> String {
    match text.char_indices().nth(QUOTED_VALUE_CHARS) {
        Some((at, _)) => format!("{}…", &text[..at]),
        None => text,
    }
}

/// `value` as JSON (escaped), cut.
fn brief(value: &Value) -> String {
    cut(value.to_string())
}

/// `text` quoted with escapes, cut.
fn quoted(text: &str) -> String {
    cut(format!("{text:?}"))
}

/// Check that `object` has only `cmd` and `allowed`. Text from the request is quoted with
/// escapes (`{:?}`) in every error, so a reply or a log line never carries raw control
/// characters.
fn no_unknown_fields(
    cmd: &str,
    object: &Map<String, Value>,
    allowed: &[&str],
) -> Result<(), String> {
    match object
        .keys()
        .find(|k| k.as_str() != "cmd" && !allowed.contains(&k.as_str()))
    {
        Some(key) => Err(if allowed.is_empty() {
            format!("\"{cmd}\": unknown field {} (it takes none)", quoted(key))
        } else {
            let list: Vec<String> = allowed.iter().map(|a| format!("\"{a}\"")).collect();
            format!(
                "\"{cmd}\": unknown field {} (it takes {})",
                quoted(key),
                list.join(", ")
            )
        }),
        None => Ok(()),
    }
}

fn string_field<'a>(
    cmd: &str,
    object: &'a Map<String, Value>,
    name: &str,
) -> Result<&'a str, String> {
    match object.get(name) {
        None => Err(format!("\"{cmd}\": missing field \"{name}\"")),
        Some(Value::String(s)) if !s.is_empty() => Ok(s),
        Some(Value::String(_)) => Err(format!("\"{cmd}\": field \"{name}\" is empty")),
        Some(other) => Err(format!(
            "\"{cmd}\": field \"{name}\" must be a string, got {}",
            brief(other)
        )),
    }
}

/// A finite number within ±`max_abs`.
fn bounded_field(
    cmd: &str,
    object: &Map<String, Value>,
    name: &str,
    unit: &str,
    max_abs: f32,
) -> Result<f32, String> {
    let value = match object.get(name) {
        None => return Err(format!("\"{cmd}\": missing field \"{name}\" ({unit})")),
        Some(Value::Number(n)) => n.as_f64(),
        Some(other) => {
            return Err(format!(
                "\"{cmd}\": field \"{name}\" must be a number ({unit}), got {}",
                brief(other)
            ));
        }
    };
    match value {
        Some(v) if v.is_finite() && v.abs() <= f64::from(max_abs) => Ok(v as f32),
        Some(v) => Err(format!(
            "\"{cmd}\": field \"{name}\" = {v} {unit} is outside [-{max_abs}, {max_abs}]"
        )),
        None => Err(format!(
            "\"{cmd}\": field \"{name}\" is not a finite number"
        )),
    }
}

/// Parse one request line (without its newline) against the user-command `limits`; the error
/// is the text of the reply's `error`.
pub fn parse_request(line: &[u8], limits: &UserCommandLimits) -> Result<Request, String> {
    let value = strict_json::from_slice(line).map_err(|e| format!("malformed JSON: {e}"))?;
    let Value::Object(object) = value else {
        return Err(format!(
            "a request must be a JSON object, got {}",
            brief(&value)
        ));
    };
    let cmd = match object.get("cmd") {
        None => return Err(format!("missing field \"cmd\" (one of {COMMANDS})")),
        Some(Value::String(s)) => s.as_str(),
        Some(other) => {
            return Err(format!(
                "field \"cmd\" must be a string, got {}",
                brief(other)
            ));
        }
    };
    match cmd {
        "status" => {
            no_unknown_fields(cmd, &object, &[])?;
            Ok(Request::Status)
        }
        "estop" => {
            no_unknown_fields(cmd, &object, &[])?;
            Ok(Request::Mode(Mode::Damping))
        }
        "mode" => {
            no_unknown_fields(cmd, &object, &["mode"])?;
            let text = string_field(cmd, &object, "mode")?;
            parse_mode(text).map(Request::Mode).ok_or_else(|| {
                format!(
                    "\"mode\": unknown mode {} (one of {MODE_NAMES})",
                    quoted(text)
                )
            })
        }
        "user_command" => {
            no_unknown_fields(cmd, &object, &["vx", "vy", "yaw_rate"])?;
            Ok(Request::UserCommand(UserCommand {
                vx_m_s: bounded_field(cmd, &object, "vx", "m/s", limits.max_abs_vx_m_s)?,
                vy_m_s: bounded_field(cmd, &object, "vy", "m/s", limits.max_abs_vy_m_s)?,
                yaw_rate_rad_s: bounded_field(
                    cmd,
                    &object,
                    "yaw_rate",
                    "rad/s",
                    limits.max_abs_yaw_rate_rad_s,
                )?,
            }))
        }
        "swap" => {
            no_unknown_fields(cmd, &object, &["skill", "path"])?;
            Ok(Request::Swap {
                skill: string_field(cmd, &object, "skill")?.to_string(),
                path: PathBuf::from(string_field(cmd, &object, "path")?),
            })
        }
        other => Err(format!(
            "unknown command {} (one of {COMMANDS})",
            quoted(other)
        )),
    }
}

/// The JSON form of a snapshot.
#[derive(Serialize)]
struct StatusJson<'a> {
    time_ns: u64,
    mode: &'static str,
    last_fault_code: u8,
    active_skill: Option<u8>,
    user_command: UserCommandJson,
    tasks: Vec<TaskJson<'a>>,
    skill_switches: u64,
    telemetry_dropped: u64,
    link: Option<LinkCounts>,
}

#[derive(Serialize)]
struct UserCommandJson {
    vx: f32,
    vy: f32,
    yaw_rate: f32,
}

#[derive(Serialize)]
struct TaskJson<'a> {
    name: &'a str,
    releases: u64,
    misses: u64,
}

#[derive(Serialize)]
struct StatusReply<'a> {
    ok: bool,
    status: Option<StatusJson<'a>>,
    extra: Value,
}

impl UserCommandJson {
    fn new(c: &UserCommand) -> Self {
        Self {
            vx: c.vx_m_s,
            vy: c.vy_m_s,
            yaw_rate: c.yaw_rate_rad_s,
        }
    }
}

fn status_json(s: &StatusSnapshot) -> StatusJson<'_> {
    StatusJson {
        time_ns: s.time_ns,
        mode: mode_name(s.mode),
        last_fault_code: s.last_fault_code,
        active_skill: (s.active_skill != NATIVE_SKILL_INDEX).then_some(s.active_skill),
        user_command: UserCommandJson::new(&s.user_command),
        tasks: s.tasks[..usize::from(s.task_count).min(MAX_TASKS)]
            .iter()
            .map(|t| TaskJson {
                name: t.name,
                releases: t.releases,
                misses: t.misses,
            })
            .collect(),
        skill_switches: s.skill_switches,
        telemetry_dropped: s.telemetry_dropped,
        link: s.link,
    }
}

fn to_line<T: Serialize>(value: &T) -> Result<String, String> {
    serde_json::to_string(value).map_err(|e| format!("internal error encoding the reply: {e}"))
}

/// Queue a request for the real-time loop.
fn enqueue(shared: &Shared, ticket: u64, request: OperatorRequest) -> Result<(), String> {
    shared.requests.try_send((ticket, request)).map_err(|e| match e {
        TrySendError::Full(_) => format!(
            "request queue full ({REQUEST_QUEUE_LEN} pending): the real-time loop is not taking requests"
        ),
        TrySendError::Disconnected(_) => "the runtime has stopped taking requests".to_string(),
    })
}

/// The supervisor's verdict on mode request `ticket`, polled until the ack timeout (an
/// `estop` is also answered by any later `estop` applied).
fn wait_mode_result(
    shared: &Shared,
    ticket: u64,
    estop: bool,
) -> Option<Result<(), TransitionRefused>> {
    let until = Instant::now() + shared.handlers.mode_ack_timeout;
    loop {
        if estop && shared.estop.applied.load(Ordering::Acquire) >= ticket {
            return Some(Ok(()));
        }
        let found = shared
            .mode_results
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .iter()
            .flatten()
            .find(|(t, _)| *t == ticket)
            .map(|&(_, result)| result);
        if found.is_some() {
            return found;
        }
        if Instant::now() >= until || shared.stop.load(Ordering::Acquire) {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The reply (without newline) to one request line, or the error message.
fn handle_request(line: &[u8], shared: &Shared) -> Result<String, String> {
    match parse_request(line, &shared.handlers.user_command_limits)? {
        Request::Status => {
            let snapshot = *shared
                .status
                .latest
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            let extra = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                (shared.handlers.status_extra)()
            }))
            .unwrap_or_else(|_| json!({"error": "the status_extra handler panicked"}));
            to_line(&StatusReply {
                ok: true,
                status: snapshot.as_ref().map(status_json),
                extra,
            })
        }
        Request::Mode(mode) => {
            // 0 is kept for user commands; 64-bit tickets never wrap.
            let ticket = shared.next_ticket.fetch_add(1, Ordering::Relaxed).max(1);
            let estop = mode == Mode::Damping;
            if estop {
                if !shared.estop.port_alive.load(Ordering::Acquire) {
                    return Err("the runtime has stopped taking requests".to_string());
                }
                shared.estop.requested.fetch_max(ticket, Ordering::Release);
            } else {
                enqueue(shared, ticket, OperatorRequest::Mode(mode))?;
            }
            let name = mode_name(mode);
            match wait_mode_result(shared, ticket, estop) {
                Some(Ok(())) => Ok(
                    json!({"ok": true, "queued": "mode", "mode": name, "applied": true})
                        .to_string(),
                ),
                Some(Err(refused)) => Err(format!("supervisor refused \"{name}\": {refused}")),
                None => Ok(
                    json!({"ok": true, "queued": "mode", "mode": name, "applied": null})
                        .to_string(),
                ),
            }
        }
        Request::UserCommand(command) => {
            enqueue(shared, 0, OperatorRequest::UserCommand(command))?;
            #[derive(Serialize)]
            struct Queued {
                ok: bool,
                queued: &'static str,
                user_command: UserCommandJson,
            }
            to_line(&Queued {
                ok: true,
                queued: "user_command",
                user_command: UserCommandJson::new(&command),
            })
        }
        Request::Swap { skill, path } => {
            let handler = &shared.handlers.on_swap;
            let outcome =
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| handler(&skill, &path)))
                    .unwrap_or_else(|_| Err(format!("swap of \"{skill}\": the handler panicked")));
            let value = outcome?;
            to_line(&json!({"ok": true, "swap": value}))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(line: &str) -> Result<Request, String> {
        parse_request(line.as_bytes(), &UserCommandLimits::DEFAULT)
    }

    #[test]
    fn requests_parse_to_exact_values() {
        assert_eq!(parse(r#"{"cmd":"status"}"#), Ok(Request::Status));
        assert_eq!(
            parse(r#"{"cmd":"estop"}"#),
            Ok(Request::Mode(Mode::Damping))
        );
        assert_eq!(
            parse(r#"{"mode":"stand_up","cmd":"mode"}"#),
            Ok(Request::Mode(Mode::StandUp))
        );
        assert_eq!(
            parse(r#"{"cmd":"user_command","vx":-2.0,"vy":0.25,"yaw_rate":2}"#),
            Ok(Request::UserCommand(UserCommand {
                vx_m_s: -2.0,
                vy_m_s: 0.25,
                yaw_rate_rad_s: 2.0
            }))
        );
        assert_eq!(
            parse(r#"{"cmd":"swap","skill":"dribble_1","path":"/p/d1"}"#),
            Ok(Request::Swap {
                skill: "dribble_1".into(),
                path: PathBuf::from("/p/d1")
            })
        );
    }

    #[test]
    fn set_tasks_copies_the_schedulers_counts() {
        use crate::schedule::{BASE_TICK_NS, dribble_tasks};
        use dribble_hal::clock::VirtualClock;
        let mut sched = Scheduler::new(&dribble_tasks(0, 0, 0, 0, 0), BASE_TICK_NS).unwrap();
        let mut clock = VirtualClock::new(0, |_, _| {});
        for _ in 0..51 {
            let tick = sched.next_tick(&mut clock);
            for r in &tick.releases {
                // Every skill job is late by 1 ns.
                let late = u64::from(sched.tasks()[r.task].name == "skill");
                sched.complete(r, r.release_ns, r.deadline_ns + late);
            }
        }
        let mut snapshot = StatusSnapshot::EMPTY;
        snapshot.tasks[7] = TaskStatus {
            name: "stale",
            releases: 1,
            misses: 1,
        };
        snapshot.set_tasks(&sched);
        let rows: Vec<(&str, u64, u64)> = snapshot.tasks[..usize::from(snapshot.task_count)]
            .iter()
            .map(|t| (t.name, t.releases, t.misses))
            .collect();
        assert_eq!(
            rows,
            [
                ("io", 51, 0),
                ("estimator", 6, 0),
                ("skill", 6, 6),
                ("high_level", 2, 0),
                ("telemetry", 2, 0)
            ]
        );
        assert_eq!(snapshot.tasks[7], TaskStatus::EMPTY);
    }

    #[test]
    fn errors_name_what_is_wrong() {
        let err = |line: &str| parse(line).unwrap_err();
        assert_eq!(
            err(r#"{"cmd":"status""#),
            "malformed JSON: EOF while parsing an object at line 1 column 15"
        );
        assert_eq!(err("[1]"), "a request must be a JSON object, got [1]");
        let deep = format!("{}{}", "[".repeat(200), "]".repeat(200));
        assert_eq!(
            err(&deep),
            "malformed JSON: recursion limit exceeded at line 1 column 128"
        );
        assert_eq!(
            err(r#"{"mode":"x"}"#),
            format!("missing field \"cmd\" (one of {COMMANDS})")
        );
        assert_eq!(err(r#"{"cmd":7}"#), "field \"cmd\" must be a string, got 7");
        assert_eq!(
            err(r#"{"cmd":"reboot"}"#),
            format!("unknown command \"reboot\" (one of {COMMANDS})")
        );
        assert_eq!(
            err(r#"{"cmd":"mode","mode":"walk"}"#),
            format!("\"mode\": unknown mode \"walk\" (one of {MODE_NAMES})")
        );
        assert_eq!(err(r#"{"cmd":"mode"}"#), "\"mode\": missing field \"mode\"");
        assert_eq!(
            err(r#"{"cmd":"status","verbose":true}"#),
            "\"status\": unknown field \"verbose\" (it takes none)"
        );
        assert_eq!(
            err(r#"{"cmd":"user_command","vx":1,"vy":0,"yawrate":0}"#),
            "\"user_command\": unknown field \"yawrate\" (it takes \"vx\", \"vy\", \"yaw_rate\")"
        );
        assert_eq!(
            err(r#"{"cmd":"user_command","vx":2.5,"vy":0,"yaw_rate":0}"#),
            "\"user_command\": field \"vx\" = 2.5 m/s is outside [-2, 2]"
        );
        assert_eq!(
            err(r#"{"cmd":"user_command","vx":1,"vy":"0","yaw_rate":0}"#),
            "\"user_command\": field \"vy\" must be a number (m/s), got \"0\""
        );
        assert_eq!(
            err(r#"{"cmd":"user_command","vx":1,"vy":0}"#),
            "\"user_command\": missing field \"yaw_rate\" (rad/s)"
        );
        assert_eq!(
            err(r#"{"cmd":"user_command","vx":1e999,"vy":0,"yaw_rate":0}"#),
            "malformed JSON: number out of range at line 1 column 32"
        );
        assert_eq!(
            err(r#"{"cmd":"swap","skill":"","path":"/x"}"#),
            "\"swap\": field \"skill\" is empty"
        );
    }
}
