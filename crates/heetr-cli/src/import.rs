//! `heetr import robomimic FILE | video DIR|FILES | lerobot DIR --out DIR`: flags, the progress
//! bar and the summary. The importers (reading through the Python readers, writing episodes,
//! resume) are heetr-collect's.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use heetr_collect::{ImportSpec, ImportSummary};

use crate::progress::Bar;

#[derive(Subcommand)]
pub enum ImportCmd {
    /// A robomimic HDF5 dataset (after dataset_states_to_obs.py), one MCAP episode per demo.
    Robomimic(RobomimicArgs),
    /// Video files (mp4, mkv, webm, avi), one video-only (MD) episode per file.
    Video(VideoArgs),
    /// A local LeRobot dataset (codebase v2.1 or v3.0), one MCAP episode per episode.
    Lerobot(LerobotArgs),
    /// ROS 2 bags (MCAP storage): topics mapped to cameras, proprio and action by a TOML file;
    /// one episode per bag (or per segment with --split-gap), on the primary camera's clock.
    Rosbag(RosbagArgs),
}

#[derive(Args, Debug, Clone)]
pub struct VideoArgs {
    /// A directory (searched recursively for .mp4 .mkv .webm .avi) or video files.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output dataset directory (created; a rerun resumes).
    #[arg(long)]
    pub out: PathBuf,
    /// Output frame rate: output step k is the source frame nearest t0 + k / FPS. Default: each
    /// file's own rate.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Frame size HxW: resized to cover it, then centre-cropped (the configs' image_size).
    #[arg(long, default_value = "84x84", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Camera name of the frames (configs/metaworld/*.toml train on `corner`).
    #[arg(long, default_value = "corner")]
    pub camera: String,
    /// CSV with columns file,task (file: path relative to the input directory, or the file
    /// name). Default: the task is the file's parent folder name.
    #[arg(long)]
    pub tasks_csv: Option<PathBuf>,
    /// Rewrite episodes of the same files that an earlier import wrote with other settings.
    #[arg(long)]
    pub overwrite: bool,
    /// Python interpreter with PyAV (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

#[derive(Args, Debug, Clone)]
pub struct RosbagArgs {
    /// Bags: rosbag2 directories (metadata.yaml + .mcap files) or .mcap files.
    #[arg(required = true)]
    pub bags: Vec<PathBuf>,
    /// The mapping TOML: task, [[cameras]] name + topic, [proprio] / [action] topic + fields
    /// (docs/IMPORT.md, section rosbag).
    #[arg(long)]
    pub mapping: PathBuf,
    /// Output dataset directory (created; a rerun resumes).
    #[arg(long)]
    pub out: PathBuf,
    /// Frame size HxW: centre-cropped to its aspect, then resized (the configs' image_size).
    #[arg(long, default_value = "84x84", value_parser = parse_size)]
    pub size: (u32, u32),
    /// A pause longer than SECONDS between two primary-camera frames starts a new episode
    /// (default: one episode per bag).
    #[arg(long, value_name = "SECONDS")]
    pub split_gap: Option<f64>,
    /// Rewrite episodes of these bags that an earlier import wrote with other settings.
    #[arg(long)]
    pub overwrite: bool,
    /// Python interpreter with mcap + mcap-ros2-support (default: HEETR_PYTHON, else
    /// <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

fn rosbag(a: RosbagArgs) -> Result<()> {
    let spec = heetr_collect::RosbagSpec {
        bags: a.bags,
        mapping: a.mapping,
        out: a.out,
        size: a.size,
        split_gap: a.split_gap,
        overwrite: a.overwrite,
        python: a.python,
    };
    let bar = Bar::new("episodes").stop_on_signals();
    let s = heetr_collect::import_rosbag(&spec, &bar).map_err(|e| bar.report(e))?;
    print_streamed(&s, "episodes");
    Ok(())
}

/// `84x84` -> (84, 84); `84` -> (84, 84).
pub fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("`{s}` is not HxW (e.g. 84x84)");
    let (h, w) = match s.split_once(['x', 'X']) {
        Some((h, w)) => (h.trim(), w.trim()),
        None => (s.trim(), s.trim()),
    };
    let (h, w) = (
        h.parse::<u32>().map_err(|_| bad())?,
        w.parse::<u32>().map_err(|_| bad())?,
    );
    if h == 0 || w == 0 {
        return Err(bad());
    }
    Ok((h, w))
}

fn video(a: VideoArgs) -> Result<()> {
    let spec = heetr_collect::VideoSpec {
        inputs: a.inputs,
        out: a.out,
        fps: a.fps,
        size: a.size,
        camera: a.camera,
        tasks_csv: a.tasks_csv,
        overwrite: a.overwrite,
        python: a.python,
    };
    let bar = Bar::new("videos").stop_on_signals();
    let s = heetr_collect::import_video(&spec, &bar).map_err(|e| bar.report(e))?;
    print_streamed(&s, "videos");
    if !s.failed.is_empty() {
        anyhow::bail!(
            "{} of {} videos could not be read (each named above); the other {} are in {}",
            s.failed.len(),
            s.selected,
            s.selected - s.failed.len(),
            s.out.display()
        );
    }
    Ok(())
}

#[derive(Args, Debug, Clone)]
pub struct LerobotArgs {
    /// The dataset root (holds meta/info.json, data/, videos/).
    pub dir: PathBuf,
    /// Output dataset directory (created; a rerun resumes).
    #[arg(long)]
    pub out: PathBuf,
    /// Frame size HxW: resized to cover it, then centre-cropped (the configs' image_size).
    #[arg(long, default_value = "84x84", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Cameras, comma separated (`front` for observation.images.front); default: every video
    /// feature.
    #[arg(long, alias = "camera", value_delimiter = ',')]
    pub cameras: Vec<String>,
    /// The feature to use as proprio (default observation.state, when the dataset has it).
    #[arg(long)]
    pub state: Option<String>,
    /// The feature to use as action (default action, when the dataset has it; without one the
    /// episodes are video-only or video + proprio: modally deficient).
    #[arg(long)]
    pub action: Option<String>,
    /// Import at most N episodes (the first N by episode index).
    #[arg(long)]
    pub max_episodes: Option<usize>,
    /// Task name for every episode (default: each episode's task string).
    #[arg(long)]
    pub task: Option<String>,
    /// Rewrite episodes of this dataset that an earlier import wrote with other settings.
    #[arg(long)]
    pub overwrite: bool,
    /// Python interpreter with pyarrow and PyAV (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

fn lerobot(a: LerobotArgs) -> Result<()> {
    let spec = heetr_collect::LerobotSpec {
        dir: a.dir,
        out: a.out,
        size: a.size,
        cameras: a.cameras,
        state: a.state,
        action: a.action,
        max_episodes: a.max_episodes,
        task: a.task,
        overwrite: a.overwrite,
        python: a.python,
    };
    let bar = Bar::new("episodes").stop_on_signals();
    let s = heetr_collect::import_lerobot(&spec, &bar).map_err(|e| bar.report(e))?;
    print_streamed(&s, "episodes");
    Ok(())
}

/// The summary of `heetr import video` / `heetr import lerobot`.
fn print_streamed(s: &heetr_collect::StreamSummary, unit: &str) {
    println!(
        "{}: {} episodes ({} of {} {unit} already there, {} imported now{}); camera(s) [{}], wrote {} frames, {:.1} MB",
        s.out.display(),
        s.episodes,
        s.already_there,
        s.selected,
        s.imported,
        if s.failed.is_empty() { String::new() } else { format!(", {} failed", s.failed.len()) },
        s.cameras
            .iter()
            .map(|c| format!("{} {}x{}", c.name, c.height, c.width))
            .collect::<Vec<_>>()
            .join(", "),
        s.steps,
        s.bytes as f64 / 1e6
    );
    if !s.tasks.is_empty() {
        let t: Vec<String> = s.tasks.iter().map(|(t, n)| format!("{t} ({n})")).collect();
        println!("tasks: {}", t.join(", "));
    }
    if s.imported > 0 && s.secs > 0.0 {
        println!(
            "imported {} {unit} in {:.1} s: {:.1} frames/s",
            s.imported,
            s.secs,
            s.steps as f64 / s.secs
        );
    }
    for m in &s.mapped {
        println!("mapped: {m}");
    }
    println!("dropped: {}", s.dropped.join("; "));
    for f in &s.failed {
        println!("failed: {f}");
    }
}

#[derive(Args, Debug, Clone)]
pub struct RobomimicArgs {
    /// The robomimic .hdf5 file, e.g. lift/ph/image.hdf5.
    pub file: PathBuf,
    /// Output dataset directory. It may hold only episodes of this same file (a rerun resumes).
    #[arg(long)]
    pub out: PathBuf,
    /// Cameras, comma separated (agentview, robot0_eye_in_hand, ...: the `<camera>_image` obs
    /// keys); default: every image key in the file.
    #[arg(long, alias = "camera", value_delimiter = ',')]
    pub cameras: Vec<String>,
    /// Import only the demos listed under /mask/KEY (robomimic's filter keys: train, valid, ...).
    #[arg(long)]
    pub filter_key: Option<String>,
    /// Import at most N demos (the first N in robomimic's integer order).
    #[arg(long)]
    pub max_demos: Option<usize>,
    /// Task name (default: env_args.env_name of the file, e.g. Lift).
    #[arg(long)]
    pub task: Option<String>,
    /// Rewrite episodes of this file that an earlier import wrote with other settings (e.g. other
    /// --cameras) instead of stopping. Never touches episodes from other sources.
    #[arg(long)]
    pub overwrite: bool,
    /// Python interpreter with h5py (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

pub fn run(cmd: ImportCmd) -> Result<()> {
    match cmd {
        ImportCmd::Video(a) => video(a),
        ImportCmd::Lerobot(a) => lerobot(a),
        ImportCmd::Rosbag(a) => rosbag(a),
        ImportCmd::Robomimic(a) => {
            let spec = ImportSpec {
                file: a.file,
                out: a.out,
                cameras: a.cameras,
                filter_key: a.filter_key,
                max_demos: a.max_demos,
                task: a.task,
                overwrite: a.overwrite,
                python: a.python,
            };
            // Ctrl-C / SIGTERM: the demo in flight is dropped, exit 130 / 143.
            let bar = Bar::new("demos").stop_on_signals();
            let summary =
                heetr_collect::import_robomimic(&spec, &bar).map_err(|e| bar.report(e))?;
            print(&summary);
            Ok(())
        }
    }
}

fn print(s: &ImportSummary) {
    println!(
        "{}: {} episodes ({} already there) of task {} from {}; {} cameras [{}], wrote {} steps, {:.1} MB",
        s.out.display(),
        s.episodes,
        s.already_there,
        s.task,
        s.file.display(),
        s.cameras.len(),
        s.cameras
            .iter()
            .map(|c| format!("{} {}x{}", c.name, c.height, c.width))
            .collect::<Vec<_>>()
            .join(", "),
        s.steps,
        s.bytes as f64 / 1e6
    );
    if s.imported > 0 && s.secs > 0.0 {
        // input rate over the demos actually read (skipped ones cost nothing)
        let share = s.imported as f64 / s.selected as f64;
        println!(
            "imported {} demos in {:.1} s: {:.2} demos/s, {:.1} steps/s, {:.1} MB/s of HDF5",
            s.imported,
            s.secs,
            s.imported as f64 / s.secs,
            s.steps as f64 / s.secs,
            s.file_bytes as f64 * share / 1e6 / s.secs
        );
    }
    println!("dropped: {}", s.dropped.join(", "));
}
