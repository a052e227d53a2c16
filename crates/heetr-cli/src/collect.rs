//! `heetr collect metaworld|robosuite`: flags, the progress bar and the summary. The engine
//! (plans, seeds, resume, the worker pool, episode writing) is heetr-collect.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand, ValueEnum};
use heetr_collect::{CollectSpec, Suite, Summary};
use heetr_env::Split;

use crate::progress::Bar;

#[derive(Subcommand)]
pub enum CollectCmd {
    /// Meta-World v3 tasks with the scripted experts (goal injected), one MCAP file per episode.
    Metaworld(MetaworldArgs),
    /// robosuite 1.5.2 tasks (Panda, OSC_POSE) with the scripted experts, one MCAP file per episode.
    Robosuite(RobosuiteArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// The paper's three datasets (section 3): `target/` (75 MS demos for each of the 5 ML45
    /// test tasks), `ms-pretrain/` (pick-out-of-hole, door-open, pick-place-wall, 15 MS each) and
    /// `md-pretrain/` (video only, 100 for each of the other 42 ML45 train tasks); successes only.
    Figure2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    Train,
    /// Validation starts (for val demos: action MSE on held-out demos when choosing).
    Val,
    Test,
}

/// The flags both suites share, with the same defaults and help.
#[derive(Args, Debug, Clone)]
pub struct CommonArgs {
    /// Square image size in pixels.
    #[arg(long, default_value_t = 84)]
    pub resolution: u32,
    /// Seed of the action noise (and recorded in every episode).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Env servers running in parallel.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Keep only successful episodes; failures do not count against --episodes.
    #[arg(long)]
    pub only_successful: bool,
    /// Stop an episode once success has held for this many consecutive steps.
    #[arg(long, default_value_t = 10)]
    pub success_hold: u32,
    /// Variation split. Collection uses `train`; `test` variations are held out for evaluation.
    #[arg(long, value_enum, default_value_t = SplitArg::Train)]
    pub split: SplitArg,
    /// Python interpreter of the env server (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

#[derive(Args, Debug, Clone)]
pub struct MetaworldArgs {
    /// Tasks, comma separated (`door-lock` or `door-lock-v3`).
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["benchmark", "preset"])]
    pub tasks: Vec<String>,
    /// All tasks of a benchmark split: ml45-train, ml45-test, ml10-train, ml10-test, all.
    #[arg(long, conflicts_with = "preset")]
    pub benchmark: Option<String>,
    /// Tasks of --benchmark to leave out, comma separated (e.g. the MS tasks, so an MD set is
    /// the paper's "other 42").
    #[arg(long, value_delimiter = ',', requires = "benchmark")]
    pub exclude: Vec<String>,
    /// Episodes per task (kept episodes: successes only with --only-successful).
    #[arg(long, default_value_t = 10, conflicts_with = "preset")]
    pub episodes: u32,
    /// Recorded modalities, comma separated: video, proprio, action. `video` alone is modally
    /// deficient (MD); the episodes then hold no proprio or action channel at all.
    #[arg(
        long,
        default_value = "video,proprio,action",
        conflicts_with = "preset"
    )]
    pub modalities: String,
    /// Gaussian action noise, std = NOISE x action range (PLEX), clipped to the action box.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Cameras, comma separated (corner, corner2, corner3, corner4, topview, behindGripper, gripperPOV).
    #[arg(long, value_delimiter = ',', default_value = "corner")]
    pub camera: Vec<String>,
    /// Output dataset directory (with --preset: the parent of the three datasets).
    #[arg(long)]
    pub out: PathBuf,
    /// Stop an episode after this many actions (Meta-World's horizon is 500).
    #[arg(long, default_value_t = 500)]
    pub max_steps: u32,
    /// Fraction of each big mesh's triangles the renderer draws, in (0, 1]; 1 = the full meshes.
    /// 0.1 renders a frame ~3x faster in software GL, the frames ~1 grey level apart and the
    /// physics unchanged (docs/BENCHMARKS.md, "Fewer triangles"). Recorded in every episode;
    /// evaluate with the same value.
    #[arg(long, default_value_t = 1.0)]
    pub mesh_detail: f64,
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Args, Debug, Clone)]
pub struct RobosuiteArgs {
    /// Tasks, comma separated: Lift, Stack, Door, PickPlaceCan, PickPlaceMilk, PickPlaceBread,
    /// PickPlaceCereal, NutAssemblySquare, NutAssemblyRound (case-insensitive).
    #[arg(long, value_delimiter = ',', required_unless_present = "benchmark")]
    pub tasks: Vec<String>,
    /// All tasks of a benchmark: `paper` (the 9 tasks above) or `all`.
    #[arg(long)]
    pub benchmark: Option<String>,
    /// Episodes per task (kept episodes: successes only with --only-successful).
    #[arg(long, default_value_t = 10)]
    pub episodes: u32,
    /// Recorded modalities, comma separated: video, proprio, action.
    #[arg(long, default_value = "video,proprio,action")]
    pub modalities: String,
    /// Gaussian action noise, std = NOISE x action range, clipped to the action box.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Cameras, comma separated (agentview, robot0_eye_in_hand, frontview, birdview, sideview).
    #[arg(
        long,
        alias = "cameras",
        value_delimiter = ',',
        default_value = "agentview"
    )]
    pub camera: Vec<String>,
    /// Output dataset directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Stop an episode after this many actions (PLEX caps robosuite episodes at 700).
    #[arg(long, default_value_t = 700)]
    pub max_steps: u32,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run(cmd: CollectCmd) -> Result<()> {
    let spec = match cmd {
        CollectCmd::Metaworld(a) => CollectSpec {
            tasks: a.tasks,
            benchmark: a.benchmark,
            exclude: a.exclude,
            preset: a.preset.map(|p| match p {
                Preset::Figure2 => heetr_collect::Preset::Figure2,
            }),
            episodes: a.episodes,
            modalities: heetr_collect::parse_modalities(&a.modalities)?,
            noise: a.noise,
            cameras: a.camera,
            out: a.out,
            max_steps: a.max_steps,
            mesh_detail: a.mesh_detail,
            ..common(Suite::Metaworld, a.common)
        },
        CollectCmd::Robosuite(a) => CollectSpec {
            tasks: a.tasks,
            benchmark: a.benchmark,
            episodes: a.episodes,
            modalities: heetr_collect::parse_modalities(&a.modalities)?,
            noise: a.noise,
            cameras: a.camera,
            out: a.out,
            max_steps: a.max_steps,
            ..common(Suite::Robosuite, a.common)
        },
    };
    // Ctrl-C / SIGTERM: the episodes in flight are dropped, exit 130 / 143 ("stopped by ...").
    let bar = Bar::new("episodes").stop_on_signals();
    let mut summary = heetr_collect::collect(&spec, &bar).map_err(|e| bar.report(e))?;
    print(&summary);
    if let Some(err) = summary.error.take() {
        return Err(err.into());
    }
    // Under the dataset locks, which the summary holds until it is dropped.
    heetr_collect::index(&summary)?;
    for s in &summary.short {
        eprintln!("warning: {s}");
    }
    Ok(())
}

/// A spec with the shared flags filled in and the suite-specific ones at neutral values.
fn common(suite: Suite, c: CommonArgs) -> CollectSpec {
    CollectSpec {
        suite,
        tasks: Vec::new(),
        benchmark: None,
        exclude: Vec::new(),
        preset: None,
        episodes: 0,
        modalities: Vec::new(),
        noise: 0.0,
        cameras: Vec::new(),
        resolution: c.resolution,
        seed: c.seed,
        workers: c.workers,
        out: PathBuf::new(),
        only_successful: c.only_successful,
        success_hold: c.success_hold,
        max_steps: 0,
        split: match c.split {
            SplitArg::Train => Split::Train,
            SplitArg::Val => Split::Val,
            SplitArg::Test => Split::Test,
        },
        mesh_detail: 1.0,
        python: c.python,
    }
}

fn print(summary: &Summary) {
    for d in &summary.datasets {
        let kept: u32 = d.tasks.iter().map(|t| t.kept).sum();
        let attempts: u32 = d.tasks.iter().map(|t| t.attempts).sum();
        let succ: u32 = d.tasks.iter().map(|t| t.successes).sum();
        let resumed: u32 = d.tasks.iter().map(|t| t.resumed).sum();
        let steps: u64 = d.tasks.iter().map(|t| t.steps_kept).sum();
        let bytes: u64 = d.tasks.iter().map(|t| t.bytes).sum();
        let rate = if attempts > 0 {
            100.0 * succ as f64 / attempts as f64
        } else {
            0.0
        };
        println!(
            "{}: {} episodes ({} already there), {} tasks, success {}/{} attempts ({rate:.1}%), mean length {:.1} steps, {:.1} MB; {}",
            d.name,
            kept,
            resumed,
            d.tasks.len(),
            succ,
            attempts,
            if kept > 0 { steps as f64 / kept as f64 } else { 0.0 },
            bytes as f64 / 1e6,
            d.dir.display()
        );
    }
    let secs = summary.secs;
    if secs > 0.0 {
        println!(
            "rolled out {} steps in {:.1} s ({:.1} steps/s)",
            summary.steps_rolled,
            secs,
            summary.steps_rolled as f64 / secs
        );
    }
}
