//! Why training stopped, one variant per cause, each naming what failed
//! and where.

use std::path::PathBuf;

use crate::env::EnvError;
use crate::error::{Blame, InputError};
use crate::learn::agent::Losses;
use crate::policy::file::PolicyError;

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// Bad configuration, or a file that cannot be read, written or parsed
    /// (a corrupt checkpoint included): the user's to fix.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Policy file trouble.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A tensor operation failed.
    #[error("tensor error: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A value could not be encoded as JSON for the file at `path`.
    #[error("cannot encode {what} as JSON for {path}: {source}")]
    Json {
        /// What was being encoded.
        what: &'static str,
        /// The file it was meant for.
        path: PathBuf,
        /// The encoder's error.
        source: serde_json::Error,
    },
    /// The thread pool that steps the environments could not start.
    #[error("cannot start {threads} environment threads: {source}")]
    ThreadPool {
        /// The threads asked for.
        threads: usize,
        /// Rayon's error.
        source: rayon::ThreadPoolBuildError,
    },
    /// A loss became NaN or infinite.
    #[error("training diverged: non-finite loss after {updates} updates: {losses:?}")]
    Diverged {
        /// Updates made when it was noticed.
        updates: u64,
        /// The offending losses.
        losses: Losses,
    },
}

impl Blame for LearnError {
    fn is_input(&self) -> bool {
        match self {
            LearnError::Input(e) => e.is_input(),
            LearnError::Policy(p) => p.is_input(),
            _ => false,
        }
    }
}
