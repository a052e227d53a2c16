//! HEETR sweeps: a TOML grid expanded into jobs (one pretraining, or one training + eval cell),
//! done markers that make every launch idempotent, a local launcher (K jobs at a time) and a
//! Slurm launcher (one `sbatch --array` per stage, no watcher process), and the aggregation
//! into per task x demos x method means and standard deviations over seeds.

pub mod aggregate;
mod error;
pub mod paired;
pub mod plot;
pub mod run;
pub mod slurm;
pub mod spec;

pub use error::{Result, SweepError};
pub use run::{job_state, run_job, run_local, select, JobState, LocalOutcome, Outcome};
pub use spec::{Job, JobKind, Spec};

use std::path::Path;

/// heetr-data's atomic write (temp file, fsync, rename), creating the parent directory first.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(SweepError::io(dir))?;
    }
    Ok(heetr_data::write_atomic(path, bytes)?)
}
