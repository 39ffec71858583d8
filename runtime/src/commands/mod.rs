//! One module per subcommand.

pub mod check;
#[cfg(feature = "sim")]
pub mod eval;
pub mod placeholders;
#[cfg(feature = "sim")]
pub mod replay;
#[cfg(feature = "sim")]
pub mod run;
#[cfg(feature = "sim")]
pub mod sim;
