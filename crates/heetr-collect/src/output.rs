//! The output directory: checking it, naming its dataset, cleaning up after interrupted runs.

use std::path::Path;

use crate::error::{io, Result};

/// The dataset name recorded in episodes: the directory's name, reduced to `[A-Za-z0-9_-]`.
pub(crate) fn dataset_name(dir: &Path) -> String {
    let raw = dir
        .canonicalize()
        .ok()
        .and_then(|d| d.file_name().map(|s| s.to_string_lossy().to_string()))
        .or_else(|| dir.file_name().map(|s| s.to_string_lossy().to_string()))
        .unwrap_or_else(|| "dataset".into());
    file_safe(&raw)
}

pub(crate) use heetr_data::file_safe;

/// The non-empty names of a comma-separated list flag, trimmed (`--camera a, b,`).
pub(crate) fn trimmed(list: &[String]) -> Vec<String> {
    list.iter()
        .map(|c| c.trim().to_string())
        .filter(|c| !c.is_empty())
        .collect()
}

pub(crate) fn ensure_writable(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io(format!(
        "cannot create the output directory {} (--out)",
        dir.display()
    )))?;
    let probe = dir.join(format!(".heetr-write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(io(format!(
        "the output directory {} is not writable (--out)",
        dir.display()
    )))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// A killed run leaves the writer's temp file (`.NAME.PID.tmp`) beside the episode; remove it
/// before writing that episode again.
pub(crate) fn remove_stale_temps(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let prefix = format!(".{}.", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with(&prefix) && n.ends_with(".tmp") {
            tracing::info!("removing {} left by an interrupted run", e.path().display());
            let _ = std::fs::remove_file(e.path());
        }
    }
}
