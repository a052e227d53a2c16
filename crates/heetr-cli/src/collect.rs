//! `heetr collect metaworld|robosuite`: roll the scripted experts out through the env server and
//! write one MCAP episode per rollout. Both suites share everything below the argument parsing
//! (one `Suite` value selects the env-server suite and its metadata).
//!
//! Determinism: episode `i` of a task is variation `i` of the chosen split (a frozen Meta-World
//! `rand_vec`, or a seeded robosuite reset; see docs/ENV_PROTOCOL.md) with action noise from a
//! ChaCha stream seeded by
//! (`--seed`, task, i). The set of episodes a command makes does not depend on `--workers`: with
//! `--only-successful` the kept episodes are the first N successful attempts in index order.
//!
//! Resume: rerunning the same command skips episodes whose file opens and whose metadata matches
//! the command; failed attempts under `--only-successful` leave a marker in `.collect/` so they
//! are not rolled out again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use heetr_data::{
    CameraRole, CameraSpec, EpisodeInfo, EpisodeReader, EpisodeWriter, Modality, PolicyInfo, Step,
    VectorSpec,
};
use heetr_env::{EnvClient, EnvInfo, EnvPool, MakeSpec, Observation, ServerConfig, Split};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const METAWORLD_HORIZON: u32 = 500;
/// Longest robosuite episode `heetr collect robosuite` accepts (the default is PLEX's 700).
const ROBOSUITE_MAX_STEPS: u32 = 10_000;

#[derive(Subcommand)]
pub enum CollectCmd {
    /// Meta-World v3 tasks with the scripted experts (goal injected), one MCAP file per episode.
    Metaworld(MetaworldArgs),
    /// robosuite 1.5.2 tasks (Panda, OSC_POSE) with the scripted experts, one MCAP file per episode.
    Robosuite(RobosuiteArgs),
}

/// The env-server suite an episode comes from, and what that implies for its metadata.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Suite {
    Metaworld,
    Robosuite,
}

impl Suite {
    fn name(self) -> &'static str {
        match self {
            Suite::Metaworld => "metaworld",
            Suite::Robosuite => "robosuite",
        }
    }

    fn default_control_hz(self) -> f64 {
        match self {
            Suite::Metaworld => 80.0,
            Suite::Robosuite => 20.0,
        }
    }

    pub(crate) fn proprio_names(self) -> &'static [&'static str] {
        match self {
            Suite::Metaworld => &[
                "hand_x",
                "hand_y",
                "hand_z",
                "gripper_open",
                "prev_hand_x",
                "prev_hand_y",
                "prev_hand_z",
                "prev_gripper_open",
            ],
            Suite::Robosuite => &[
                "eef_x",
                "eef_y",
                "eef_z",
                "eef_qx",
                "eef_qy",
                "eef_qz",
                "eef_qw",
                "gripper_q0",
                "gripper_q1",
            ],
        }
    }

    pub(crate) fn action_names(self) -> &'static [&'static str] {
        match self {
            Suite::Metaworld => &["dx", "dy", "dz", "gripper"],
            Suite::Robosuite => &["dx", "dy", "dz", "dax", "day", "daz", "gripper"],
        }
    }

    fn expert(self) -> &'static str {
        match self {
            Suite::Metaworld => "metaworld.policies, goal injected",
            Suite::Robosuite => "heetr_env.robosuite_experts (phase machines on sim state)",
        }
    }

    pub(crate) fn camera_role(self, name: &str) -> CameraRole {
        match (self, name) {
            (Suite::Metaworld, "corner") | (Suite::Robosuite, "agentview") => CameraRole::Primary,
            (Suite::Metaworld, "gripperPOV" | "behindGripper")
            | (Suite::Robosuite, "robot0_eye_in_hand") => CameraRole::Wrist,
            _ => CameraRole::Other,
        }
    }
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
    Test,
}

#[derive(Args, Debug, Clone)]
pub struct MetaworldArgs {
    /// Tasks, comma separated (`door-lock` or `door-lock-v3`).
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["benchmark", "preset"])]
    pub tasks: Vec<String>,
    /// All tasks of a benchmark split: ml45-train, ml45-test, ml10-train, ml10-test, all.
    #[arg(long, conflicts_with = "preset")]
    pub benchmark: Option<String>,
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
    /// Square image size in pixels.
    #[arg(long, default_value_t = 84)]
    pub resolution: u32,
    /// Seed of the action noise (and recorded in every episode).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Env servers running in parallel.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Output dataset directory (with --preset: the parent of the three datasets).
    #[arg(long)]
    pub out: PathBuf,
    /// Keep only successful episodes; failures do not count against --episodes.
    #[arg(long)]
    pub only_successful: bool,
    /// Stop an episode once success has held for this many consecutive steps.
    #[arg(long, default_value_t = 10)]
    pub success_hold: u32,
    /// Stop an episode after this many actions (Meta-World's horizon is 500).
    #[arg(long, default_value_t = 500)]
    pub max_steps: u32,
    /// Variation split. Collection uses `train`; `test` variations are held out for evaluation.
    #[arg(long, value_enum, default_value_t = SplitArg::Train)]
    pub split: SplitArg,
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Python interpreter of the env server (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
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
    /// Square image size in pixels.
    #[arg(long, default_value_t = 84)]
    pub resolution: u32,
    /// Seed of the action noise (and recorded in every episode).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Env servers running in parallel.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Output dataset directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Keep only successful episodes; failures do not count against --episodes.
    #[arg(long)]
    pub only_successful: bool,
    /// Stop an episode once success has held for this many consecutive steps.
    #[arg(long, default_value_t = 10)]
    pub success_hold: u32,
    /// Stop an episode after this many actions (PLEX caps robosuite episodes at 700).
    #[arg(long, default_value_t = 700)]
    pub max_steps: u32,
    /// Variation split. Collection uses `train`; `test` variations are held out for evaluation.
    #[arg(long, value_enum, default_value_t = SplitArg::Train)]
    pub split: SplitArg,
    /// Python interpreter of the env server (default: HEETR_PYTHON, else <repo>/.venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

pub fn run(cmd: CollectCmd) -> Result<()> {
    match cmd {
        CollectCmd::Metaworld(args) => metaworld(args),
        CollectCmd::Robosuite(args) => robosuite(args),
    }
}

/// One dataset to make.
#[derive(Debug, Clone)]
struct Plan {
    dir: PathBuf,
    name: String,
    tasks: Vec<String>,
    episodes: u32,
    modalities: Vec<Modality>,
}

#[derive(Debug, Clone)]
struct Settings {
    suite: Suite,
    cameras: Vec<String>,
    resolution: u32,
    noise: f64,
    seed: u64,
    split: Split,
    only_successful: bool,
    success_hold: u32,
    max_steps: u32,
}

fn parse_modalities(s: &str) -> Result<Vec<Modality>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let m = Modality::parse(part).ok_or_else(|| {
            anyhow!("unknown modality `{part}` in --modalities; use a comma-separated subset of video, proprio, action")
        })?;
        if !out.contains(&m) {
            out.push(m);
        }
    }
    if out.is_empty() {
        bail!("--modalities is empty; use a comma-separated subset of video, proprio, action");
    }
    Ok(out)
}

/// The flags both suites share, checked the same way.
struct Common<'a> {
    suite: Suite,
    max_steps: u32,
    resolution: u32,
    noise: f64,
    workers: usize,
    camera: &'a [String],
    default_camera: &'a str,
    seed: u64,
    split: SplitArg,
    only_successful: bool,
    success_hold: u32,
    out: &'a Path,
}

fn settings(c: Common<'_>) -> Result<Settings> {
    let horizon = match c.suite {
        Suite::Metaworld => METAWORLD_HORIZON,
        Suite::Robosuite => ROBOSUITE_MAX_STEPS,
    };
    if c.max_steps == 0 || c.max_steps > horizon {
        bail!(
            "--max-steps {} is out of range: {} episodes have 1..={horizon} steps",
            c.max_steps,
            match c.suite {
                Suite::Metaworld => "Meta-World",
                Suite::Robosuite => "robosuite",
            }
        );
    }
    if c.resolution == 0 || c.resolution > 480 {
        bail!("--resolution {} is out of range 1..=480", c.resolution);
    }
    if !(c.noise.is_finite() && c.noise >= 0.0) {
        bail!("--noise {} must be a non-negative number", c.noise);
    }
    if c.workers == 0 {
        bail!("--workers must be at least 1");
    }
    let cameras: Vec<String> = c
        .camera
        .iter()
        .map(|c| c.trim().to_string())
        .filter(|c| !c.is_empty())
        .collect();
    if cameras.is_empty() {
        bail!(
            "--camera is empty; name at least one camera, e.g. {}",
            c.default_camera
        );
    }
    // Fail on an unusable output directory before starting any server.
    ensure_writable(c.out)?;
    Ok(Settings {
        suite: c.suite,
        cameras,
        resolution: c.resolution,
        noise: c.noise,
        seed: c.seed,
        split: match c.split {
            SplitArg::Train => Split::Train,
            SplitArg::Test => Split::Test,
        },
        only_successful: c.only_successful,
        success_hold: c.success_hold.max(1),
        max_steps: c.max_steps,
    })
}

fn first_server(python: Option<&Path>) -> Result<(ServerConfig, EnvClient)> {
    let python = heetr_env::python::discover(python)?;
    let mut cfg = ServerConfig::new(python);
    cfg.probe_gl = true;
    let first = EnvClient::spawn(&cfg).context("starting the env server")?;
    Ok((cfg, first))
}

fn metaworld(args: MetaworldArgs) -> Result<()> {
    if args.preset.is_none() && args.tasks.is_empty() && args.benchmark.is_none() {
        bail!("name the tasks: --tasks door-lock,door-unlock, --benchmark ml45-train|ml45-test, or --preset figure2");
    }
    if args.preset.is_none() && args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let modalities = parse_modalities(&args.modalities)?;
    let settings = settings(Common {
        suite: Suite::Metaworld,
        max_steps: args.max_steps,
        resolution: args.resolution,
        noise: args.noise,
        workers: args.workers,
        camera: &args.camera,
        default_camera: "corner",
        seed: args.seed,
        split: args.split,
        only_successful: args.only_successful || args.preset.is_some(),
        success_hold: args.success_hold,
        out: &args.out,
    })?;
    let (cfg, mut first) = first_server(args.python.as_deref())?;
    let benchmarks = first.tasks("metaworld")?.benchmarks;
    let all = benchmarks.get("all").cloned().unwrap_or_default();
    let resolve = |t: &str| -> Result<String> {
        let name = if t.ends_with("-v3") {
            t.to_string()
        } else {
            format!("{t}-v3")
        };
        if all.contains(&name) {
            Ok(name)
        } else {
            bail!(
                "unknown Meta-World task `{t}`; known tasks: {}",
                all.iter()
                    .map(|s| s.trim_end_matches("-v3"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    };
    let bench = |b: &str| -> Result<Vec<String>> {
        benchmarks.get(b).cloned().ok_or_else(|| {
            anyhow!(
                "unknown benchmark `{b}`; use one of {}",
                benchmarks.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })
    };

    let plans = match args.preset {
        Some(Preset::Figure2) => {
            let ms_tasks: Vec<String> = ["pick-out-of-hole", "door-open", "pick-place-wall"]
                .iter()
                .map(|t| resolve(t))
                .collect::<Result<_>>()?;
            let md_tasks: Vec<String> = bench("ml45-train")?
                .into_iter()
                .filter(|t| !ms_tasks.contains(t))
                .collect();
            let ms = vec![Modality::Video, Modality::Proprio, Modality::Action];
            vec![
                plan(&args.out, "target", bench("ml45-test")?, 75, ms.clone()),
                plan(&args.out, "ms-pretrain", ms_tasks, 15, ms),
                plan(
                    &args.out,
                    "md-pretrain",
                    md_tasks,
                    100,
                    vec![Modality::Video],
                ),
            ]
        }
        None => {
            let mut tasks = Vec::new();
            if let Some(b) = &args.benchmark {
                tasks = bench(b)?;
            }
            for t in &args.tasks {
                let t = resolve(t.trim())?;
                if !tasks.contains(&t) {
                    tasks.push(t);
                }
            }
            let name = dataset_name(&args.out);
            vec![Plan {
                dir: args.out.clone(),
                name,
                tasks,
                episodes: args.episodes,
                modalities,
            }]
        }
    };
    execute(cfg, first, args.workers, &plans, &settings)
}

fn robosuite(args: RobosuiteArgs) -> Result<()> {
    if args.tasks.is_empty() && args.benchmark.is_none() {
        bail!("name the tasks: --tasks Lift,Stack,... or --benchmark paper");
    }
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let modalities = parse_modalities(&args.modalities)?;
    let settings = settings(Common {
        suite: Suite::Robosuite,
        max_steps: args.max_steps,
        resolution: args.resolution,
        noise: args.noise,
        workers: args.workers,
        camera: &args.camera,
        default_camera: "agentview",
        seed: args.seed,
        split: args.split,
        only_successful: args.only_successful,
        success_hold: args.success_hold,
        out: &args.out,
    })?;
    let (cfg, mut first) = first_server(args.python.as_deref())?;
    let benchmarks = first.tasks("robosuite")?.benchmarks;
    let all = benchmarks.get("all").cloned().unwrap_or_default();
    let mut tasks: Vec<String> = Vec::new();
    if let Some(b) = &args.benchmark {
        tasks = benchmarks.get(b).cloned().ok_or_else(|| {
            anyhow!(
                "unknown benchmark `{b}`; use one of {}",
                benchmarks.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })?;
    }
    for t in &args.tasks {
        let t = t.trim();
        let Some(name) = all.iter().find(|k| k.eq_ignore_ascii_case(t)) else {
            bail!(
                "unknown robosuite task `{t}`; known tasks: {}",
                all.join(", ")
            );
        };
        if !tasks.contains(name) {
            tasks.push(name.clone());
        }
    }
    // A camera the suite lacks is a user error: ask the server once, before any rollout.
    if let Some(task) = tasks.first() {
        let probe = MakeSpec {
            suite: "robosuite".into(),
            task: task.clone(),
            cameras: if modalities.contains(&Modality::Video) {
                settings.cameras.clone()
            } else {
                Vec::new()
            },
            height: settings.resolution,
            width: settings.resolution,
            max_steps: settings.max_steps,
            options: Default::default(),
        };
        if let Err(e) = first.make(&probe) {
            return Err(anyhow!(e).context(format!(
                "checking --camera {} on robosuite task {task}",
                probe.cameras.join(",")
            )));
        }
    }
    let plans = vec![Plan {
        dir: args.out.clone(),
        name: dataset_name(&args.out),
        tasks,
        episodes: args.episodes,
        modalities,
    }];
    execute(cfg, first, args.workers, &plans, &settings)
}

/// Start the other servers, roll everything out, index the datasets.
fn execute(
    cfg: ServerConfig,
    first: EnvClient,
    workers: usize,
    plans: &[Plan],
    settings: &Settings,
) -> Result<()> {
    let plans = plans.to_vec();
    for p in &plans {
        ensure_writable(&p.dir)?;
    }

    // The other K-1 servers, started in parallel.
    let mut clients = vec![first];
    if workers > 1 {
        clients.extend(
            EnvPool::spawn(&cfg, workers - 1)
                .context("starting the env servers")?
                .into_clients(),
        );
    }
    let started = Instant::now();
    let summary = collect(clients, &plans, settings)?;
    summary.print(&plans, started.elapsed().as_secs_f64());
    if let Some(err) = summary.error {
        return Err(err);
    }
    for (p, states) in plans.iter().zip(&summary.per_plan) {
        if states.iter().all(|t| t.kept == 0) {
            continue; // nothing to index
        }
        heetr_data::dataset::Dataset::open_reporting(&p.dir, true)
            .with_context(|| format!("indexing {}", p.dir.display()))?;
    }
    for s in &summary.short {
        eprintln!("warning: {s}");
    }
    Ok(())
}

fn plan(
    out: &Path,
    name: &str,
    tasks: Vec<String>,
    episodes: u32,
    modalities: Vec<Modality>,
) -> Plan {
    Plan {
        dir: out.join(name),
        name: name.to_string(),
        tasks,
        episodes,
        modalities,
    }
}

pub(crate) fn dataset_name(dir: &Path) -> String {
    let raw = dir
        .canonicalize()
        .ok()
        .and_then(|d| d.file_name().map(|s| s.to_string_lossy().to_string()))
        .or_else(|| dir.file_name().map(|s| s.to_string_lossy().to_string()))
        .unwrap_or_else(|| "dataset".into());
    raw.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

pub(crate) fn ensure_writable(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| {
        format!(
            "cannot create the output directory {} (--out)",
            dir.display()
        )
    })?;
    let probe = dir.join(format!(".heetr-write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").with_context(|| {
        format!(
            "the output directory {} is not writable (--out)",
            dir.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Stable 64-bit mix (splitmix64 finaliser).
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The noise seed of one episode: depends on (--seed, task, attempt) only.
fn episode_seed(seed: u64, task: &str, attempt: u64) -> u64 {
    // FNV-1a of the task name: stable across Rust versions, unlike DefaultHasher.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in task.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
    }
    mix(mix(seed) ^ h ^ mix(attempt.wrapping_add(0x4845_4554)))
}

fn episode_file(plan: &Plan, task: &str, split: Split, attempt: u64) -> PathBuf {
    plan.dir
        .join(format!("{task}_{}_{attempt:05}.mcap", split.as_str()))
}

fn failed_marker(plan: &Plan, task: &str, split: Split, attempt: u64) -> PathBuf {
    plan.dir
        .join(".collect")
        .join(format!("{task}_{}_{attempt:05}.failed", split.as_str()))
}

/// What an episode's metadata must say for a rerun to reuse it.
fn expected_info(
    plan: &Plan,
    s: &Settings,
    env: Option<&EnvInfo>,
    task: &str,
    attempt: u64,
) -> EpisodeInfo {
    let video = plan.modalities.contains(&Modality::Video);
    let cameras = if video {
        s.cameras
            .iter()
            .map(|c| CameraSpec {
                name: c.clone(),
                role: s.suite.camera_role(c),
                height: s.resolution,
                width: s.resolution,
            })
            .collect()
    } else {
        Vec::new()
    };
    let names = |v: Option<&Vec<String>>, fallback: &[&str]| VectorSpec {
        names: v
            .cloned()
            .unwrap_or_else(|| fallback.iter().map(|s| s.to_string()).collect()),
    };
    let proprio = plan
        .modalities
        .contains(&Modality::Proprio)
        .then(|| names(env.map(|e| &e.proprio_names), s.suite.proprio_names()));
    let action = plan
        .modalities
        .contains(&Modality::Action)
        .then(|| names(env.map(|e| &e.action_names), s.suite.action_names()));
    let mut extra = BTreeMap::new();
    extra.insert("split".into(), s.split.as_str().into());
    extra.insert("variation_index".into(), attempt.to_string());
    extra.insert("collect_seed".into(), s.seed.to_string());
    extra.insert("success_hold".into(), s.success_hold.to_string());
    extra.insert("max_steps".into(), s.max_steps.to_string());
    extra.insert("only_successful".into(), s.only_successful.to_string());
    extra.insert("image_convention".into(), "upright".into());
    extra.insert("expert".into(), s.suite.expert().into());
    EpisodeInfo {
        episode_id: format!("{task}_{}_{attempt:05}", s.split.as_str()),
        dataset: plan.name.clone(),
        source: s.suite.name().into(),
        task: task.to_string(),
        variation: Some(attempt),
        control_hz: env
            .map(|e| e.control_hz)
            .unwrap_or(s.suite.default_control_hz()),
        cameras,
        proprio,
        action,
        seed: episode_seed(s.seed, task, attempt),
        policy: PolicyInfo {
            kind: "expert".into(),
            noise: s.noise as f32,
        },
        versions: BTreeMap::new(),
        extra,
    }
}

/// Does an existing file hold this episode? Versions and the recorded variation details are
/// not compared (they are outputs, not settings).
fn matches(existing: &EpisodeInfo, want: &EpisodeInfo) -> std::result::Result<(), String> {
    let mut a = existing.clone();
    let mut b = want.clone();
    a.versions.clear();
    b.versions.clear();
    // details the server reports per variation (outputs, not settings)
    for k in ["rand_vec", "benchmark_seed", "seed_scheme", "split_key"] {
        a.extra.remove(k);
        b.extra.remove(k);
    }
    differing_settings(&a, &b)
}

/// `Err` names the fields in which two episode records differ ("cameras, extra"). Callers first
/// clear what is an output rather than a setting (versions, per-variation details).
pub(crate) fn differing_settings(
    a: &EpisodeInfo,
    b: &EpisodeInfo,
) -> std::result::Result<(), String> {
    if a == b {
        return Ok(());
    }
    let fields: [(&str, bool); 8] = [
        ("task", a.task != b.task),
        ("cameras", a.cameras != b.cameras),
        ("proprio", a.proprio != b.proprio),
        ("action", a.action != b.action),
        ("seed", a.seed != b.seed),
        ("policy.noise", a.policy != b.policy),
        ("dataset", a.dataset != b.dataset),
        ("extra", a.extra != b.extra),
    ];
    let diff: Vec<&str> = fields.iter().filter(|(_, d)| *d).map(|(n, _)| *n).collect();
    Err(if diff.is_empty() {
        "episode_id/variation/control_hz".into()
    } else {
        diff.join(", ")
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Known {
    Success,
    Failure,
}

/// Look for a finished attempt on disk.
fn existing_result(
    plan: &Plan,
    s: &Settings,
    task: &str,
    attempt: u64,
) -> Result<Option<(Known, u32, u64)>> {
    let path = episode_file(plan, task, s.split, attempt);
    if path.exists() {
        match EpisodeReader::open(&path) {
            Ok(r) => {
                let meta = r.meta();
                let want = expected_info(plan, s, None, task, attempt);
                // proprio/action names come from the server; compare presence + dims via a
                // name-insensitive copy when no env info is at hand
                let mut have = meta.info.clone();
                let mut want_cmp = want.clone();
                for (h, w) in [
                    (&mut have.proprio, &mut want_cmp.proprio),
                    (&mut have.action, &mut want_cmp.action),
                ] {
                    if let (Some(h), Some(w)) = (h.as_mut(), w.as_mut()) {
                        if h.dim() == w.dim() {
                            w.names = h.names.clone();
                        }
                    }
                }
                want_cmp.control_hz = have.control_hz;
                if let Err(fields) = matches(&have, &want_cmp) {
                    bail!(
                        "{} was collected with different settings ({fields} differ); rerun with the original flags or use a new --out",
                        path.display()
                    );
                }
                let k = if meta.success {
                    Known::Success
                } else {
                    Known::Failure
                };
                if s.only_successful && k == Known::Failure {
                    bail!(
                        "{} is a failed episode but --only-successful is set; use a new --out",
                        path.display()
                    );
                }
                return Ok(Some((k, meta.num_steps, r.file_size())));
            }
            Err(e) => {
                tracing::warn!(
                    "{}: not a valid episode ({e}); collecting it again",
                    path.display()
                );
                return Ok(None);
            }
        }
    }
    if s.only_successful && failed_marker(plan, task, s.split, attempt).exists() {
        let marker = std::fs::read_to_string(failed_marker(plan, task, s.split, attempt))
            .unwrap_or_default();
        if marker.trim() == marker_key(plan, s, task, attempt) {
            return Ok(Some((Known::Failure, 0, 0)));
        }
    }
    Ok(None)
}

fn marker_key(plan: &Plan, s: &Settings, task: &str, attempt: u64) -> String {
    let info = expected_info(plan, s, None, task, attempt);
    let mut key = info
        .extra
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(";");
    key.push_str(&format!(
        ";seed={};noise={};cameras={:?};res={};mod={:?}",
        info.seed, s.noise, s.cameras, s.resolution, plan.modalities
    ));
    key
}

struct Job {
    plan: usize,
    task_slot: usize,
    task: String,
    attempt: u64,
}

struct Done {
    plan: usize,
    task_slot: usize,
    attempt: u64,
    result: std::result::Result<EpisodeOutcome, anyhow::Error>,
}

#[derive(Debug, Clone, Copy)]
struct EpisodeOutcome {
    success: bool,
    /// Observations recorded (actions taken + 1).
    steps: u32,
    /// Actions sent to the simulator.
    actions: u32,
    /// Bytes of the written file (0 when nothing was kept).
    bytes: u64,
    kept: bool,
}

#[derive(Default)]
struct TaskState {
    next_attempt: u64,
    in_flight: u32,
    kept: u32,
    attempts: u32,
    successes: u32,
    steps_kept: u64,
    bytes: u64,
    resumed: u32,
    exhausted: bool,
}

struct Summary {
    per_plan: Vec<Vec<TaskState>>,
    steps_rolled: u64,
    error: Option<anyhow::Error>,
    short: Vec<String>,
}

impl Summary {
    fn print(&self, plans: &[Plan], secs: f64) {
        for (p, states) in plans.iter().zip(&self.per_plan) {
            let kept: u32 = states.iter().map(|t| t.kept).sum();
            let attempts: u32 = states.iter().map(|t| t.attempts).sum();
            let succ: u32 = states.iter().map(|t| t.successes).sum();
            let resumed: u32 = states.iter().map(|t| t.resumed).sum();
            let steps: u64 = states.iter().map(|t| t.steps_kept).sum();
            let bytes: u64 = states.iter().map(|t| t.bytes).sum();
            let rate = if attempts > 0 {
                100.0 * succ as f64 / attempts as f64
            } else {
                0.0
            };
            println!(
                "{}: {} episodes ({} already there), {} tasks, success {}/{} attempts ({rate:.1}%), mean length {:.1} steps, {:.1} MB; {}",
                p.name,
                kept,
                resumed,
                p.tasks.len(),
                succ,
                attempts,
                if kept > 0 { steps as f64 / kept as f64 } else { 0.0 },
                bytes as f64 / 1e6,
                p.dir.display()
            );
        }
        if secs > 0.0 {
            println!(
                "rolled out {} steps in {:.1} s ({:.1} steps/s)",
                self.steps_rolled,
                secs,
                self.steps_rolled as f64 / secs
            );
        }
    }
}

/// Attempts allowed per task: enough for experts that fail now and then, bounded for ones that
/// never succeed.
fn attempt_cap(episodes: u32) -> u64 {
    episodes as u64 * 3 + 20
}

fn collect(clients: Vec<EnvClient>, plans: &[Plan], s: &Settings) -> Result<Summary> {
    let mut states: Vec<Vec<TaskState>> = plans
        .iter()
        .map(|p| p.tasks.iter().map(|_| TaskState::default()).collect())
        .collect();
    let total: u64 = plans
        .iter()
        .map(|p| p.episodes as u64 * p.tasks.len() as u64)
        .sum();
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} episodes  {per_sec}  ETA {eta}  {msg}",
        )
        .expect("valid template"),
    );

    let (job_tx, job_rx) = mpsc::channel::<Option<Job>>();
    let job_rx = Arc::new(Mutex::new(job_rx));
    let (done_tx, done_rx) = mpsc::channel::<Done>();
    let workers = clients.len();
    let plans_arc: Arc<Vec<Plan>> = Arc::new(plans.to_vec());
    let mut handles = Vec::new();
    for (w, client) in clients.into_iter().enumerate() {
        let job_rx = Arc::clone(&job_rx);
        let done_tx = done_tx.clone();
        let plans = Arc::clone(&plans_arc);
        let s = s.clone();
        handles.push(
            std::thread::Builder::new()
                .name(format!("collect-{w}"))
                .spawn(move || worker(client, &plans, &s, &job_rx, &done_tx))
                .expect("spawn worker"),
        );
    }
    drop(done_tx);

    let mut in_flight = 0usize;
    let mut steps_rolled = 0u64;
    let mut error: Option<anyhow::Error> = None;
    let mut succ_total = 0u32;
    let mut att_total = 0u32;
    loop {
        // Dispatch while workers are free.
        while error.is_none() && in_flight < workers {
            let Some(job) = next_job(plans, s, &mut states, &bar)? else {
                break;
            };
            states[job.plan][job.task_slot].in_flight += 1;
            in_flight += 1;
            job_tx.send(Some(job)).expect("workers alive");
        }
        if in_flight == 0 {
            break;
        }
        let done = done_rx
            .recv()
            .map_err(|_| anyhow!("all collection workers stopped"))?;
        in_flight -= 1;
        let st = &mut states[done.plan][done.task_slot];
        st.in_flight -= 1;
        match done.result {
            Ok(o) => {
                st.attempts += 1;
                att_total += 1;
                steps_rolled += o.actions as u64;
                if o.success {
                    st.successes += 1;
                    succ_total += 1;
                }
                if o.kept {
                    st.kept += 1;
                    st.steps_kept += o.steps as u64;
                    st.bytes += o.bytes;
                    bar.inc(1);
                }
                bar.set_message(format!("success {succ_total}/{att_total}"));
            }
            Err(e) => {
                let task = &plans[done.plan].tasks[done.task_slot];
                let e = e.context(format!(
                    "collecting {task} episode {} (variation {} of split {}) into {}; episodes already written stay valid, rerun to resume",
                    done.attempt,
                    done.attempt,
                    s.split.as_str(),
                    plans[done.plan].dir.display()
                ));
                if error.is_none() {
                    error = Some(e);
                } else {
                    tracing::error!("{e:#}");
                }
            }
        }
    }
    for _ in 0..workers {
        let _ = job_tx.send(None);
    }
    for h in handles {
        let _ = h.join();
    }
    bar.finish_and_clear();
    let mut short = Vec::new();
    for (p, sts) in plans.iter().zip(&states) {
        for (t, st) in p.tasks.iter().zip(sts) {
            if st.exhausted && st.kept < p.episodes {
                short.push(format!(
                    "{}/{t}: only {} of {} episodes succeeded within {} attempts",
                    p.name,
                    st.kept,
                    p.episodes,
                    attempt_cap(p.episodes)
                ));
            }
        }
    }
    Ok(Summary {
        per_plan: states,
        steps_rolled,
        error,
        short,
    })
}

/// The next attempt to roll out, in (plan, task, attempt) order; finished attempts found on disk
/// are counted on the way.
fn next_job(
    plans: &[Plan],
    s: &Settings,
    states: &mut [Vec<TaskState>],
    bar: &ProgressBar,
) -> Result<Option<Job>> {
    for (pi, p) in plans.iter().enumerate() {
        for (ti, task) in p.tasks.iter().enumerate() {
            loop {
                let st = &mut states[pi][ti];
                let need_more = if s.only_successful {
                    st.kept + st.in_flight < p.episodes
                } else {
                    st.next_attempt < p.episodes as u64
                };
                if !need_more {
                    break;
                }
                if st.next_attempt >= attempt_cap(p.episodes) {
                    st.exhausted = true;
                    break;
                }
                let attempt = st.next_attempt;
                st.next_attempt += 1;
                match existing_result(p, s, task, attempt)? {
                    Some((k, steps, bytes)) => {
                        st.attempts += 1;
                        if k == Known::Success {
                            st.successes += 1;
                        }
                        if k == Known::Success || !s.only_successful {
                            st.kept += 1;
                            st.resumed += 1;
                            st.steps_kept += steps as u64;
                            st.bytes += bytes;
                            bar.inc(1);
                        }
                    }
                    None => {
                        return Ok(Some(Job {
                            plan: pi,
                            task_slot: ti,
                            task: task.clone(),
                            attempt,
                        }))
                    }
                }
            }
        }
    }
    Ok(None)
}

fn worker(
    mut client: EnvClient,
    plans: &[Plan],
    s: &Settings,
    jobs: &Mutex<mpsc::Receiver<Option<Job>>>,
    done: &mpsc::Sender<Done>,
) {
    let mut current: Option<(String, bool, EnvInfo)> = None;
    loop {
        let job = {
            let rx = jobs.lock().unwrap_or_else(|p| p.into_inner());
            rx.recv()
        };
        let Ok(Some(job)) = job else { break };
        let plan = &plans[job.plan];
        let result = run_episode(&mut client, &mut current, plan, s, &job.task, job.attempt);
        let failed = result.is_err();
        let _ = done.send(Done {
            plan: job.plan,
            task_slot: job.task_slot,
            attempt: job.attempt,
            result,
        });
        if failed {
            // A failed server cannot be trusted with more work; keep draining so the
            // dispatcher is not left waiting.
            current = None;
        }
    }
    let _ = client.close();
}

fn run_episode(
    client: &mut EnvClient,
    current: &mut Option<(String, bool, EnvInfo)>,
    plan: &Plan,
    s: &Settings,
    task: &str,
    attempt: u64,
) -> Result<EpisodeOutcome> {
    let video = plan.modalities.contains(&Modality::Video);
    let want_proprio = plan.modalities.contains(&Modality::Proprio);
    let want_action = plan.modalities.contains(&Modality::Action);
    let needs_make = !matches!(current, Some((t, v, _)) if t == task && *v == video);
    if needs_make {
        let spec = MakeSpec {
            suite: s.suite.name().into(),
            task: task.to_string(),
            cameras: if video { s.cameras.clone() } else { Vec::new() },
            height: s.resolution,
            width: s.resolution,
            max_steps: s.max_steps,
            options: Default::default(),
        };
        let info = client.make(&spec)?;
        *current = Some((task.to_string(), video, info));
    }
    let env = current
        .as_ref()
        .map(|(_, _, e)| e.clone())
        .expect("made above");
    let mut info = expected_info(plan, s, Some(&env), task, attempt);
    let mut versions = client.hello().versions.clone();
    versions.extend(env.versions.clone());
    versions.insert("python".into(), client.hello().python.clone());
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    info.versions = versions;

    let mut obs = client.reset(s.split, attempt, true)?;
    if let Some(v) = &obs.variation {
        for (k, val) in &v.details {
            info.extra.insert(k.clone(), val.clone());
        }
    }
    let path = episode_file(plan, task, s.split, attempt);
    remove_stale_temps(&path);
    let mut writer = EpisodeWriter::create(&path, info.clone())?;
    let mut rng = ChaCha8Rng::seed_from_u64(info.seed);
    let range: Vec<f64> = env
        .action_high
        .iter()
        .zip(&env.action_low)
        .map(|(h, l)| h - l)
        .collect();

    let mut consecutive = 0u32;
    let mut first_success: Option<u32> = None;
    let mut goal: Option<Vec<Vec<u8>>> = None;
    let mut recorded = 0u32;
    loop {
        let clean = obs
            .expert_action
            .clone()
            .ok_or_else(|| anyhow!("the server sent no expert action"))?;
        let action: Vec<f32> = clean
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                let noisy = if s.noise > 0.0 {
                    a + s.noise * range[i] * gaussian(&mut rng)
                } else {
                    a
                };
                noisy.clamp(env.action_low[i], env.action_high[i]) as f32
            })
            .collect();
        if obs.success {
            consecutive += 1;
            if first_success.is_none() {
                first_success = Some(recorded);
                if video {
                    goal = Some(obs.images.iter().map(|i| i.data.clone()).collect());
                }
            }
        } else {
            consecutive = 0;
        }
        let stop = consecutive >= s.success_hold || obs.truncated || obs.t >= s.max_steps;
        if !stop {
            // The server steps and renders while this thread writes the current frame.
            let a64: Vec<f64> = action.iter().map(|&a| a as f64).collect();
            client.step_start(&a64, true)?;
        }
        push(&mut writer, &obs, want_proprio, want_action, &action)?;
        recorded += 1;
        if stop {
            break;
        }
        obs = client.step_finish()?;
    }
    let success = first_success.is_some();
    if s.only_successful && !success {
        drop(writer); // deletes the temp file
        let marker = failed_marker(plan, task, s.split, attempt);
        write_marker(&marker, &marker_key(plan, s, task, attempt))?;
        return Ok(EpisodeOutcome {
            success,
            steps: recorded,
            actions: recorded - 1,
            bytes: 0,
            kept: false,
        });
    }
    if let Some(g) = goal {
        for (i, img) in g.iter().enumerate() {
            writer.set_goal(i, img)?;
        }
    }
    writer.finish(success, first_success)?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    Ok(EpisodeOutcome {
        success,
        steps: recorded,
        actions: recorded - 1,
        bytes,
        kept: true,
    })
}

fn push(
    writer: &mut EpisodeWriter,
    obs: &Observation,
    want_proprio: bool,
    want_action: bool,
    action: &[f32],
) -> Result<()> {
    let images: Vec<&[u8]> = obs.images.iter().map(|i| i.data.as_slice()).collect();
    let proprio: Vec<f32> = obs.proprio.iter().map(|&x| x as f32).collect();
    writer.push(Step {
        images: &images,
        proprio: want_proprio.then_some(proprio.as_slice()),
        action: want_action.then_some(action),
    })?;
    Ok(())
}

/// A killed run leaves the writer's temp file (`.NAME.PID.tmp`) beside the episode; remove it
/// before writing that episode again.
pub(crate) fn remove_stale_temps(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let prefix = format!(".{}.", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with(&prefix) && n.ends_with(".tmp") {
            tracing::info!("removing {} left by an interrupted run", e.path().display());
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn write_marker(path: &Path, key: &str) -> Result<()> {
    let dir = path.parent().expect("marker has a parent");
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, key).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Standard normal by Box-Muller (two uniforms per draw: simple and stable across versions).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modalities_parse() {
        assert_eq!(parse_modalities("video").unwrap(), vec![Modality::Video]);
        assert_eq!(
            parse_modalities("video, proprio,action,video")
                .unwrap()
                .len(),
            3
        );
        let e = parse_modalities("video,depth").unwrap_err().to_string();
        assert!(
            e.contains("`depth`") && e.contains("video, proprio, action"),
            "{e}"
        );
        assert!(parse_modalities(",").is_err());
    }

    #[test]
    fn seeds_are_stable_and_distinct() {
        assert_eq!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(0, "door-lock-v3", 3)
        );
        assert_ne!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(0, "door-lock-v3", 4)
        );
        assert_ne!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(1, "door-lock-v3", 3)
        );
        assert_ne!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(0, "door-unlock-v3", 3)
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f64> = (0..20000).map(|_| gaussian(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }
}
