//! `heetr pretrain` and `heetr finetune`: argument parsing, the progress bar, and the call into
//! heetr-train. Everything else (config, checks, the loop, the run directory) lives there.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::{bail, Result};
use clap::Args;
use heetr_train::run_dir::InitRecord;
use heetr_train::{Mode, Observer, Progress, Run, RunRequest};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// TOML config (see configs/). Optional with --resume on an existing run directory.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run directory (config.toml, metrics.jsonl, checkpoints/, loss.png).
    /// Default: runs/<config file name without .toml>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its last checkpoint (optimizer, RNG position and step
    /// counter included). Needs no other flag; with --config on a directory that holds no run
    /// yet, starts it, so the same command line serves a first start and a requeue.
    #[arg(long)]
    pub resume: bool,
    /// Override a config field, e.g. --set train.steps=10 --set datasets.0.probability=0.5.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

#[derive(Args, Debug, Clone)]
pub struct FinetuneArgs {
    #[command(flatten)]
    pub train: TrainArgs,
    /// Pretrained checkpoint: a checkpoint directory (e.g. RUN/checkpoints/step-000600), or a
    /// run directory: its best checkpoint (by the pretraining run's train.best_metric, default
    /// the action validation loss), else its last. Loaded strictly: missing or unexpected
    /// tensors are an error. What was chosen is printed and recorded in the run's run.json.
    #[arg(long)]
    pub init: Option<PathBuf>,
}

struct Bar {
    bar: ProgressBar,
    signal: Arc<AtomicUsize>,
}

/// SIGTERM (Slurm preemption or time limit, `scancel`) and SIGINT (Ctrl-C) ask the run to
/// checkpoint at the end of the current step and stop; a second one exits at once. Returns the
/// number of the signal received, 0 while none.
pub(crate) fn stop_on_signals() -> Arc<AtomicUsize> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let got = Arc::new(AtomicUsize::new(0));
    let seen = Arc::new(AtomicBool::new(false));
    for sig in [SIGTERM, SIGINT] {
        // Registration fails only for forbidden signals; these two are not, and without the
        // handler the default (exit) still applies.
        let _ = signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, seen.clone());
        let _ = signal_hook::flag::register(sig, seen.clone());
        let _ = signal_hook::flag::register_usize(sig, got.clone(), sig as usize);
    }
    got
}

/// The exit status of a run stopped by a signal: 128 + its number, as the shell reports it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Stopped(pub String, pub i32);

impl Observer for Bar {
    fn start(&mut self, total: u64, from: u64) {
        self.bar.set_length(total);
        self.bar.set_position(from);
        self.bar.reset_eta();
    }
    fn step(&mut self, p: &Progress) {
        self.bar.set_position(p.step);
        self.bar.set_message(format!(
            "loss {:.4} ({}) {:.1} win/s",
            p.loss, p.dataset, p.windows_per_s
        ));
    }
    fn message(&mut self, msg: &str) {
        self.bar.println(msg);
    }
    fn should_stop(&mut self) -> bool {
        self.signal.load(Ordering::Relaxed) != 0
    }
}

pub fn pretrain(args: TrainArgs) -> Result<()> {
    run(Mode::Pretrain, args, None)
}

pub fn finetune(args: FinetuneArgs) -> Result<()> {
    run(Mode::Finetune, args.train, args.init)
}

fn run(mode: Mode, a: TrainArgs, init: Option<PathBuf>) -> Result<()> {
    let out = match (&a.out, &a.config) {
        (Some(o), _) => o.clone(),
        (None, Some(c)) => {
            let stem = c
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "run".into());
            PathBuf::from("runs").join(stem)
        }
        (None, None) => {
            bail!("pass --config FILE to start a run, or --out DIR --resume to continue one")
        }
    };
    let run = Run::prepare(&RunRequest {
        mode,
        config: a.config,
        overrides: a.set,
        init,
        out,
        resume: a.resume,
    })?;
    let total = run.config().train.steps as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps  {msg}  eta {eta}",
        )
        .expect("valid template"),
    );
    eprintln!(
        "{} into {} ({} steps{})",
        match mode {
            Mode::Pretrain => "pretraining",
            Mode::Finetune => "fine-tuning",
        },
        run.dir().display(),
        total,
        match run.start_step() {
            0 => String::new(),
            s => format!(", resuming after step {s}"),
        }
    );
    for line in run.data_report().lines() {
        eprintln!("{line}");
    }
    eprintln!(
        "(episode files per task: {})",
        run.dir().join(heetr_train::data::DATA_FILE).display()
    );
    if let Some(init) = &run.config().init {
        eprintln!("init: {}", InitRecord::of(init));
    }
    let signal = stop_on_signals();
    let mut obs = Bar {
        bar: bar.clone(),
        signal: signal.clone(),
    };
    let res = run.train(&mut obs);
    bar.finish_and_clear();
    let s = match res {
        Err(e @ heetr_train::TrainError::Interrupted { .. }) => {
            let sig = signal.load(Ordering::Relaxed) as i32;
            return Err(Stopped(e.to_string(), 128 + sig).into());
        }
        r => r?,
    };
    println!(
        "done: {} steps ({} in this process) in {}",
        s.steps,
        s.steps_run,
        s.run_dir.display()
    );
    println!("last checkpoint: {}", s.last_checkpoint.display());
    if let Some((p, _)) = &s.best {
        println!("best checkpoint: {}", InitRecord::of(p));
    }
    let draws: Vec<String> = s.draws.iter().map(|(n, k)| format!("{n} {k}")).collect();
    println!(
        "throughput: {:.1} windows/s, {:.1}% of step time waiting for data; batches per dataset: {}",
        s.windows_per_s,
        100.0 * s.data_share,
        draws.join(", ")
    );
    Ok(())
}
