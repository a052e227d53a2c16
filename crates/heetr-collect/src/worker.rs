//! The worker pool: one thread per env server takes attempts from a queue; the dispatcher hands
//! them out in (plan, task, attempt) order, counts finished attempts found on disk on the way,
//! and tallies what comes back.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use heetr_env::{EnvClient, EnvInfo};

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

struct Done {
    plan: usize,
    task_slot: usize,
    attempt: u64,
    result: std::result::Result<EpisodeOutcome, CollectError>,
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

/// Roll every plan out on these servers (one worker thread each). `secs` is left 0.
pub(crate) fn collect(
    clients: Vec<EnvClient>,
    plans: &[Plan],
    s: &Settings,
    progress: &dyn Progress,
) -> Result<Summary> {
    let mut states: Vec<Vec<TaskState>> = plans
        .iter()
        .map(|p| p.tasks.iter().map(|_| TaskState::default()).collect())
        .collect();
    let total: u64 = plans
        .iter()
        .map(|p| p.episodes as u64 * p.tasks.len() as u64)
        .sum();
    progress.start(total);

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
    let mut error: Option<CollectError> = None;
    let mut succ_total = 0u32;
    let mut att_total = 0u32;
    loop {
        // Dispatch while workers are free.
        while error.is_none() && in_flight < workers {
            let Some(job) = next_job(plans, s, &mut states, progress)? else {
                break;
            };
            states[job.plan][job.task_slot].in_flight += 1;
            in_flight += 1;
            job_tx.send(Some(job)).expect("workers alive");
        }
        if in_flight == 0 {
            break;
        }
        let done = done_rx.recv().map_err(|_| CollectError::WorkersStopped)?;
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
                    progress.advance(1);
                }
                progress.status(&format!("success {succ_total}/{att_total}"));
            }
            Err(e) => {
                let task = &plans[done.plan].tasks[done.task_slot];
                let e = CollectError::Episode {
                    task: task.clone(),
                    attempt: done.attempt,
                    split: s.split.as_str(),
                    dir: plans[done.plan].dir.clone(),
                    source: Box::new(e),
                };
                if error.is_none() {
                    error = Some(e);
                } else {
                    tracing::error!("{}", chain(&e));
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
    progress.finish();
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
    let datasets = plans
        .iter()
        .zip(&states)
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
    Ok(Summary {
        datasets,
        steps_rolled,
        secs: 0.0,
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
