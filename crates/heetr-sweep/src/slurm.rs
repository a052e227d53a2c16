//! The Slurm launcher: everything is submitted up front, so no process has to stay alive.
//!
//! One `sbatch --array` for the pretrainings, then one array of cells per pretraining they
//! fine-tune from (`--dependency=afterok:<array>_<task>`: a cell waits for its own pretraining
//! only) and one without a dependency for the cells trained from scratch. Array task ids are
//! the sweep's job indices, and each task runs `heetr sweep run-cell SPEC $SLURM_ARRAY_TASK_ID`,
//! which skips a done cell, trains with `--resume` (a requeued task continues from its run
//! directory) and writes the cell's markers.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Result, SweepError};
use crate::run::shell_quote;
use crate::spec::Job;
use crate::write_atomic;

/// Resources and policy from the command line.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    /// At most this many tasks of one array at once (`%K`).
    pub parallel: usize,
    pub gpus: Option<u32>,
    pub cpus: Option<u32>,
    /// `--mem`, e.g. `16G`.
    pub mem: Option<String>,
    /// `--time`, e.g. `04:00:00`.
    pub time: Option<String>,
    pub partition: Option<String>,
    /// `--requeue` (preempted or failed-node tasks are requeued and resume); else `--no-requeue`.
    pub requeue: bool,
    /// Extra `#SBATCH` arguments, verbatim.
    pub extra: Vec<String>,
    /// The `sbatch` program (default `sbatch`).
    pub sbatch: Option<PathBuf>,
    /// Write the scripts but submit nothing.
    pub dry_run: bool,
}

/// One submitted (or, in a dry run, written) array.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Submitted {
    pub stage: String,
    pub script: PathBuf,
    pub array: String,
    pub dependency: Option<String>,
    pub job_id: Option<String>,
}

/// Compresses sorted indices into Slurm's array syntax: `0-3,7,9-10`.
pub fn array_list(idx: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && idx[j + 1] == idx[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            idx[i].to_string()
        } else {
            format!("{}-{}", idx[i], idx[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

#[allow(clippy::too_many_arguments)]
fn script(
    stage: &str,
    array: &str,
    dependency: Option<&str>,
    opts: &SlurmOptions,
    logs: &Path,
    workdir: &Path,
    heetr: &Path,
    spec: &Path,
) -> String {
    let mut s = String::from("#!/bin/bash\n");
    let mut sb = |a: String| {
        s.push_str("#SBATCH ");
        s.push_str(&a);
        s.push('\n');
    };
    sb(format!("--job-name=heetr-{stage}"));
    let throttle = if opts.parallel > 0 {
        format!("%{}", opts.parallel)
    } else {
        String::new()
    };
    sb(format!("--array={array}{throttle}"));
    sb(format!("--output={}/slurm-%A_%a.out", logs.display()));
    sb("--open-mode=append".into());
    sb(format!("--chdir={}", workdir.display()));
    sb(if opts.requeue {
        "--requeue".into()
    } else {
        "--no-requeue".into()
    });
    if let Some(g) = opts.gpus.filter(|&g| g > 0) {
        sb(format!("--gres=gpu:{g}"));
    }
    if let Some(c) = opts.cpus {
        sb(format!("--cpus-per-task={c}"));
    }
    if let Some(m) = &opts.mem {
        sb(format!("--mem={m}"));
    }
    if let Some(t) = &opts.time {
        sb(format!("--time={t}"));
    }
    if let Some(p) = &opts.partition {
        sb(format!("--partition={p}"));
    }
    if let Some(d) = dependency {
        sb(format!("--dependency={d}"));
        sb("--kill-on-invalid-dep=yes".into());
    }
    for e in &opts.extra {
        sb(e.clone());
    }
    s.push_str(&format!(
        "# Written by `heetr sweep run --launcher slurm`; each task is one job of the sweep.\n\
         exec {} sweep run-cell {} \"$SLURM_ARRAY_TASK_ID\"\n",
        shell_quote(&heetr.to_string_lossy()),
        shell_quote(&spec.to_string_lossy()),
    ));
    s
}

/// What [`submit`] did.
#[derive(Debug, Clone, Default)]
pub struct SubmitReport {
    pub arrays: Vec<Submitted>,
    /// Jobs left alone because the array task an earlier submit made for them is still queued or
    /// running (`squeue`): submitting twice would run one cell twice at once.
    pub already_queued: Vec<(String, String)>,
}

/// The Slurm task id (`<array>_<index>`) recorded when a job was submitted.
pub fn submitted_as(job: &Job) -> Option<String> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(job.dir.join("submitted.json")).ok()?).ok()?;
    v["slurm"].as_str().map(String::from)
}

/// Array tasks in the queue, as `<array>_<index>` (pending ranges expanded by `squeue -r`).
fn queued_tasks() -> Result<std::collections::BTreeSet<String>> {
    let prog = std::env::var_os("HEETR_SQUEUE").unwrap_or_else(|| "squeue".into());
    let o = Command::new(&prog)
        .args(["-h", "-r", "-o", "%i"])
        .output()
        .map_err(|e| SweepError::Launch(format!("could not run squeue: {e}")))?;
    if !o.status.success() {
        return Err(SweepError::Launch(format!(
            "squeue failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )));
    }
    Ok(String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect())
}

/// Submits the selected, not yet done jobs that are not queued already. `spec` and `heetr`
/// must be absolute paths.
pub fn submit(
    jobs: &[Job],
    selected: &[usize],
    out: &Path,
    spec: &Path,
    heetr: &Path,
    opts: &SlurmOptions,
) -> Result<SubmitReport> {
    let workdir = std::env::current_dir().map_err(SweepError::io(Path::new(".")))?;
    let abs = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            workdir.join(p)
        }
    };
    let logs = abs(&out.join("logs"));
    let dir = abs(&out.join("slurm"));
    std::fs::create_dir_all(&logs).map_err(SweepError::io(&logs))?;
    let queued = if opts.dry_run {
        Default::default()
    } else {
        queued_tasks()?
    };
    let mut already_queued = Vec::new();
    let todo: Vec<usize> = selected
        .iter()
        .copied()
        .filter(|&i| !jobs[i].results().is_file())
        .filter(|&i| match submitted_as(&jobs[i]) {
            Some(t) if queued.contains(&t) => {
                already_queued.push((jobs[i].id.clone(), t));
                false
            }
            _ => true,
        })
        .collect();
    let mut submitted: Vec<Submitted> = Vec::new();
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let mut do_stage = |stage: String, idx: Vec<usize>, dep: Option<String>| -> Result<String> {
        let array = array_list(&idx);
        let text = script(
            &stage,
            &array,
            dep.as_deref(),
            opts,
            &logs,
            &workdir,
            heetr,
            spec,
        );
        let path = dir.join(format!("{stamp}-{stage}.sbatch"));
        write_atomic(&path, text.as_bytes())?;
        let job_id = if opts.dry_run {
            None
        } else {
            let prog = opts.sbatch.clone().unwrap_or_else(|| "sbatch".into());
            let o = Command::new(&prog)
                .arg("--parsable")
                .arg(&path)
                .output()
                .map_err(|e| {
                    SweepError::Launch(format!("could not run {}: {e}", prog.display()))
                })?;
            if !o.status.success() {
                return Err(SweepError::Launch(format!(
                    "sbatch {} failed: {}",
                    path.display(),
                    String::from_utf8_lossy(&o.stderr).trim()
                )));
            }
            let id = String::from_utf8_lossy(&o.stdout)
                .trim()
                .split(';')
                .next()
                .unwrap_or_default()
                .to_string();
            if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
                return Err(SweepError::Launch(format!(
                    "sbatch printed no job id: {:?}",
                    String::from_utf8_lossy(&o.stdout)
                )));
            }
            Some(id)
        };
        if let Some(j) = &job_id {
            for &i in &idx {
                write_atomic(
                    &jobs[i].dir.join("submitted.json"),
                    serde_json::json!({ "slurm": format!("{j}_{i}") })
                        .to_string()
                        .as_bytes(),
                )?;
            }
        }
        submitted.push(Submitted {
            stage,
            script: path,
            array,
            dependency: dep,
            job_id: job_id.clone(),
        });
        Ok(job_id.unwrap_or_else(|| "DRYRUN".into()))
    };

    let pre: Vec<usize> = todo
        .iter()
        .copied()
        .filter(|&i| jobs[i].is_pretrain())
        .collect();
    let pre_job = if pre.is_empty() {
        None
    } else {
        Some(do_stage("pretrain".into(), pre.clone(), None)?)
    };
    // Cells grouped by the pretraining they need.
    let mut groups: Vec<(Option<usize>, Vec<usize>)> = Vec::new();
    for &i in todo.iter().filter(|&&i| !jobs[i].is_pretrain()) {
        let key = jobs[i].init();
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(i),
            None => groups.push((key, vec![i])),
        }
    }
    for (init, idx) in groups {
        let (stage, dep) = match init {
            None => ("cells-scratch".to_string(), None),
            Some(p) => {
                let name = jobs[p].id.trim_start_matches("pretrain.").to_string();
                let dep = match (&pre_job, pre.contains(&p)) {
                    (Some(j), true) => Some(format!("afterok:{j}_{p}")),
                    _ if jobs[p].results().is_file() => None,
                    _ => {
                        return Err(SweepError::Launch(format!(
                            "cells need {} which is neither done nor selected: add --only {}",
                            jobs[p].id, jobs[p].id
                        )))
                    }
                };
                (format!("cells-{name}"), dep)
            }
        };
        do_stage(stage, idx, dep)?;
    }
    if !submitted.is_empty() {
        let record = dir.join(format!("{stamp}-submitted.json"));
        write_atomic(
            &record,
            &serde_json::to_vec_pretty(&submitted).expect("serializable"),
        )?;
    }
    Ok(SubmitReport {
        arrays: submitted,
        already_queued,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_syntax() {
        assert_eq!(array_list(&[0, 1, 2, 3, 7, 9, 10]), "0-3,7,9-10");
        assert_eq!(array_list(&[4]), "4");
        assert_eq!(array_list(&[]), "");
    }

    #[test]
    fn script_has_resources_dependency_and_run_cell() {
        let opts = SlurmOptions {
            parallel: 2,
            gpus: Some(1),
            cpus: Some(8),
            mem: Some("32G".into()),
            time: Some("02:00:00".into()),
            partition: Some("gpu".into()),
            requeue: true,
            ..Default::default()
        };
        let s = script(
            "cells-heetr",
            "3-10",
            Some("afterok:17_0"),
            &opts,
            Path::new("/s/logs"),
            Path::new("/repo"),
            Path::new("/bin/heetr"),
            Path::new("/repo/my spec.toml"),
        );
        for want in [
            "#SBATCH --array=3-10%2\n",
            "#SBATCH --output=/s/logs/slurm-%A_%a.out\n",
            "#SBATCH --requeue\n",
            "#SBATCH --gres=gpu:1\n",
            "#SBATCH --cpus-per-task=8\n",
            "#SBATCH --mem=32G\n",
            "#SBATCH --time=02:00:00\n",
            "#SBATCH --partition=gpu\n",
            "#SBATCH --dependency=afterok:17_0\n",
            "exec /bin/heetr sweep run-cell '/repo/my spec.toml' \"$SLURM_ARRAY_TASK_ID\"\n",
        ] {
            assert!(s.contains(want), "missing {want:?} in\n{s}");
        }
    }
}
