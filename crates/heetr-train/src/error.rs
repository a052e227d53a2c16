//! Errors of heetr-train. Each names what the user has to change.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can stop a training run.
#[derive(Debug, Error)]
pub enum TrainError {
    /// A config value is wrong: `field` is the TOML path (`datasets[1] "md".losses.action`).
    #[error("config {field}: {msg}")]
    Config {
        /// Where.
        field: String,
        /// What is wrong and what to do.
        msg: String,
    },
    /// The data store reported a problem.
    #[error(transparent)]
    Data(#[from] heetr_data::DataError),
    /// The model reported a problem (bad checkpoint, shapes).
    #[error(transparent)]
    Model(#[from] heetr_core::HeetrError),
    /// A loss became NaN or infinite; the run stopped before applying the step.
    #[error("{0}")]
    NonFinite(String),
    /// Stopped on request (a signal) after checkpointing.
    #[error("stopped at step {step} on request; checkpoint {}; the same command with --resume continues from it", checkpoint.display())]
    Interrupted {
        /// Steps done.
        step: u64,
        /// The checkpoint written there.
        checkpoint: std::path::PathBuf,
    },
    /// The run directory is not in the expected state.
    #[error("run directory {path}: {msg}")]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The mixture suggester's inputs or solver (`heetr data mixture`).
    #[error("mixture: {0}")]
    Mixture(String),
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

impl TrainError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| TrainError::Io { path, source }
    }
}

/// Result alias.
pub type Result<T> = std::result::Result<T, TrainError>;
