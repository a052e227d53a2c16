#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A user mistake: a bad path, a checkpoint that does not fit the task.
    #[error("{0}")]
    Input(String),
    #[error("env server: {0}")]
    Env(String),
    #[error("model: {0}")]
    Model(String),
    #[error("{0}")]
    Data(#[from] heetr_data::DataError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T, E = EvalError> = std::result::Result<T, E>;
