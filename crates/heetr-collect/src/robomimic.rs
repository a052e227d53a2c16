//! `heetr import robomimic FILE --out DIR`: one MCAP episode per robomimic demo, written by
//! heetr-data's `EpisodeWriter` (the one writer of the format), then indexed like any dataset.
//!
//! The HDF5 side is Python (`python -m heetr_env.robomimic`, h5py) behind heetr-env's client; a
//! reader thread asks for bounded chunks of steps while this thread writes, so a multi-GB file
//! streams. Mapping, resume and the directory rule: docs/IMPORT.md.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use heetr_data::{
    CameraSpec, EpisodeInfo, EpisodeReader, EpisodeWriter, PolicyInfo, Step, VectorSpec,
};
use heetr_env::robomimic::{DatasetInfo, DemoChunk, DemoInfo, RobomimicReader, Selection};

use crate::error::{io, CollectError, Result};
use crate::output::{dataset_name, ensure_writable, file_safe, remove_stale_temps, trimmed};
use crate::resume::differing_settings;
use crate::suite::Suite;
use crate::summary::ImportSummary;
use crate::Progress;

/// One `heetr import robomimic` command as plain values.
#[derive(Debug, Clone)]
pub struct ImportSpec {
    /// The robomimic .hdf5 file, e.g. lift/ph/image.hdf5.
    pub file: PathBuf,
    /// Output dataset directory. It may hold only episodes of this same file (a rerun resumes).
    pub out: PathBuf,
    /// Cameras (the `<camera>_image` obs keys); empty: every image key in the file.
    pub cameras: Vec<String>,
    /// Import only the demos listed under /mask/KEY.
    pub filter_key: Option<String>,
    /// Import at most N demos (the first N in robomimic's integer order).
    pub max_demos: Option<usize>,
    /// Task name (default: env_args.env_name of the file).
    pub task: Option<String>,
    /// Rewrite episodes of this file that an earlier import wrote with other settings instead of
    /// stopping. Never touches episodes from other sources.
    pub overwrite: bool,
    /// Python interpreter with h5py (default: `heetr_env::python::discover`'s search).
    pub python: Option<PathBuf>,
}

/// `extra` keys that tie an episode to its source demo.
const SOURCE_FILE: &str = "source_file";
const SOURCE_DEMO: &str = "source_demo";

/// One demo to write.
struct Job {
    demo: DemoInfo,
    path: PathBuf,
    info: EpisodeInfo,
}

/// Import the demos of a robomimic file into `spec.out` and index it.
pub fn import_robomimic(args: &ImportSpec, progress: &dyn Progress) -> Result<ImportSummary> {
    let file = &args.file;
    if !file.is_file() {
        return Err(CollectError::Input(format!(
            "{}: {}; pass the path of a robomimic .hdf5 dataset (e.g. lift/ph/image.hdf5)",
            file.display(),
            if file.exists() {
                "is not a file"
            } else {
                "no such file"
            }
        )));
    }
    let file = file
        .canonicalize()
        .map_err(io(format!("cannot resolve {}", file.display())))?;
    let input_bytes = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0);
    let python = heetr_env::python::discover(args.python.as_deref())?;
    let mut reader = RobomimicReader::spawn(&python, &file)?;
    let cameras = trimmed(&args.cameras);
    let ds = reader.open(&Selection {
        cameras: (!cameras.is_empty()).then_some(cameras),
        filter_key: args.filter_key.clone(),
        max_demos: args.max_demos,
    })?;
    for w in &ds.warnings {
        progress.warning(w);
    }
    if ds.cameras.is_empty() {
        progress.warning(&format!(
            "{} has no image observations (a low-dim dataset): the episodes hold proprio and actions only",
            file.display()
        ));
    }
    if ds.demos.is_empty() {
        return Err(CollectError::Input(format!(
            "{}: nothing to import ({} of {} demos selected{})",
            file.display(),
            ds.demos.len(),
            ds.total_demos,
            match (&args.filter_key, args.max_demos) {
                (Some(k), _) => format!(" by --filter-key {k}"),
                (None, Some(n)) => format!(" by --max-demos {n}"),
                _ => String::new(),
            }
        )));
    }
    let task = match (&args.task, &ds.env_name) {
        (Some(t), _) => t.trim().to_string(),
        (None, Some(t)) => t.clone(),
        (None, None) => {
            return Err(CollectError::Input(format!(
                "{}: /data has no env_args.env_name to name the task; pass --task NAME (e.g. Lift)",
                file.display()
            )))
        }
    };
    ensure_writable(&args.out)?;
    // One writer per dataset directory, until the manifest below is written.
    let _lock = heetr_data::DatasetLock::acquire(&args.out)?;
    let jobs = plan(args, &ds, &file, &task, reader.hello())?;
    let (todo, done) = triage(args, &file, jobs, progress)?;

    progress.start((todo.len() + done) as u64);
    progress.advance(done as u64);
    let started = Instant::now();
    let written = write_all(reader, &ds, &todo, progress);
    progress.finish();
    let (steps, bytes) = written.map_err(|e| match e {
        CollectError::Stopped { now, .. } => CollectError::Stopped {
            written: (done as u64) + now,
            total: (todo.len() + done) as u64,
            now,
            dirs: args.out.display().to_string(),
        },
        e => CollectError::Import {
            file: file.clone(),
            out: args.out.clone(),
            source: Box::new(e),
        },
    })?;
    let secs = started.elapsed().as_secs_f64();
    let (dataset, _) = heetr_data::Dataset::open_reporting(&args.out, true).map_err(|source| {
        CollectError::Index {
            dir: args.out.clone(),
            source,
        }
    })?;
    Ok(ImportSummary {
        out: args.out.clone(),
        episodes: dataset.len(),
        already_there: done,
        imported: todo.len(),
        selected: ds.demos.len(),
        task,
        file,
        file_bytes: input_bytes,
        cameras: ds.cameras.clone(),
        steps,
        bytes,
        secs,
        dropped: ds.dropped.clone(),
    })
}

/// Episode file names sort like robomimic's integer order (`demo_2` before `demo_10`).
fn episode_stem(task: &str, demo: &str) -> String {
    let task = file_safe(task);
    match demo
        .strip_prefix("demo_")
        .and_then(|n| n.parse::<u64>().ok())
    {
        Some(n) => format!("{task}_demo_{n:05}"),
        None => format!("{task}_{demo}"),
    }
}

fn plan(
    args: &ImportSpec,
    ds: &DatasetInfo,
    file: &Path,
    task: &str,
    hello: &heetr_env::Hello,
) -> Result<Vec<Job>> {
    let suite = Suite::Robosuite;
    let names = |n: &[&str]| VectorSpec {
        names: n.iter().map(|s| s.to_string()).collect(),
    };
    let cameras: Vec<CameraSpec> = ds
        .cameras
        .iter()
        .map(|c| CameraSpec {
            name: c.name.clone(),
            role: suite.camera_role(&c.name),
            height: c.height,
            width: c.width,
        })
        .collect();
    let mut versions: BTreeMap<String, String> = ds.versions.clone();
    versions.insert("python".into(), hello.python.clone());
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    if let Some(v) = &ds.env_version {
        versions.insert("robosuite".into(), v.clone());
    }
    let dataset = dataset_name(&args.out);
    let mut jobs = Vec::with_capacity(ds.demos.len());
    for d in &ds.demos {
        let stem = episode_stem(task, &d.name);
        let mut extra = BTreeMap::new();
        extra.insert(SOURCE_FILE.into(), file.display().to_string());
        extra.insert(SOURCE_DEMO.into(), d.name.clone());
        extra.insert("filter_keys".into(), d.filter_keys.join(","));
        if let Some(n) = &ds.env_name {
            extra.insert("env_name".into(), n.clone());
        }
        if let Some(c) = &ds.controller {
            extra.insert("controller".into(), c.clone());
        }
        extra.insert("image_convention".into(), "upright".into());
        if !d.proprio_missing.is_empty() {
            extra.insert("proprio_missing".into(), d.proprio_missing.join(","));
        }
        let info = EpisodeInfo {
            episode_id: stem.clone(),
            dataset: dataset.clone(),
            source: "robomimic".into(),
            task: task.to_string(),
            variation: None,
            control_hz: ds.control_freq,
            cameras: cameras.clone(),
            proprio: d.proprio.then(|| names(suite.proprio_names())),
            action: Some(names(suite.action_names())),
            seed: 0,
            // robomimic files do not say who made the demos (ph/mh: humans, mg: a policy)
            policy: PolicyInfo {
                kind: "unknown".into(),
                noise: 0.0,
            },
            versions: versions.clone(),
            extra,
        };
        jobs.push(Job {
            demo: d.clone(),
            path: args.out.join(format!("{stem}.mcap")),
            info,
        });
    }
    Ok(jobs)
}

/// Which jobs still need writing, and how many are already on disk. Episodes of other sources
/// in the directory are an error: one dataset directory holds one import.
fn triage(
    args: &ImportSpec,
    file: &Path,
    jobs: Vec<Job>,
    progress: &dyn Progress,
) -> Result<(Vec<Job>, usize)> {
    let file_s = file.display().to_string();
    let planned: BTreeMap<PathBuf, usize> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.path.clone(), i))
        .collect();
    let mut present: Vec<Option<EpisodeReader>> = (0..jobs.len()).map(|_| None).collect();
    let mut foreign = Vec::new();
    let mut others_of_file = 0usize;
    let entries = std::fs::read_dir(&args.out)
        .map_err(io(format!("cannot list {} (--out)", args.out.display())))?;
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
            Ok(r) => {
                let info = &r.meta().info;
                let ours = info.source == "robomimic"
                    && info.extra.get(SOURCE_FILE).map(String::as_str) == Some(file_s.as_str());
                if !ours {
                    let from = match info.extra.get(SOURCE_FILE) {
                        Some(f) => format!("source {} file {f}", info.source),
                        None => format!("source {}", info.source),
                    };
                    foreign.push(format!("{name} ({from})"));
                } else if let Some(&i) = planned.get(&p) {
                    present[i] = Some(r);
                } else {
                    others_of_file += 1;
                }
            }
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
            "{} already holds {} episode file(s) that are not from {}, e.g. {}; a dataset directory holds one import: use a new --out",
            args.out.display(),
            foreign.len(),
            file.display(),
            foreign[0]
        )));
    }
    if others_of_file > 0 {
        progress.warning(&format!(
            "{} holds {others_of_file} more episode(s) of {} from an earlier import with another selection (--filter-key, --max-demos, --task); they are kept",
            args.out.display(),
            file.display()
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
            Err(_) if args.overwrite => todo.push(job),
            Err(fields) => {
                return Err(CollectError::ImportedDifferently {
                    path: job.path,
                    file: file.to_path_buf(),
                    demo: job.demo.name,
                    fields,
                })
            }
        }
    }
    Ok((todo, done))
}

/// Does an episode on disk hold exactly what this job would write? Versions are outputs, not
/// settings, and are not compared.
fn same_episode(have: &EpisodeReader, job: &Job) -> std::result::Result<(), String> {
    let meta = have.meta();
    let (mut a, mut b) = (meta.info.clone(), job.info.clone());
    a.versions.clear();
    b.versions.clear();
    if meta.num_steps as usize != job.demo.steps {
        return Err("num_steps".into());
    }
    differing_settings(&a, &b)
}

/// What the reader thread sends: one chunk of demo `job`, or the error that stopped it.
type Chunk = std::result::Result<(usize, DemoChunk), heetr_env::robomimic::RobomimicError>;

/// Read on a thread, write here: the reader fetches the next chunk while this thread compresses.
/// Returns (steps, bytes) written.
fn write_all(
    mut reader: RobomimicReader,
    ds: &DatasetInfo,
    jobs: &[Job],
    progress: &dyn Progress,
) -> Result<(u64, u64)> {
    let per_chunk = ds.steps_per_chunk();
    let demos: Vec<DemoInfo> = jobs.iter().map(|j| j.demo.clone()).collect();
    let (tx, rx) = mpsc::sync_channel::<Chunk>(2);
    let handle = std::thread::Builder::new()
        .name("robomimic-reader".into())
        .spawn(move || {
            'demos: for (i, d) in demos.iter().enumerate() {
                let mut start = 0;
                while start < d.steps {
                    let stop = (start + per_chunk).min(d.steps);
                    let chunk = reader.read(d, start, stop, stop == d.steps);
                    let failed = chunk.is_err();
                    if tx.send(chunk.map(|c| (i, c))).is_err() || failed {
                        break 'demos; // the writer stopped, or the reader failed
                    }
                    start = stop;
                }
            }
            let _ = reader.close();
        })
        .expect("spawn reader thread");

    let mut written = 0u64;
    let result = (|| -> Result<(u64, u64)> {
        let (mut steps, mut bytes) = (0u64, 0u64);
        'jobs: for (i, job) in jobs.iter().enumerate() {
            if progress.should_stop() {
                break; // a `Stopped` below
            }
            remove_stale_temps(&job.path);
            let mut writer = EpisodeWriter::create(&job.path, job.info.clone())?;
            let mut got = 0usize;
            while got < job.demo.steps {
                if progress.should_stop() {
                    break 'jobs; // the writer's drop removes its temp file
                }
                let (j, chunk) = rx.recv().map_err(|_| CollectError::ReaderStopped)??;
                if j != i || chunk.start != got {
                    return Err(CollectError::OutOfOrder {
                        got_demo: j,
                        got_step: chunk.start,
                        want_demo: i,
                        want_step: got,
                    });
                }
                push_chunk(&mut writer, &chunk)?;
                if let Some(goal) = &chunk.goal {
                    for (cam, img) in goal.iter().enumerate() {
                        writer.set_goal(cam, img)?;
                    }
                }
                got = chunk.stop;
            }
            // robomimic's first success is a transition t: the state after it is our step t + 1
            let first = job
                .demo
                .first_success
                .map(|t| t as u32 + 1)
                .filter(|&s| (s as usize) < job.demo.steps);
            writer
                .finish(job.demo.success, first)
                .map_err(|source| CollectError::Write {
                    path: job.path.clone(),
                    source,
                })?;
            written += 1;
            steps += job.demo.steps as u64;
            bytes += std::fs::metadata(&job.path).map(|m| m.len()).unwrap_or(0);
            progress.advance(1);
            progress.status(&format!("{steps} steps"));
        }
        Ok((steps, bytes))
    })();
    drop(rx); // unblocks the reader thread if the writer stopped early
    let _ = handle.join();
    // A stop asked for, or one that reached the reader too (Ctrl-C signals the whole foreground
    // process group), ends with what was written; import_robomimic adds what was there.
    if progress.should_stop() && (result.is_err() || written < jobs.len() as u64) {
        return Err(CollectError::Stopped {
            written,
            total: jobs.len() as u64,
            now: written,
            dirs: String::new(),
        });
    }
    result
}

fn push_chunk(writer: &mut EpisodeWriter, c: &DemoChunk) -> Result<()> {
    let frame: Vec<usize> = c
        .images
        .iter()
        .map(|im| im.len() / c.len().max(1))
        .collect();
    for k in 0..c.len() {
        let images: Vec<&[u8]> = c
            .images
            .iter()
            .zip(&frame)
            .map(|(im, &n)| &im[k * n..(k + 1) * n])
            .collect();
        writer.push(Step {
            images: &images,
            proprio: c.proprio.as_ref().map(|p| {
                &p[k * heetr_env::robomimic::PROPRIO_DIM..][..heetr_env::robomimic::PROPRIO_DIM]
            }),
            action: Some(
                &c.actions[k * heetr_env::robomimic::ACTION_DIM..]
                    [..heetr_env::robomimic::ACTION_DIM],
            ),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_names_sort_in_robomimic_order() {
        let mut names: Vec<String> = ["demo_10", "demo_2", "demo_0", "demo_100000"]
            .iter()
            .map(|d| episode_stem("Lift", d))
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "Lift_demo_00000",
                "Lift_demo_00002",
                "Lift_demo_00010",
                "Lift_demo_100000"
            ]
        );
        assert_eq!(
            episode_stem("Pick Place", "demo_3"),
            "Pick_Place_demo_00003"
        );
    }
}
