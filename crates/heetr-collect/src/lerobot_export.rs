//! `heetr export lerobot DATASET --out DIR`: a HEETR dataset as a LeRobot v3.0 dataset. The
//! episodes are read here (heetr-data, the one reader of the format) and sent to
//! `python -m heetr_env.lerobot_export` (pyarrow + PyAV), which writes the parquet files, the
//! videos and the metadata. The export is built in a hidden sibling directory and renamed to
//! `--out` at the end, so an interrupted or failed export leaves no half-written dataset.
//! Feature mapping: docs/IMPORT.md, section "Export to LeRobot".

use std::path::{Path, PathBuf};
use std::time::Instant;

use heetr_data::{DataError, Dataset, DatasetLock, EpisodeReader, ManifestEntry};
use heetr_env::lerobot_export::{CreateSpec, ExportCamera, LerobotWriter, CHUNK_BYTES};

use crate::error::{io, CollectError, Result};
use crate::Progress;

/// One `heetr export lerobot` command as plain values.
#[derive(Debug, Clone)]
pub struct LerobotExportSpec {
    /// The HEETR dataset directory.
    pub dataset: PathBuf,
    /// The LeRobot dataset directory to create (must not exist, or be empty).
    pub out: PathBuf,
    /// `av1` (LeRobot's default, libsvtav1), `h264` or `hevc`.
    pub codec: String,
    /// Constant rate factor (LeRobot's default 30; lower is closer to the source frames).
    pub crf: u32,
    /// `robot_type` in meta/info.json.
    pub robot_type: Option<String>,
    /// Python interpreter with pyarrow + av.
    pub python: Option<PathBuf>,
}

/// What an export did (the CLI prints it).
#[derive(Debug, Clone)]
pub struct ExportSummary {
    pub out: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    pub fps: f64,
    /// `heetr -> LeRobot` feature lines.
    pub features: Vec<String>,
    /// What of the episodes LeRobot's layout does not hold.
    pub dropped: Vec<String>,
    /// Bytes of the dataset written, and the seconds it took.
    pub bytes: u64,
    pub secs: f64,
    /// pyarrow, av versions of the writer.
    pub versions: Vec<(String, String)>,
}

/// The LeRobot features every episode must share (LeRobot declares them once per dataset).
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    cameras: Vec<ExportCamera>,
    state: Option<Vec<String>>,
    action: Option<Vec<String>>,
    fps: f64,
}

fn layout_of(e: &ManifestEntry) -> Layout {
    let i = &e.meta.info;
    Layout {
        cameras: i
            .cameras
            .iter()
            .map(|c| ExportCamera {
                name: c.name.clone(),
                height: c.height,
                width: c.width,
            })
            .collect(),
        state: i.proprio.as_ref().map(|v| v.names.clone()),
        action: i.action.as_ref().map(|v| v.names.clone()),
        fps: i.control_hz,
    }
}

/// Why two episodes cannot share one LeRobot dataset, in words.
fn differs(a: &Layout, b: &Layout) -> Option<String> {
    let cams = |l: &Layout| {
        l.cameras
            .iter()
            .map(|c| format!("{} {}x{}", c.name, c.height, c.width))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let vec = |v: &Option<Vec<String>>| match v {
        None => "none".to_string(),
        Some(n) => format!("{} ({})", n.len(), n.join(" ")),
    };
    if a.cameras != b.cameras {
        Some(format!("cameras [{}] against [{}]", cams(b), cams(a)))
    } else if a.state != b.state {
        Some(format!(
            "proprio {} against {}",
            vec(&b.state),
            vec(&a.state)
        ))
    } else if a.action != b.action {
        Some(format!(
            "action {} against {}",
            vec(&b.action),
            vec(&a.action)
        ))
    } else if (a.fps - b.fps).abs() > 1e-9 {
        Some(format!("control_hz {} against {}", b.fps, a.fps))
    } else {
        None
    }
}

/// The hidden directory `.<out name>.<what>` beside `out`.
fn sibling(out: &Path, what: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "lerobot".into());
    out.with_file_name(format!(".{name}.{what}"))
}

/// The hidden directory the export is built in, beside `out`.
fn partial_dir(out: &Path) -> PathBuf {
    sibling(out, "partial")
}

/// One export per `--out`: heetr-data's [`DatasetLock`] on the hidden sibling `.<out>.lock`
/// (not inside the build directory, which a rerun removes and the end renames), held from
/// before `--out` is looked at until the export ends. A second export to the same `--out` stops
/// at once, naming the holder, instead of removing the first one's build directory as the
/// leftover of an interrupted export. The lock directory is removed when the export ends, however
/// it ends short of `kill -9` (a lock left then blocks no one): an export that locked the file
/// just before it was removed finds its lock not current and acquires again.
struct ExportLock {
    dir: PathBuf,
    _lock: DatasetLock,
}

impl ExportLock {
    fn acquire(out: &Path) -> Result<ExportLock> {
        let dir = sibling(out, "lock");
        loop {
            let lock = DatasetLock::acquire(&dir).map_err(|e| match e {
                DataError::Locked { holder, .. } => CollectError::Input(format!(
                    "{} is being exported by another process: {holder} (it holds {}); wait for it to finish (or stop it), or pass another --out",
                    out.display(),
                    dir.display()
                )),
                e => e.into(),
            })?;
            if lock.is_current() {
                return Ok(ExportLock { dir, _lock: lock });
            }
        }
    }
}

impl Drop for ExportLock {
    fn drop(&mut self) {
        // removed while held; the lock itself goes with the field after this
        let _ = std::fs::remove_file(self.dir.join(heetr_data::LOCK_FILE));
        let _ = std::fs::remove_dir(&self.dir);
    }
}

/// Export `spec.dataset` to `spec.out`.
pub fn export_lerobot(spec: &LerobotExportSpec, progress: &dyn Progress) -> Result<ExportSummary> {
    if !spec.dataset.is_dir() {
        return Err(CollectError::Input(format!(
            "{}: no such dataset directory; pass a directory of HEETR episodes (heetr collect / import)",
            spec.dataset.display()
        )));
    }
    if !["av1", "h264", "hevc"].contains(&spec.codec.as_str()) {
        return Err(CollectError::Input(format!(
            "--codec {}: use av1 (LeRobot's default), h264 or hevc",
            spec.codec
        )));
    }
    if spec.crf > 63 {
        return Err(CollectError::Input(format!(
            "--crf {}: use 0..=63",
            spec.crf
        )));
    }
    let _lock = ExportLock::acquire(&spec.out)?;
    if spec.out.exists() {
        let empty = spec.out.is_dir()
            && std::fs::read_dir(&spec.out)
                .map(|mut d| d.next().is_none())
                .unwrap_or(false);
        if !empty {
            return Err(CollectError::Input(format!(
                "{} already exists; the export never writes into existing data: pass a new --out",
                spec.out.display()
            )));
        }
    }
    let ds = Dataset::open(&spec.dataset).map_err(|source| CollectError::Index {
        dir: spec.dataset.clone(),
        source,
    })?;
    let entries = ds.episodes();
    let Some(first) = entries.first() else {
        return Err(CollectError::Input(format!(
            "{}: no episodes to export",
            spec.dataset.display()
        )));
    };
    let layout = layout_of(first);
    for e in &entries[1..] {
        if let Some(why) = differs(&layout, &layout_of(e)) {
            return Err(CollectError::Input(format!(
                "{}: {} has {why} of {}; a LeRobot dataset declares one set of features, so export episodes of one layout at a time (heetr data info lists them)",
                spec.dataset.display(),
                e.file,
                first.file
            )));
        }
    }
    for c in &layout.cameras {
        if c.height % 2 == 1 || c.width % 2 == 1 {
            return Err(CollectError::Input(format!(
                "{}: camera {} is {}x{}; LeRobot's yuv420p videos need an even height and width (re-import with an even --size)",
                spec.dataset.display(),
                c.name,
                c.height,
                c.width
            )));
        }
    }

    let partial = partial_dir(&spec.out);
    if partial.exists() {
        progress.warning(&format!(
            "removing {} left by an interrupted export; exporting from the start",
            partial.display()
        ));
        std::fs::remove_dir_all(&partial)
            .map_err(io(format!("cannot remove {}", partial.display())))?;
    }
    if let Some(parent) = partial.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(io(format!("cannot create {} (--out)", parent.display())))?;
    }
    let started = Instant::now();
    let mut exported = 0;
    let stopped = |exported| export_stopped(spec, &partial, exported, entries.len());
    // A stop asked for while the writer finishes (or that killed it: Ctrl-C reaches the Python
    // writer too) abandons the export all the same: the dataset is renamed into place whole or
    // not at all.
    let result = write(spec, &ds, &layout, &partial, progress, &mut exported).and_then(|x| {
        if progress.should_stop() {
            Err(stopped(exported))
        } else {
            Ok(x)
        }
    });
    let (finished, versions) = match result {
        Ok(x) => x,
        Err(e) => {
            // the writer has exited (dropped in `write`), so nothing writes here any more
            let _ = std::fs::remove_dir_all(&partial);
            if progress.should_stop() {
                return Err(stopped(exported));
            }
            return Err(e);
        }
    };
    if spec.out.exists() {
        std::fs::remove_dir(&spec.out).map_err(io(format!(
            "cannot replace the empty {}",
            spec.out.display()
        )))?;
    }
    std::fs::rename(&partial, &spec.out).map_err(io(format!(
        "cannot rename {} to {}",
        partial.display(),
        spec.out.display()
    )))?;
    let bytes = dir_bytes(&spec.out);
    let mut features: Vec<String> = layout
        .cameras
        .iter()
        .map(|c| {
            format!(
                "/camera/{0}/image -> observation.images.{0} (video {1}, {2}x{3})",
                c.name, spec.codec, c.height, c.width
            )
        })
        .collect();
    if let Some(s) = &layout.state {
        features.push(format!(
            "/proprio -> observation.state (float32 {})",
            s.len()
        ));
    }
    if let Some(a) = &layout.action {
        features.push(format!("/action -> action (float32 {})", a.len()));
    }
    features.push("task -> meta/tasks.parquet, task_index".into());
    Ok(ExportSummary {
        out: spec.out.clone(),
        episodes: finished.episodes,
        frames: finished.frames,
        tasks: finished.tasks,
        fps: layout.fps,
        features,
        dropped: vec![
            "goal frames (/goal/<camera>/image)".into(),
            "success, first_success_step".into(),
            "episode metadata (source, variation, seed, policy, extra.*)".into(),
        ],
        bytes,
        secs: started.elapsed().as_secs_f64(),
        versions,
    })
}

fn write(
    spec: &LerobotExportSpec,
    ds: &Dataset,
    layout: &Layout,
    root: &Path,
    progress: &dyn Progress,
    exported: &mut usize,
) -> Result<(heetr_env::lerobot_export::Finished, Vec<(String, String)>)> {
    let python = heetr_env::python::discover(spec.python.as_deref())?;
    let what = format!("exporting {}", spec.dataset.display());
    let mut w = LerobotWriter::spawn(&python, what)?;
    w.create(&CreateSpec {
        root,
        fps: layout.fps,
        robot_type: spec.robot_type.as_deref(),
        codec: &spec.codec,
        crf: spec.crf,
        cameras: &layout.cameras,
        state: layout.state.as_deref(),
        action: layout.action.as_deref(),
    })?;
    let frame_bytes: Vec<usize> = layout
        .cameras
        .iter()
        .map(|c| c.height as usize * c.width as usize * 3)
        .collect();
    let per_step = frame_bytes.iter().sum::<usize>().max(1);
    let per_chunk = (CHUNK_BYTES / per_step).max(1);
    let sd = layout.state.as_ref().map_or(0, Vec::len);
    let ad = layout.action.as_ref().map_or(0, Vec::len);
    progress.start(ds.episodes().len() as u64);
    // asked before every episode and every chunk of frames
    let stop = |exported| export_stopped(spec, root, exported, ds.episodes().len());
    for (i, e) in ds.episodes().iter().enumerate() {
        if progress.should_stop() {
            return Err(stop(*exported));
        }
        let path = ds.dir().join(&e.file);
        let data = EpisodeReader::open(&path)
            .and_then(|r| r.decode())
            .map_err(|source| CollectError::Index {
                dir: spec.dataset.clone(),
                source,
            })?;
        let n = data.num_steps();
        w.episode(i, &e.meta.info.task, n)?;
        let mut start = 0;
        while start < n {
            if progress.should_stop() {
                return Err(stop(*exported));
            }
            let end = (start + per_chunk).min(n);
            let images: Vec<&[u8]> = data
                .frames
                .iter()
                .zip(&frame_bytes)
                .map(|(f, &b)| &f[start * b..end * b])
                .collect();
            let state = data.proprio.as_ref().map(|p| &p[start * sd..end * sd]);
            let action = data.action.as_ref().map(|a| &a[start * ad..end * ad]);
            w.frames(end - start, &layout.cameras, &images, state, action)?;
            start = end;
        }
        w.end_episode()?;
        *exported += 1;
        progress.advance(1);
    }
    progress.status("writing parquet and metadata");
    let finished = w.finish()?;
    let versions = w.versions.clone().into_iter().collect();
    let _ = w.close();
    progress.finish();
    Ok((finished, versions))
}

/// The export stopped by the user after `exported` of `total` episodes, built in `partial`.
fn export_stopped(
    spec: &LerobotExportSpec,
    partial: &Path,
    exported: usize,
    total: usize,
) -> CollectError {
    CollectError::ExportStopped {
        exported,
        total,
        out: spec.out.clone(),
        partial: partial.to_path_buf(),
    }
}

fn dir_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            total += dir_bytes(&p);
        } else {
            total += e.metadata().map(|m| m.len()).unwrap_or(0);
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_that_differ_say_how() {
        let cam = |h| ExportCamera {
            name: "corner".into(),
            height: h,
            width: 84,
        };
        let a = Layout {
            cameras: vec![cam(84)],
            state: Some(vec!["x".into()]),
            action: None,
            fps: 80.0,
        };
        assert_eq!(differs(&a, &a.clone()), None);
        let b = Layout {
            cameras: vec![cam(64)],
            ..a.clone()
        };
        assert_eq!(
            differs(&a, &b).unwrap(),
            "cameras [corner 64x84] against [corner 84x84]"
        );
        let c = Layout {
            action: Some(vec!["dx".into()]),
            ..a.clone()
        };
        assert_eq!(differs(&a, &c).unwrap(), "action 1 (dx) against none");
        assert_eq!(
            partial_dir(Path::new("/x/out")),
            PathBuf::from("/x/.out.partial")
        );
    }
}
