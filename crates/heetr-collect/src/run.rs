//! `collect`: check the command, start the servers, plan, roll out; `index`: the manifests.

use std::path::Path;
use std::time::Instant;

use heetr_data::DatasetLock;
use heetr_env::{EnvClient, EnvPool, ServerConfig};

use crate::error::{CollectError, Result};
use crate::output::ensure_writable;
use crate::plan::{self, Plan};
use crate::settings::{checked_modalities, settings, CollectSpec, Settings};
use crate::suite::Suite;
use crate::summary::Summary;
use crate::{dispatch, Progress};

/// Roll the scripted experts out and write the episodes. Every check that needs no server comes
/// first. Each dataset directory is locked (heetr-data's `DatasetLock`; another writer there is
/// an error naming it) until the returned summary is dropped. A failed rollout stops the run and
/// comes back as [`Summary::error`] (with what was done); the datasets are then not indexed.
/// Index them with [`index`] otherwise (while the summary holds the locks). A stop asked for by
/// [`Progress::should_stop`] drops the episodes in flight and ends with
/// [`CollectError::Stopped`].
pub fn collect(spec: &CollectSpec, progress: &dyn Progress) -> Result<Summary> {
    plan::check_tasks(spec)?;
    let modalities = checked_modalities(&spec.modalities)?;
    let settings = settings(spec)?;
    let (cfg, mut first) = first_server(spec.python.as_deref())?;
    let plans = match spec.suite {
        Suite::Metaworld => plan::metaworld(&mut first, spec, modalities)?,
        Suite::Robosuite => plan::robosuite(&mut first, spec, modalities, &settings)?,
    };
    execute(cfg, first, spec.workers, &plans, &settings, progress)
}

fn first_server(python: Option<&Path>) -> Result<(ServerConfig, EnvClient)> {
    let python = heetr_env::python::discover(python)?;
    let mut cfg = ServerConfig::new(python);
    cfg.probe_gl = true;
    let first = EnvClient::spawn(&cfg).map_err(CollectError::StartServer)?;
    Ok((cfg, first))
}

/// Start the other servers and roll everything out.
fn execute(
    cfg: ServerConfig,
    first: EnvClient,
    workers: usize,
    plans: &[Plan],
    settings: &Settings,
    progress: &dyn Progress,
) -> Result<Summary> {
    let plans = plans.to_vec();
    // One writer per dataset directory, from before the files there are looked at until the
    // summary (and with it the locks) is dropped, after `index`.
    let mut locks = Vec::new();
    for p in &plans {
        ensure_writable(&p.dir)?;
        locks.push(DatasetLock::acquire(&p.dir)?);
    }

    // The other K-1 servers, started in parallel.
    let pool = EnvPool::grow(&cfg, vec![first], workers).map_err(CollectError::StartServers)?;
    let started = Instant::now();
    let mut summary = dispatch::collect(pool, &plans, settings, progress)?;
    summary.secs = started.elapsed().as_secs_f64();
    summary.locks = locks;
    Ok(summary)
}

/// Write the manifest of each dataset that holds episodes.
pub fn index(summary: &Summary) -> Result<()> {
    for d in &summary.datasets {
        if d.tasks.iter().all(|t| t.kept == 0) {
            continue; // nothing to index
        }
        heetr_data::dataset::Dataset::open_reporting(&d.dir, true).map_err(|source| {
            CollectError::Index {
                dir: d.dir.clone(),
                source,
            }
        })?;
    }
    Ok(())
}
