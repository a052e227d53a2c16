//! A dataset is a directory of episode files plus `manifest.json`: one row per episode, built from
//! file summaries and metadata records only (no frame is decoded). The manifest remembers each
//! file's size and mtime; any file added, removed or changed makes it stale, and a stale manifest
//! is rebuilt, never believed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::meta::EpisodeMeta;
use crate::reader::EpisodeReader;

pub const MANIFEST_FILE: &str = "manifest.json";
const MANIFEST_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestEntry {
    /// File name inside the dataset directory.
    pub file: String,
    pub size: u64,
    pub mtime_ns: u64,
    pub meta: EpisodeMeta,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    version: u32,
    episodes: Vec<ManifestEntry>,
}

/// Which episodes of a dataset to use. Applied in this order: tasks and `only_successful`, then
/// per task `shortest` and `random`, then `max_episodes` (balanced across tasks).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Filter {
    /// Keep only these tasks (empty: all).
    #[serde(default)]
    pub tasks: Vec<String>,
    /// Per task, keep the N shortest episodes (the paper's fine-tuning sets). Ties break by file name.
    #[serde(default)]
    pub shortest: Option<usize>,
    /// Per task, keep a seeded random N (PLEX's fine-tuning sets).
    #[serde(default)]
    pub random: Option<usize>,
    /// Seed of `random`.
    #[serde(default)]
    pub random_seed: u64,
    /// At most this many episodes in all, balanced across tasks: taken round-robin, one episode
    /// of each task in turn (tasks by name, each task's episodes by file name), so a cap never
    /// drops a task. A cap smaller than the number of tasks is an error.
    #[serde(default)]
    pub max_episodes: Option<usize>,
    /// Keep only successful episodes.
    #[serde(default)]
    pub only_successful: bool,
}

#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    episodes: Vec<ManifestEntry>,
}

/// What [`Dataset::open`] did with the manifest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ManifestState {
    Fresh,
    Rebuilt,
    /// Rebuilt in memory; the directory is not writable, so it was not saved.
    RebuiltNotSaved,
}

impl Dataset {
    /// Opens a dataset directory, rebuilding its manifest when it is missing or stale.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        Ok(Self::open_reporting(dir, false)?.0)
    }

    /// Opens with a filter applied.
    pub fn open_filtered(dir: impl AsRef<Path>, filter: &Filter) -> Result<Self> {
        let ds = Self::open(dir)?;
        ds.filter(filter)
    }

    /// Opens and says what happened to the manifest; `force` rebuilds it even when fresh.
    pub fn open_reporting(dir: impl AsRef<Path>, force: bool) -> Result<(Self, ManifestState)> {
        let dir = dir.as_ref().to_path_buf();
        let files = list_episode_files(&dir)?;
        let manifest_path = dir.join(MANIFEST_FILE);
        if !force {
            if let Some(m) = read_manifest(&manifest_path) {
                if is_fresh(&m, &files) {
                    return Ok((
                        Dataset {
                            dir,
                            episodes: m.episodes,
                        },
                        ManifestState::Fresh,
                    ));
                }
                tracing::info!("{}: manifest is stale, rebuilding", manifest_path.display());
            }
        }
        let episodes = files
            .par_iter()
            .map(|f| {
                let reader = EpisodeReader::open(dir.join(&f.name))?;
                Ok(ManifestEntry {
                    file: f.name.clone(),
                    size: f.size,
                    mtime_ns: f.mtime_ns,
                    meta: reader.meta().clone(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let state = match write_manifest(&manifest_path, &episodes) {
            Ok(()) => ManifestState::Rebuilt,
            Err(e) => {
                tracing::warn!("could not save the manifest: {e}");
                ManifestState::RebuiltNotSaved
            }
        };
        Ok((Dataset { dir, episodes }, state))
    }

    /// A dataset view over already-opened episodes, without touching any manifest.
    pub fn from_readers(dir: &Path, readers: impl IntoIterator<Item = EpisodeReader>) -> Self {
        let episodes = readers
            .into_iter()
            .map(|r| ManifestEntry {
                file: r
                    .path()
                    .file_name()
                    .map(|n| n.to_string_lossy().to_string())
                    .unwrap_or_default(),
                size: r.file_size(),
                mtime_ns: 0,
                meta: r.meta().clone(),
            })
            .collect();
        Dataset {
            dir: dir.into(),
            episodes,
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }
    pub fn episodes(&self) -> &[ManifestEntry] {
        &self.episodes
    }
    pub fn len(&self) -> usize {
        self.episodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }
    pub fn path_of(&self, i: usize) -> PathBuf {
        self.dir.join(&self.episodes[i].file)
    }

    /// A new dataset view with only the episodes the filter keeps. An empty result is an error
    /// that names the filter, because training on nothing is never what the user meant.
    pub fn filter(&self, f: &Filter) -> Result<Self> {
        let mut eps: Vec<ManifestEntry> = self
            .episodes
            .iter()
            .filter(|e| f.tasks.is_empty() || f.tasks.contains(&e.meta.info.task))
            .filter(|e| !f.only_successful || e.meta.success)
            .cloned()
            .collect();
        if !f.tasks.is_empty() {
            for t in &f.tasks {
                if !eps.iter().any(|e| &e.meta.info.task == t) {
                    let known: std::collections::BTreeSet<&str> = self
                        .episodes
                        .iter()
                        .map(|e| e.meta.info.task.as_str())
                        .collect();
                    return Err(DataError::Dataset {
                        path: self.dir.clone(),
                        reason: format!(
                            "filter `tasks`: no episode of task `{t}`; the dataset has {}",
                            known.into_iter().collect::<Vec<_>>().join(", ")
                        ),
                    });
                }
            }
        }
        if f.shortest.is_some() || f.random.is_some() {
            let mut by_task: BTreeMap<String, Vec<ManifestEntry>> = BTreeMap::new();
            for e in eps {
                by_task.entry(e.meta.info.task.clone()).or_default().push(e);
            }
            eps = Vec::new();
            for (_, mut group) in by_task {
                group.sort_by(|a, b| a.file.cmp(&b.file));
                if let Some(n) = f.shortest {
                    group.sort_by_key(|e| e.meta.num_steps);
                    group.truncate(n);
                }
                if let Some(n) = f.random {
                    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(f.random_seed);
                    group.shuffle(&mut rng);
                    group.truncate(n);
                }
                eps.extend(group);
            }
        }
        eps.sort_by(|a, b| a.file.cmp(&b.file));
        if let Some(n) = f.max_episodes {
            eps = self.cap_balanced(eps, n)?;
        }
        if eps.is_empty() {
            return Err(DataError::Dataset {
                path: self.dir.clone(),
                reason: format!("the filter {f:?} keeps no episode"),
            });
        }
        Ok(Dataset {
            dir: self.dir.clone(),
            episodes: eps,
        })
    }
}

impl Dataset {
    /// `max_episodes`: round-robin over the tasks (by name), each task's episodes in file-name
    /// order, until `n` are taken; the result is in file-name order. Refuses a cap that cannot
    /// keep one episode of every task.
    fn cap_balanced(&self, eps: Vec<ManifestEntry>, n: usize) -> Result<Vec<ManifestEntry>> {
        let mut by_task: BTreeMap<String, std::collections::VecDeque<ManifestEntry>> =
            BTreeMap::new();
        for e in eps {
            by_task
                .entry(e.meta.info.task.clone())
                .or_default()
                .push_back(e);
        }
        if n < by_task.len() {
            let tasks: Vec<&str> = by_task.keys().map(String::as_str).collect();
            return Err(DataError::Dataset {
                path: self.dir.clone(),
                reason: format!(
                    "filter `max_episodes = {n}` is smaller than the number of tasks the filter keeps ({}: {}), so it would drop whole tasks; raise `max_episodes` to at least {}, or choose tasks with `filter.tasks`",
                    tasks.len(),
                    tasks.join(", "),
                    tasks.len()
                ),
            });
        }
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let before = out.len();
            for group in by_task.values_mut() {
                if out.len() == n {
                    break;
                }
                if let Some(e) = group.pop_front() {
                    out.push(e);
                }
            }
            if out.len() == before {
                break; // fewer episodes than the cap: all kept
            }
        }
        out.sort_by(|a, b| a.file.cmp(&b.file));
        Ok(out)
    }
}

pub(crate) struct FileStat {
    pub(crate) name: String,
    size: u64,
    mtime_ns: u64,
}

pub(crate) fn list_episode_files(dir: &Path) -> Result<Vec<FileStat>> {
    if !dir.exists() {
        return Err(DataError::Dataset {
            path: dir.into(),
            reason: "does not exist".into(),
        });
    }
    if !dir.is_dir() {
        return Err(DataError::Dataset {
            path: dir.into(),
            reason:
                "is a file, not a dataset directory (for one episode use `heetr data info FILE`)"
                    .into(),
        });
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().to_string();
        // Hidden files include writers' temp files, which are never episodes.
        if name.starts_with('.') || !name.ends_with(".mcap") {
            continue;
        }
        // Follows symlinks (DirEntry::metadata does not): a dataset of links to episodes kept
        // elsewhere is a dataset, and a link to nothing is an error, not a skipped episode.
        let path = entry.path();
        let md = std::fs::metadata(&path).map_err(|e| DataError::Dataset {
            path: path.clone(),
            reason: format!("cannot read this episode file ({e}); a link to a missing file?"),
        })?;
        if !md.is_file() {
            continue;
        }
        let mtime_ns = md
            .modified()
            .ok()
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos() as u64);
        files.push(FileStat {
            name,
            size: md.len(),
            mtime_ns,
        });
    }
    if files.is_empty() {
        return Err(DataError::Dataset {
            path: dir.into(),
            reason: "holds no episode files (*.mcap); collect some with `heetr collect`".into(),
        });
    }
    files.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(files)
}

fn read_manifest(path: &Path) -> Option<Manifest> {
    let text = std::fs::read_to_string(path).ok()?;
    match serde_json::from_str::<Manifest>(&text) {
        Ok(m) if m.version == MANIFEST_VERSION => Some(m),
        Ok(_) => None,
        Err(e) => {
            tracing::warn!("{}: unreadable manifest ({e}), rebuilding", path.display());
            None
        }
    }
}

fn is_fresh(m: &Manifest, files: &[FileStat]) -> bool {
    m.episodes.len() == files.len()
        && m.episodes
            .iter()
            .zip(files)
            .all(|(e, f)| e.file == f.name && e.size == f.size && e.mtime_ns == f.mtime_ns)
}

fn write_manifest(path: &Path, episodes: &[ManifestEntry]) -> Result<()> {
    let m = Manifest {
        version: MANIFEST_VERSION,
        episodes: episodes.to_vec(),
    };
    let text = serde_json::to_string_pretty(&m).expect("manifest serializes");
    write_atomic(path, text.as_bytes())
}

/// `s` with every character outside `[A-Za-z0-9_-]` replaced by `_`: dataset, episode and
/// video file names made from task or run names.
pub fn file_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Temp file, fsync, rename: readers see the old file or the new one, never half of one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{camera, info, write_episode};

    /// Files named so that file-name order puts every `a` task episode first: the order that
    /// used to let a cap drop tasks `b` and `c`.
    fn three_tasks(dir: &Path) {
        for (task, n) in [("a-task", 5), ("b-task", 3), ("c-task", 1)] {
            for i in 0..n {
                let id = format!("{task}-{i}");
                let inf = info(&id, task, vec![camera("corner", 4, 4)], 2, 2);
                write_episode(
                    &dir.join(format!("{id}.mcap")),
                    inf,
                    5 + i,
                    i as u32,
                    Some(2),
                )
                .unwrap();
            }
        }
    }

    fn per_task(d: &Dataset) -> BTreeMap<String, Vec<String>> {
        let mut m: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for e in d.episodes() {
            m.entry(e.meta.info.task.clone())
                .or_default()
                .push(e.file.clone());
        }
        m
    }

    #[test]
    fn max_episodes_is_balanced_across_tasks() {
        let t = tempfile::tempdir().unwrap();
        three_tasks(t.path());
        let ds = Dataset::open(t.path()).unwrap();
        let cap = |n| {
            ds.filter(&Filter {
                max_episodes: Some(n),
                ..Default::default()
            })
            .unwrap()
        };
        // Round-robin a, b, c, a, b, a: every task kept, each task's first files by name.
        let m = per_task(&cap(6));
        assert_eq!(
            m["a-task"],
            ["a-task-0.mcap", "a-task-1.mcap", "a-task-2.mcap"]
        );
        assert_eq!(m["b-task"], ["b-task-0.mcap", "b-task-1.mcap"]);
        assert_eq!(m["c-task"], ["c-task-0.mcap"]);
        // Deterministic, and in file-name order.
        let files: Vec<String> = cap(6).episodes().iter().map(|e| e.file.clone()).collect();
        let mut sorted = files.clone();
        sorted.sort();
        assert_eq!(files, sorted);
        assert_eq!(cap(4).len(), 4);
        assert_eq!(per_task(&cap(4))["a-task"].len(), 2);
        // A cap above the total keeps everything.
        assert_eq!(cap(100).len(), 9);
        // After a task filter, the cap balances over the tasks left.
        let two = ds
            .filter(&Filter {
                tasks: vec!["a-task".into(), "c-task".into()],
                max_episodes: Some(2),
                ..Default::default()
            })
            .unwrap();
        assert_eq!(
            per_task(&two).values().map(Vec::len).collect::<Vec<_>>(),
            [1, 1]
        );
    }

    #[test]
    fn a_cap_that_would_drop_a_task_is_refused() {
        let t = tempfile::tempdir().unwrap();
        three_tasks(t.path());
        let ds = Dataset::open(t.path()).unwrap();
        let e = ds
            .filter(&Filter {
                max_episodes: Some(2),
                ..Default::default()
            })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&t.path().display().to_string())
                && e.contains("max_episodes = 2")
                && e.contains("3: a-task, b-task, c-task")
                && e.contains("at least 3")
                && e.contains("filter.tasks"),
            "{e}"
        );
    }
}
