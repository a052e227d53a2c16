use std::path::PathBuf;

/// Everything that can go wrong talking to an env server. Messages name the cause and the fix;
/// errors that involve the server process carry the tail of its stderr.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(
        "no Python env for the env server: looked for {}; run scripts/setup_python.sh in the repository \
         (it creates .venv), or pass --python PATH / set HEETR_PYTHON",
        fmt_paths(.searched)
    )]
    PythonNotFound { searched: Vec<PathBuf> },

    #[error("Python interpreter {path} (from {origin}) does not exist; fix the path or run scripts/setup_python.sh")]
    PythonMissing { path: PathBuf, origin: String },

    #[error("cannot start `{} -m {module}`: {source}", .python.display())]
    Spawn {
        python: PathBuf,
        module: String,
        source: std::io::Error,
    },

    #[error("env server died during `{op}` ({status}){}", tail(.stderr))]
    ServerDied {
        op: String,
        status: String,
        stderr: String,
    },

    #[error("env server did not answer `{op}` within {secs:.0} s; it was killed{}", tail(.stderr))]
    Timeout {
        op: String,
        secs: f64,
        stderr: String,
    },

    #[error("env server protocol error during `{op}`: {message}{}", tail(.stderr))]
    Protocol {
        op: String,
        message: String,
        stderr: String,
    },

    #[error("env server speaks protocol {got}, this client speaks {expected}; update python/ and the heetr binary together")]
    Version { expected: u64, got: u64 },

    /// The server answered with an error reply (`kind` as in docs/ENV_PROTOCOL.md).
    #[error("env server rejected `{op}`: {message} [{kind}]")]
    Server {
        op: String,
        kind: String,
        message: String,
    },

    #[error("env server was already closed or failed; start a new one")]
    Closed,
}

impl EnvError {
    /// The server-side error kind (`unknown_task`, `gl_error`, ...) when the server replied with one.
    pub fn server_kind(&self) -> Option<&str> {
        match self {
            EnvError::Server { kind, .. } => Some(kind),
            _ => None,
        }
    }
}

fn tail(stderr: &str) -> String {
    let s = stderr.trim_end();
    if s.is_empty() {
        String::new()
    } else {
        format!("; server stderr (last lines):\n{s}")
    }
}

fn fmt_paths(p: &[PathBuf]) -> String {
    if p.is_empty() {
        return "nothing (no repository found above the current directory or the executable)"
            .into();
    }
    p.iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

pub type Result<T, E = EnvError> = std::result::Result<T, E>;
