//! `dribble-rt teleop --control-socket PATH`: drive a running daemon from the keyboard through
//! its control socket (line-delimited JSON, see `dribble_runtime::control`).
//!
//! On a terminal, keys act at once (the terminal is put in non-canonical mode without echo
//! and restored on exit); from a pipe, every character read is a key, so scripts and tests can
//! send key sequences.

use std::io::{BufRead, BufReader, IsTerminal, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dribble-rt teleop`.
#[derive(clap::Args)]
pub struct TeleopArgs {
    /// The daemon's control socket (`run --control-socket PATH`).
    #[arg(long)]
    pub control_socket: PathBuf,
    /// Change of vx or vy per key press, m/s.
    #[arg(long, default_value_t = 0.1)]
    pub step: f32,
    /// Change of the yaw rate per key press, rad/s.
    #[arg(long, default_value_t = 0.2)]
    pub yaw_step: f32,
}

/// The key map, as shown at start.
pub const KEYS: &str = "w/s: vx +/-   a/d: vy +/-   q/e: yaw rate +/-   0: command zero\n\
     t: stand up   r: run (skills)   p: passive   b: damp   space: E-STOP   i: status   x: quit";

/// The user command being built (the target velocity: the ball's for the high-level policy).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Command {
    vx_m_s: f32,
    vy_m_s: f32,
    yaw_rate_rad_s: f32,
}

/// What one key asks of the daemon.
#[derive(Debug, PartialEq)]
enum Action {
    Send(String),
    Quit,
    Ignore,
}

fn command_request(c: &Command) -> String {
    format!(
        "{{\"cmd\":\"user_command\",\"vx\":{},\"vy\":{},\"yaw_rate\":{}}}",
        c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s
    )
}

fn mode_request(mode: &str) -> String {
    format!("{{\"cmd\":\"mode\",\"mode\":\"{mode}\"}}")
}

/// Round to the key step's resolution, so repeated presses give 0.3, not 0.30000001.
fn stepped(v: f32, delta: f32) -> f32 {
    ((v + delta) * 1000.0).round() / 1000.0
}

/// Apply `key` to `command`; the request to send.
fn action(key: u8, command: &mut Command, step: f32, yaw_step: f32) -> Action {
    let c = command;
    match key {
        b'w' => c.vx_m_s = stepped(c.vx_m_s, step),
        b's' => c.vx_m_s = stepped(c.vx_m_s, -step),
        b'a' => c.vy_m_s = stepped(c.vy_m_s, step),
        b'd' => c.vy_m_s = stepped(c.vy_m_s, -step),
        b'q' => c.yaw_rate_rad_s = stepped(c.yaw_rate_rad_s, yaw_step),
        b'e' => c.yaw_rate_rad_s = stepped(c.yaw_rate_rad_s, -yaw_step),
        b'0' => *c = Command::default(),
        b't' => return Action::Send(mode_request("stand_up")),
        b'r' => return Action::Send(mode_request("running")),
        b'p' => return Action::Send(mode_request("passive")),
        b'b' => return Action::Send(mode_request("damping")),
        b' ' => return Action::Send("{\"cmd\":\"estop\"}".into()),
        b'i' => return Action::Send("{\"cmd\":\"status\"}".into()),
        b'x' | 3 | 4 => return Action::Quit,
        _ => return Action::Ignore,
    }
    Action::Send(command_request(c))
}

/// The terminal in non-canonical, no-echo mode while this lives.
struct RawTerminal {
    saved: libc::termios,
}

impl RawTerminal {
    fn enter() -> Option<Self> {
        // SAFETY: tcgetattr/tcsetattr on stdin with a valid termios struct.
        unsafe {
            let mut saved: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(libc::STDIN_FILENO, &mut saved) != 0 {
                return None;
            }
            let mut raw = saved;
            raw.c_lflag &= !(libc::ICANON | libc::ECHO | libc::ISIG);
            raw.c_cc[libc::VMIN] = 1;
            raw.c_cc[libc::VTIME] = 0;
            (libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &raw) == 0)
                .then_some(Self { saved })
        }
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        // SAFETY: restores the attributes read in `enter`.
        unsafe {
            libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &self.saved);
        }
    }
}

/// A one-line summary of the daemon's reply.
fn describe(reply: &str) -> String {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(reply) else {
        return format!("reply: {reply}");
    };
    if v["ok"] != true {
        return format!("refused: {}", v["error"].as_str().unwrap_or(reply));
    }
    let s = &v["status"];
    if s.is_object() {
        return format!(
            "status: t {:.1} s, mode {}, skill {}, command {}",
            s["time_ns"].as_f64().unwrap_or(0.0) / 1e9,
            s["mode"],
            s["active_skill"],
            s["user_command"]
        );
    }
    match v["queued"].as_str() {
        Some("mode") => format!("mode {} applied: {}", v["mode"], v["applied"]),
        Some(q) => format!("{q} queued"),
        None => "ok".into(),
    }
}

/// Read keys, send requests, print replies.
pub fn run(args: TeleopArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let socket = &args.control_socket;
    let stream = UnixStream::connect(socket).map_err(|e| {
        format!(
            "{}: cannot connect ({e}); start the daemon with `dribble-rt run --control-socket {}`",
            socket.display(),
            socket.display()
        )
    })?;
    let mut replies = BufReader::new(stream.try_clone()?);
    let mut requests = stream;
    let raw = std::io::stdin()
        .is_terminal()
        .then(RawTerminal::enter)
        .flatten();
    // In raw mode a newline does not return the carriage.
    let eol = if raw.is_some() { "\r\n" } else { "\n" };
    print!("{}{eol}", KEYS.replace('\n', eol));
    let mut command = Command::default();
    let mut stdin = std::io::stdin().lock();
    let mut key = [0u8; 1];
    let mut reply = String::new();
    while stdin.read(&mut key)? == 1 {
        let request = match action(key[0], &mut command, args.step, args.yaw_step) {
            Action::Quit => break,
            Action::Ignore => continue,
            Action::Send(r) => r,
        };
        writeln!(requests, "{request}")?;
        reply.clear();
        if replies.read_line(&mut reply)? == 0 {
            return Err(format!("{}: the daemon closed the connection", socket.display()).into());
        }
        let c = command;
        print!(
            "vx {:+.2} vy {:+.2} yaw {:+.2}  {}{eol}",
            c.vx_m_s,
            c.vy_m_s,
            c.yaw_rate_rad_s,
            describe(reply.trim_end())
        );
        std::io::stdout().flush()?;
    }
    drop(raw);
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_build_the_command_and_the_mode_requests() {
        let mut c = Command::default();
        for k in *b"wwwdq" {
            action(k, &mut c, 0.1, 0.2);
        }
        assert_eq!(
            c,
            Command {
                vx_m_s: 0.3,
                vy_m_s: -0.1,
                yaw_rate_rad_s: 0.2
            }
        );
        assert_eq!(
            action(b'e', &mut c, 0.1, 0.2),
            Action::Send(r#"{"cmd":"user_command","vx":0.3,"vy":-0.1,"yaw_rate":0}"#.into())
        );
        assert_eq!(
            action(b' ', &mut c, 0.1, 0.2),
            Action::Send(r#"{"cmd":"estop"}"#.into())
        );
        assert_eq!(
            action(b't', &mut c, 0.1, 0.2),
            Action::Send(r#"{"cmd":"mode","mode":"stand_up"}"#.into())
        );
        assert_eq!(action(b'x', &mut c, 0.1, 0.2), Action::Quit);
        assert_eq!(action(b'\n', &mut c, 0.1, 0.2), Action::Ignore);
    }
}
