//! Resume: which attempts a rerun finds finished on disk (episode files whose metadata match
//! the command, and failure markers under `.collect/`), and the settings comparison that import
//! shares.

use std::path::Path;

use heetr_data::{EpisodeInfo, EpisodeReader};

use crate::episode::{episode_file, expected_info, failed_marker};
use crate::error::{io, CollectError, Result};
use crate::plan::Plan;
use crate::settings::Settings;

/// Does an existing file hold this episode? Versions and the recorded variation details are
/// not compared (they are outputs, not settings).
fn matches(existing: &EpisodeInfo, want: &EpisodeInfo) -> std::result::Result<(), String> {
    let mut a = existing.clone();
    let mut b = want.clone();
    a.versions.clear();
    b.versions.clear();
    // details the server reports per variation (outputs, not settings)
    for k in ["rand_vec", "benchmark_seed", "seed_scheme", "split_key"] {
        a.extra.remove(k);
        b.extra.remove(k);
    }
    differing_settings(&a, &b)
}

/// `Err` names the fields in which two episode records differ ("cameras, extra.resize"). Callers first
/// clear what is an output rather than a setting (versions, per-variation details).
pub(crate) fn differing_settings(
    a: &EpisodeInfo,
    b: &EpisodeInfo,
) -> std::result::Result<(), String> {
    if a == b {
        return Ok(());
    }
    let fields: [(&str, bool); 7] = [
        ("task", a.task != b.task),
        ("cameras", a.cameras != b.cameras),
        ("proprio", a.proprio != b.proprio),
        ("action", a.action != b.action),
        ("seed", a.seed != b.seed),
        ("policy.noise", a.policy != b.policy),
        ("dataset", a.dataset != b.dataset),
    ];
    let mut diff: Vec<String> = fields
        .iter()
        .filter(|(_, d)| *d)
        .map(|(n, _)| n.to_string())
        .collect();
    // name the extra keys ("extra.mesh_detail"): they are the settings a user can tell apart
    let keys: std::collections::BTreeSet<&String> = a.extra.keys().chain(b.extra.keys()).collect();
    diff.extend(
        keys.into_iter()
            .filter(|k| a.extra.get(*k) != b.extra.get(*k))
            .map(|k| format!("extra.{k}")),
    );
    Err(if diff.is_empty() {
        "episode_id/variation/control_hz".into()
    } else {
        diff.join(", ")
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Known {
    Success,
    Failure,
}

/// Look for a finished attempt on disk.
pub(crate) fn existing_result(
    plan: &Plan,
    s: &Settings,
    task: &str,
    attempt: u64,
) -> Result<Option<(Known, u32, u64)>> {
    let path = episode_file(plan, task, s.split, attempt);
    if path.exists() {
        match EpisodeReader::open(&path) {
            Ok(r) => {
                let meta = r.meta();
                let want = expected_info(plan, s, None, task, attempt);
                // proprio/action names come from the server; compare presence + dims via a
                // name-insensitive copy when no env info is at hand
                let mut have = meta.info.clone();
                let mut want_cmp = want.clone();
                for (h, w) in [
                    (&mut have.proprio, &mut want_cmp.proprio),
                    (&mut have.action, &mut want_cmp.action),
                ] {
                    if let (Some(h), Some(w)) = (h.as_mut(), w.as_mut()) {
                        if h.dim() == w.dim() {
                            w.names = h.names.clone();
                        }
                    }
                }
                want_cmp.control_hz = have.control_hz;
                if let Err(fields) = matches(&have, &want_cmp) {
                    return Err(CollectError::DifferentSettings { path, fields });
                }
                let k = if meta.success {
                    Known::Success
                } else {
                    Known::Failure
                };
                if s.only_successful && k == Known::Failure {
                    return Err(CollectError::FailedEpisode { path });
                }
                return Ok(Some((k, meta.num_steps, r.file_size())));
            }
            Err(e) => {
                tracing::warn!(
                    "{}: not a valid episode ({e}); collecting it again",
                    path.display()
                );
                return Ok(None);
            }
        }
    }
    if s.only_successful && failed_marker(plan, task, s.split, attempt).exists() {
        let marker = std::fs::read_to_string(failed_marker(plan, task, s.split, attempt))
            .unwrap_or_default();
        if marker.trim() == marker_key(plan, s, task, attempt) {
            return Ok(Some((Known::Failure, 0, 0)));
        }
    }
    Ok(None)
}

pub(crate) fn marker_key(plan: &Plan, s: &Settings, task: &str, attempt: u64) -> String {
    let info = expected_info(plan, s, None, task, attempt);
    let mut key = info
        .extra
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(";");
    key.push_str(&format!(
        ";seed={};noise={};cameras={:?};res={};mod={:?}",
        info.seed, s.noise, s.cameras, s.resolution, plan.modalities
    ));
    key
}

pub(crate) fn write_marker(path: &Path, key: &str) -> Result<()> {
    let dir = path.parent().expect("marker has a parent");
    std::fs::create_dir_all(dir).map_err(io(format!("cannot create {}", dir.display())))?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, key).map_err(io(format!("cannot write {}", tmp.display())))?;
    std::fs::rename(&tmp, path).map_err(io(format!("cannot write {}", path.display())))?;
    Ok(())
}
