//! One module per subcommand; `run`, `status` and `teleop` are the onboard daemon's, the rest
//! tools (and, with the `sim` feature, the simulator and the evaluation bench).

use dribble_hal::RobotKind;

pub mod check;
#[cfg(feature = "sim")]
pub mod eval;
pub mod export;
pub mod placeholders;
#[cfg(feature = "sim")]
pub mod plot;
#[cfg(feature = "sim")]
pub mod replay;
pub mod run;
#[cfg(feature = "sim")]
pub mod sim;
pub mod status;
pub mod teleop;

/// Parse `go2` / `go1` for clap.
pub fn parse_robot(name: &str) -> Result<RobotKind, String> {
    RobotKind::from_name(name).ok_or_else(|| format!("unknown robot '{name}' (go2, go1)"))
}
