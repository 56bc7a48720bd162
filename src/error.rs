//! Typed errors of the brickcast library.
//!
//! Every error names what the user must look at: the file, the grid and the
//! field where that applies. The binary prints the chain with `anyhow` and
//! exits non-zero; under MPI the failing rank aborts the whole job.

use std::path::PathBuf;

/// Errors raised while opening, reading or rendering a dataset.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: no such file")]
    MissingFile { path: PathBuf },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error("{path}: grid {grid}: {message}")]
    Grid { path: PathBuf, grid: String, message: String },
    #[error("unknown field '{field}' in {dataset} (available: {available})")]
    UnknownField { dataset: String, field: String, available: String },
    #[error("{path}: grid {grid}, field '{field}': {message}")]
    Read { path: PathBuf, grid: String, field: String, message: String },
    #[error("invalid setting: {0}")]
    Invalid(String),
    #[error("communication failure: {0}")]
    Comm(String),
    #[error("{0}")]
    Message(String),
    /// The frame was asked to stop ([`crate::interrupt`]).
    #[error("interrupted")]
    Interrupted,
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
}

/// Library result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for an invalid user setting.
    pub fn invalid(msg: impl Into<String>) -> Self {
        Error::Invalid(msg.into())
    }

    /// A read of one field of one grid failed (what every frontend reports).
    pub fn read(path: &std::path::Path, grid: &str, field: &str, message: String) -> Self {
        Error::Read { path: path.to_path_buf(), grid: grid.to_string(), field: field.to_string(), message }
    }
}

/// How much of a value a message echoes.
const ECHO_CHARS: usize = 60;

/// `s` cut to [`ECHO_CHARS`] characters, for a message that quotes a
/// value as given (a flag's, or a scene file's).
pub fn echo(s: &str) -> String {
    if s.chars().count() <= ECHO_CHARS {
        s.to_string()
    } else {
        format!("{}... ({} characters)", s.chars().take(ECHO_CHARS).collect::<String>(), s.chars().count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echo_cuts_long_values_by_characters() {
        let sixty = "é".repeat(60);
        assert_eq!(echo(&sixty), sixty);
        assert_eq!(echo(&format!("{sixty}x")), format!("{sixty}... (61 characters)"));
    }
}
