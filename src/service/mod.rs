//! The service: wires configuration, CAN and the loop into the commands.

pub mod latency;
pub mod notify;
pub mod plot;
pub mod simulate;
pub mod trace;

use crate::config::ConfigError;
use crate::error::CliError;

/// A configuration error at the edge: 66 for a file that cannot be read,
/// 78 for one that is wrong.
pub fn config_error(e: ConfigError) -> CliError {
    if e.is_unreadable() { CliError::no_input(e.to_string()) } else { CliError::config(e.to_string()) }
}
