//! The evaluation loop: episodes spread over K env servers, each episode on a fixed evaluation
//! variation, with a goal image from the chosen protocol, scored by a held-success rule.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;

use heetr_env::{Dispatch, EnvClient, EnvInfo, EnvPool, ServerConfig};

use crate::agent::{every_checkpoint, resolve_checkpoint, CheckpointRef};
use crate::episode::{make_spec, Episodes, Job, Lane};
use crate::error::{EvalError, Result};
use crate::expert_cache::ExpertCache;
use crate::report::{group_result, report, Slot};
pub use crate::report::{EpisodeResult, EvalReport, GroupResult};
pub use crate::spec::{EvalSpec, GoalMode, PolicySpec};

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
    let any_ckpt = groups
        .iter()
        .any(|(_, p)| matches!(p, PolicySpec::Checkpoint(_)));
    let cameras = cameras_of(spec, groups)?;
    let (probe, info) = probe(spec, groups, server, &cameras, any_ckpt)?;
    let demo = match &spec.goal {
        GoalMode::Demo { dataset } if any_ckpt => {
            Some(Arc::new(demo_goals(dataset, &info.task, &cameras)?))
        }
        _ => None,
    };
    let expert_cache = match (&spec.expert_cache, &spec.goal) {
        (Some(root), GoalMode::Expert) if any_ckpt => {
            Some(ExpertCache::open(root, spec, &info, &cameras)?)
        }
        _ => None,
    };
    let workers = spec.workers.clamp(1, spec.episodes * groups.len());
    let pool = EnvPool::grow(server, vec![probe], workers)?;
    let episodes = Episodes {
        spec,
        groups,
        info: &info,
        cameras: &cameras,
        demo,
        expert_cache,
        device: &device,
    };
    let queue = pool.run(
        Queue::new(spec, groups, progress),
        |env, lane: &mut Lane, job| episodes.run(env, lane, job),
    );
    let results = groups
        .iter()
        .zip(queue.results)
        .map(|((name, policy), slots)| group_result(name, policy, slots))
        .collect();
    let report = report(spec, &info, !any_ckpt, results);
    let json = serde_json::to_vec_pretty(&report).expect("report serializes");
    heetr_data::write_atomic(&spec.out.join("results.json"), &json)?;
    Ok(report)
}

/// The cameras to render: the checkpoints' (all must agree), else the expert's video cameras
/// (none when nothing needs images).
fn cameras_of(spec: &EvalSpec, groups: &[(String, PolicySpec)]) -> Result<Vec<String>> {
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
    Ok(match cameras {
        Some(c) => c,
        None if spec.videos > 0 => spec.cameras.clone(),
        None => Vec::new(),
    })
}

/// Makes the env once on a first server: unknown tasks and misfit checkpoints fail before any
/// worker starts. The server becomes the pool's first.
fn probe(
    spec: &EvalSpec,
    groups: &[(String, PolicySpec)],
    server: &ServerConfig,
    cameras: &[String],
    any_ckpt: bool,
) -> Result<(EnvClient, EnvInfo)> {
    let mut probe = EnvClient::spawn(server)?;
    let info = probe.make(&make_spec(spec, cameras)).map_err(|e| {
        if let Some(hint) = other_suite_hint(&mut probe, spec, &e) {
            EvalError::Input(hint)
        } else if any_ckpt {
            EvalError::Input(format!(
                "the checkpoint needs cameras {cameras:?} at {}px, and the env cannot provide them: {e}",
                spec.resolution
            ))
        } else {
            EvalError::Env(e)
        }
    })?;
    for (_, p) in groups {
        if let PolicySpec::Checkpoint(c) = p {
            check_fits(c, &info, spec)?;
        }
    }
    Ok((probe, info))
}

/// Every (group, episode) in order; results land in their slots as they finish.
struct Queue<'a> {
    jobs: VecDeque<Job>,
    results: Vec<Vec<Slot>>,
    groups: &'a [(String, PolicySpec)],
    first_variation: u64,
    progress: &'a dyn Progress,
}

impl<'a> Queue<'a> {
    fn new(
        spec: &EvalSpec,
        groups: &'a [(String, PolicySpec)],
        progress: &'a dyn Progress,
    ) -> Self {
        Queue {
            jobs: (0..groups.len())
                .flat_map(|g| (0..spec.episodes).map(move |index| Job { group: g, index }))
                .collect(),
            results: vec![vec![None; spec.episodes]; groups.len()],
            groups,
            first_variation: spec.first_variation,
            progress,
        }
    }
}

impl Dispatch<EpisodeResult, EvalError> for Queue<'_> {
    type Job = Job;

    fn next(&mut self) -> Option<Job> {
        self.jobs.pop_front()
    }

    fn done(&mut self, job: Job, result: Result<EpisodeResult>) {
        let slot = match result {
            Ok(ep) => {
                self.progress.episode_done(&self.groups[job.group].0, &ep);
                Ok(ep)
            }
            Err(err) => Err(format!(
                "episode {} (variation {}): {err}",
                job.index,
                self.first_variation + job.index as u64,
            )),
        };
        self.results[job.group][job.index] = Some(slot);
    }
}

/// Which checkpoints of each run directory to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckpointChoice {
    /// The newest step checkpoint: the number a run ends with (ours).
    Final,
    /// The best by the run's validation metric (`best-val`).
    BestVal,
    /// Every kept step checkpoint, a group each: the max over them per seed is PLEX's
    /// best-of-N, selected on the evaluation's own starts (optimistic, and labelled so).
    Every,
}

/// Resolves `--checkpoint` values into groups named after their run directories (with
/// `@step-NNNNNN` per checkpoint under [`CheckpointChoice::Every`]).
pub fn checkpoint_groups(
    paths: &[PathBuf],
    choice: CheckpointChoice,
) -> Result<Vec<(String, PolicySpec)>> {
    // Names label table rows and video files: when file names repeat (runs/s0/ckpt,
    // runs/s1/ckpt), use the whole paths.
    let short: Vec<String> = paths
        .iter()
        .map(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_else(|| p.display().to_string())
        })
        .collect();
    let unique = short.iter().collect::<std::collections::HashSet<_>>().len() == short.len();
    let mut groups = Vec::new();
    for (p, name) in paths.iter().zip(short) {
        let name = if unique {
            name
        } else {
            p.display().to_string()
        };
        let refs = match choice {
            CheckpointChoice::Every => every_checkpoint(p)?,
            c => vec![resolve_checkpoint(p, c == CheckpointChoice::BestVal)?],
        };
        for c in refs {
            let label = match choice {
                CheckpointChoice::Every => format!("{name}@{}", c.label),
                _ => name.clone(),
            };
            groups.push((label, PolicySpec::Checkpoint(Box::new(c))));
        }
    }
    Ok(groups)
}
