//! What the env pool's workers roll out: attempts handed out in (plan, task, attempt) order,
//! finished attempts found on disk counted on the way, and a tally of what comes back.

use heetr_env::{Dispatch, EnvInfo, EnvPool};

use crate::error::{chain, CollectError, Result};
use crate::plan::Plan;
use crate::resume::{existing_result, Known};
use crate::rollout::{run_episode, EpisodeOutcome};
use crate::settings::Settings;
use crate::summary::{DatasetSummary, Summary, TaskSummary};
use crate::Progress;

struct Job {
    plan: usize,
    task_slot: usize,
    task: String,
    attempt: u64,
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

/// Attempts allowed per task: enough for experts that fail now and then, bounded for ones that
/// never succeed.
fn attempt_cap(episodes: u32) -> u64 {
    episodes as u64 * 3 + 20
}

/// Roll every plan out on the pool's servers (one worker thread each). `secs` is left 0.
pub(crate) fn collect(
    pool: EnvPool,
    plans: &[Plan],
    s: &Settings,
    progress: &dyn Progress,
) -> Result<Summary> {
    let total: u64 = plans
        .iter()
        .map(|p| p.episodes as u64 * p.tasks.len() as u64)
        .sum();
    progress.start(total);
    let tally = Tally {
        plans,
        s,
        progress,
        states: plans
            .iter()
            .map(|p| p.tasks.iter().map(|_| TaskState::default()).collect())
            .collect(),
        steps_rolled: 0,
        successes: 0,
        attempts: 0,
        written_now: 0,
        stopped: false,
        error: None,
        fatal: None,
    };
    let tally = pool.run(
        tally,
        |client, current: &mut Option<(String, bool, EnvInfo)>, job: &Job| {
            let plan = &plans[job.plan];
            run_episode(client, current, plan, s, &job.task, job.attempt, progress)
        },
    );
    progress.finish();
    if tally.stopped {
        return Err(tally.stopped_error(total));
    }
    if let Some(e) = tally.fatal {
        return Err(e);
    }
    Ok(tally.summary())
}

/// The dispatcher's books: what each task still needs, what came back, the first error.
struct Tally<'a> {
    plans: &'a [Plan],
    s: &'a Settings,
    progress: &'a dyn Progress,
    states: Vec<Vec<TaskState>>,
    steps_rolled: u64,
    successes: u32,
    attempts: u32,
    /// Episodes written by this run.
    written_now: u64,
    /// A stop was asked for ([`Progress::should_stop`]): nothing more is handed out, what is in
    /// flight is dropped.
    stopped: bool,
    /// The first failed rollout: nothing more is handed out, what is in flight finishes.
    error: Option<CollectError>,
    /// Reading the finished attempts on disk failed: the run stops with this.
    fatal: Option<CollectError>,
}

impl Dispatch<EpisodeOutcome, CollectError> for Tally<'_> {
    type Job = Job;

    fn next(&mut self) -> Option<Job> {
        if self.progress.should_stop() {
            self.stopped = true;
        }
        if self.stopped || self.error.is_some() || self.fatal.is_some() {
            return None;
        }
        match next_job(self.plans, self.s, &mut self.states, self.progress) {
            Ok(Some(job)) => {
                self.states[job.plan][job.task_slot].in_flight += 1;
                Some(job)
            }
            Ok(None) => None,
            Err(e) => {
                self.fatal = Some(e);
                None
            }
        }
    }

    fn done(&mut self, job: Job, result: Result<EpisodeOutcome>) {
        let st = &mut self.states[job.plan][job.task_slot];
        st.in_flight -= 1;
        match result {
            Ok(o) if o.interrupted => {
                self.stopped = true;
                self.steps_rolled += o.actions as u64;
            }
            // A stop that reached the env servers too (Ctrl-C signals the whole foreground
            // process group) ends their rollouts with errors: they are interruptions.
            Err(e) if self.stopped || self.progress.should_stop() => {
                self.stopped = true;
                tracing::debug!(task = %job.task, attempt = job.attempt, "dropped on stop: {}", chain(&e));
            }
            Ok(o) => {
                st.attempts += 1;
                self.attempts += 1;
                self.steps_rolled += o.actions as u64;
                if o.success {
                    st.successes += 1;
                    self.successes += 1;
                }
                if o.kept {
                    self.written_now += 1;
                    st.kept += 1;
                    st.steps_kept += o.steps as u64;
                    st.bytes += o.bytes;
                    self.progress.advance(1);
                }
                self.progress
                    .status(&format!("success {}/{}", self.successes, self.attempts));
            }
            Err(e) => {
                let plan = &self.plans[job.plan];
                let e = CollectError::Episode {
                    task: job.task,
                    attempt: job.attempt,
                    split: self.s.split.as_str(),
                    dir: plan.dir.clone(),
                    source: Box::new(e),
                };
                if self.error.is_none() {
                    self.error = Some(e);
                } else {
                    tracing::error!("{}", chain(&e));
                }
            }
        }
    }
}

impl Tally<'_> {
    /// What a stopped run did: episodes on disk now of those asked for.
    fn stopped_error(&self, total: u64) -> CollectError {
        let written = self.states.iter().flatten().map(|st| st.kept as u64).sum();
        CollectError::Stopped {
            written,
            total,
            now: self.written_now,
            dirs: self
                .plans
                .iter()
                .map(|p| p.dir.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
        }
    }

    fn summary(self) -> Summary {
        let mut short = Vec::new();
        for (p, sts) in self.plans.iter().zip(&self.states) {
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
        let datasets = self
            .plans
            .iter()
            .zip(&self.states)
            .map(|(p, sts)| DatasetSummary {
                name: p.name.clone(),
                dir: p.dir.clone(),
                tasks: p
                    .tasks
                    .iter()
                    .zip(sts)
                    .map(|(task, st)| TaskSummary {
                        task: task.clone(),
                        kept: st.kept,
                        resumed: st.resumed,
                        attempts: st.attempts,
                        successes: st.successes,
                        steps_kept: st.steps_kept,
                        bytes: st.bytes,
                    })
                    .collect(),
            })
            .collect();
        Summary {
            datasets,
            steps_rolled: self.steps_rolled,
            secs: 0.0,
            error: self.error,
            short,
            locks: Vec::new(),
        }
    }
}

/// The next attempt to roll out, in (plan, task, attempt) order; finished attempts found on disk
/// are counted on the way.
fn next_job(
    plans: &[Plan],
    s: &Settings,
    states: &mut [Vec<TaskState>],
    progress: &dyn Progress,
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
                            progress.advance(1);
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
