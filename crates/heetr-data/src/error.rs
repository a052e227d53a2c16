//! One error type for the episode store. Every variant names the file it is about, so a user
//! staring at a dataset of ten thousand episodes knows which one to look at.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// An OS error on a file; its kind (`StorageFull` for a full disk) is kept in `error`. The
    /// message holds the OS's text, so `error` is not also a `source` (a chain printed with
    /// anyhow's `{:#}` would say it twice).
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a readable MCAP file ({reason})")]
    Mcap { path: PathBuf, reason: String },
    #[error("{path}: no `heetr.episode` metadata record; this MCAP file was not written by HEETR (or was written by a tool that dropped metadata)")]
    MissingMetadata { path: PathBuf },
    #[error("{path}: metadata field `{field}`: {reason}")]
    BadMetadata {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{path}: episode schema version {found} is newer than this build understands ({supported}); upgrade heetr")]
    SchemaVersion {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    #[error("{path}: presence flag `has.{modality}` says {flag} but the file holds {count} message(s) on {topic}; the flags and the data disagree, so neither can be trusted")]
    LyingFlag {
        path: PathBuf,
        modality: &'static str,
        flag: bool,
        topic: String,
        count: u64,
    },
    #[error("{path}: {topic} has {found} messages but the episode has {expected} steps")]
    StepCount {
        path: PathBuf,
        topic: String,
        expected: u64,
        found: u64,
    },
    #[error("{path}: {topic} at step {step}: {reason}")]
    BadMessage {
        path: PathBuf,
        topic: String,
        step: u64,
        reason: String,
    },
    #[error("{path}: {reason}")]
    BadStep { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Dataset { path: PathBuf, reason: String },
    #[error("{0}")]
    Invalid(String),
    /// Another writer holds the dataset directory ([`crate::DatasetLock`]).
    #[error("{} is in use by another writer: {holder}; wait for it to finish (or stop it), or use another directory", .dir.display())]
    Locked { dir: PathBuf, holder: String },
}

impl DataError {
    pub(crate) fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        DataError::Io {
            path: path.into(),
            error,
        }
    }
    /// An error of the MCAP writer: its I/O errors stay I/O errors (with their kind and the OS's
    /// message: "No space left on device"), the rest say what was wrong with the MCAP data.
    pub(crate) fn mcap_write(path: impl Into<PathBuf>, err: mcap::McapError) -> Self {
        match err {
            mcap::McapError::Io(error) => DataError::io(path, error),
            e => DataError::mcap(path, e),
        }
    }
    /// The OS error's kind, for an I/O error.
    pub fn io_kind(&self) -> Option<std::io::ErrorKind> {
        match self {
            DataError::Io { error, .. } => Some(error.kind()),
            _ => None,
        }
    }
    pub(crate) fn mcap(path: impl Into<PathBuf>, err: impl std::fmt::Display) -> Self {
        DataError::Mcap {
            path: path.into(),
            reason: err.to_string(),
        }
    }
    pub(crate) fn meta(path: impl Into<PathBuf>, field: &str, reason: impl Into<String>) -> Self {
        DataError::BadMetadata {
            path: path.into(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

pub type Result<T, E = DataError> = std::result::Result<T, E>;
