//! The HEETR episode store.
//!
//! One episode is one MCAP file: `foxglove.RawImage` frames per camera, `/proprio` and `/action` as
//! float vectors, and a `heetr.episode` metadata record whose presence flags (`has.video`,
//! `has.proprio`, `has.action`) are cross-checked against the file's own message counts every time
//! it is opened. A dataset is a directory of episodes plus a `manifest.json` built from summaries
//! alone. The [`sampler`] draws fixed-length training windows with per-sample presence and
//! per-step padding masks. The on-disk layout is documented in `docs/FORMAT.md`.
//!
//! ```no_run
//! # fn main() -> Result<(), heetr_data::DataError> {
//! # let ds = heetr_data::Dataset::open("data/door-lock")?;
//! for ep in ds.episodes() {
//!     println!("{} {} steps", ep.file, ep.meta.num_steps);
//! }
//! # Ok(()) }
//! ```

mod error;
mod lock;
mod meta;
mod reader;
mod schema;
mod writer;

pub mod cache;
pub mod chart;
pub mod dataset;
pub mod fixtures;
pub mod preview;
pub mod sampler;
pub mod validate;

pub use cache::EpisodeCache;
pub use dataset::{file_safe, write_atomic, Dataset, Filter, ManifestEntry, ManifestState};
pub use error::{DataError, Result};
pub use lock::{DatasetLock, LockHolder, LOCK_FILE};
pub use meta::{
    CameraRole, CameraSpec, EpisodeInfo, EpisodeMeta, Modality, PolicyInfo, Presence, VectorSpec,
    SCHEMA_VERSION,
};
pub use reader::{EpisodeData, EpisodeReader, LowDim};
pub use schema::{
    camera_topic, float_vector_descriptor_set, goal_topic, FloatVector, ACTION_TOPIC,
    EPISODE_RECORD, FLOAT_VECTOR_SCHEMA, PROPRIO_TOPIC,
};
pub use writer::{EpisodeWriter, Step, CHUNK_SIZE};
