use std::path::PathBuf;

use heetr_data::DataError;
use heetr_env::robomimic::RobomimicError;
use heetr_env::EnvError;

/// Everything that stops a collection or an import. Messages name the cause and the fix (the
/// `heetr` flag to change, where there is one). The variants that say what was being done
/// (`StartServer`, `Episode`, `Index`, ...) wrap the failure as their `source`, so printing the
/// chain (anyhow's `{:#}`) reads "what was being done: why it failed".
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// A bad setting, or a request that the files already on disk do not allow.
    #[error("{0}")]
    Input(String),

    #[error("unknown {suite} task `{task}`; known tasks: {known}")]
    UnknownTask {
        suite: &'static str,
        task: String,
        known: String,
    },

    #[error("unknown benchmark `{name}`; use one of {known}")]
    UnknownBenchmark { name: String, known: String },

    /// A directory or file that cannot be created, written, resolved or listed; `what` says which.
    #[error("{what}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },

    #[error("{} was collected with different settings ({fields} differ); rerun with the original flags or use a new --out", .path.display())]
    DifferentSettings { path: PathBuf, fields: String },

    #[error("{} is a failed episode but --only-successful is set; use a new --out", .path.display())]
    FailedEpisode { path: PathBuf },

    #[error("starting the env server")]
    StartServer(#[source] EnvError),

    #[error("starting the env servers")]
    StartServers(#[source] EnvError),

    #[error("checking --camera {cameras} on robosuite task {task}")]
    CameraCheck {
        cameras: String,
        task: String,
        #[source]
        source: Box<EnvError>,
    },

    #[error("the server sent no expert action")]
    NoExpertAction,

    /// One rollout failed; the episodes written before it stay valid.
    #[error("collecting {task} episode {attempt} (variation {attempt} of split {split}) into {}; episodes already written stay valid, rerun to resume", .dir.display())]
    Episode {
        task: String,
        attempt: u64,
        split: &'static str,
        dir: PathBuf,
        #[source]
        source: Box<CollectError>,
    },

    #[error("indexing {}", .dir.display())]
    Index {
        dir: PathBuf,
        #[source]
        source: DataError,
    },

    #[error("{} was imported from {} {demo} with other settings ({fields} differ); pass --overwrite to import it again, or use a new --out", .path.display(), .file.display())]
    ImportedDifferently {
        path: PathBuf,
        file: PathBuf,
        demo: String,
        fields: String,
    },

    /// An import failed part way; the episodes written before it stay valid.
    #[error("importing {} into {}; episodes already written stay valid, rerun to resume", .file.display(), .out.display())]
    Import {
        file: PathBuf,
        out: PathBuf,
        #[source]
        source: Box<CollectError>,
    },

    #[error("the reader thread stopped")]
    ReaderStopped,

    /// [`crate::Progress::should_stop`] said yes: the episodes in flight were dropped, the ones
    /// on disk are whole. The CLI prints "stopped by SIGINT: " before it and exits 128 + signal.
    #[error("{written} of {total} episodes written ({now} by this run) into {dirs}; rerun the same command to resume")]
    Stopped {
        /// Episodes on disk now (found there or written by this run) of the `total` asked for.
        written: u64,
        total: u64,
        now: u64,
        /// The dataset directories, comma separated.
        dirs: String,
    },

    /// [`crate::Progress::should_stop`] said yes during `heetr export lerobot`: the writer was
    /// stopped, its hidden build directory removed, and `out` not created. A LeRobot dataset is
    /// written whole or not at all, so a rerun exports from the start.
    #[error("export abandoned after {exported} of {total} episodes; nothing was written to {} (the build directory {} was removed); rerun the same command to export from the start", .out.display(), .partial.display())]
    ExportStopped {
        exported: usize,
        total: usize,
        out: PathBuf,
        partial: PathBuf,
    },

    #[error("reader out of order: got demo #{got_demo} step {got_step}, expected #{want_demo} step {want_step}")]
    OutOfOrder {
        got_demo: usize,
        got_step: usize,
        want_demo: usize,
        want_step: usize,
    },

    #[error("writing {}", .path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: DataError,
    },

    #[error(transparent)]
    Env(#[from] EnvError),

    #[error(transparent)]
    Data(#[from] DataError),

    #[error(transparent)]
    Robomimic(#[from] RobomimicError),

    /// A streamed source reader (video, LeRobot, ROS 2 bag) failed or rejected its input.
    #[error(transparent)]
    Reader(#[from] heetr_env::reader::ReaderError),

    /// An episode on disk was imported from the same source item with other settings.
    #[error("{} was imported from {from} with other settings ({fields} differ); pass --overwrite to import it again, or use a new --out", .path.display())]
    ReimportDiffers {
        path: PathBuf,
        from: String,
        fields: String,
    },
}

pub type Result<T, E = CollectError> = std::result::Result<T, E>;

/// `Io { what, source }` for `map_err`.
pub(crate) fn io(what: String) -> impl FnOnce(std::io::Error) -> CollectError {
    move |source| CollectError::Io { what, source }
}

/// An error and its causes joined by ": ", as the `heetr` binary prints errors (anyhow's `{:#}`).
pub(crate) fn chain(err: &dyn std::error::Error) -> String {
    let mut s = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn context_variants_chain_their_cause() {
        let e = CollectError::Episode {
            task: "door-lock-v3".into(),
            attempt: 3,
            split: "train",
            dir: "data/x".into(),
            source: Box::new(CollectError::NoExpertAction),
        };
        assert_eq!(
            chain(&e),
            "collecting door-lock-v3 episode 3 (variation 3 of split train) into data/x; episodes \
             already written stay valid, rerun to resume: the server sent no expert action"
        );
    }
}
