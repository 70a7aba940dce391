//! CLI errors and their exit codes (DESIGN.md): 1 for a processing failure, 2 for bad
//! usage or unreadable input. Each prints one line on stderr.

use std::fmt;

/// A failure of one command, with the exit status it maps to.
#[derive(Debug)]
pub enum CliError {
    /// Bad usage or unreadable input: exit status 2.
    Usage(String),
    /// The processing itself failed (e.g. registration did not converge): exit status 1.
    Processing(String),
}

impl CliError {
    /// The process exit status of this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Usage(_) => 2,
            CliError::Processing(_) => 1,
        }
    }

    /// Wraps an input-side `imaging` error (unreadable or invalid input: status 2).
    pub fn input(context: &str, e: impl fmt::Display) -> Self {
        CliError::Usage(format!("{context}: {e}"))
    }

    /// Wraps a processing error (status 1).
    pub fn processing(context: &str, e: impl fmt::Display) -> Self {
        CliError::Processing(format!("{context}: {e}"))
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Usage(m) | CliError::Processing(m) => f.write_str(m),
        }
    }
}

/// Result alias of the CLI.
pub type CliResult<T> = Result<T, CliError>;
