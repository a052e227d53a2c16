//! heetr-collect: makes episodes. Expert rollouts through env servers (`heetr collect metaworld |
//! robosuite`, [`collect`]) and imports of other formats (`heetr import robomimic`,
//! [`import_robomimic`]; `heetr import rosbag`, [`import_rosbag`]; ...), written by heetr-data's
//! `EpisodeWriter` and indexed like any dataset; and the way back, `heetr export lerobot`
//! ([`export_lerobot`]).
//! It knows nothing of models or of the command line: settings come in as plain structs,
//! progress goes out through [`Progress`], and errors are [`CollectError`]s whose messages name
//! the `heetr` flags to change.
//!
//! Determinism: episode `i` of a task is variation `i` of the chosen split (a frozen Meta-World
//! `rand_vec`, or a seeded robosuite reset; see docs/ENV_PROTOCOL.md) with action noise from a
//! ChaCha stream seeded by (`seed`, task, i). The set of episodes a command makes does not depend
//! on `workers`: with `only_successful` the kept episodes are the first N successful attempts in
//! index order.
//!
//! Resume: rerunning the same command skips episodes whose file opens and whose metadata matches
//! the command; failed attempts under `only_successful` leave a marker in `.collect/` so they
//! are not rolled out again. Import resumes the same way (docs/IMPORT.md).

mod dispatch;
mod episode;
mod error;
mod lerobot;
mod lerobot_export;
mod output;
mod plan;
mod resume;
mod robomimic;
mod rollout;
mod rosbag;
mod run;
mod seed;
mod settings;
mod streamed;
mod suite;
mod summary;
#[cfg(test)]
mod tests;
mod video;

pub use error::{CollectError, Result};
pub use lerobot::{import_lerobot, LerobotSpec};
pub use lerobot_export::{export_lerobot, ExportSummary, LerobotExportSpec};
pub use robomimic::{import_robomimic, ImportSpec};
pub use rosbag::{import_rosbag, CameraMap, Mapping, RosbagSpec, VectorMap};
pub use run::{collect, index};
pub use settings::{parse_modalities, CollectSpec, Preset};
pub use suite::Suite;
pub use summary::{DatasetSummary, ImportSummary, StreamSummary, Summary, TaskSummary};
pub use video::{import_video, VideoSpec, VIDEO_EXTENSIONS};

/// What a collection or an import reports while it runs (the CLI draws a progress bar). Every
/// method does nothing by default; `()` reports nowhere.
pub trait Progress: Sync {
    /// The work ahead: `total` episodes (or demos) in all, ones already on disk included.
    fn start(&self, _total: u64) {}
    /// `n` more are done: written now, or found on disk by a rerun.
    fn advance(&self, _n: u64) {}
    /// A short status for the bar: `success 3/5`, `1200 steps`.
    fn status(&self, _text: &str) {}
    /// The rollouts or writes are over (called before the summary comes back).
    fn finish(&self) {}
    /// Something the user should know that does not stop the run.
    fn warning(&self, _text: &str) {}
    /// Has the user asked the run to stop (the CLI: SIGINT, SIGTERM)? Asked before every episode
    /// and every step: the episodes in flight are dropped (their temp files removed), nothing
    /// more is started, and the run ends with [`CollectError::Stopped`] (what is on disk is
    /// whole and a rerun resumes). An importer that cannot stop should never be handed a
    /// `Progress` that says yes.
    fn should_stop(&self) -> bool {
        false
    }
}

impl Progress for () {}
