//! One evaluation episode on one env server: the goal image, the agent, the rollout, the video.

use std::collections::BTreeMap;
use std::sync::Arc;

use heetr_core::{Device, Heetr};
use heetr_env::{EnvClient, EnvInfo, MakeSpec, Observation};
use rand::{Rng, SeedableRng};

use crate::agent::{load_model, Agent, ExpertAgent, PolicyAgent};
use crate::error::{EvalError, Result};
use crate::expert_cache::{ExpertCache, ExpertRollout, ExpertStep};
use crate::report::EpisodeResult;
use crate::spec::{EvalSpec, PolicySpec};
use crate::video::VideoRecorder;

/// Episode `index` of group `group`.
pub(crate) struct Job {
    pub(crate) group: usize,
    pub(crate) index: usize,
}

/// What a worker keeps between episodes: whether its server has made the env, and the models it
/// loaded (one per group). Dropped with the server when an episode fails.
#[derive(Default)]
pub(crate) struct Lane {
    made: bool,
    models: BTreeMap<usize, Heetr>,
}

/// Goal frames (one per camera) for each successful training demo of the task.
pub(crate) type DemoGoals = Arc<Vec<Vec<Vec<u8>>>>;

/// What every episode shares.
pub(crate) struct Episodes<'a> {
    pub(crate) spec: &'a EvalSpec,
    pub(crate) groups: &'a [(String, PolicySpec)],
    pub(crate) info: &'a EnvInfo,
    pub(crate) cameras: &'a [String],
    pub(crate) demo: Option<DemoGoals>,
    /// `--expert-cache`: expert rollouts shared with earlier and parallel evaluations.
    pub(crate) expert_cache: Option<ExpertCache>,
    pub(crate) device: &'a Device,
}

/// What one rollout did.
struct Rollout {
    success: bool,
    length: u32,
    first_success: Option<u32>,
    last: Observation,
    /// What the server reports about the start.
    start: BTreeMap<String, String>,
}

/// The agent of an episode, its goal, whether that goal came from an expert that failed, and the
/// action MSE along the expert's trajectory (with always-0's).
type Setup = (
    Box<dyn Agent>,
    Option<Vec<Vec<u8>>>,
    bool,
    Option<(f64, f64)>,
);

pub(crate) fn make_spec(spec: &EvalSpec, cameras: &[String]) -> MakeSpec {
    MakeSpec {
        suite: spec.suite.clone(),
        task: spec.task.clone(),
        cameras: cameras.to_vec(),
        height: spec.resolution,
        width: spec.resolution,
        max_steps: spec.max_steps,
        options: spec.make_options(),
    }
}

impl Episodes<'_> {
    /// Runs one episode on `env`.
    pub(crate) fn run(
        &self,
        env: &mut EnvClient,
        lane: &mut Lane,
        job: &Job,
    ) -> Result<EpisodeResult> {
        let spec = self.spec;
        if !lane.made {
            env.make(&make_spec(spec, self.cameras))?;
            lane.made = true;
        }
        let variation = spec.first_variation + job.index as u64;
        let mut video = (job.index < spec.videos && !self.cameras.is_empty())
            .then(|| VideoRecorder::new(spec.resolution as usize, spec.resolution as usize, None));
        let (mut agent, goal, failed_goal, action_mse) = self.setup(env, lane, job, variation)?;
        if let (Some(v), Some(g)) = (video.as_mut(), goal.as_ref().and_then(|g| g.first())) {
            v.set_goal(g);
        }
        let r = rollout(
            env,
            agent.as_mut(),
            variation,
            goal.as_deref(),
            spec,
            video.as_mut(),
        )?;
        let video = match video {
            Some(v) => Some(self.write_video(v, job, goal.is_none(), &r.last)?),
            None => None,
        };
        Ok(EpisodeResult {
            index: job.index,
            variation,
            success: r.success,
            length: r.length,
            first_success: r.first_success,
            start: r.start,
            goal_from_failed_expert: failed_goal,
            expert_state_action_mse: action_mse.map(|m| m.0),
            zero_action_mse: action_mse.map(|m| m.1),
            video,
        })
    }

    /// The agent and its goal: the expert needs none; a checkpoint gets a demo's goal or the
    /// expert's first-success frame from this start (and is then scored along the expert's way).
    fn setup(
        &self,
        env: &mut EnvClient,
        lane: &mut Lane,
        job: &Job,
        variation: u64,
    ) -> Result<Setup> {
        let c = match &self.groups[job.group].1 {
            PolicySpec::Expert => return Ok((Box::new(ExpertAgent), None, false, None)),
            PolicySpec::Checkpoint(c) => c,
        };
        if let std::collections::btree_map::Entry::Vacant(v) = lane.models.entry(job.group) {
            v.insert(load_model(c, self.device)?);
        }
        let model = &lane.models[&job.group];
        let info = self.info;
        let agent = || {
            PolicyAgent::new(
                model,
                c.config.proprio_dim > 0,
                info.action_low.clone(),
                info.action_high.clone(),
            )
        };
        if let Some(d) = &self.demo {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.spec.seed);
            rng.set_stream(job.index as u64);
            let goal = d[rng.gen_range(0..d.len())].clone();
            return Ok((Box::new(agent()), Some(goal), false, None));
        }
        let expert = self.expert_rollout(env, variation)?;
        let mse = expert_state_action_mse(&mut agent(), &expert)?;
        Ok((Box::new(agent()), Some(expert.goal), expert.failed, mse))
    }

    /// The expert's rollout from `variation`: from the cache when it has it, else rolled out
    /// (and stored).
    fn expert_rollout(&self, env: &mut EnvClient, variation: u64) -> Result<ExpertRollout> {
        if let Some(r) = self.expert_cache.as_ref().and_then(|c| c.load(variation)) {
            return Ok(r);
        }
        let r = expert_goal(env, variation, self.spec)?;
        if let Some(c) = &self.expert_cache {
            c.store(variation, &r)?;
        }
        Ok(r)
    }

    /// Writes the episode's GIF (the goal beside each frame) and returns its file name.
    fn write_video(
        &self,
        mut v: VideoRecorder,
        job: &Job,
        no_goal: bool,
        last: &Observation,
    ) -> Result<String> {
        if no_goal {
            // The expert has no goal input: show its own final frame beside.
            if let Some(img) = last.images.first() {
                v.set_goal(&img.data);
            }
        }
        let name = &self.groups[job.group].0;
        let file = format!("{}-ep{:03}.gif", heetr_data::file_safe(name), job.index);
        v.write_gif(&self.spec.out.join(&file), self.info.control_hz.min(30.0))?;
        Ok(file)
    }
}

/// Runs one episode of `agent` from variation `variation` until success has held
/// `success_hold` steps or the step cap.
fn rollout(
    env: &mut EnvClient,
    agent: &mut dyn Agent,
    variation: u64,
    goal: Option<&[Vec<u8>]>,
    spec: &EvalSpec,
    mut video: Option<&mut VideoRecorder>,
) -> Result<Rollout> {
    agent.reset(goal)?;
    let mut obs = env.reset(spec.split, variation, agent.wants_expert())?;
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
        let success = if obs.success {
            held += 1;
            first.get_or_insert(obs.t);
            held >= spec.success_hold
        } else {
            held = 0;
            false
        };
        if success || obs.truncated || obs.t >= spec.max_steps {
            return Ok(Rollout {
                success,
                length: obs.t,
                first_success: first,
                last: obs,
                start,
            });
        }
        let a = agent.act(&obs)?;
        obs = env.step(&a, agent.wants_expert())?;
    }
}

/// The expert's first-success frame from `variation` (or its last frame, flagged), and its
/// trajectory to it.
fn expert_goal(env: &mut EnvClient, variation: u64, spec: &EvalSpec) -> Result<ExpertRollout> {
    let mut obs = env.reset(spec.split, variation, true)?;
    let mut steps = Vec::new();
    loop {
        if obs.success || obs.truncated || obs.t >= spec.max_steps {
            return Ok(ExpertRollout {
                goal: obs.images.into_iter().map(|i| i.data).collect(),
                failed: !obs.success,
                steps,
            });
        }
        let a = obs.expert_action.clone().ok_or(EvalError::NoExpertAction)?;
        let next = env.step(&a, true)?;
        let seen = std::mem::replace(&mut obs, next);
        steps.push(ExpertStep {
            frames: seen.images.into_iter().map(|i| i.data).collect(),
            proprio: seen.proprio.iter().map(|&x| x as f32).collect(),
            action: a.iter().map(|&x| x as f32).collect(),
        });
    }
}

/// Mean squared error between the policy's actions and the expert's along the expert's own
/// trajectory to the goal (both clamped to the action bounds): how well the policy imitates on
/// held-out starts, a graded signal where success rates are all 0 or all 1. Also returns the
/// MSE of always acting 0 (the expert actions' mean square) as the yardstick.
fn expert_state_action_mse(
    agent: &mut PolicyAgent,
    expert: &ExpertRollout,
) -> Result<Option<(f64, f64)>> {
    agent.reset(Some(&expert.goal))?;
    let (mut sum, mut zero, mut n) = (0.0, 0.0, 0usize);
    for s in &expert.steps {
        let frames: Vec<&[u8]> = s.frames.iter().map(|f| f.as_slice()).collect();
        let a = agent.act_on(&frames, &s.proprio)?;
        for (i, (&p, &e)) in a.iter().zip(&s.action).enumerate() {
            let e = agent.clamp(i, e as f64);
            sum += (p - e) * (p - e);
            zero += e * e;
            n += 1;
        }
    }
    Ok((n > 0).then(|| (sum / n as f64, zero / n as f64)))
}
