//! What the streamed importers share (`heetr import video`, `heetr import lerobot`): one job per
//! episode, the resume triage of the output directory, and writing one episode from a reader's
//! chunks (heetr-env's `stream::next_chunk`). Episodes go through heetr-data's `EpisodeWriter`
//! (temp file, fsync, rename), so an episode is on disk whole or not at all.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use heetr_data::{EpisodeInfo, EpisodeReader, EpisodeWriter, Step};
use heetr_env::stream::{Chunk, Layout};

use crate::error::{io, CollectError, Result};
use crate::output::remove_stale_temps;
use crate::resume::differing_settings;
use crate::Progress;

/// One episode to write.
#[derive(Debug, Clone)]
pub(crate) struct Job {
    pub path: PathBuf,
    pub info: EpisodeInfo,
    /// Steps the episode will have, when the source says so before decoding (LeRobot); a video's
    /// count is known only once decoded.
    pub steps: Option<usize>,
    /// What it comes from, for messages (`clip.mp4`, `episode 3`).
    pub label: String,
}

/// `extra` keys that describe what the decoder found (codec, source size, ...): outputs of an
/// import, not settings, so resume does not compare them.
pub(crate) const FOUND_KEYS: [&str; 5] = [
    "source_codec",
    "source_fps",
    "source_size",
    "source_frames",
    "source_pix_fmt",
];

/// Which jobs still need writing, and how many are on disk already. Episode files whose
/// metadata is not `ours` (another source) stop the import: a dataset directory holds one
/// import. `what` names the source in that message (`videos`, `the LeRobot dataset D`).
pub(crate) fn triage(
    out: &Path,
    jobs: Vec<Job>,
    ours: &dyn Fn(&EpisodeInfo) -> bool,
    what: &str,
    overwrite: bool,
    progress: &dyn Progress,
) -> Result<(Vec<Job>, usize)> {
    let planned: BTreeMap<PathBuf, usize> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.path.clone(), i))
        .collect();
    let mut present: Vec<Option<EpisodeReader>> = (0..jobs.len()).map(|_| None).collect();
    let mut foreign = Vec::new();
    let mut others = 0usize;
    let entries =
        std::fs::read_dir(out).map_err(io(format!("cannot list {} (--out)", out.display())))?;
    let mut paths: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|x| x == "mcap")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    paths.sort();
    for p in paths {
        let name = p
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        match EpisodeReader::open(&p) {
            Ok(r) if !ours(&r.meta().info) => {
                let info = &r.meta().info;
                let from = match info.extra.get("source_file") {
                    Some(f) => format!("source {} file {f}", info.source),
                    None => format!("source {}", info.source),
                };
                foreign.push(format!("{name} ({from})"));
            }
            Ok(r) => match planned.get(&p) {
                Some(&i) => present[i] = Some(r),
                None => others += 1,
            },
            Err(e) if planned.contains_key(&p) => {
                tracing::warn!(
                    "{}: not a valid episode ({e}); importing it again",
                    p.display()
                );
            }
            Err(e) => foreign.push(format!("{name} (unreadable: {e})")),
        }
    }
    if !foreign.is_empty() {
        return Err(CollectError::Input(format!(
            "{} already holds {} episode file(s) that are not from {what}, e.g. {}; a dataset directory holds one import: use a new --out",
            out.display(),
            foreign.len(),
            foreign[0]
        )));
    }
    if others > 0 {
        progress.warning(&format!(
            "{} holds {others} more episode(s) of {what} that this command does not write (an earlier selection); they are kept",
            out.display()
        ));
    }
    let mut todo = Vec::new();
    let mut done = 0usize;
    for (job, have) in jobs.into_iter().zip(present) {
        let Some(have) = have else {
            todo.push(job);
            continue;
        };
        match same_episode(&have, &job) {
            Ok(()) => done += 1,
            Err(_) if overwrite => todo.push(job),
            Err(fields) => {
                return Err(CollectError::ReimportDiffers {
                    path: job.path,
                    from: job.label,
                    fields,
                })
            }
        }
    }
    Ok((todo, done))
}

/// Does an episode on disk hold what this job would write? Versions, the frame rate of a file
/// read at its own rate, and what the decoder found ([`FOUND_KEYS`]) are outputs, not settings.
fn same_episode(have: &EpisodeReader, job: &Job) -> std::result::Result<(), String> {
    let meta = have.meta();
    if job.steps.is_some_and(|n| n != meta.num_steps as usize) {
        return Err("num_steps".into());
    }
    let (mut a, mut b) = (meta.info.clone(), job.info.clone());
    a.versions.clear();
    b.versions.clear();
    for k in FOUND_KEYS {
        a.extra.remove(k);
        b.extra.remove(k);
    }
    if b.control_hz == 0.0 {
        b.control_hz = a.control_hz; // the file's own rate: known once decoded
    }
    differing_settings(&a, &b)
}

/// Write one episode from `next(max)` chunks until one says `done`. `Ok(None)`: the user asked
/// to stop (the partial episode is dropped, its temp file removed). Any error also drops it.
/// Returns (steps, bytes).
pub(crate) fn write_episode(
    job: &Job,
    layout: &Layout,
    mut next: impl FnMut(usize) -> Result<Chunk>,
    progress: &dyn Progress,
) -> Result<Option<(u64, u64)>> {
    remove_stale_temps(&job.path);
    let per_chunk = layout.steps_per_chunk();
    let mut writer = EpisodeWriter::create(&job.path, job.info.clone())?;
    let mut steps = 0usize;
    loop {
        if progress.should_stop() {
            return Ok(None);
        }
        let chunk = next(per_chunk)?;
        push_chunk(&mut writer, layout, &chunk)?;
        steps += chunk.n;
        if chunk.done {
            break;
        }
    }
    if steps == 0 {
        return Err(CollectError::Input(format!(
            "{}: no frames decoded",
            job.label
        )));
    }
    if let Some(n) = job.steps.filter(|&n| n != steps) {
        return Err(CollectError::Input(format!(
            "{}: the reader sent {steps} steps, the source says {n}",
            job.label
        )));
    }
    writer
        .finish(false, None)
        .map_err(|source| CollectError::Write {
            path: job.path.clone(),
            source,
        })?;
    let bytes = std::fs::metadata(&job.path).map(|m| m.len()).unwrap_or(0);
    Ok(Some((steps as u64, bytes)))
}

fn push_chunk(writer: &mut EpisodeWriter, layout: &Layout, c: &Chunk) -> Result<()> {
    let frame: Vec<usize> = layout.cameras.iter().map(|c| c.frame_bytes()).collect();
    let (p, a) = (layout.proprio.unwrap_or(0), layout.action.unwrap_or(0));
    for k in 0..c.n {
        let images: Vec<&[u8]> = c
            .images
            .iter()
            .zip(&frame)
            .map(|(im, &n)| &im[k * n..(k + 1) * n])
            .collect();
        writer.push(Step {
            images: &images,
            proprio: c.proprio.as_ref().map(|v| &v[k * p..(k + 1) * p]),
            action: c.action.as_ref().map(|v| &v[k * a..(k + 1) * a]),
        })?;
    }
    Ok(())
}

/// The end of a streamed import: a stop asked for part way is `CollectError::Stopped` (the
/// episodes on disk stay valid, a rerun resumes); otherwise the directory is indexed and the
/// number of episodes it now holds returned.
pub(crate) fn finish(
    out: &Path,
    stopped: bool,
    done: usize,
    written: usize,
    selected: usize,
) -> Result<usize> {
    if stopped {
        return Err(CollectError::Stopped {
            written: (done + written) as u64,
            total: selected as u64,
            now: written as u64,
            dirs: out.display().to_string(),
        });
    }
    let (dataset, _) =
        heetr_data::Dataset::open_reporting(out, true).map_err(|source| CollectError::Index {
            dir: out.to_path_buf(),
            source,
        })?;
    Ok(dataset.len())
}
