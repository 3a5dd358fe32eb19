//! Error types of the library. Bad input from the outside world (a file, a
//! flag, a sensor value) is an [`InputError`]: the binary maps it to exit code 2.
//! Other library errors say whether they are bad input through [`Blame`];
//! [`crate::is_input_error`] asks any of them.

use std::path::PathBuf;

/// Something the user gave us is wrong: says what and where.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A TOML or JSON document is malformed or has a bad field. The message
    /// carries line, column and field from the parser.
    #[error("{path}: {message}")]
    Parse {
        /// The file (or `<string>` for in-memory documents).
        path: PathBuf,
        /// What the parser said, with line and field.
        message: String,
    },
    /// A value is outside what it may be.
    #[error("invalid {what}: {why}")]
    Invalid {
        /// The flag, field or value in question.
        what: String,
        /// Why it is rejected.
        why: String,
    },
}

impl InputError {
    /// Shorthand for [`InputError::Invalid`].
    pub fn invalid(what: impl Into<String>, why: impl Into<String>) -> Self {
        InputError::Invalid {
            what: what.into(),
            why: why.into(),
        }
    }
}

/// Whose fault an error is: the user's (bad input, exit code 2) or not.
pub trait Blame {
    /// True when the user can fix it by changing a flag or a file.
    fn is_input(&self) -> bool;
}

impl Blame for InputError {
    fn is_input(&self) -> bool {
        true
    }
}
