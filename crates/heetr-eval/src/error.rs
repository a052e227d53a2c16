#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A user mistake: a bad path, a checkpoint that does not fit the task.
    #[error("{0}")]
    Input(String),
    /// The env server failed (its message names the cause); the episode's server is dropped.
    #[error("env server: {0}")]
    Env(heetr_env::EnvError),
    #[error("env server: the server sent no expert action")]
    NoExpertAction,
    /// The policy refused an input (a shape its config does not take).
    #[error("model: {0}")]
    Model(heetr_core::HeetrError),
    #[error("model: {}: {error}", .dir.display())]
    Load {
        dir: std::path::PathBuf,
        error: heetr_core::HeetrError,
    },
    #[error("{0}")]
    Data(#[from] heetr_data::DataError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

// By hand, not `#[from]`: the message already holds the server's (a source would print it twice).
impl From<heetr_env::EnvError> for EvalError {
    fn from(e: heetr_env::EnvError) -> Self {
        EvalError::Env(e)
    }
}

pub type Result<T, E = EvalError> = std::result::Result<T, E>;
