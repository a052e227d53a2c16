//! `heetr import video DIR|FILES --out DIR`: one video-only (MD) episode per video file. Decoding
//! is Python (`python -m heetr_env.video`, PyAV) behind heetr-env's reader; frames are resized
//! to cover `--size` and centre-cropped, resampled to `--fps` by the nearest frame. A file that
//! cannot be read is reported and skipped; the others are imported. Mapping and resume:
//! docs/IMPORT.md.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use heetr_data::{CameraRole, CameraSpec, EpisodeInfo, PolicyInfo};
use heetr_env::reader::ReaderError;
use heetr_env::stream::next_chunk;
use heetr_env::video::{VideoReader, NEXT_TIMEOUT};

use crate::error::{io, CollectError, Result};
use crate::output::{dataset_name, ensure_writable, file_safe};
use crate::streamed::{self, triage, write_episode, Job};
use crate::summary::StreamSummary;
use crate::Progress;

/// File name extensions taken from a directory (case-insensitive).
pub const VIDEO_EXTENSIONS: [&str; 4] = ["mp4", "mkv", "webm", "avi"];

/// One `heetr import video` command as plain values.
#[derive(Debug, Clone)]
pub struct VideoSpec {
    /// Directories (searched recursively for VIDEO_EXTENSIONS) and video files.
    pub inputs: Vec<PathBuf>,
    pub out: PathBuf,
    /// Output frame rate; `None`: each file's own rate.
    pub fps: Option<f64>,
    /// Output frame size (height, width).
    pub size: (u32, u32),
    /// The camera name the frames are stored under (configs name it: `corner` for Meta-World).
    pub camera: String,
    /// CSV with columns `file,task`; without it the task is the file's parent folder name.
    pub tasks_csv: Option<PathBuf>,
    /// Rewrite episodes an earlier import of the same files wrote with other settings.
    pub overwrite: bool,
    pub python: Option<PathBuf>,
}

/// `extra` key of the source file (absolute path).
const SOURCE_FILE: &str = "source_file";

/// One input file: where it is, the name it is known by in the CSV and in episode names.
#[derive(Debug, Clone)]
struct Input {
    path: PathBuf,
    /// Path relative to the directory it was found in (the file name for files named directly).
    rel: PathBuf,
}

/// Import the videos into `spec.out` and index it. Files that cannot be decoded are listed in
/// the summary's `failed` (the CLI exits non-zero); the rest are imported.
pub fn import_video(spec: &VideoSpec, progress: &dyn Progress) -> Result<StreamSummary> {
    let (h, w) = spec.size;
    if h == 0 || w == 0 {
        return Err(CollectError::Input(format!(
            "--size {h}x{w}: both sides must be positive"
        )));
    }
    if let Some(f) = spec.fps.filter(|f| !(f.is_finite() && *f > 0.0)) {
        return Err(CollectError::Input(format!(
            "--fps {f}: must be a positive number"
        )));
    }
    let camera = spec.camera.trim();
    if camera.is_empty() || file_safe(camera) != camera {
        return Err(CollectError::Input(format!(
            "--camera `{camera}`: use letters, digits, `_` or `-`"
        )));
    }
    let inputs = find_inputs(&spec.inputs)?;
    let tasks = match &spec.tasks_csv {
        Some(csv) => Some(read_tasks_csv(csv)?),
        None => None,
    };
    let python = heetr_env::python::discover(spec.python.as_deref())?;
    let first = spec.inputs.first().cloned().unwrap_or_default();
    let mut reader = VideoReader::spawn(&python, &first)?;
    ensure_writable(&spec.out)?;
    let _lock = heetr_data::DatasetLock::acquire(&spec.out)?;
    let jobs = plan(spec, &inputs, tasks.as_ref(), reader.source.hello())?;
    let selected = jobs.len();
    let ours = |i: &EpisodeInfo| i.source == "video";
    let (todo, done) = triage(&spec.out, jobs, &ours, "videos", spec.overwrite, progress)?;
    if done > 0 {
        progress.warning(&format!(
            "{done} of {selected} videos are already in {} (same file and settings): skipped",
            spec.out.display()
        ));
    }

    progress.start(selected as u64);
    progress.advance(done as u64);
    let started = Instant::now();
    let (mut steps, mut bytes, mut written) = (0u64, 0u64, 0usize);
    let mut failed = Vec::new();
    let mut tasks_done: BTreeMap<String, usize> = BTreeMap::new();
    for mut job in todo.iter().cloned() {
        if progress.should_stop() {
            break;
        }
        let file = PathBuf::from(&job.info.extra[SOURCE_FILE]);
        let opened = reader.open(&file, h, w, spec.fps, camera);
        let (info, layout) = match opened {
            Ok(x) => x,
            // Ctrl-C signals the whole foreground group: the reader's end is the stop
            Err(_) if progress.should_stop() => break,
            Err(e) if is_bad_file(&e) => {
                failed.push(e.to_string());
                progress.warning(&format!("skipped: {e}"));
                progress.advance(1);
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        job.info.control_hz = info.fps;
        let x = &mut job.info.extra;
        x.insert("source_codec".into(), info.codec.clone());
        x.insert("source_fps".into(), format!("{}", info.src_fps));
        x.insert(
            "source_size".into(),
            format!("{}x{}", info.height, info.width),
        );
        if let Some(n) = info.frames {
            x.insert("source_frames".into(), n.to_string());
        }
        if let Some(p) = &info.pix_fmt {
            x.insert("source_pix_fmt".into(), p.clone());
        }
        let source = &mut reader.source;
        let res = write_episode(
            &job,
            &layout,
            |max| Ok(next_chunk(source, max, &layout, NEXT_TIMEOUT)?),
            progress,
        );
        match res {
            Ok(Some((s, b))) => {
                steps += s;
                bytes += b;
                written += 1;
                *tasks_done.entry(job.info.task.clone()).or_default() += 1;
                progress.advance(1);
                progress.status(&format!("{steps} frames"));
            }
            Ok(None) => break,
            Err(_) if progress.should_stop() => break, // the stop reached the reader too
            Err(CollectError::Reader(e)) if is_bad_file(&e) => {
                failed.push(e.to_string());
                progress.warning(&format!("skipped: {e}"));
                progress.advance(1);
            }
            Err(e) => {
                return Err(CollectError::Import {
                    file,
                    out: spec.out.clone(),
                    source: Box::new(e),
                })
            }
        }
    }
    progress.finish();
    let _ = reader.source.close();
    let secs = started.elapsed().as_secs_f64();
    let stopped = progress.should_stop() && written + failed.len() < todo.len();
    let episodes = streamed::finish(&spec.out, stopped, done, written, selected)?;
    Ok(StreamSummary {
        out: spec.out.clone(),
        episodes,
        already_there: done,
        imported: written,
        selected,
        source: first,
        tasks: tasks_done.into_iter().collect(),
        cameras: vec![heetr_env::robomimic::CameraShape {
            name: camera.to_string(),
            height: h,
            width: w,
        }],
        steps,
        bytes,
        secs,
        mapped: vec![format!(
            "video frames -> /camera/{camera}/image ({h}x{w}, resized to cover, centre-cropped{})",
            match spec.fps {
                Some(f) => format!(", resampled to {f} fps by the nearest frame"),
                None => ", at each file's own frame rate".into(),
            }
        )],
        dropped: vec!["audio and subtitle streams".into()],
        failed,
    })
}

/// The reader rejected this file (corrupt, truncated, not a video): skip it, go on.
fn is_bad_file(e: &ReaderError) -> bool {
    matches!(e, ReaderError::Input { kind, .. } if kind == "bad_video")
}

fn is_video(p: &Path) -> bool {
    p.extension()
        .and_then(|x| x.to_str())
        .is_some_and(|x| VIDEO_EXTENSIONS.contains(&x.to_ascii_lowercase().as_str()))
}

/// Directories are searched recursively (sorted, hidden entries skipped); files are taken as
/// named, whatever their extension.
fn find_inputs(args: &[PathBuf]) -> Result<Vec<Input>> {
    if args.is_empty() {
        return Err(CollectError::Input(
            "no input: pass a directory of videos or video files".into(),
        ));
    }
    let mut out = Vec::new();
    for a in args {
        if a.is_dir() {
            let mut found = Vec::new();
            walk(a, &mut found)?;
            found.sort();
            if found.is_empty() {
                return Err(CollectError::Input(format!(
                    "{}: no video files ({}) in this directory or below",
                    a.display(),
                    VIDEO_EXTENSIONS.join(", ")
                )));
            }
            for p in found {
                let rel = p.strip_prefix(a).unwrap_or(&p).to_path_buf();
                out.push(Input { path: p, rel });
            }
        } else if a.is_file() {
            let rel = PathBuf::from(a.file_name().unwrap_or_default());
            out.push(Input {
                path: a.clone(),
                rel,
            });
        } else {
            return Err(CollectError::Input(format!(
                "{}: no such file or directory",
                a.display()
            )));
        }
    }
    Ok(out)
}

fn walk(dir: &Path, found: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(io(format!("cannot list {}", dir.display())))?;
    for e in entries.flatten() {
        let p = e.path();
        if e.file_name().to_string_lossy().starts_with('.') {
            continue;
        }
        if p.is_dir() {
            walk(&p, found)?;
        } else if is_video(&p) {
            found.push(p);
        }
    }
    Ok(())
}

/// `file,task` rows (a header row `file,task` is skipped). A task holds no comma, so a row is
/// split at its last comma; `file` is matched against the path relative to the input
/// directory, then against the file name.
fn read_tasks_csv(csv: &Path) -> Result<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(csv)
        .map_err(io(format!("cannot read {} (--tasks-csv)", csv.display())))?;
    let mut map = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some((file, task)) = line.rsplit_once(',') else {
            return Err(CollectError::Input(format!(
                "{} line {}: `{line}` is not `file,task`",
                csv.display(),
                i + 1
            )));
        };
        let (file, task) = (unquote(file), unquote(task));
        if i == 0 && file.eq_ignore_ascii_case("file") && task.eq_ignore_ascii_case("task") {
            continue;
        }
        if file.is_empty() || task.is_empty() {
            return Err(CollectError::Input(format!(
                "{} line {}: empty file or task in `{line}`",
                csv.display(),
                i + 1
            )));
        }
        map.insert(file, task);
    }
    Ok(map)
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    s.strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .unwrap_or(s)
        .to_string()
}

/// The task of an input: its row in the CSV, else its parent folder's name.
fn task_of(input: &Input, tasks: Option<&BTreeMap<String, String>>) -> Result<String> {
    if let Some(t) = tasks {
        let rel = input.rel.to_string_lossy().replace('\\', "/");
        let name = input
            .path
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        return t
            .get(&rel)
            .or_else(|| t.get(&name))
            .cloned()
            .ok_or_else(|| {
                CollectError::Input(format!(
                    "{}: no row for it in --tasks-csv (add `{rel},TASK`)",
                    input.path.display()
                ))
            });
    }
    let parent = input.path.canonicalize().ok().and_then(|p| {
        p.parent()
            .and_then(|d| d.file_name())
            .map(|n| n.to_string_lossy().to_string())
    });
    parent.filter(|p| !p.is_empty()).ok_or_else(|| {
        CollectError::Input(format!(
            "{}: no parent folder to name its task; pass --tasks-csv",
            input.path.display()
        ))
    })
}

/// The episode's file stem: its relative path without the extension, `/` as `_`.
fn episode_stem(input: &Input) -> String {
    let rel = input.rel.with_extension("");
    file_safe(&rel.to_string_lossy().replace(['/', '\\'], "_"))
}

fn plan(
    spec: &VideoSpec,
    inputs: &[Input],
    tasks: Option<&BTreeMap<String, String>>,
    hello: &heetr_env::Hello,
) -> Result<Vec<Job>> {
    let mut versions: BTreeMap<String, String> = hello.versions.clone();
    versions.insert("python".into(), hello.python.clone());
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    let dataset = dataset_name(&spec.out);
    let (h, w) = spec.size;
    let mut by_stem: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut jobs = Vec::with_capacity(inputs.len());
    for input in inputs {
        let file = input
            .path
            .canonicalize()
            .map_err(io(format!("cannot resolve {}", input.path.display())))?;
        let stem = episode_stem(input);
        if let Some(other) = by_stem.insert(stem.clone(), file.clone()) {
            return Err(CollectError::Input(format!(
                "{} and {} would both be episode {stem}.mcap; rename one or import them into separate --out directories",
                other.display(),
                file.display()
            )));
        }
        let task = task_of(input, tasks)?;
        let bytes = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0);
        let mut extra = BTreeMap::new();
        extra.insert(SOURCE_FILE.into(), file.display().to_string());
        extra.insert("source_bytes".into(), bytes.to_string());
        extra.insert(
            "fps".into(),
            match spec.fps {
                Some(f) => format!("{f} (nearest frame)"),
                None => "source".into(),
            },
        );
        extra.insert("resize".into(), format!("{h}x{w} cover + centre crop"));
        extra.insert("image_convention".into(), "upright".into());
        let info = EpisodeInfo {
            episode_id: stem.clone(),
            dataset: dataset.clone(),
            source: "video".into(),
            task,
            variation: None,
            // the file's own rate when --fps is not given: set once the file is opened
            control_hz: spec.fps.unwrap_or(0.0),
            cameras: vec![CameraSpec {
                name: spec.camera.trim().to_string(),
                role: CameraRole::Primary,
                height: h,
                width: w,
            }],
            proprio: None,
            action: None,
            seed: 0,
            policy: PolicyInfo {
                kind: "unknown".into(),
                noise: 0.0,
            },
            versions: versions.clone(),
            extra,
        };
        jobs.push(Job {
            path: spec.out.join(format!("{stem}.mcap")),
            info,
            steps: None,
            label: input.path.display().to_string(),
        });
    }
    Ok(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(rel: &str) -> Input {
        Input {
            path: PathBuf::from("/v").join(rel),
            rel: PathBuf::from(rel),
        }
    }

    #[test]
    fn stems_follow_the_relative_path() {
        assert_eq!(
            episode_stem(&input("door-open/clip 1.mp4")),
            "door-open_clip_1"
        );
        assert_eq!(episode_stem(&input("a.webm")), "a");
    }

    #[test]
    fn tasks_csv_rows_split_at_the_last_comma() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("tasks.csv");
        std::fs::write(
            &csv,
            "file,task\n\"a,b.mp4\",door-open\nsub/c.mkv,drawer-close\n\n",
        )
        .unwrap();
        let t = read_tasks_csv(&csv).unwrap();
        assert_eq!(t["a,b.mp4"], "door-open");
        assert_eq!(t["sub/c.mkv"], "drawer-close");
        assert_eq!(
            task_of(&input("sub/c.mkv"), Some(&t)).unwrap(),
            "drawer-close"
        );
        let e = task_of(&input("d.mp4"), Some(&t)).unwrap_err().to_string();
        assert!(
            e.contains("no row for it in --tasks-csv (add `d.mp4,TASK`)"),
            "{e}"
        );
        std::fs::write(&csv, "file,task\nbroken line\n").unwrap();
        let e = read_tasks_csv(&csv).unwrap_err().to_string();
        assert!(
            e.contains("line 2: `broken line` is not `file,task`"),
            "{e}"
        );
    }
}
