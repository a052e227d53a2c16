//! The heteromodal training loop (paper section 2): each step draws dataset D with probability
//! p_D, takes D's next batch, computes only D's losses weighted by λ, and takes one AdamW step.
//!
//! Every random choice is a pure function of (seed, step) (see [`crate::rng`]), so resuming from
//! a checkpoint at step s replays steps s+1.. exactly: same batches, crops, dropout masks, and
//! with the restored AdamW moments, the same metrics as a run that never stopped.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use heetr_core::{losses, Device, Heetr, ModelConfig, Optimizer, StepData};
use heetr_data::sampler::{Loader, WindowSampler};
use serde_json::{json, Map, Value};

use crate::config::{Config, TrainConfig};
use crate::data::{self, Source};
use crate::encode::{CacheSource, EmbeddingCache, FrameIds, Images};
use crate::error::{Result, TrainError};
use crate::health::{effective_rank, singular_values, CollapseMonitor};
use crate::rng::{crop_seed, dropout_seed, Mixture};
use crate::run_dir::{self, RunDir, TrainState};

/// Pretraining or fine-tuning (the same loop; fine-tuning requires `init`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// `heetr pretrain`.
    Pretrain,
    /// `heetr finetune`.
    Finetune,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Pretrain => "pretrain",
            Mode::Finetune => "finetune",
        }
    }
}

/// What the command line asked for.
#[derive(Debug, Clone)]
pub struct RunRequest {
    /// Pretrain or finetune.
    pub mode: Mode,
    /// `--config` (optional with `--resume` on an existing run).
    pub config: Option<PathBuf>,
    /// `--set key=value`.
    pub overrides: Vec<String>,
    /// `--init` (overrides the config's `init`).
    pub init: Option<PathBuf>,
    /// `--out`.
    pub out: PathBuf,
    /// `--resume`: continue the run in `out` if there is one (else start it, given `config`).
    pub resume: bool,
}

/// Progress callbacks (the CLI draws a bar; tests pass [`Quiet`]).
pub trait Observer {
    /// Before the first step: steps in all, and the step the run starts after.
    fn start(&mut self, _total: u64, _from: u64) {}
    /// After every step.
    fn step(&mut self, _p: &Progress) {}
    /// A line for the user (resumed from..., collapse warnings, checkpoints).
    fn message(&mut self, _msg: &str) {}
    /// Polled after every step: true asks the run to checkpoint where it is and stop with
    /// [`TrainError::Interrupted`] (the CLI answers SIGTERM/SIGINT so, for Slurm preemption).
    fn should_stop(&mut self) -> bool {
        false
    }
}

/// An observer that ignores everything.
pub struct Quiet;
impl Observer for Quiet {}

/// One step's progress.
#[derive(Debug, Clone)]
pub struct Progress {
    /// Steps done.
    pub step: u64,
    /// Steps in all.
    pub total: u64,
    /// Dataset of this step.
    pub dataset: String,
    /// Weighted loss of this step.
    pub loss: f64,
    /// This step's windows per second.
    pub windows_per_s: f64,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Steps done (the config's `train.steps`).
    pub steps: u64,
    /// Steps this process ran (less than `steps` after a resume).
    pub steps_run: u64,
    /// The last checkpoint.
    pub last_checkpoint: PathBuf,
    /// The best checkpoint and its validation loss.
    pub best: Option<(PathBuf, f64)>,
    /// Windows per second over this process's steps, loading included.
    pub windows_per_s: f64,
    /// Share of step time spent waiting for batches (the rest is the model).
    pub data_share: f64,
    /// Batches each dataset served over the whole run.
    pub draws: Vec<(String, u64)>,
}

/// A prepared run: config resolved and checked, datasets open, run directory ready.
pub struct Run {
    cfg: Config,
    model_cfg: ModelConfig,
    dir: RunDir,
    sources: Vec<Source>,
    resume_from: Option<(u64, PathBuf)>,
}

fn cfg_err(field: &str, msg: String) -> TrainError {
    TrainError::Config {
        field: field.into(),
        msg,
    }
}

/// Fields of `a` and `b` (JSON objects) whose values differ.
fn differing_fields(a: &impl serde::Serialize, b: &impl serde::Serialize) -> Vec<String> {
    let (a, b) = (
        serde_json::to_value(a).unwrap_or_default(),
        serde_json::to_value(b).unwrap_or_default(),
    );
    match (a, b) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .filter(|k| a.get(*k) != b.get(*k))
                .map(|k| {
                    format!(
                        "{k}: {} vs {}",
                        a.get(k).unwrap_or(&Value::Null),
                        b.get(k).unwrap_or(&Value::Null)
                    )
                })
                .collect()
        }
        _ => vec!["(not comparable)".into()],
    }
}

/// Resolves `init` and the model config: the finetune model comes from the checkpoint.
fn resolve(mode: Mode, mut cfg: Config) -> Result<(Config, ModelConfig)> {
    if mode == Mode::Finetune && cfg.init.is_none() {
        return Err(cfg_err(
            "init",
            "fine-tuning needs a pretrained checkpoint: pass --init CHECKPOINT (a checkpoint or run directory)".into(),
        ));
    }
    let model = match &cfg.init {
        Some(init) => {
            let ckpt = run_dir::resolve_init(init)?;
            let p = ckpt.join(heetr_core::checkpoint::CONFIG_FILE);
            let bytes = std::fs::read(&p).map_err(TrainError::io(&p))?;
            let ck: ModelConfig = serde_json::from_slice(&bytes).map_err(|e| {
                cfg_err(
                    "init",
                    format!("{}: unreadable model config: {e}", p.display()),
                )
            })?;
            if let Some(m) = &cfg.model {
                if m != &ck {
                    return Err(cfg_err(
                        "model",
                        format!(
                            "differs from the checkpoint's model ({}); remove [model] to use the checkpoint's",
                            differing_fields(m, &ck).join("; ")
                        ),
                    ));
                }
            }
            // Strict load up front: missing or unexpected tensors fail before any training.
            Heetr::load(&ckpt, &Device::flex())?;
            cfg.init = Some(ckpt);
            ck
        }
        None => cfg.model.clone().unwrap_or_default(),
    };
    model
        .validate()
        .map_err(|e| cfg_err("model", e.to_string()))?;
    cfg.model = Some(model.clone());
    Ok((cfg, model))
}

impl Run {
    /// Reads and checks everything before any training: config, datasets, run directory.
    pub fn prepare(req: &RunRequest) -> Result<Self> {
        let dir = RunDir::new(&req.out);
        let from_request = |req: &RunRequest| -> Result<Config> {
            let path = req.config.as_ref().ok_or_else(|| {
                cfg_err(
                    "--config",
                    format!(
                        "{} holds no run to resume; pass --config to start one",
                        req.out.display()
                    ),
                )
            })?;
            let mut c = crate::config::load(path, &req.overrides)?;
            if let Some(i) = &req.init {
                c.init = Some(i.clone());
            }
            Ok(c)
        };
        let (cfg, resume_from) = if req.resume && dir.has_run() {
            let stored_text = std::fs::read_to_string(dir.path(run_dir::CONFIG))
                .map_err(TrainError::io(dir.path(run_dir::CONFIG)))?;
            let stored = crate::config::parse(
                &stored_text,
                &dir.path(run_dir::CONFIG).display().to_string(),
                &[],
            )?;
            if req.config.is_some() || !req.overrides.is_empty() || req.init.is_some() {
                let (asked, _) = resolve(req.mode, from_request(req)?)?;
                if asked != stored {
                    return Err(cfg_err(
                        "--resume",
                        format!(
                            "the given config differs from the run's {} ({}); resume with no --config/--set, or use a new --out",
                            run_dir::CONFIG,
                            differing_fields(&asked, &stored).join("; ")
                        ),
                    ));
                }
            }
            let kind = std::fs::read_to_string(dir.path(run_dir::RUN))
                .ok()
                .and_then(|t| serde_json::from_str::<Value>(&t).ok())
                .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(String::from));
            if let Some(k) = kind {
                if k != req.mode.name() {
                    return Err(TrainError::RunDir {
                        path: req.out.clone(),
                        msg: format!("is a {k} run; resume it with `heetr {k} --resume`"),
                    });
                }
            }
            dir.prepare()?;
            (stored, dir.last_checkpoint())
        } else {
            if dir.has_run() {
                return Err(TrainError::RunDir {
                    path: req.out.clone(),
                    msg:
                        "already holds a run; pass --resume to continue it, or choose another --out"
                            .into(),
                });
            }
            (resolve(req.mode, from_request(req)?)?.0, None)
        };
        let model_cfg = cfg.model.clone().expect("resolved");
        let sources = data::open_sources(&cfg, &model_cfg)?;
        if resume_from.is_none() {
            dir.prepare()?;
            heetr_data::write_atomic(&dir.path(run_dir::CONFIG), cfg.to_toml().as_bytes())?;
            heetr_data::write_atomic(
                &dir.path(run_dir::RUN),
                json!({
                    "kind": req.mode.name(),
                    "init": cfg.init.as_deref().map(run_dir::InitRecord::of),
                    "machine": run_dir::machine(),
                })
                .to_string()
                .as_bytes(),
            )?;
            // A fresh start (also after a resume that found no checkpoint) restarts the metrics.
            let _ = std::fs::remove_file(dir.path(run_dir::METRICS));
        }
        if data::DataReport::of(&sources).write(&dir.root)? {
            tracing::warn!(
                "the episodes differ from those the run started with; see {}",
                data::DATA_FILE
            );
        }
        Ok(Self {
            cfg,
            model_cfg,
            dir,
            sources,
            resume_from,
        })
    }

    /// The resolved config.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Which episodes the run uses, per dataset and task (also in `<run>/data.json`).
    pub fn data_report(&self) -> data::DataReport {
        data::DataReport::of(&self.sources)
    }

    /// The step this run resumes after (0 for a fresh run).
    pub fn start_step(&self) -> u64 {
        self.resume_from.as_ref().map_or(0, |r| r.0)
    }

    /// The run directory.
    pub fn dir(&self) -> &Path {
        &self.dir.root
    }

    /// Trains to `train.steps`, checkpointing, validating and logging on the way.
    pub fn train(self, obs: &mut dyn Observer) -> Result<Summary> {
        let Run {
            cfg,
            model_cfg,
            dir,
            sources,
            resume_from,
        } = self;
        let t = cfg.train.clone();
        let dev = heetr_core::device(&t.device)?.autodiff();
        let (mut model, mut opt, mut state) =
            start_model(&cfg, &model_cfg, &dir, resume_from.as_ref(), &dev, obs)?;
        let start = state.step;
        let mut feed = Feed::open(&cfg, &model_cfg, &sources, start)?;
        let images = choose_images(&cfg, &model, &sources, &feed.train, &feed.val, obs)?;
        let health = if t.health_every > 0 {
            health_frames(&sources, &model_cfg, t.seed, t.health_windows)?
        } else {
            None
        };
        let mut log = MetricsLog::open(dir.path(run_dir::METRICS))?;

        let total = t.steps as u64;
        obs.start(total, start);
        let mut last_ckpt = resume_from.as_ref().map(|r| r.1.clone());
        let (mut data_s, mut model_s) = (0.0f64, 0.0f64);
        for step in start..total {
            let d = feed.mixture.draw(step);
            let src = &sources[d];
            let (m, rec) = train_step(
                model,
                &mut opt,
                &mut feed,
                (d, src),
                &images,
                &model_cfg,
                (&t, &dev),
                step,
                last_ckpt.as_deref(),
            )?;
            model = m;
            data_s += rec.data_s;
            model_s += rec.model_s;
            let done = step + 1;
            log.train(done, &src.name, &rec, t.batch_size)?;
            obs.step(&Progress {
                step: done,
                total,
                dataset: src.name.clone(),
                loss: rec.total,
                windows_per_s: rec.windows_per_s(t.batch_size),
            });
            if done % t.log_every as u64 == 0 {
                tracing::info!(step = done, dataset = %src.name, loss = rec.total, lr = rec.stats.lr, grad_norm = rec.stats.grad_norm, "train");
            }
            let last = done == total;
            let improved = if t.validate_every > 0 && (done % t.validate_every as u64 == 0 || last)
            {
                validate_step(
                    &model,
                    &sources,
                    &feed,
                    &images,
                    &model_cfg,
                    &mut log,
                    &mut state,
                    (done, &t),
                )?
            } else {
                false
            };
            if let Some(frames) = &health {
                if done % t.health_every as u64 == 0 || last {
                    let at = (done, t.health_drop);
                    health_step(&model, frames, &model_cfg, &mut log, &mut state, at, obs)?;
                }
            }
            let at = (done, last, improved);
            checkpoint_step(&dir, &model, &opt, &mut state, &t, at, &mut last_ckpt, obs)?;
        }
        feed.loaders.clear(); // stops the loader threads
        let plot = crate::plot::plot_metrics(&log.path, &dir.path(run_dir::PLOT));
        if let Err(e) = plot {
            obs.message(&format!("could not draw the loss curve: {e}"));
        }
        let last_checkpoint = last_ckpt.unwrap_or_else(|| dir.step_dir(total));
        let served = sources.iter().map(|s| s.name.clone()).zip(feed.served);
        Ok(Summary {
            run_dir: dir.root.clone(),
            steps: total,
            steps_run: total - start,
            last_checkpoint,
            best: state.best.map(|(v, _)| (dir.best_dir(), v)),
            windows_per_s: throughput(total - start, t.batch_size, data_s + model_s),
            data_share: if data_s + model_s > 0.0 {
                data_s / (data_s + model_s)
            } else {
                0.0
            },
            draws: served.collect(),
        })
    }
}

/// Windows per second over `steps` steps that took `secs`.
fn throughput(steps: u64, batch_size: usize, secs: f64) -> f64 {
    if secs > 0.0 {
        steps as f64 * batch_size as f64 / secs
    } else {
        0.0
    }
}

/// After step `done`: the step checkpoint when due (older ones pruned), `best` when the score
/// improved, and on a stop request a checkpoint where the run is, then
/// [`TrainError::Interrupted`].
#[allow(clippy::too_many_arguments)]
fn checkpoint_step(
    dir: &RunDir,
    model: &Heetr,
    opt: &Optimizer,
    state: &mut TrainState,
    t: &TrainConfig,
    (done, last, improved): (u64, bool, bool),
    last_ckpt: &mut Option<PathBuf>,
    obs: &mut dyn Observer,
) -> Result<()> {
    if done % t.checkpoint_every as u64 == 0 || last {
        state.step = done;
        let dest = dir.step_dir(done);
        dir.write_checkpoint(&dest, |tmp| save_checkpoint(tmp, model, opt, state))?;
        dir.prune(t.keep_last)?;
        *last_ckpt = Some(dest);
    }
    if improved {
        state.step = done;
        dir.write_checkpoint(&dir.best_dir(), |tmp| {
            save_checkpoint(tmp, model, opt, state)
        })?;
    }
    if !last && obs.should_stop() {
        let dest = dir.step_dir(done);
        if last_ckpt.as_deref() != Some(dest.as_path()) {
            state.step = done;
            dir.write_checkpoint(&dest, |tmp| save_checkpoint(tmp, model, opt, state))?;
        }
        return Err(TrainError::Interrupted {
            step: done,
            checkpoint: dest,
        });
    }
    Ok(())
}

/// The model, optimizer and trainer state to start from: a resumed checkpoint (state, weights
/// and AdamW moments, checked against each other), `init`'s weights, or a fresh model; then the
/// freeze plan applied.
fn start_model(
    cfg: &Config,
    model_cfg: &ModelConfig,
    dir: &RunDir,
    resume_from: Option<&(u64, PathBuf)>,
    dev: &Device,
    obs: &mut dyn Observer,
) -> Result<(Heetr, Optimizer, TrainState)> {
    let t = &cfg.train;
    let mut opt = Optimizer::new(t.optim());
    let mut state = TrainState {
        step: 0,
        best: None,
        best_metric: None,
        collapse: CollapseMonitor::default(),
    };
    let mut model = match resume_from {
        Some((step, ck)) => {
            state = RunDir::read_state(ck)?;
            if state.step != *step {
                return Err(TrainError::RunDir {
                    path: ck.clone(),
                    msg: format!(
                        "state says step {} but the directory says {step}",
                        state.step
                    ),
                });
            }
            // heetr-core restores the parameter ids the AdamW moments are keyed by.
            let m = Heetr::load(ck, dev)?;
            opt = Optimizer::load(ck)?;
            if opt.steps() as u64 != *step {
                return Err(TrainError::RunDir {
                    path: ck.clone(),
                    msg: format!(
                        "optimizer state is at step {}, the checkpoint at {step}",
                        opt.steps()
                    ),
                });
            }
            dir.truncate_metrics(*step)?;
            obs.message(&format!("resuming after step {step} from {}", ck.display()));
            m
        }
        None => {
            dev.seed(t.seed);
            match &cfg.init {
                Some(init) => {
                    let m = Heetr::load(init, dev)?;
                    obs.message(&format!("initialised from {}", init.display()));
                    m
                }
                None => Heetr::new(model_cfg, dev)?,
            }
        }
    };
    let (frozen, thawed) = cfg.freeze.plan(&model_cfg.cameras);
    for g in &frozen {
        model = model.set_trainable(g, false)?;
    }
    for g in &thawed {
        model = model.set_trainable(g, true)?;
    }
    Ok((model, opt, state))
}

/// Where batches come from: the p_D mixture, one train and one validation sampler per dataset,
/// and a loader per dataset drawn from, each at its next batch index.
struct Feed {
    mixture: Mixture,
    /// Batches each dataset has served, this run's resumed steps included.
    served: Vec<u64>,
    train: Vec<Arc<WindowSampler>>,
    val: Vec<Arc<WindowSampler>>,
    loaders: Vec<Option<Loader>>,
}

impl Feed {
    fn open(cfg: &Config, model_cfg: &ModelConfig, sources: &[Source], start: u64) -> Result<Self> {
        let t = &cfg.train;
        let probs: Vec<f64> = sources.iter().map(|s| s.cfg.probability).collect();
        let mixture = Mixture::new(t.seed, &probs);
        let served = mixture.counts_before(start);
        let total_eps: usize = sources.iter().map(|s| s.dataset.len()).sum();
        let (mut train, mut val) = (Vec::new(), Vec::new());
        for s in sources {
            let share = t.cache_bytes as f64 * s.dataset.len() as f64 / total_eps.max(1) as f64;
            let (tr, va) = data::samplers(s, cfg, model_cfg, share as u64)?;
            train.push(tr);
            val.push(va);
        }
        let loaders = sources
            .iter()
            .enumerate()
            .map(|(i, s)| {
                (s.cfg.probability > 0.0)
                    .then(|| Loader::new(train[i].clone(), served[i], t.loader_threads, t.prefetch))
            })
            .collect();
        Ok(Feed {
            mixture,
            served,
            train,
            val,
            loaders,
        })
    }
}

/// `metrics.jsonl`, appended one flushed line per record.
struct MetricsLog {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl MetricsLog {
    fn open(path: PathBuf) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(TrainError::io(&path))?;
        Ok(MetricsLog {
            path,
            file: std::io::BufWriter::new(file),
        })
    }

    fn write(&mut self, v: Value) -> Result<()> {
        writeln!(self.file, "{v}")
            .and_then(|_| self.file.flush())
            .map_err(TrainError::io(&self.path))
    }

    fn train(&mut self, step: u64, dataset: &str, r: &StepRecord, batch_size: usize) -> Result<()> {
        self.write(json!({
            "kind": "train",
            "step": step,
            "dataset": dataset,
            "losses": r.losses,
            "total": r.total,
            "lr": r.stats.lr,
            "grad_norm": r.stats.grad_norm,
            "windows_per_s": r.windows_per_s(batch_size),
            "data_s": r.data_s,
            "model_s": r.model_s,
        }))
    }
}

/// What one training step did.
struct StepRecord {
    /// `<dataset>/<loss>` -> value.
    losses: Map<String, Value>,
    total: f64,
    stats: heetr_core::StepStats,
    /// Waiting for the batch.
    data_s: f64,
    /// Forward, backward and the update.
    model_s: f64,
}

impl StepRecord {
    fn windows_per_s(&self, batch_size: usize) -> f64 {
        batch_size as f64 / (self.data_s + self.model_s).max(1e-9)
    }
}

/// One step on dataset `d`'s next batch: its losses, then one AdamW update. A non-finite loss or
/// gradient stops the run, naming the last good checkpoint.
#[allow(clippy::too_many_arguments)]
fn train_step(
    model: Heetr,
    opt: &mut Optimizer,
    feed: &mut Feed,
    (d, src): (usize, &Source),
    images: &Images,
    model_cfg: &ModelConfig,
    (t, dev): (&TrainConfig, &Device),
    step: u64,
    last_ckpt: Option<&Path>,
) -> Result<(Heetr, StepRecord)> {
    let t0 = Instant::now();
    let loader = feed.loaders[d]
        .as_mut()
        .expect("drawn datasets have p_D > 0");
    let batch = loader.next_batch()?;
    feed.served[d] += 1;
    let ids = FrameIds::of(&batch);
    let input = data::to_input(src, batch, model_cfg)?;
    let t1 = Instant::now();
    model.seed_crops(crop_seed(t.seed, step));
    let drop_seed = dropout_seed(t.seed, step);
    model.seed_dropout(drop_seed);
    dev.seed(drop_seed); // burn's dropout on devices the kernels do not serve
    let feats = images.train_features(&model, d, &input, &ids, crop_seed(t.seed, step));
    let out = model.forward_features(&feats, StepData::from(&input), true);
    let l = losses(&out, &input, src.weights, t.stop_grad);
    let mut named = Map::new();
    let mut bad = Vec::new();
    let mut note = |k: &str, v: f64| {
        if !v.is_finite() {
            bad.push(format!("{k} = {v}"));
        }
        named.insert(format!("{}/{k}", src.name), json!(v));
    };
    if src.cfg.losses.action.is_some() {
        note("action", l.action.clone().into_scalar::<f32>() as f64);
    }
    if let Some(v) = &l.video {
        note("video", v.clone().into_scalar::<f32>() as f64);
    }
    let total = l.total.clone().into_scalar::<f32>() as f64;
    if !total.is_finite() && bad.is_empty() {
        bad.push(format!("total = {total}"));
    }
    if !bad.is_empty() {
        return Err(non_finite(step + 1, &src.name, &bad, last_ckpt));
    }
    let (model, stats) = opt.step(model, l.total);
    if !stats.applied {
        let bad = [format!("gradient norm = {}", stats.grad_norm)];
        return Err(non_finite(step + 1, &src.name, &bad, last_ckpt));
    }
    let t2 = Instant::now();
    let record = StepRecord {
        losses: named,
        total,
        stats,
        data_s: (t1 - t0).as_secs_f64(),
        model_s: (t2 - t1).as_secs_f64(),
    };
    Ok((model, record))
}

/// Validates, logs it, and says whether the score is the best yet by `train.best_metric` (a
/// change of metric, e.g. after a resume with another setting, starts the ranking afresh).
#[allow(clippy::too_many_arguments)]
fn validate_step(
    model: &Heetr,
    sources: &[Source],
    feed: &Feed,
    images: &Images,
    model_cfg: &ModelConfig,
    log: &mut MetricsLog,
    state: &mut TrainState,
    (done, t): (u64, &TrainConfig),
) -> Result<bool> {
    let (per, val_total) = validate(
        model,
        sources,
        &feed.val,
        images,
        model_cfg,
        t.validation_batches,
    )?;
    log.write(json!({"kind": "val", "step": done, "losses": per, "total": val_total}))?;
    let (score, metric) = t
        .best_metric
        .score(&per, &data::action_datasets(sources), val_total);
    let same = state.best_metric == Some(metric);
    if score.is_finite() && (!same || state.best.is_none_or(|(b, _)| score < b)) {
        state.best = Some((score, done));
        state.best_metric = Some(metric);
        return Ok(true);
    }
    Ok(false)
}

/// The image embeddings' effective rank on the fixed frames, logged; a fall below
/// `health_drop` of its best is a collapse warning.
fn health_step(
    model: &Heetr,
    frames: &HealthFrames,
    model_cfg: &ModelConfig,
    log: &mut MetricsLog,
    state: &mut TrainState,
    (done, drop): (u64, f64),
    obs: &mut dyn Observer,
) -> Result<()> {
    let (rank, n) = rank_of(model, frames, model_cfg);
    log.write(json!({"kind": "health", "step": done, "effective_rank": rank, "frames": n}))?;
    if let Some(best) = state.collapse.observe(rank, drop) {
        let msg = format!(
            "warning: possible representation collapse at step {done}: image-embedding effective rank {rank:.2} fell below {:.0}% of its best {best:.2}",
            drop * 100.0
        );
        tracing::warn!("{msg}");
        obs.message(&msg);
    }
    Ok(())
}

/// The run's image path ([`Images`]); builds the embedding cache when the encoder is frozen
/// and `train.embedding_cache` is on, and says what it cost.
fn choose_images(
    cfg: &Config,
    model: &Heetr,
    sources: &[Source],
    train: &[Arc<WindowSampler>],
    val: &[Arc<WindowSampler>],
    obs: &mut dyn Observer,
) -> Result<Images> {
    let t = &cfg.train;
    let images = Images::choose(cfg.freeze.encoder, t);
    if !(cfg.freeze.encoder && t.embedding_cache) {
        return Ok(images);
    }
    let list: Vec<CacheSource<'_>> = sources
        .iter()
        .enumerate()
        .map(|(i, s)| CacheSource {
            train: (&s.dataset, &*train[i]),
            validation: s
                .cfg
                .validation
                .is_some()
                .then(|| (&s.validation, &*val[i])),
            camera_map: &s.camera_map,
        })
        .collect();
    let c = EmbeddingCache::build(model, &list, t.embedding_crops, t.seed, t.cache_bytes)?;
    let msg = format!(
        "embedding cache (frozen encoder): {} images x {} crop(s), {:.1} MiB, built in {:.1} s",
        c.images,
        1 + t.embedding_crops,
        c.bytes as f64 / (1u64 << 20) as f64,
        c.build_s
    );
    tracing::info!("{msg}");
    obs.message(&msg);
    Ok(Images::Cached(c))
}

fn non_finite(step: u64, ds: &str, what: &[String], last: Option<&Path>) -> TrainError {
    let keep = match last {
        Some(p) => format!("the last good checkpoint is {}", p.display()),
        None => "no checkpoint was written yet".into(),
    };
    TrainError::NonFinite(format!(
        "training diverged at step {step} on dataset `{ds}` ({}); nothing after the last checkpoint was saved; {keep}. Lower train.lr or train.grad_clip, then start again or --resume",
        what.join(", ")
    ))
}

fn save_checkpoint(dir: &Path, model: &Heetr, opt: &Optimizer, state: &TrainState) -> Result<()> {
    model.save(dir)?;
    opt.save(dir)?;
    let p = dir.join(run_dir::STATE);
    std::fs::write(
        &p,
        serde_json::to_vec_pretty(state).expect("state serializes"),
    )
    .map_err(TrainError::io(&p))
}

/// Validation: fixed batches (indices 0..n of each validation sampler), eval mode. The total is
/// the paper's objective, sum over D of p_D * sum over L_D of λ * L.
fn validate(
    model: &Heetr,
    sources: &[Source],
    samplers: &[Arc<WindowSampler>],
    images: &Images,
    cfg: &ModelConfig,
    batches: usize,
) -> Result<(Map<String, Value>, f64)> {
    let inf = model.inference();
    let mut per = Map::new();
    let mut total = 0.0;
    for (i, (s, sampler)) in sources.iter().zip(samplers).enumerate() {
        let (mut a, mut v) = (0.0f64, 0.0f64);
        for b in 0..batches {
            let batch = sampler.batch(b as u64)?;
            let ids = FrameIds::of(&batch);
            let input = data::to_input(s, batch, cfg)?;
            let feats = images.validation_features(&inf, i, &input, &ids);
            let out = inf.forward_features(&feats, StepData::from(&input), false);
            let l = losses(&out, &input, s.weights, true);
            a += l.action.into_scalar::<f32>() as f64;
            if let Some(x) = l.video {
                v += x.into_scalar::<f32>() as f64;
            }
        }
        let (a, v) = (a / batches as f64, v / batches as f64);
        let mut weighted = 0.0;
        if s.cfg.losses.action.is_some() {
            per.insert(format!("{}/action", s.name), json!(a));
            weighted += s.weights.action * a;
        }
        if let Some((w, _)) = s.weights.video {
            per.insert(format!("{}/video", s.name), json!(v));
            weighted += w * v;
        }
        total += s.cfg.probability * weighted;
    }
    Ok((per, total))
}

/// Fixed frames for the effective rank: the real frames of `windows` windows drawn once (seeded)
/// from the first video dataset's validation episodes, per model camera.
struct HealthFrames {
    n: usize,
    per_camera: Vec<Vec<u8>>,
}

fn health_frames(
    sources: &[Source],
    cfg: &ModelConfig,
    seed: u64,
    windows: usize,
) -> Result<Option<HealthFrames>> {
    let Some(i) = sources
        .iter()
        .position(|s| s.camera_map.iter().all(Option::is_some))
    else {
        return Ok(None);
    };
    let sampler = WindowSampler::new(
        &sources[i].validation,
        heetr_data::sampler::SamplerConfig {
            window: cfg.window,
            batch_size: windows,
            goal: sources[i].cfg.goal,
            seed: crate::rng::mix(seed, 0x6865_616c),
        },
        Arc::new(heetr_data::EpisodeCache::new(256 << 20)),
    )?;
    let b = sampler.batch(0)?;
    let px = cfg.image_size * cfg.image_size * 3;
    let w = b.window;
    let rows: Vec<usize> = (0..b.batch_size * w)
        .filter(|&r| b.valid[r] && b.present[r / w].video)
        .collect();
    let per_camera = sources[i]
        .camera_map
        .iter()
        .map(|j| {
            let f = &b.frames[j.expect("video dataset")];
            rows.iter()
                .flat_map(|&r| f[r * px..(r + 1) * px].iter().copied())
                .collect()
        })
        .collect();
    Ok((!rows.is_empty()).then_some(HealthFrames {
        n: rows.len(),
        per_camera,
    }))
}

fn rank_of(model: &Heetr, f: &HealthFrames, cfg: &ModelConfig) -> (f64, usize) {
    let inf = model.inference();
    let fd = cfg.feature_dim;
    let e = fd * cfg.cameras.len();
    let mut x = vec![0f32; f.n * e];
    for (c, bytes) in f.per_camera.iter().enumerate() {
        let emb = inf.encode_camera(c, bytes, f.n, false);
        let v: Vec<f32> = emb.into_data().try_to_vec::<f32>().unwrap_or_default();
        for r in 0..f.n.min(v.len() / fd.max(1)) {
            x[r * e + c * fd..r * e + (c + 1) * fd].copy_from_slice(&v[r * fd..(r + 1) * fd]);
        }
    }
    (effective_rank(&singular_values(&x, f.n, e)), f.n)
}
