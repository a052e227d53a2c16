//! Running one job (the same code under every launcher), its markers, and the local launcher.

use std::collections::VecDeque;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;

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

/// Runs the selected jobs on this machine, `k` at a time: the pretrainings first, then the cells
/// (a cell whose pretraining failed fails at once, naming it). `report` gets one line per event.
pub fn run_local(
    jobs: &[Job],
    selected: &[usize],
    k: usize,
    heetr: &Path,
    report: &(dyn Fn(&str) + Sync),
) -> Result<LocalOutcome> {
    let outcome = Mutex::new(LocalOutcome::default());
    let first_err: Mutex<Option<SweepError>> = Mutex::new(None);
    for stage in [true, false] {
        let queue: Mutex<VecDeque<usize>> = Mutex::new(
            selected
                .iter()
                .copied()
                .filter(|&i| jobs[i].is_pretrain() == stage)
                .collect(),
        );
        std::thread::scope(|s| {
            for _ in 0..k.max(1) {
                s.spawn(|| loop {
                    let Some(i) = queue.lock().unwrap().pop_front() else {
                        break;
                    };
                    let job = &jobs[i];
                    if job.results().is_file() {
                        outcome.lock().unwrap().skipped.push(job.id.clone());
                        continue;
                    }
                    report(&format!(
                        "start  {} at {} (load {}; log {})",
                        job.id,
                        clock(),
                        load_average(),
                        job.log.display()
                    ));
                    let t0 = std::time::Instant::now();
                    match run_job(jobs, i, heetr) {
                        Ok(Outcome::Skipped) => {
                            outcome.lock().unwrap().skipped.push(job.id.clone())
                        }
                        Ok(Outcome::Succeeded) => {
                            report(&format!(
                                "done   {} in {:.1} s (load {})",
                                job.id,
                                t0.elapsed().as_secs_f64(),
                                load_average()
                            ));
                            outcome.lock().unwrap().succeeded.push(job.id.clone())
                        }
                        Ok(Outcome::Failed(f)) => {
                            report(&format!(
                                "FAILED {}: {} (log {})",
                                job.id,
                                f.reason,
                                f.log.display()
                            ));
                            outcome.lock().unwrap().failed.push((job.id.clone(), f))
                        }
                        Err(e) => {
                            first_err.lock().unwrap().get_or_insert(e);
                        }
                    }
                });
            }
        });
        if let Some(e) = first_err.lock().unwrap().take() {
            return Err(e);
        }
    }
    Ok(outcome.into_inner().unwrap())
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
