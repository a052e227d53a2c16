//! `heetr sweep`: the thin edge over heetr-sweep (grid expansion, markers, launchers, aggregation).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use heetr_sweep::{aggregate, job_state, run_job, select, slurm, JobState, Outcome, Spec};

#[derive(Subcommand, Debug)]
pub enum SweepCmd {
    /// Run (or submit) every job of the grid that is not done yet; done jobs are skipped.
    Run(RunArgs),
    /// Run one job by index or id, in this process (what each Slurm array task calls).
    RunCell {
        spec: PathBuf,
        /// Job index (the Slurm array task id) or job id.
        index: String,
    },
    /// Done / failed / started / pending jobs, with the log of each failure.
    Status { spec: PathBuf },
    /// Write <name>.csv, .json and .md (the spec's `name`, default figure2): mean and std of
    /// success over seeds per task x demos x method, with the spec's `[reference]` numbers.
    Aggregate {
        spec: PathBuf,
        /// Output directory. Default: the sweep's `out`.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Copy, Clone, Debug, ValueEnum, PartialEq)]
pub enum Launcher {
    /// K jobs at a time on this machine; returns when they are finished.
    Local,
    /// One `sbatch --array` per stage, submitted up front; returns at once.
    Slurm,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    pub spec: PathBuf,
    #[arg(long, value_enum, default_value = "local")]
    pub launcher: Launcher,
    /// Jobs at a time (local), or the `%K` throttle of each array (slurm; 0 = no throttle).
    #[arg(short = 'j', long, default_value_t = 1)]
    pub parallel: usize,
    /// Only these jobs (ids from `heetr sweep status`, or indices); repeat or comma-separate.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Slurm: GPUs per job (`--gres=gpu:N`).
    #[arg(long)]
    pub gpus: Option<u32>,
    /// Slurm: CPUs per job (`--cpus-per-task`).
    #[arg(long)]
    pub cpus: Option<u32>,
    /// Slurm: memory per job, e.g. 32G.
    #[arg(long)]
    pub mem: Option<String>,
    /// Slurm: time limit per job, e.g. 04:00:00.
    #[arg(long)]
    pub time: Option<String>,
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm: requeue preempted jobs; they resume from their run directory (`--resume`).
    #[arg(long)]
    pub requeue: bool,
    /// Slurm: an extra sbatch argument, verbatim (repeatable), e.g. --sbatch-arg=--account=x.
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    pub sbatch_arg: Vec<String>,
    /// Slurm: write the sbatch scripts under <out>/slurm/ but submit nothing.
    #[arg(long)]
    pub dry_run: bool,
}

pub fn run(cmd: SweepCmd) -> Result<()> {
    match cmd {
        SweepCmd::Run(a) => run_sweep(a),
        SweepCmd::RunCell { spec, index } => run_cell(&spec, &index),
        SweepCmd::Status { spec } => status(&spec),
        SweepCmd::Aggregate { spec, out } => {
            let s = Spec::load(&spec)?;
            let jobs = s.expand()?;
            let fig = aggregate::figure(&s, &jobs)?;
            let dir = out.unwrap_or_else(|| s.out.clone());
            let paths = aggregate::write(&fig, &dir)?;
            let missing: usize = fig.points.iter().map(|p| p.missing.len()).sum();
            println!(
                "wrote {} ({} points; {} cell(s) without results)",
                paths
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                fig.points.len(),
                missing
            );
            Ok(())
        }
    }
}

fn heetr_bin(spec: &Spec) -> Result<PathBuf> {
    match &spec.heetr {
        Some(p) => Ok(absolute(p)?),
        None => std::env::current_exe().context("cannot find the running heetr binary"),
    }
}

fn absolute(p: &Path) -> Result<PathBuf> {
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    })
}

fn run_sweep(a: RunArgs) -> Result<()> {
    let spec = Spec::load(&a.spec)?;
    let jobs = spec.expand()?;
    let selected = select(&jobs, &a.only)?;
    let heetr = heetr_bin(&spec)?;
    let done = selected
        .iter()
        .filter(|&&i| jobs[i].results().is_file())
        .count();
    match a.launcher {
        Launcher::Local => {
            eprintln!(
                "sweep {}: {} job(s) selected, {done} already done, {} at a time",
                spec.out.display(),
                selected.len(),
                a.parallel.max(1)
            );
            let report = |line: &str| eprintln!("{line}");
            let o = heetr_sweep::run_local(&jobs, &selected, a.parallel, &heetr, &report)?;
            println!(
                "{} ran, {} skipped (already done), {} failed",
                o.succeeded.len(),
                o.skipped.len(),
                o.failed.len()
            );
            for (id, f) in &o.failed {
                println!(
                    "failed: {id}: {} (log {}); rerun it alone: heetr sweep run {} --only {id}",
                    f.reason,
                    f.log.display(),
                    a.spec.display()
                );
            }
            if !o.failed.is_empty() {
                bail!("{} job(s) failed (see above)", o.failed.len());
            }
            Ok(())
        }
        Launcher::Slurm => {
            let opts = slurm::SlurmOptions {
                parallel: a.parallel,
                gpus: a.gpus,
                cpus: a.cpus,
                mem: a.mem,
                time: a.time,
                partition: a.partition,
                requeue: a.requeue,
                extra: a.sbatch_arg,
                sbatch: std::env::var_os("HEETR_SBATCH").map(PathBuf::from),
                dry_run: a.dry_run,
            };
            let report = slurm::submit(
                &jobs,
                &selected,
                &spec.out,
                &absolute(&a.spec)?,
                &heetr,
                &opts,
            )?;
            for (id, t) in &report.already_queued {
                println!("left alone: {id} is still queued or running as slurm task {t}");
            }
            let subs = report.arrays;
            if subs.is_empty() && report.already_queued.is_empty() {
                println!(
                    "nothing to submit: all {} selected job(s) are done",
                    selected.len()
                );
            }
            for s in &subs {
                println!(
                    "{} {}: array {}{} ({})",
                    if a.dry_run { "wrote" } else { "submitted" },
                    s.stage,
                    s.array,
                    s.dependency
                        .as_ref()
                        .map(|d| format!(", {d}"))
                        .unwrap_or_default(),
                    match &s.job_id {
                        Some(j) => format!("job {j}, script {}", s.script.display()),
                        None => format!("script {}", s.script.display()),
                    }
                );
            }
            if !subs.is_empty() && !a.dry_run {
                println!(
                    "nothing needs to stay running; follow with: heetr sweep status {}",
                    a.spec.display()
                );
            }
            Ok(())
        }
    }
}

fn run_cell(spec_path: &Path, index: &str) -> Result<()> {
    let spec = Spec::load(spec_path)?;
    let jobs = spec.expand()?;
    let i = select(&jobs, &[index.to_string()])?[0];
    let job = &jobs[i];
    let heetr = heetr_bin(&spec)?;
    match run_job(&jobs, i, &heetr)? {
        Outcome::Skipped => println!("{}: already done ({})", job.id, job.results().display()),
        Outcome::Succeeded => println!("{}: done ({})", job.id, job.results().display()),
        Outcome::Failed(f) => bail!("{}: {} (log {})", job.id, f.reason, f.log.display()),
    }
    Ok(())
}

fn status(spec_path: &Path) -> Result<()> {
    let spec = Spec::load(spec_path)?;
    let jobs = spec.expand()?;
    let (mut done, mut failed, mut started, mut pending) = (0, 0, 0, 0);
    // One write at the end: `status | head` must not panic on a closed pipe.
    let mut text = format!("{:>5}  {:<8}  job\n", "index", "state");
    for j in &jobs {
        let (state, extra) = match job_state(j) {
            JobState::Done => {
                done += 1;
                ("done", String::new())
            }
            JobState::Failed(f) => {
                failed += 1;
                (
                    "FAILED",
                    format!("  {} (log {})", f.reason, f.log.display()),
                )
            }
            JobState::Started(s) => {
                started += 1;
                (
                    "started",
                    format!(
                        "  on {} pid {}{} (running, or killed: rerun to resume)",
                        s.host,
                        s.pid,
                        s.slurm_job
                            .map(|j| format!(" slurm job {j}"))
                            .unwrap_or_default()
                    ),
                )
            }
            JobState::Pending => {
                pending += 1;
                (
                    "pending",
                    slurm::submitted_as(j)
                        .map(|t| format!("  submitted as slurm task {t}"))
                        .unwrap_or_default(),
                )
            }
        };
        text.push_str(&format!("{:>5}  {state:<8}  {}{extra}\n", j.index, j.id));
    }
    text.push_str(&format!(
        "{} jobs: {done} done, {failed} failed, {started} started, {pending} pending\n",
        jobs.len()
    ));
    let _ = std::io::Write::write_all(&mut std::io::stdout(), text.as_bytes());
    Ok(())
}
