//! Checks of a training config that need no data (probabilities, losses, cadence, optimizer
//! ranges): run before any dataset is opened, each error naming its field.

use std::collections::BTreeSet;

use heetr_core::ModelConfig;

use crate::config::{Config, DatasetConfig};
use crate::error::{Result, TrainError};

/// `datasets[i] "name"` for messages.
pub fn label(i: usize, d: &DatasetConfig) -> String {
    format!("datasets[{i}] \"{}\"", d.display_name())
}

fn cfg_err(field: String, msg: String) -> TrainError {
    TrainError::Config { field, msg }
}

/// Checks that need no data: probabilities, losses, train cadence.
pub fn check_static(cfg: &Config, model: &ModelConfig) -> Result<()> {
    if cfg.datasets.is_empty() {
        return Err(cfg_err(
            "datasets".into(),
            "no [[datasets]] entry; add at least one".into(),
        ));
    }
    let mut names = BTreeSet::new();
    for (i, d) in cfg.datasets.iter().enumerate() {
        let l = label(i, d);
        if !names.insert(d.display_name()) {
            return Err(cfg_err(
                format!("{l}.name"),
                "two datasets have this name; set `name` to tell them apart in metrics".into(),
            ));
        }
        if !(d.probability.is_finite() && (0.0..=1.0).contains(&d.probability)) {
            return Err(cfg_err(
                format!("{l}.probability"),
                format!("{} is not in [0, 1]", d.probability),
            ));
        }
        let ls = &d.losses;
        if ls.action.is_none() && ls.video.is_none() {
            return Err(cfg_err(
                format!("{l}.losses"),
                "no loss; set `action = 1.0` and/or `video = { weight = 1.0, k = 1 }`".into(),
            ));
        }
        if let Some(a) = ls.action {
            if !(a.is_finite() && a >= 0.0) {
                return Err(cfg_err(
                    format!("{l}.losses.action"),
                    format!("weight {a} must be >= 0"),
                ));
            }
        }
        if let Some(v) = &ls.video {
            if !(v.weight.is_finite() && v.weight >= 0.0) {
                return Err(cfg_err(
                    format!("{l}.losses.video.weight"),
                    format!("weight {} must be >= 0", v.weight),
                ));
            }
            if v.k == 0 || v.k >= model.window {
                return Err(cfg_err(
                    format!("{l}.losses.video.k"),
                    format!(
                        "k = {} must be in 1..{} (model.window = {})",
                        v.k, model.window, model.window
                    ),
                ));
            }
        }
    }
    let sum: f64 = cfg.datasets.iter().map(|d| d.probability).sum();
    if (sum - 1.0).abs() > 1e-6 {
        let parts: Vec<String> = cfg
            .datasets
            .iter()
            .enumerate()
            .map(|(i, d)| format!("{} = {}", label(i, d), d.probability))
            .collect();
        return Err(cfg_err(
            "datasets.probability".into(),
            format!("p_D must sum to 1, but {} sum to {sum}", parts.join(", ")),
        ));
    }
    let t = &cfg.train;
    for (name, v) in [
        ("train.steps", t.steps),
        ("train.batch_size", t.batch_size),
        ("train.checkpoint_every", t.checkpoint_every),
        ("train.keep_last", t.keep_last),
        ("train.loader_threads", t.loader_threads),
        ("train.log_every", t.log_every),
    ] {
        if v == 0 {
            return Err(cfg_err(name.into(), "must be at least 1".into()));
        }
    }
    if let Err(e) = heetr_core::device(&t.device) {
        return Err(cfg_err("train.device".into(), e.to_string()));
    }
    if t.validate_every > 0 && t.validation_batches == 0 {
        return Err(cfg_err(
            "train.validation_batches".into(),
            "must be at least 1 when train.validate_every > 0".into(),
        ));
    }
    if t.health_every > 0 && t.health_windows == 0 {
        return Err(cfg_err(
            "train.health_windows".into(),
            "must be at least 1 when train.health_every > 0".into(),
        ));
    }
    if !(t.health_drop > 0.0 && t.health_drop < 1.0) {
        return Err(cfg_err(
            "train.health_drop".into(),
            format!("{} must be in (0, 1)", t.health_drop),
        ));
    }
    for (name, v) in [
        ("train.lr", t.lr),
        ("train.weight_decay", t.weight_decay),
        ("train.grad_clip", t.grad_clip),
        ("train.eps", t.eps),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(cfg_err(name.into(), format!("{v} must be >= 0")));
        }
    }
    if t.lr == 0.0 {
        return Err(cfg_err("train.lr".into(), "must be > 0".into()));
    }
    for (name, v) in [("train.beta1", t.beta1), ("train.beta2", t.beta2)] {
        if !(0.0..1.0).contains(&v) {
            return Err(cfg_err(name.into(), format!("{v} must be in [0, 1)")));
        }
    }
    Ok(())
}
