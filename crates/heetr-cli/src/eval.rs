//! `heetr eval`: score a trained policy (or the scripted expert) in MuJoCo.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use heetr_eval::{
    checkpoint_groups, evaluate, CheckpointChoice, EpisodeResult, EvalSpec, GoalMode, PolicySpec,
};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GoalArg {
    /// The expert rolled out from the same initial state; its first-success frame.
    Expert,
    /// The first-success frame of a random training demo (PLEX); needs --demos.
    Demo,
}

/// Which variation split the starts come from.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// Held-out starts, disjoint from the demos' (the protocol of every reported number).
    Test,
    /// Validation starts, disjoint from train and test: for every choice (recipe, steps,
    /// checkpoint), so that the test starts are used only for the numbers reported.
    Val,
    /// The starts the demos were collected from (episode i of `heetr collect` is train
    /// variation i): does the policy reproduce what it was trained on?
    Train,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    Expert,
}

#[derive(Args)]
pub struct EvalArgs {
    /// Checkpoint dir, run dir (final checkpoint) or a file in a checkpoint dir. Repeat once per
    /// training seed: each is a group, and the report gives mean +- std over groups.
    #[arg(long, required_unless_present = "policy")]
    pub checkpoint: Vec<PathBuf>,
    /// Training seeds: expands `{seed}` in each --checkpoint, e.g.
    /// `--checkpoint 'runs/ft-s{seed}' --seeds 0,1,2` evaluates three runs as three groups.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Score the scripted expert instead (an upper bound, and a check of the env).
    #[arg(long, conflicts_with = "checkpoint")]
    pub policy: Option<PolicyArg>,
    /// Task name, e.g. door-lock (Meta-World, `-v3` optional).
    #[arg(long)]
    pub task: String,
    #[arg(long, default_value = "metaworld")]
    pub suite: String,
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    #[arg(long, default_value_t = 500)]
    pub max_steps: u32,
    /// `info.success` must hold this many consecutive steps (PLEX: 5).
    #[arg(long, default_value_t = 5)]
    pub success_hold: u32,
    #[arg(long, value_enum, default_value_t = GoalArg::Expert)]
    pub goal: GoalArg,
    /// Dataset of training demos for `--goal demo`.
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Parallel env servers.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Where the policy runs: cpu, or cuda[:N] / wgpu[:N] / vulkan[:N] in a heetr built with that
    /// feature (docs/TRAINING.md, "GPUs").
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Write GIFs (goal beside the camera view) of the first N episodes of each group.
    #[arg(long, default_value_t = 0)]
    pub video: usize,
    /// Variation split of the starts: test (held out) or train (the demos' own starts).
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    pub split: SplitArg,
    /// First variation of --split; episodes use consecutive variations from it.
    #[arg(long, default_value_t = 0)]
    pub first_variation: u64,
    /// Seeds the choice of demo goals.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Keep the expert's rollout from each start in DIR and reuse it on later evaluations of the
    /// same task, split, cameras, resolution and step cap (expert goals): a sweep's cells share
    /// one. Results are the same with or without it.
    #[arg(long, value_name = "DIR")]
    pub expert_cache: Option<PathBuf>,
    /// Use each run's best checkpoint by validation loss (labelled best-val), not the final one.
    #[arg(long, conflicts_with = "every_checkpoint")]
    pub best: bool,
    /// Evaluate every step checkpoint each run kept, a group each (`run@step-NNNNNN`): the max
    /// over a run's groups is PLEX's best-of-N (selected on these very starts: optimistic).
    #[arg(long)]
    pub every_checkpoint: bool,
    /// Camera for the expert's videos (checkpoints use their own cameras).
    #[arg(long, default_value = "corner")]
    pub camera: String,
    #[arg(long, default_value_t = 84)]
    pub resolution: u32,
    /// Meta-World: the fraction of each big mesh's triangles the renderer draws, (0, 1]
    /// (`heetr collect metaworld --mesh-detail`). Default: what the checkpoints' training
    /// episodes record (full meshes when they record none), so the policy sees frames rendered
    /// as the ones it learned from.
    #[arg(long)]
    pub mesh_detail: Option<f64>,
    /// Python interpreter of the env server (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let goal = match (args.goal, &args.demos) {
        (GoalArg::Expert, _) => GoalMode::Expert,
        (GoalArg::Demo, Some(d)) => GoalMode::Demo { dataset: d.clone() },
        (GoalArg::Demo, None) => {
            bail!("--goal demo needs --demos DATASET_DIR (the training demos of the task)")
        }
    };
    if args.success_hold == 0 {
        bail!("--success-hold must be at least 1");
    }
    let groups = if args.policy.is_some() {
        vec![("expert".to_string(), PolicySpec::Expert)]
    } else {
        let choice = match (args.best, args.every_checkpoint) {
            (true, _) => CheckpointChoice::BestVal,
            (_, true) => CheckpointChoice::Every,
            _ => CheckpointChoice::Final,
        };
        checkpoint_groups(&expand_seeds(&args.checkpoint, &args.seeds)?, choice)?
    };
    let mesh_detail = mesh_detail(args.mesh_detail, &groups)?;
    let python = heetr_env::python::discover(args.python.as_deref())?;
    let server = heetr_env::ServerConfig::new(python);
    let spec = EvalSpec {
        suite: args.suite.clone(),
        task: args.task.clone(),
        cameras: vec![args.camera.clone()],
        resolution: args.resolution,
        mesh_detail,
        episodes: args.episodes,
        max_steps: args.max_steps,
        success_hold: args.success_hold,
        split: match args.split {
            SplitArg::Test => heetr_env::Split::Test,
            SplitArg::Val => heetr_env::Split::Val,
            SplitArg::Train => heetr_env::Split::Train,
        },
        first_variation: args.first_variation,
        workers: args.workers,
        device: args.device.clone(),
        goal,
        expert_cache: args.expert_cache.clone(),
        videos: args.video,
        out: args.out.clone(),
        seed: args.seed,
    };
    let bar = ProgressBar::new((args.episodes * groups.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "eval {bar:30} {pos}/{len} episodes  {msg}  [{elapsed} < {eta}]",
        )
        .expect("valid template"),
    );
    let done = std::sync::atomic::AtomicUsize::new(0);
    let wins = std::sync::atomic::AtomicUsize::new(0);
    let progress = |_: &str, e: &EpisodeResult| {
        use std::sync::atomic::Ordering::Relaxed;
        let n = done.fetch_add(1, Relaxed) + 1;
        let k = wins.fetch_add(e.success as usize, Relaxed) + e.success as usize;
        bar.set_message(format!("success {k}/{n}"));
        bar.inc(1);
    };
    let report = evaluate(&spec, &groups, &server, &progress)?;
    bar.finish_and_clear();

    println!(
        "{} {}: {} episodes per group, {}, goal: {}, success held {} steps, cap {} steps",
        report.suite,
        report.task,
        report.episodes_per_group,
        report.variations,
        report.goal,
        report.success_hold,
        report.max_steps
    );
    println!(
        "{:<28} {:<12} {:>9} {:>8} {:>17} {:>22}",
        "group", "checkpoint", "success", "rate", "Wilson 95%", "action MSE"
    );
    let mut failed = 0;
    for g in &report.groups {
        let mse = match (g.expert_state_action_mse, g.zero_action_mse) {
            (Some(m), Some(z)) => format!("{m:.4} (0: {z:.4})"),
            _ => "-".to_string(),
        };
        println!(
            "{:<28} {:<12} {:>4}/{:<4} {:>7.1}% {:>7.1}% - {:>5.1}% {:>22}",
            g.name,
            g.checkpoint_label,
            g.successes,
            g.episodes_run,
            100.0 * g.success_rate,
            100.0 * g.wilson95.0,
            100.0 * g.wilson95.1,
            mse
        );
        for e in &g.errors {
            eprintln!("  error: {e}");
        }
        failed += g.errors.len();
    }
    if report.groups.len() > 1 {
        println!(
            "mean over {} groups: {:.1}% +- {:.1}% (sample std)",
            report.over_groups.n,
            100.0 * report.over_groups.mean,
            100.0 * report.over_groups.std
        );
        if let Some(m) = report.over_groups_action_mse {
            println!(
                "action MSE on the expert's trajectories: {:.4} +- {:.4} over {} groups",
                m.mean, m.std, m.n
            );
        }
    }
    if report.over_groups_action_mse.is_some() {
        println!("(action MSE: the policy's actions against the expert's along the expert's own trajectory to each goal; 0: the MSE of always acting 0)");
    }
    println!("results: {}", args.out.join("results.json").display());
    if args.video > 0 {
        println!("videos:  {}/*.gif", args.out.display());
    }
    if failed > 0 {
        bail!("{failed} episode(s) could not be run (see the errors above); the {} finished ones are in results.json",
            report.groups.iter().map(|g| g.episodes_run).sum::<usize>());
    }
    Ok(())
}

/// `--mesh-detail`, else the value the checkpoints' training frames were rendered with.
fn mesh_detail(flag: Option<f64>, groups: &[(String, PolicySpec)]) -> Result<f64> {
    if let Some(msg) = flag.and_then(heetr_env::mesh_detail_error) {
        bail!(msg);
    }
    // One read per run: `--every-checkpoint` gives several groups of the same run.
    let mut runs: Vec<&Path> = Vec::new();
    for (_, p) in groups {
        if let PolicySpec::Checkpoint(c) = p {
            if let Some(run) = c.dir.parent().and_then(Path::parent) {
                if !runs.contains(&run) {
                    runs.push(run);
                }
            }
        }
    }
    let mut seen: Vec<(f64, PathBuf)> = Vec::new();
    for found in runs.into_iter().filter_map(trained_mesh_detail) {
        if !seen.iter().any(|(d, _)| *d == found.0) {
            seen.push(found);
        }
    }
    match (flag, seen.as_slice()) {
        (Some(d), [(t, ep)]) if *t != d => {
            eprintln!(
                "warning: --mesh-detail {d}, but the policy's training frames were rendered at {t} ({}): it is evaluated on frames unlike its own",
                ep.display()
            );
            Ok(d)
        }
        (Some(d), _) => Ok(d),
        (None, []) => Ok(1.0),
        (None, [(t, _)]) => {
            if *t != 1.0 {
                println!("mesh detail {t}: as the policy's training episodes were rendered");
            }
            Ok(*t)
        }
        (None, many) => bail!(
            "the checkpoints' training episodes were rendered at different mesh details ({}); evaluate them separately or pass --mesh-detail",
            many.iter()
                .map(|(d, ep)| format!("{d} in {}", ep.display()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The mesh detail recorded by the first episode a run trained on (its `data.json`), with that
/// episode's path. None when there is no run record (a checkpoint copied on its own); a record
/// whose episode cannot be read says so and counts as none.
fn trained_mesh_detail(run: &Path) -> Option<(f64, PathBuf)> {
    let text = std::fs::read_to_string(run.join(heetr_train::data::DATA_FILE)).ok()?;
    let report: heetr_train::data::DataReport = serde_json::from_str(&text).ok()?;
    let set = &report.datasets.first()?.train;
    let file = set.tasks.values().find_map(|t| t.files.first())?;
    let episode = Path::new(&set.path).join(file);
    let Ok(reader) = heetr_data::EpisodeReader::open(&episode) else {
        eprintln!(
            "note: cannot read {} (the first training episode of {}) to learn its mesh detail; full meshes unless --mesh-detail says otherwise",
            episode.display(),
            run.display()
        );
        return None;
    };
    let detail = match reader.meta().info.extra.get("mesh_detail") {
        Some(v) => v.parse().ok()?,
        None => 1.0,
    };
    Some((detail, episode))
}

/// `{seed}` in a checkpoint path, once per `--seeds` value.
fn expand_seeds(paths: &[PathBuf], seeds: &[u64]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        let s = p.to_string_lossy();
        match (s.contains("{seed}"), seeds.is_empty()) {
            (true, true) => {
                bail!("--checkpoint {s} contains {{seed}}: give --seeds, e.g. --seeds 0,1,2")
            }
            (true, false) => out.extend(
                seeds
                    .iter()
                    .map(|k| PathBuf::from(s.replace("{seed}", &k.to_string()))),
            ),
            (false, false) => bail!(
                "--seeds needs `{{seed}}` in --checkpoint (e.g. 'runs/ft-s{{seed}}'); {s} has none"
            ),
            (false, true) => out.push(p.clone()),
        }
    }
    Ok(out)
}
