//! `heetr import lerobot DIR --out DIR`: one episode per LeRobot episode (codebase v2.x or v3.0),
//! read by `python -m heetr_env.lerobot` (pyarrow + PyAV) behind heetr-env's reader. Video keys
//! become cameras, `observation.state` proprio, `action` actions; what the dataset lacks is
//! absent (no `action`: a modally deficient episode). Every file the selected episodes need is
//! checked before the first episode is written. Mapping, dropped fields, resume: docs/IMPORT.md.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use heetr_data::{CameraRole, CameraSpec, EpisodeInfo, PolicyInfo, VectorSpec};
use heetr_env::lerobot::{LerobotInfo, LerobotReader, Mapping, NEXT_TIMEOUT};
use heetr_env::stream::next_chunk;

use crate::error::{io, CollectError, Result};
use crate::output::{dataset_name, ensure_writable, file_safe, trimmed};
use crate::streamed::{self, triage, write_episode, Job};
use crate::summary::StreamSummary;
use crate::Progress;

/// One `heetr import lerobot` command as plain values.
#[derive(Debug, Clone)]
pub struct LerobotSpec {
    /// The dataset root (holds meta/info.json).
    pub dir: PathBuf,
    pub out: PathBuf,
    /// Frame size (height, width): resized to cover, centre-cropped.
    pub size: (u32, u32),
    /// Cameras to keep (`front` or `observation.images.front`); empty: every video feature.
    pub cameras: Vec<String>,
    /// Proprio and action features (default `observation.state`, `action` where present).
    pub state: Option<String>,
    pub action: Option<String>,
    pub max_episodes: Option<usize>,
    /// Task name for every episode instead of the dataset's task strings.
    pub task: Option<String>,
    pub overwrite: bool,
    pub python: Option<PathBuf>,
}

/// `extra` key of the dataset root (absolute path).
const SOURCE_DATASET: &str = "source_dataset";

/// Import the episodes into `spec.out` and index it.
pub fn import_lerobot(spec: &LerobotSpec, progress: &dyn Progress) -> Result<StreamSummary> {
    let (h, w) = spec.size;
    if h == 0 || w == 0 {
        return Err(CollectError::Input(format!(
            "--size {h}x{w}: both sides must be positive"
        )));
    }
    if !spec.dir.is_dir() {
        return Err(CollectError::Input(format!(
            "{}: no such directory; pass the root of a local LeRobot dataset (it holds meta/info.json)",
            spec.dir.display()
        )));
    }
    let dir = spec
        .dir
        .canonicalize()
        .map_err(io(format!("cannot resolve {}", spec.dir.display())))?;
    let python = heetr_env::python::discover(spec.python.as_deref())?;
    let mut reader = LerobotReader::spawn(&python, &dir)?;
    let cameras = trimmed(&spec.cameras);
    let ds = reader.open(
        h,
        w,
        &Mapping {
            cameras: (!cameras.is_empty()).then_some(cameras),
            state: spec.state.clone(),
            action: spec.action.clone(),
            max_episodes: spec.max_episodes,
        },
    )?;
    for wn in &ds.warnings {
        progress.warning(wn);
    }
    if ds.episodes.is_empty() {
        return Err(CollectError::Input(format!(
            "{}: no episodes to import ({} in the dataset)",
            dir.display(),
            ds.total_episodes
        )));
    }
    ensure_writable(&spec.out)?;
    let _lock = heetr_data::DatasetLock::acquire(&spec.out)?;
    let jobs = plan(spec, &ds, &dir, reader.source.hello())?;
    let selected = jobs.len();
    let dir_s = dir.display().to_string();
    let ours = |i: &EpisodeInfo| {
        i.source == "lerobot" && i.extra.get(SOURCE_DATASET).map(String::as_str) == Some(&dir_s)
    };
    let what = format!("the LeRobot dataset {}", dir.display());
    let (todo, done) = triage(&spec.out, jobs, &ours, &what, spec.overwrite, progress)?;
    if done > 0 {
        progress.warning(&format!(
            "{done} of {selected} episodes are already in {} (same dataset and settings): skipped",
            spec.out.display()
        ));
    }

    progress.start(selected as u64);
    progress.advance(done as u64);
    let started = Instant::now();
    let layout = ds.layout();
    let (mut steps, mut bytes, mut written) = (0u64, 0u64, 0usize);
    let mut tasks_done: BTreeMap<String, usize> = BTreeMap::new();
    let mut stopped = false;
    for job in &todo {
        if progress.should_stop() {
            stopped = true;
            break;
        }
        let index: u64 = job.info.extra["source_episode"]
            .parse()
            .expect("plan writes an integer");
        let res = reader
            .start(index)
            .map_err(CollectError::from)
            .and_then(|()| {
                let source = &mut reader.source;
                write_episode(
                    job,
                    &layout,
                    |max| Ok(next_chunk(source, max, &layout, NEXT_TIMEOUT)?),
                    progress,
                )
            });
        match res {
            Ok(Some((s, b))) => {
                steps += s;
                bytes += b;
                written += 1;
                *tasks_done.entry(job.info.task.clone()).or_default() += 1;
                progress.advance(1);
                progress.status(&format!("{steps} steps"));
            }
            // asked to stop; an error then is the stop reaching the reader too (Ctrl-C signals
            // the whole foreground group): the episode in flight is dropped either way
            Ok(None) => {
                stopped = true;
                break;
            }
            Err(_) if progress.should_stop() => {
                stopped = true;
                break;
            }
            Err(e) => {
                progress.finish();
                return Err(CollectError::Import {
                    file: dir.clone(),
                    out: spec.out.clone(),
                    source: Box::new(e),
                });
            }
        }
    }
    progress.finish();
    let _ = reader.source.close();
    let secs = started.elapsed().as_secs_f64();
    let episodes = streamed::finish(&spec.out, stopped, done, written, selected)?;
    Ok(StreamSummary {
        out: spec.out.clone(),
        episodes,
        already_there: done,
        imported: written,
        selected,
        source: dir,
        tasks: tasks_done.into_iter().collect(),
        cameras: layout.cameras.clone(),
        steps,
        bytes,
        secs,
        mapped: ds.mapped.clone(),
        dropped: ds.dropped.clone(),
        failed: Vec::new(),
    })
}

/// A task name HEETR's format accepts: no `,` or newline (LeRobot's tasks are sentences).
fn task_name(text: &str) -> String {
    let t: String = text
        .trim()
        .chars()
        .map(|c| if c == ',' || c.is_control() { ';' } else { c })
        .collect();
    if t.is_empty() {
        "unknown".into()
    } else {
        t
    }
}

/// Role by name: a wrist camera is `wrist`, the first other camera `primary`, the rest `other`.
fn roles(names: &[&str]) -> Vec<CameraRole> {
    let mut primary = false;
    names
        .iter()
        .map(|n| {
            if n.to_ascii_lowercase().contains("wrist") || n.to_ascii_lowercase().contains("hand") {
                CameraRole::Wrist
            } else if !primary {
                primary = true;
                CameraRole::Primary
            } else {
                CameraRole::Other
            }
        })
        .collect()
}

fn plan(
    spec: &LerobotSpec,
    ds: &LerobotInfo,
    dir: &Path,
    hello: &heetr_env::Hello,
) -> Result<Vec<Job>> {
    let mut versions: BTreeMap<String, String> = ds.versions.clone();
    versions.insert("python".into(), hello.python.clone());
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    versions.insert("lerobot_codebase".into(), ds.version.clone());
    let names: Vec<&str> = ds.cameras.iter().map(|c| c.name.as_str()).collect();
    let cameras: Vec<CameraSpec> = ds
        .cameras
        .iter()
        .zip(roles(&names))
        .map(|(c, role)| CameraSpec {
            name: c.name.clone(),
            role,
            height: c.height,
            width: c.width,
        })
        .collect();
    let vector = |v: &Option<Vec<String>>| v.as_ref().map(|n| VectorSpec { names: n.clone() });
    let dataset = dataset_name(&spec.out);
    let mut jobs = Vec::with_capacity(ds.episodes.len());
    for e in &ds.episodes {
        let text = match (&spec.task, &e.task) {
            (Some(t), _) => t.trim().to_string(),
            (None, Some(t)) => t.clone(),
            (None, None) => {
                return Err(CollectError::Input(format!(
                    "{}: episode {} lists no task; pass --task NAME",
                    dir.display(),
                    e.index
                )))
            }
        };
        let stem = format!("episode_{:06}", e.index);
        let mut extra = BTreeMap::new();
        extra.insert(SOURCE_DATASET.into(), dir.display().to_string());
        extra.insert("source_episode".into(), e.index.to_string());
        extra.insert("lerobot_version".into(), ds.version.clone());
        extra.insert("task_text".into(), e.tasks.join(" | "));
        extra.insert("fps".into(), format!("{}", ds.fps));
        if let Some(r) = &ds.robot_type {
            extra.insert("robot_type".into(), r.clone());
        }
        extra.insert(
            "cameras".into(),
            ds.cameras
                .iter()
                .map(|c| format!("{}={}", c.name, c.key))
                .collect::<Vec<_>>()
                .join(" "),
        );
        if let Some(k) = &ds.proprio_key {
            extra.insert("proprio_key".into(), k.clone());
        }
        if let Some(k) = &ds.action_key {
            extra.insert("action_key".into(), k.clone());
        }
        extra.insert(
            "resize".into(),
            format!("{}x{} cover + centre crop", spec.size.0, spec.size.1),
        );
        extra.insert("image_convention".into(), "upright".into());
        let info = EpisodeInfo {
            episode_id: stem.clone(),
            dataset: dataset.clone(),
            source: "lerobot".into(),
            task: task_name(&text),
            variation: None,
            control_hz: ds.fps,
            cameras: cameras.clone(),
            proprio: vector(&ds.proprio_names),
            action: vector(&ds.action_names),
            seed: 0,
            policy: PolicyInfo {
                kind: "unknown".into(),
                noise: 0.0,
            },
            versions: versions.clone(),
            extra,
        };
        jobs.push(Job {
            path: spec.out.join(format!("{}.mcap", file_safe(&stem))),
            info,
            steps: Some(e.steps),
            label: format!("episode {} of {}", e.index, dir.display()),
        });
    }
    Ok(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_lose_commas_and_roles_follow_names() {
        assert_eq!(
            task_name("push the block, then stop"),
            "push the block; then stop"
        );
        assert_eq!(task_name("  "), "unknown");
        assert_eq!(
            roles(&["front", "wrist", "top"]),
            [CameraRole::Primary, CameraRole::Wrist, CameraRole::Other]
        );
        assert_eq!(
            roles(&["left_wrist", "cam_high"]),
            [CameraRole::Wrist, CameraRole::Primary]
        );
    }
}
