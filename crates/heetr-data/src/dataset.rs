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

/// Which episodes of a dataset to use. Applied in this order: tasks, shortest, random, max.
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
    /// At most this many episodes in all (first by file name).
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
            eps.truncate(n);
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
        let md = entry
            .metadata()
            .map_err(|e| DataError::io(entry.path(), e))?;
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
