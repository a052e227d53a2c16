//! The evaluation loop: episodes spread over K env servers, each episode on a fixed evaluation
//! variation, with a goal image from the chosen protocol, scored by a held-success rule.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use heetr_env::{EnvClient, EnvInfo, MakeSpec, Observation, ServerConfig, Split};
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::agent::{
    load_model, resolve_checkpoint, Agent, CheckpointRef, ExpertAgent, PolicyAgent,
};
use crate::error::{EvalError, Result};
use crate::stats::{mean_std, wilson95, MeanStd};
use crate::video::VideoRecorder;

/// Where an episode's goal image comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum GoalMode {
    /// Roll the scripted expert out from the same initial state (`reset` of the same variation is
    /// bit-identical) and take its first-success frame; then reset again for the policy.
    Expert,
    /// The first-success frame of a random training demonstration of the task (PLEX's protocol:
    /// the goal then shows a different scene configuration than the episode's).
    Demo { dataset: PathBuf },
}

impl GoalMode {
    fn name(&self) -> &'static str {
        match self {
            GoalMode::Expert => "expert",
            GoalMode::Demo { .. } => "demo",
        }
    }
}

/// One group of episodes: the scripted expert, or one training seed's checkpoint.
#[derive(Debug, Clone)]
pub enum PolicySpec {
    Expert,
    Checkpoint(Box<CheckpointRef>),
}

#[derive(Debug, Clone)]
pub struct EvalSpec {
    pub suite: String,
    pub task: String,
    /// Cameras for the expert's videos (a checkpoint's own cameras are used for checkpoints).
    pub cameras: Vec<String>,
    pub resolution: u32,
    pub episodes: usize,
    pub max_steps: u32,
    /// `info.success` must hold this many consecutive steps. PLEX: 5.
    pub success_hold: u32,
    /// Which variation split the starts come from: `Test` (default; disjoint from the train
    /// split that collection uses for demos) or `Train` (exactly the starts demos were collected
    /// from: episode `i` of `heetr collect` is train variation `i`).
    pub split: Split,
    /// Evaluation variations are `first_variation ..` of `split`.
    pub first_variation: u64,
    pub workers: usize,
    /// Where the policy runs (heetr-core's device names: `cpu`, `cuda:N`, `wgpu`...).
    pub device: String,
    pub goal: GoalMode,
    /// Write GIFs of the first `videos` episodes of each group.
    pub videos: usize,
    pub out: PathBuf,
    /// Seeds the demo-goal choice.
    pub seed: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeResult {
    pub index: usize,
    pub variation: u64,
    pub success: bool,
    pub length: u32,
    pub first_success: Option<u32>,
    /// What the env server reports about the start (Meta-World: `benchmark_seed`, `rand_vec`),
    /// the same details `heetr collect` records in each episode's `extra`: with `--split train`
    /// they match the demo collected from that variation.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub start: BTreeMap<String, String>,
    /// The expert never succeeded from this start, so its last frame was the goal.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub goal_from_failed_expert: bool,
    /// The policy's action MSE along the expert's trajectory from this start (expert goals only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expert_state_action_mse: Option<f64>,
    /// The same for a policy that always acts 0: the yardstick for the MSE above.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zero_action_mse: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct GroupResult {
    pub name: String,
    pub policy: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<String>,
    /// `final`, or `best-of-N` when the best checkpoint was asked for.
    pub checkpoint_label: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config_hash: Option<String>,
    pub episodes_run: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub wilson95: (f64, f64),
    /// Mean over episodes of [`EpisodeResult::expert_state_action_mse`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expert_state_action_mse: Option<f64>,
    /// Mean over episodes of [`EpisodeResult::zero_action_mse`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zero_action_mse: Option<f64>,
    pub episodes: Vec<EpisodeResult>,
    /// Episodes that could not be run (a dead env server, a model error), with the reason.
    pub errors: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub suite: String,
    pub task: String,
    pub goal: String,
    pub success_hold: u32,
    pub max_steps: u32,
    pub episodes_per_group: usize,
    /// `train` or `test`: the variation split the starts came from.
    pub split: String,
    pub variations: String,
    pub versions: BTreeMap<String, String>,
    pub groups: Vec<GroupResult>,
    /// Mean and sample std of the groups' success rates (over training seeds).
    pub over_groups: MeanStd,
    /// The same over the groups' expert-state action MSE (expert goals only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub over_groups_action_mse: Option<MeanStd>,
}

struct Job {
    group: usize,
    index: usize,
}

/// What a worker reports as episodes finish, for the progress bar.
pub trait Progress: Sync {
    fn episode_done(&self, group: &str, result: &EpisodeResult);
}

impl<F: Fn(&str, &EpisodeResult) + Sync> Progress for F {
    fn episode_done(&self, group: &str, result: &EpisodeResult) {
        self(group, result)
    }
}

/// Checks that a checkpoint can act in this task before any env time is spent.
fn check_fits(ckpt: &CheckpointRef, env: &EnvInfo, spec: &EvalSpec) -> Result<()> {
    let c = &ckpt.config;
    let env_cams: Vec<&str> = env.cameras.iter().map(|c| c.name.as_str()).collect();
    let mut problems = Vec::new();
    if c.cameras.iter().map(|s| s.as_str()).collect::<Vec<_>>() != env_cams {
        problems.push(format!(
            "cameras {:?} but the env renders {env_cams:?}",
            c.cameras
        ));
    }
    if c.action_dim != env.action_dim {
        problems.push(format!(
            "action_dim {} but {} has {}-d actions",
            c.action_dim, env.task, env.action_dim
        ));
    }
    if c.image_size != spec.resolution as usize {
        problems.push(format!(
            "image_size {} but --resolution is {}",
            c.image_size, spec.resolution
        ));
    }
    if c.proprio_dim != 0 && c.proprio_dim != env.proprio_names.len() {
        problems.push(format!(
            "proprio_dim {} but {} has {}-d proprio",
            c.proprio_dim,
            env.task,
            env.proprio_names.len()
        ));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(EvalError::Input(format!(
            "checkpoint {} does not fit {}: {}",
            ckpt.dir.display(),
            env.task,
            problems.join("; ")
        )))
    }
}

fn make_spec(spec: &EvalSpec, cameras: &[String]) -> MakeSpec {
    MakeSpec {
        suite: spec.suite.clone(),
        task: spec.task.clone(),
        cameras: cameras.to_vec(),
        height: spec.resolution,
        width: spec.resolution,
        max_steps: spec.max_steps,
        options: Default::default(),
    }
}

/// Demo goals: the first-success frame of each successful training demo of the task.
fn demo_goals(
    dataset: &std::path::Path,
    task: &str,
    cameras: &[String],
) -> Result<Vec<Vec<Vec<u8>>>> {
    let ds = heetr_data::Dataset::open(dataset)?;
    let mut goals = Vec::new();
    for (i, e) in ds.episodes().iter().enumerate() {
        let t = &e.meta.info.task;
        if !(t == task || t.trim_end_matches("-v3") == task.trim_end_matches("-v3"))
            || !e.meta.success
        {
            continue;
        }
        let names: Vec<&str> = e
            .meta
            .info
            .cameras
            .iter()
            .map(|c| c.name.as_str())
            .collect();
        if names != cameras.iter().map(|s| s.as_str()).collect::<Vec<_>>() {
            return Err(EvalError::Input(format!(
                "--goal demo: {} has cameras {names:?}, the policy needs {cameras:?}",
                ds.path_of(i).display()
            )));
        }
        let data = heetr_data::EpisodeReader::open(ds.path_of(i))?.decode()?;
        goals.push(
            (0..cameras.len())
                .map(|c| heetr_data::sampler::goal_frame(&data, c).to_vec())
                .collect(),
        );
    }
    if goals.is_empty() {
        return Err(EvalError::Input(format!(
            "--goal demo: {} has no successful episode of task {task}",
            dataset.display()
        )));
    }
    Ok(goals)
}

/// What one rollout did: success, length, first success step, the last observation and the
/// start's details.
type Rollout = (
    bool,
    u32,
    Option<u32>,
    Observation,
    BTreeMap<String, String>,
);

/// Runs one episode of `agent` from variation `variation` until success has held
/// `success_hold` steps or the step cap.
#[allow(clippy::too_many_arguments)]
fn rollout(
    env: &mut EnvClient,
    agent: &mut dyn Agent,
    variation: u64,
    goal: Option<&[Vec<u8>]>,
    spec: &EvalSpec,
    mut video: Option<&mut VideoRecorder>,
) -> Result<Rollout> {
    let env_err = |e: heetr_env::EnvError| EvalError::Env(e.to_string());
    agent.reset(goal)?;
    let mut obs = env
        .reset(spec.split, variation, agent.wants_expert())
        .map_err(env_err)?;
    let start = obs
        .variation
        .as_ref()
        .map(|v| v.details.clone())
        .unwrap_or_default();
    let (mut held, mut first) = (0u32, None);
    loop {
        if let (Some(v), Some(img)) = (video.as_deref_mut(), obs.images.first()) {
            v.push(&img.data);
        }
        if obs.success {
            held += 1;
            first.get_or_insert(obs.t);
            if held >= spec.success_hold {
                return Ok((true, obs.t, first, obs, start));
            }
        } else {
            held = 0;
        }
        if obs.truncated || obs.t >= spec.max_steps {
            return Ok((false, obs.t, first, obs, start));
        }
        let a = agent.act(&obs)?;
        obs = env.step(&a, agent.wants_expert()).map_err(env_err)?;
    }
}

/// The observations the expert acted on, each with its action.
type Trajectory = Vec<(Observation, Vec<f64>)>;

/// The expert's first-success frame from `variation` (or its last frame, flagged), and its
/// trajectory to it.
fn expert_goal(
    env: &mut EnvClient,
    variation: u64,
    spec: &EvalSpec,
) -> Result<(Vec<Vec<u8>>, bool, Trajectory)> {
    let env_err = |e: heetr_env::EnvError| EvalError::Env(e.to_string());
    let mut obs = env.reset(spec.split, variation, true).map_err(env_err)?;
    let mut trajectory = Vec::new();
    loop {
        if obs.success || obs.truncated || obs.t >= spec.max_steps {
            let frames = obs.images.iter().map(|i| i.data.clone()).collect();
            return Ok((frames, !obs.success, trajectory));
        }
        let a = obs
            .expert_action
            .clone()
            .ok_or_else(|| EvalError::Env("no expert action".into()))?;
        let next = env.step(&a, true).map_err(env_err)?;
        trajectory.push((std::mem::replace(&mut obs, next), a));
    }
}

/// Mean squared error between the policy's actions and the expert's along the expert's own
/// trajectory to the goal (both clamped to the action bounds): how well the policy imitates on
/// held-out starts, a graded signal where success rates are all 0 or all 1. Also returns the
/// MSE of always acting 0 (the expert actions' mean square) as the yardstick.
fn expert_state_action_mse(
    agent: &mut dyn Agent,
    goal: &[Vec<u8>],
    trajectory: &Trajectory,
    low: &[f64],
    high: &[f64],
) -> Result<Option<(f64, f64)>> {
    agent.reset(Some(goal))?;
    let (mut sum, mut zero, mut n) = (0.0, 0.0, 0usize);
    for (obs, expert) in trajectory {
        let a = agent.act(obs)?;
        for (i, (&p, &e)) in a.iter().zip(expert).enumerate() {
            let e = e.clamp(low[i], high[i]);
            sum += (p - e) * (p - e);
            zero += e * e;
            n += 1;
        }
    }
    Ok((n > 0).then(|| (sum / n as f64, zero / n as f64)))
}

/// When the server does not know `spec.task` but another suite has a task of that name (`Stack`
/// with the default `--suite metaworld`), the message that says which `--suite` to pass.
fn other_suite_hint(
    probe: &mut EnvClient,
    spec: &EvalSpec,
    err: &heetr_env::EnvError,
) -> Option<String> {
    if err.server_kind() != Some("unknown_task") {
        return None;
    }
    let bare = |t: &str| t.trim_end_matches("-v3").to_ascii_lowercase();
    let want = bare(&spec.task);
    ["metaworld", "robosuite"]
        .into_iter()
        .filter(|s| *s != spec.suite)
        .find(|other| {
            probe.tasks(other).is_ok_and(|t| {
                t.benchmarks
                    .get("all")
                    .is_some_and(|all| all.iter().any(|k| bare(k) == want))
            })
        })
        .map(|other| {
            format!(
                "`{}` is a {other} task, not a {} one: pass --suite {other}",
                spec.task, spec.suite
            )
        })
}

/// Mean of the values present, None when there are none.
fn mean_of(xs: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = xs.flatten().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Evaluates every group on `spec.episodes` episodes. Episodes that fail (a dead server) are
/// reported per group; everything that finished is still in the report.
pub fn evaluate(
    spec: &EvalSpec,
    groups: &[(String, PolicySpec)],
    server: &ServerConfig,
    progress: &dyn Progress,
) -> Result<EvalReport> {
    if spec.episodes == 0 || groups.is_empty() {
        return Err(EvalError::Input(
            "nothing to evaluate (0 episodes or no policy)".into(),
        ));
    }
    let device = heetr_core::device(&spec.device).map_err(|e| EvalError::Input(e.to_string()))?;
    std::fs::create_dir_all(&spec.out).map_err(|e| EvalError::Io {
        path: spec.out.display().to_string(),
        source: e,
    })?;
    // Cameras: the checkpoints' (all must agree), else the expert's video cameras.
    let mut cameras: Option<Vec<String>> = None;
    for (_, p) in groups {
        if let PolicySpec::Checkpoint(c) = p {
            match &cameras {
                None => cameras = Some(c.config.cameras.clone()),
                Some(cs) if cs != &c.config.cameras => {
                    return Err(EvalError::Input(format!(
                        "checkpoints disagree on cameras: {cs:?} vs {:?} ({})",
                        c.config.cameras,
                        c.dir.display()
                    )))
                }
                _ => {}
            }
        }
    }
    let needs_images = cameras.is_some() || spec.videos > 0;
    let cameras = cameras.unwrap_or_else(|| {
        if needs_images {
            spec.cameras.clone()
        } else {
            Vec::new()
        }
    });

    // Probe the env once: unknown tasks and misfit checkpoints fail before any worker starts.
    let mut probe = EnvClient::spawn(server).map_err(|e| EvalError::Env(e.to_string()))?;
    let from_ckpt = groups
        .iter()
        .any(|(_, p)| matches!(p, PolicySpec::Checkpoint(_)));
    let info = probe.make(&make_spec(spec, &cameras)).map_err(|e| {
        if let Some(hint) = other_suite_hint(&mut probe, spec, &e) {
            EvalError::Input(hint)
        } else if from_ckpt {
            EvalError::Input(format!(
                "the checkpoint needs cameras {cameras:?} at {}px, and the env cannot provide them: {e}",
                spec.resolution
            ))
        } else {
            EvalError::Env(e.to_string())
        }
    })?;
    for (_, p) in groups {
        if let PolicySpec::Checkpoint(c) = p {
            check_fits(c, &info, spec)?;
        }
    }
    let demo = match &spec.goal {
        GoalMode::Demo { dataset }
            if groups
                .iter()
                .any(|(_, p)| matches!(p, PolicySpec::Checkpoint(_))) =>
        {
            Some(Arc::new(demo_goals(dataset, &info.task, &cameras)?))
        }
        _ => None,
    };
    let mut clients = vec![probe];
    let workers = spec.workers.clamp(1, spec.episodes * groups.len());

    let jobs: VecDeque<Job> = (0..groups.len())
        .flat_map(|g| (0..spec.episodes).map(move |index| Job { group: g, index }))
        .collect();
    let queue = Mutex::new(jobs);
    type Slot = Option<std::result::Result<EpisodeResult, String>>;
    let results: Mutex<Vec<Vec<Slot>>> = Mutex::new(vec![vec![None; spec.episodes]; groups.len()]);
    for _ in 1..workers {
        clients.push(EnvClient::spawn(server).map_err(|e| EvalError::Env(e.to_string()))?);
    }

    std::thread::scope(|s| {
        for client in clients.drain(..) {
            let (queue, results, info, cameras, demo, device) =
                (&queue, &results, &info, &cameras, demo.clone(), &device);
            s.spawn(move || {
                let mut env = Some(client);
                let mut made = false;
                let mut models: BTreeMap<usize, heetr_core::Heetr> = BTreeMap::new();
                loop {
                    let Some(job) = queue.lock().expect("queue").pop_front() else {
                        break;
                    };
                    let (name, policy) = &groups[job.group];
                    let r = (|| -> Result<EpisodeResult> {
                        if env.is_none() {
                            env = Some(
                                EnvClient::spawn(server)
                                    .map_err(|e| EvalError::Env(e.to_string()))?,
                            );
                            made = false;
                        }
                        let e = env.as_mut().expect("env");
                        if !made {
                            e.make(&make_spec(spec, cameras))
                                .map_err(|e| EvalError::Env(e.to_string()))?;
                            made = true;
                        }
                        let variation = spec.first_variation + job.index as u64;
                        let mut video =
                            (job.index < spec.videos && !cameras.is_empty()).then(|| {
                                VideoRecorder::new(
                                    spec.resolution as usize,
                                    spec.resolution as usize,
                                    None,
                                )
                            });
                        let mut action_mse = None;
                        let (mut agent, goal, failed_goal): (
                            Box<dyn Agent>,
                            Option<Vec<Vec<u8>>>,
                            bool,
                        ) = match policy {
                            PolicySpec::Expert => (Box::new(ExpertAgent), None, false),
                            PolicySpec::Checkpoint(c) => {
                                if let std::collections::btree_map::Entry::Vacant(v) =
                                    models.entry(job.group)
                                {
                                    v.insert(load_model(c, device)?);
                                }
                                let model = &models[&job.group];
                                let agent = PolicyAgent::new(
                                    model,
                                    c.config.proprio_dim > 0,
                                    info.action_low.clone(),
                                    info.action_high.clone(),
                                );
                                let (goal, failed) = match &demo {
                                    Some(d) => {
                                        let mut rng =
                                            rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed);
                                        rng.set_stream(job.index as u64);
                                        (d[rng.gen_range(0..d.len())].clone(), false)
                                    }
                                    None => {
                                        let (goal, failed, trajectory) =
                                            expert_goal(e, variation, spec)?;
                                        let mut probe = PolicyAgent::new(
                                            model,
                                            c.config.proprio_dim > 0,
                                            info.action_low.clone(),
                                            info.action_high.clone(),
                                        );
                                        action_mse = expert_state_action_mse(
                                            &mut probe,
                                            &goal,
                                            &trajectory,
                                            &info.action_low,
                                            &info.action_high,
                                        )?;
                                        (goal, failed)
                                    }
                                };
                                (Box::new(agent), Some(goal), failed)
                            }
                        };
                        if let (Some(v), Some(g)) =
                            (video.as_mut(), goal.as_ref().and_then(|g| g.first()))
                        {
                            v.set_goal(g);
                        }
                        let (success, length, first, last, start) = rollout(
                            e,
                            agent.as_mut(),
                            variation,
                            goal.as_deref(),
                            spec,
                            video.as_mut(),
                        )?;
                        let mut video_path = None;
                        if let Some(mut v) = video {
                            if goal.is_none() {
                                // The expert has no goal input: show its own final frame beside.
                                if let Some(img) = last.images.first() {
                                    v.set_goal(&img.data);
                                }
                            }
                            let file =
                                format!("{}-ep{:03}.gif", heetr_data::file_safe(name), job.index);
                            v.write_gif(&spec.out.join(&file), info.control_hz.min(30.0))?;
                            video_path = Some(file);
                        }
                        Ok(EpisodeResult {
                            index: job.index,
                            variation,
                            success,
                            length,
                            first_success: first,
                            start,
                            goal_from_failed_expert: failed_goal,
                            expert_state_action_mse: action_mse.map(|m| m.0),
                            zero_action_mse: action_mse.map(|m| m.1),
                            video: video_path,
                        })
                    })();
                    let slot = match r {
                        Ok(ep) => {
                            progress.episode_done(name, &ep);
                            Ok(ep)
                        }
                        Err(err) => {
                            if matches!(err, EvalError::Env(_)) {
                                // The server may be dead: drop it; the next job starts a new one.
                                env = None;
                            }
                            Err(format!(
                                "episode {} (variation {}): {err}",
                                job.index,
                                spec.first_variation + job.index as u64
                            ))
                        }
                    };
                    results.lock().expect("results")[job.group][job.index] = Some(slot);
                }
                if let Some(e) = env {
                    let _ = e.close();
                }
            });
        }
    });

    let results = results.into_inner().expect("results");
    let mut out_groups = Vec::new();
    for ((name, policy), slots) in groups.iter().zip(results) {
        let mut episodes = Vec::new();
        let mut errors = Vec::new();
        for s in slots.into_iter().flatten() {
            match s {
                Ok(e) => episodes.push(e),
                Err(m) => errors.push(m),
            }
        }
        let successes = episodes.iter().filter(|e| e.success).count();
        let n = episodes.len();
        let (ckpt, label, hash, pol) = match policy {
            PolicySpec::Expert => (None, "n/a".to_string(), None, "expert".to_string()),
            PolicySpec::Checkpoint(c) => (
                Some(c.dir.display().to_string()),
                c.label.clone(),
                Some(c.config_hash.clone()),
                "checkpoint".to_string(),
            ),
        };
        out_groups.push(GroupResult {
            name: name.clone(),
            policy: pol,
            checkpoint: ckpt,
            checkpoint_label: label,
            config_hash: hash,
            episodes_run: n,
            successes,
            success_rate: if n > 0 {
                successes as f64 / n as f64
            } else {
                f64::NAN
            },
            wilson95: wilson95(successes, n),
            expert_state_action_mse: mean_of(episodes.iter().map(|e| e.expert_state_action_mse)),
            zero_action_mse: mean_of(episodes.iter().map(|e| e.zero_action_mse)),
            episodes,
            errors,
        });
    }
    let rates: Vec<f64> = out_groups
        .iter()
        .filter(|g| g.episodes_run > 0)
        .map(|g| g.success_rate)
        .collect();
    let mses: Vec<f64> = out_groups
        .iter()
        .filter_map(|g| g.expert_state_action_mse)
        .collect();
    let over_groups_action_mse = (!mses.is_empty()).then(|| mean_std(&mses));
    let mut versions = info.versions.clone();
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    let report = EvalReport {
        suite: info.suite.clone(),
        task: info.task.clone(),
        goal: if groups.iter().all(|(_, p)| matches!(p, PolicySpec::Expert)) {
            "none (expert)".into()
        } else {
            spec.goal.name().into()
        },
        success_hold: spec.success_hold,
        max_steps: spec.max_steps,
        episodes_per_group: spec.episodes,
        split: spec.split.as_str().into(),
        variations: format!(
            "{} split, variations {}..{}",
            spec.split.as_str(),
            spec.first_variation,
            spec.first_variation + spec.episodes as u64
        ),
        versions,
        groups: out_groups,
        over_groups_action_mse,
        over_groups: mean_std(&rates),
    };
    let json = serde_json::to_vec_pretty(&report).expect("report serializes");
    heetr_data::write_atomic(&spec.out.join("results.json"), &json)?;
    Ok(report)
}

/// Resolves `--checkpoint` values into groups named after their run directories.
pub fn checkpoint_groups(paths: &[PathBuf], best: bool) -> Result<Vec<(String, PolicySpec)>> {
    let mut groups = Vec::new();
    for p in paths {
        let c = resolve_checkpoint(p, best)?;
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| p.display().to_string());
        groups.push((name, PolicySpec::Checkpoint(Box::new(c))));
    }
    // Names label table rows and video files: when file names repeat (runs/s0/ckpt,
    // runs/s1/ckpt), use the whole paths.
    let mut names: Vec<&String> = groups.iter().map(|(n, _)| n).collect();
    names.sort();
    names.dedup();
    if names.len() < groups.len() {
        for ((name, _), p) in groups.iter_mut().zip(paths) {
            *name = p.display().to_string();
        }
    }
    Ok(groups)
}
