//! `heetr export lerobot DATASET --out DIR`: flags, the progress bar and the summary. The
//! exporter (reading the episodes, the Python writer, the atomic rename) is heetr-collect.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};

use crate::progress::Bar;

#[derive(Subcommand)]
pub enum ExportCmd {
    /// A LeRobot v3.0 dataset (meta/, data/, videos/), readable by `LeRobotDataset(repo_id,
    /// root=DIR)`.
    Lerobot(LerobotArgs),
}

#[derive(Args, Debug, Clone)]
pub struct LerobotArgs {
    /// The HEETR dataset directory (episodes of one layout: same cameras, proprio, action, rate).
    pub dataset: PathBuf,
    /// The LeRobot dataset directory to create (must not exist, or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Video codec: av1 (libsvtav1, LeRobot's default), h264 or hevc.
    #[arg(long, default_value = "av1")]
    pub codec: String,
    /// Constant rate factor of the videos (LeRobot's default 30; lower keeps frames closer).
    #[arg(long, default_value_t = 30)]
    pub crf: u32,
    /// `robot_type` written to meta/info.json.
    #[arg(long)]
    pub robot_type: Option<String>,
    /// Python interpreter with pyarrow + av (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

pub fn run(cmd: ExportCmd) -> Result<()> {
    match cmd {
        ExportCmd::Lerobot(a) => {
            let spec = heetr_collect::LerobotExportSpec {
                dataset: a.dataset,
                out: a.out,
                codec: a.codec,
                crf: a.crf,
                robot_type: a.robot_type,
                python: a.python,
            };
            let bar = Bar::new("episodes").stop_on_signals();
            let s = heetr_collect::export_lerobot(&spec, &bar).map_err(|e| bar.report(e))?;
            println!(
                "{}: LeRobot v3.0 dataset, {} episodes, {} frames at {} fps, {} tasks, {:.1} MB in {:.1} s",
                s.out.display(),
                s.episodes,
                s.frames,
                s.fps,
                s.tasks,
                s.bytes as f64 / 1e6,
                s.secs
            );
            for f in &s.features {
                println!("feature: {f}");
            }
            println!("dropped: {}", s.dropped.join("; "));
            Ok(())
        }
    }
}
