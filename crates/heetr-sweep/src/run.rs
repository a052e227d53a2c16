//! Running one job (the same code under every launcher), its markers, and the local launcher.

use std::collections::HashSet;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Condvar, Mutex};

use serde::{Deserialize, Serialize};

use crate::error::{Result, SweepError};
use crate::spec::Job;
use crate::write_atomic;

/// Where a job stands, read from its markers alone (no launcher has to be alive).
#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    /// `results.json` exists: never recomputed.
    Done,
    /// The last attempt failed; its log holds the details.
    Failed(FailInfo),
    /// An attempt started and has not finished (running, or killed without a trace).
    Started(StartInfo),
    /// Never started.
    Pending,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailInfo {
    pub reason: String,
    pub log: PathBuf,
    pub at: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartInfo {
    pub host: String,
    pub pid: u32,
    pub at: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
}

fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn host() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .or_else(|| {
            std::fs::read_to_string("/etc/hostname")
                .ok()
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "localhost".into())
}

fn read_json<T: for<'de> Deserialize<'de>>(p: &Path) -> Option<T> {
    serde_json::from_slice(&std::fs::read(p).ok()?).ok()
}

pub fn job_state(job: &Job) -> JobState {
    if job.results().is_file() {
        return JobState::Done;
    }
    if let Some(f) = read_json::<FailInfo>(&job.failed_marker()) {
        return JobState::Failed(f);
    }
    if let Some(s) = read_json::<StartInfo>(&job.started_marker()) {
        return JobState::Started(s);
    }
    JobState::Pending
}

/// What one call of [`run_job`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Its `results.json` was already there.
    Skipped,
    Succeeded,
    Failed(FailInfo),
}

/// Selects jobs by id or index (`--only`); empty selects all.
pub fn select(jobs: &[Job], only: &[String]) -> Result<Vec<usize>> {
    if only.is_empty() {
        return Ok((0..jobs.len()).collect());
    }
    let mut out = Vec::new();
    for o in only {
        let i = jobs
            .iter()
            .position(|j| &j.id == o)
            .or_else(|| o.parse::<usize>().ok().filter(|&i| i < jobs.len()))
            .ok_or_else(|| SweepError::NoSuchJob(o.clone()))?;
        if !out.contains(&i) {
            out.push(i);
        }
    }
    out.sort_unstable();
    Ok(out)
}

/// Runs job `index` of `jobs` with the `heetr` binary: skips it when done, else runs its steps
/// (training with `--resume`, so a requeued or rerun job continues from its run directory),
/// appending their output to the job's log, and leaves `results.json` or `failed.json`.
pub fn run_job(jobs: &[Job], index: usize, heetr: &Path) -> Result<Outcome> {
    let job = &jobs[index];
    if job.results().is_file() {
        return Ok(Outcome::Skipped);
    }
    std::fs::create_dir_all(&job.dir).map_err(SweepError::io(&job.dir))?;
    let _ = std::fs::remove_file(job.failed_marker());
    let fail = |reason: String| -> Result<Outcome> {
        let info = FailInfo {
            reason,
            log: job.log.clone(),
            at: now(),
        };
        write_atomic(
            &job.failed_marker(),
            &serde_json::to_vec_pretty(&info).expect("serializable"),
        )?;
        let _ = std::fs::remove_file(job.started_marker());
        Ok(Outcome::Failed(info))
    };
    if let Some(i) = job.init() {
        if !jobs[i].results().is_file() {
            return fail(format!(
                "its pretraining {} is not done (run it first: --only {})",
                jobs[i].id, jobs[i].id
            ));
        }
    }
    let start = StartInfo {
        host: host(),
        pid: std::process::id(),
        at: now(),
        slurm_job: std::env::var("SLURM_JOB_ID").ok(),
    };
    write_atomic(
        &job.started_marker(),
        &serde_json::to_vec_pretty(&start).expect("serializable"),
    )?;
    if let Some(d) = job.log.parent() {
        std::fs::create_dir_all(d).map_err(SweepError::io(d))?;
    }
    let mut log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&job.log)
        .map_err(SweepError::io(&job.log))?;
    for (k, args) in job.steps.iter().enumerate() {
        let line = format!("{} {}", heetr.display(), shell_join(args));
        writeln!(
            log,
            "\n=== heetr sweep: {} step {}/{} at {} on {} (pid {}{}): {line}",
            job.id,
            k + 1,
            job.steps.len(),
            start.at,
            start.host,
            start.pid,
            start
                .slurm_job
                .as_ref()
                .map(|j| format!(", slurm job {j}"))
                .unwrap_or_default()
        )
        .map_err(SweepError::io(&job.log))?;
        let out = log.try_clone().map_err(SweepError::io(&job.log))?;
        let err = log.try_clone().map_err(SweepError::io(&job.log))?;
        let status = Command::new(heetr)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .status();
        let status = match status {
            Ok(s) => s,
            Err(e) => return fail(format!("could not start {}: {e}", heetr.display())),
        };
        if !status.success() {
            let code = status
                .code()
                .map(|c| format!("exit code {c}"))
                .unwrap_or_else(|| "killed by a signal".into());
            let _ = writeln!(log, "=== heetr sweep: {} failed: {code}", job.id);
            return fail(format!("`heetr {}` failed ({code})", args[0]));
        }
    }
    let results = if job.is_pretrain() {
        serde_json::to_vec_pretty(&serde_json::json!({
            "job": job.id,
            "run": job.run_dir(),
            "finished_at": now(),
        }))
        .expect("serializable")
    } else {
        let p = job.eval_dir().join("results.json");
        match std::fs::read(&p) {
            Ok(b) => b,
            Err(e) => return fail(format!("eval wrote no {}: {e}", p.display())),
        }
    };
    write_atomic(&job.results(), &results)?;
    let _ = writeln!(log, "=== heetr sweep: {} done", job.id);
    let _ = std::fs::remove_file(job.started_marker());
    Ok(Outcome::Succeeded)
}

/// Quotes an argument vector for a log line or a shell script.
pub fn shell_join(args: &[String]) -> String {
    args.iter()
        .map(|a| shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}

pub fn shell_quote(a: &str) -> String {
    let plain = !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', r"'\''"))
    }
}

/// What the local launcher did, per job id.
#[derive(Debug, Default)]
pub struct LocalOutcome {
    pub succeeded: Vec<String>,
    pub skipped: Vec<String>,
    pub failed: Vec<(String, FailInfo)>,
}

/// Runs the selected jobs on this machine, `k` at a time: the pretrainings first, then the cells,
/// each as soon as its own pretraining is done (not after all of them: a slot left idle while the
/// slowest pretraining runs is time lost). A cell whose pretraining failed fails at once, naming
/// it. `report` gets one line per event.
pub fn run_local(
    jobs: &[Job],
    selected: &[usize],
    k: usize,
    heetr: &Path,
    report: &(dyn Fn(&str) + Sync),
) -> Result<LocalOutcome> {
    let outcome = Mutex::new(LocalOutcome::default());
    let mut order: Vec<usize> = selected.to_vec();
    order.sort_by_key(|&i| !jobs[i].is_pretrain()); // stable: pretrainings first, spec order kept
    let res = schedule(
        &order,
        k,
        |i| jobs[i].init(),
        |i| {
            let job = &jobs[i];
            if job.results().is_file() {
                outcome.lock().unwrap().skipped.push(job.id.clone());
                return Ok(());
            }
            report(&format!(
                "start  {} at {} (load {}; log {})",
                job.id,
                clock(),
                load_average(),
                job.log.display()
            ));
            let t0 = std::time::Instant::now();
            let done = run_job(jobs, i, heetr)?;
            let mut o = outcome.lock().unwrap();
            match done {
                Outcome::Skipped => o.skipped.push(job.id.clone()),
                Outcome::Succeeded => {
                    report(&format!(
                        "done   {} in {:.1} s (load {})",
                        job.id,
                        t0.elapsed().as_secs_f64(),
                        load_average()
                    ));
                    o.succeeded.push(job.id.clone())
                }
                Outcome::Failed(f) => {
                    report(&format!(
                        "FAILED {}: {} (log {})",
                        job.id,
                        f.reason,
                        f.log.display()
                    ));
                    o.failed.push((job.id.clone(), f))
                }
            }
            Ok(())
        },
    );
    res.map(|()| outcome.into_inner().unwrap())
}

/// Runs `order` on `k` threads: each takes the first job not waiting on its `dep`, a job
/// (a pretraining) that is itself in `order` and has not finished yet. A dependency outside
/// `order` does not hold a job back (the job itself says whether it can run). The first `Err`
/// stops new jobs from starting and is returned once the running ones end.
fn schedule<D, R>(order: &[usize], k: usize, dep: D, run: R) -> Result<()>
where
    D: Fn(usize) -> Option<usize> + Sync,
    R: Fn(usize) -> Result<()> + Sync,
{
    struct State {
        pending: Vec<usize>,
        unfinished: HashSet<usize>,
        err: Option<SweepError>,
    }
    let state = Mutex::new(State {
        pending: order.to_vec(),
        unfinished: order.iter().copied().collect(),
        err: None,
    });
    let wake = Condvar::new();
    std::thread::scope(|s| {
        for _ in 0..k.max(1) {
            s.spawn(|| loop {
                let i = {
                    let mut st = state.lock().unwrap();
                    loop {
                        if st.err.is_some() || st.pending.is_empty() {
                            return;
                        }
                        let ready = st.pending.iter().position(|&j| {
                            dep(j).is_none_or(|d| d == j || !st.unfinished.contains(&d))
                        });
                        match ready {
                            Some(p) => break st.pending.remove(p),
                            None => st = wake.wait(st).unwrap(),
                        }
                    }
                };
                let r = run(i);
                let mut st = state.lock().unwrap();
                st.unfinished.remove(&i);
                if let Err(e) = r {
                    st.err.get_or_insert(e);
                }
                wake.notify_all();
            });
        }
    });
    match state.into_inner().unwrap().err {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The 1, 5 and 15 minute load averages, so a log shows whether the machine was idle.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|| "unknown".into())
}

/// Seconds since the Unix epoch (UTC), the clock the sweep log's times are in.
fn clock() -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    format!("{t:.0}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// Runs `order` under `schedule` with jobs that sleep `ms[i]` milliseconds;
    /// returns the events, "start i" and "end i", in the order they happened.
    fn trace(order: &[usize], k: usize, deps: &[Option<usize>], ms: &[u64]) -> Vec<String> {
        let log = Mutex::new(Vec::new());
        schedule(
            order,
            k,
            |i| deps[i],
            |i| {
                log.lock().unwrap().push(format!("start {i}"));
                std::thread::sleep(Duration::from_millis(ms[i]));
                log.lock().unwrap().push(format!("end {i}"));
                Ok(())
            },
        )
        .unwrap();
        log.into_inner().unwrap()
    }

    fn at(log: &[String], e: &str) -> usize {
        log.iter()
            .position(|x| x == e)
            .unwrap_or_else(|| panic!("{e} not in {log:?}"))
    }

    #[test]
    fn a_cell_starts_when_its_own_pretraining_is_done_not_after_all_of_them() {
        // 0: slow pretraining, 1: fast pretraining, 2: cell of 0, 3: cell of 1
        let deps = [None, None, Some(0), Some(1)];
        let log = trace(&[0, 1, 2, 3], 2, &deps, &[400, 20, 10, 10]);
        assert!(at(&log, "start 3") < at(&log, "end 0"), "{log:?}");
        for (cell, pre) in [(2, 0), (3, 1)] {
            assert!(at(&log, &format!("end {pre}")) < at(&log, &format!("start {cell}")));
        }
        assert_eq!(log.len(), 8);
    }

    #[test]
    fn a_dependency_outside_the_selection_holds_nothing_back() {
        let deps = [None, Some(7)];
        let log = trace(&[1, 0], 1, &deps, &[1, 1]);
        assert_eq!(log, ["start 1", "end 1", "start 0", "end 0"]);
    }

    #[test]
    fn the_first_error_stops_new_jobs_and_is_returned() {
        let ran = Mutex::new(Vec::new());
        let r = schedule(
            &[0, 1, 2],
            1,
            |_| None,
            |i| {
                ran.lock().unwrap().push(i);
                if i == 1 {
                    Err(SweepError::Spec("boom".into()))
                } else {
                    Ok(())
                }
            },
        );
        assert!(matches!(r, Err(SweepError::Spec(m)) if m == "boom"));
        assert_eq!(ran.into_inner().unwrap(), [0, 1]);
    }
}
