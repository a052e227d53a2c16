//! One optimisation step, PLEX style: AdamW, linear warm-up then a constant learning rate,
//! global-norm clipping (`plex-code-facts.md` 4.4).

use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::clip::clip_global_norm;
use crate::model::Heetr;

/// Optimiser settings (defaults: PLEX's experiment scripts; betas/eps: PyTorch's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps: lr * min((step+1)/warmup, 1).
    pub warmup_steps: usize,
    /// Global gradient-norm clip (`None` = no clipping).
    pub clip_norm: Option<f64>,
    /// Adam beta1.
    pub beta1: f64,
    /// Adam beta2.
    pub beta2: f64,
    /// Adam epsilon.
    pub eps: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            lr: 5e-4,
            weight_decay: 1e-5,
            warmup_steps: 200,
            clip_norm: Some(0.25),
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Learning rate used.
    pub lr: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// False when the norm was NaN or infinite: the update was skipped and the model returned
    /// unchanged, so a caller can stop with its last good weights instead of poisoned ones.
    pub applied: bool,
}

/// AdamW state plus the step counter.
pub struct Optimizer {
    cfg: OptimConfig,
    inner: ModuleOptimizer,
    step: usize,
}

impl Optimizer {
    /// Fresh state (the schedule restarts, as PLEX re-creates its scheduler per stage).
    pub fn new(cfg: OptimConfig) -> Self {
        let inner = AdamWConfig::new()
            .with_beta_1(cfg.beta1 as f32)
            .with_beta_2(cfg.beta2 as f32)
            .with_epsilon(cfg.eps as f32)
            .with_weight_decay(cfg.weight_decay as f32)
            .init();
        Self {
            cfg,
            inner,
            step: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The learning rate of the next step.
    pub fn lr(&self) -> f64 {
        let w = self.cfg.warmup_steps.max(1) as f64;
        self.cfg.lr * ((self.step + 1) as f64 / w).min(1.0)
    }

    /// Writes the AdamW moments (`<dir>/optimizer.bpk`) and the config + step counter
    /// (`<dir>/optimizer.json`), so a resumed run continues the schedule and the moments.
    pub fn save(&self, dir: impl AsRef<std::path::Path>) -> crate::Result<()> {
        let dir = dir.as_ref();
        let err = |msg: String| crate::HeetrError::Checkpoint {
            path: dir.display().to_string(),
            msg,
        };
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
        let meta = serde_json::json!({ "config": self.cfg, "step": self.step });
        std::fs::write(
            dir.join("optimizer.json"),
            serde_json::to_vec_pretty(&meta)?,
        )
        .map_err(|e| err(e.to_string()))?;
        self.inner
            .save(dir.join("optimizer.bpk"))
            .map_err(|e| err(format!("{e:?}")))
    }

    /// Reads what [`Optimizer::save`] wrote.
    pub fn load(dir: impl AsRef<std::path::Path>) -> crate::Result<Self> {
        let dir = dir.as_ref();
        let err = |msg: String| crate::HeetrError::Checkpoint {
            path: dir.display().to_string(),
            msg,
        };
        let bytes = std::fs::read(dir.join("optimizer.json")).map_err(|e| err(e.to_string()))?;
        #[derive(Deserialize)]
        struct Meta {
            config: OptimConfig,
            step: usize,
        }
        let meta: Meta = serde_json::from_slice(&bytes)?;
        let mut o = Self::new(meta.config);
        o.step = meta.step;
        o.inner = o
            .inner
            .load(dir.join("optimizer.bpk"))
            .map_err(|e| err(format!("{e:?}")))?;
        Ok(o)
    }

    /// Backward on `loss`, clip, update. Only parameters that require grad change. A
    /// non-finite gradient norm skips the update (neither the weights, the moments nor the step
    /// counter change).
    pub fn step(&mut self, model: Heetr, loss: Tensor<1>) -> (Heetr, StepStats) {
        let mut grads = GradientsParams::from_grads(loss.backward(), &model);
        let grad_norm = match self.cfg.clip_norm {
            Some(max) => clip_global_norm(&model, &mut grads, max),
            None => crate::clip::global_norm(&model, &grads),
        };
        let lr = self.lr();
        if !grad_norm.is_finite() {
            let stats = StepStats {
                lr,
                grad_norm,
                applied: false,
            };
            return (model, stats);
        }
        let model = self.inner.step(lr, model, grads);
        self.step += 1;
        (
            model,
            StepStats {
                lr,
                grad_norm,
                applied: true,
            },
        )
    }
}
