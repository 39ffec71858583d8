//! One module per subcommand.

pub mod check;
#[cfg(feature = "sim")]
pub mod eval;
pub mod export;
pub mod placeholders;
#[cfg(feature = "sim")]
pub mod plot;
#[cfg(feature = "sim")]
pub mod replay;
#[cfg(feature = "sim")]
pub mod run;
#[cfg(feature = "sim")]
pub mod sim;
#[cfg(feature = "sim")]
pub mod status;
pub mod teleop;
