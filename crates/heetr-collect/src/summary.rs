use std::path::PathBuf;

use heetr_env::robomimic::CameraShape;

use crate::error::CollectError;

/// What a collection did, per dataset and task (the CLI prints it).
#[derive(Debug)]
pub struct Summary {
    pub datasets: Vec<DatasetSummary>,
    /// Actions sent to the simulators by this run (resumed episodes cost none).
    pub steps_rolled: u64,
    /// Seconds from the start of the rollouts (all servers up) to the end.
    pub secs: f64,
    /// The first rollout that failed (later failures are logged); the episodes written before
    /// it stay valid. Datasets are not indexed then.
    pub error: Option<CollectError>,
    /// Tasks whose expert did not succeed often enough within the attempt cap (with
    /// `only_successful`), one line each: `ms/door-lock-v3: only 3 of 10 episodes succeeded
    /// within 50 attempts`.
    pub short: Vec<String>,
    /// The dataset directories' locks, held until the summary is dropped (so [`crate::index`]
    /// writes the manifests under them).
    pub(crate) locks: Vec<heetr_data::DatasetLock>,
}

/// One dataset directory of a collection.
#[derive(Debug, Clone)]
pub struct DatasetSummary {
    pub name: String,
    pub dir: PathBuf,
    pub tasks: Vec<TaskSummary>,
}

/// One task of a dataset.
#[derive(Debug, Clone, Default)]
pub struct TaskSummary {
    pub task: String,
    /// Episodes in the dataset now, `resumed` of them found on disk.
    pub kept: u32,
    pub resumed: u32,
    /// Rollouts (made now or found on disk) and how many of them succeeded.
    pub attempts: u32,
    pub successes: u32,
    /// Steps and file bytes of the kept episodes.
    pub steps_kept: u64,
    pub bytes: u64,
}

/// What an import did (the CLI prints it).
#[derive(Debug, Clone)]
pub struct ImportSummary {
    /// The dataset directory and how many episodes it holds now (other selections' included).
    pub out: PathBuf,
    pub episodes: usize,
    /// Demos of this selection found on disk, and demos imported now.
    pub already_there: usize,
    pub imported: usize,
    /// Demos selected in the file.
    pub selected: usize,
    pub task: String,
    /// The source file (canonical path) and its size in bytes.
    pub file: PathBuf,
    pub file_bytes: u64,
    /// Cameras kept.
    pub cameras: Vec<CameraShape>,
    /// Steps and bytes written now.
    pub steps: u64,
    pub bytes: u64,
    /// Seconds spent reading and writing the demos.
    pub secs: f64,
    /// What of the source the episodes do not hold.
    pub dropped: Vec<String>,
}

/// What a streamed import (`heetr import video`, `heetr import lerobot`) did (the CLI prints it).
#[derive(Debug, Clone)]
pub struct StreamSummary {
    /// The dataset directory and how many episodes it holds now.
    pub out: PathBuf,
    pub episodes: usize,
    /// Items (files, episodes) of this command found on disk, and imported now.
    pub already_there: usize,
    pub imported: usize,
    /// Items this command covers.
    pub selected: usize,
    /// The input directory (or first file).
    pub source: PathBuf,
    /// Episodes written now per task.
    pub tasks: Vec<(String, usize)>,
    /// Cameras written (after --size).
    pub cameras: Vec<CameraShape>,
    /// Steps (frames) and bytes written now, and the seconds reading and writing them took.
    pub steps: u64,
    pub bytes: u64,
    pub secs: f64,
    /// How the source's fields map onto the episode, and what is left out and why.
    pub mapped: Vec<String>,
    pub dropped: Vec<String>,
    /// One line per item that could not be read (the rest were imported): the CLI exits 2.
    pub failed: Vec<String>,
}
