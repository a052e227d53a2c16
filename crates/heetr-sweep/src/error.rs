use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("sweep spec: {0}")]
    Spec(String),
    #[error("{path}: {msg}")]
    Parse { path: PathBuf, msg: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("no job {0:?} in this sweep (use a cell id from `heetr sweep status`, or an index)")]
    NoSuchJob(String),
    #[error("{0}")]
    Launch(String),
    #[error(transparent)]
    Data(#[from] heetr_data::DataError),
}

impl SweepError {
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
        move |source| SweepError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

pub type Result<T> = std::result::Result<T, SweepError>;
