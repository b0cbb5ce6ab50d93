//! The error that reaches the command line: one readable line and the
//! documented exit status (SPEC.md "Exit status").

/// Exit statuses of SPEC.md (sysexits.h values).
pub mod exit {
    pub const OK: i32 = 0;
    pub const USAGE: i32 = 2;
    pub const DATA: i32 = 65;
    pub const NO_INPUT: i32 = 66;
    pub const SOFTWARE: i32 = 70;
    pub const IO: i32 = 74;
    pub const CONFIG: i32 = 78;
}

/// An error at the edge of the program: its message is the one line that
/// names the file, the line or key, and what is wrong.
#[derive(Debug)]
pub struct CliError {
    pub status: i32,
    pub message: String,
}

impl CliError {
    pub fn new(status: i32, message: impl Into<String>) -> Self {
        CliError { status, message: message.into() }
    }
    pub fn usage(message: impl Into<String>) -> Self {
        CliError::new(exit::USAGE, message)
    }
    pub fn data(message: impl Into<String>) -> Self {
        CliError::new(exit::DATA, message)
    }
    pub fn no_input(message: impl Into<String>) -> Self {
        CliError::new(exit::NO_INPUT, message)
    }
    pub fn config(message: impl Into<String>) -> Self {
        CliError::new(exit::CONFIG, message)
    }
    pub fn io(message: impl Into<String>) -> Self {
        CliError::new(exit::IO, message)
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for CliError {}

impl From<crate::model::profile::ProfileError> for CliError {
    fn from(e: crate::model::profile::ProfileError) -> Self {
        use crate::model::profile::ProfileError;
        let status = match &e {
            ProfileError::Unreadable { .. } => exit::NO_INPUT,
            ProfileError::Malformed { .. } => exit::DATA,
            ProfileError::UnknownScenario(_) => exit::USAGE,
        };
        CliError::new(status, e.to_string())
    }
}
