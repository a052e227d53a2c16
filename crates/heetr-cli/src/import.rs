//! `heetr import robomimic FILE --out DIR`: flags, the progress bar and the summary. The
//! importer (reading through the Python reader, writing episodes, resume) is heetr-collect.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use heetr_collect::{ImportSpec, ImportSummary};

use crate::progress::Bar;

#[derive(Subcommand)]
pub enum ImportCmd {
    /// A robomimic HDF5 dataset (after dataset_states_to_obs.py), one MCAP episode per demo.
    Robomimic(RobomimicArgs),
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
