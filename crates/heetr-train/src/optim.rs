//! AdamW with warm-up and global-norm clipping whose state survives a process restart.
//!
//! Same update as `heetr_core::Optimizer` (PLEX: linear warm-up then constant, torch's global
//! clip); this copy exists because resuming needs the AdamW moments on disk, and heetr-core's
//! optimizer keeps them private. burn keys optimizer state by parameter id, and safetensors does
//! not store ids, so a checkpoint also records each parameter's id in visit order and
//! [`restore_param_ids`] gives a freshly loaded model the ids its optimizer state refers to.

use std::path::Path;

use heetr_core::burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use heetr_core::burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use heetr_core::burn::tensor::Tensor;
use heetr_core::clip::{clip_global_norm, global_norm};
use heetr_core::{Heetr, OptimConfig, StepStats};

use crate::error::{Result, TrainError};

/// AdamW state plus the step counter.
pub struct TrainOptimizer {
    cfg: OptimConfig,
    inner: ModuleOptimizer,
    step: usize,
}

impl TrainOptimizer {
    /// Fresh state.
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

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The learning rate of the next step: lr * min((step+1)/warmup, 1).
    pub fn lr(&self) -> f64 {
        let w = self.cfg.warmup_steps.max(1) as f64;
        self.cfg.lr * ((self.step + 1) as f64 / w).min(1.0)
    }

    /// Backward, clip, update: only parameters that require grad change. When the gradient
    /// norm is not finite nothing is updated and the flag is false.
    pub fn step(&mut self, model: Heetr, loss: Tensor<1>) -> (Heetr, StepStats, bool) {
        let mut grads = GradientsParams::from_grads(loss.backward(), &model);
        let grad_norm = match self.cfg.clip_norm {
            Some(max) => clip_global_norm(&model, &mut grads, max),
            None => global_norm(&model, &grads),
        };
        let lr = self.lr();
        if !grad_norm.is_finite() {
            return (model, StepStats { lr, grad_norm }, false);
        }
        let model = self.inner.step(lr, model, grads);
        self.step += 1;
        (model, StepStats { lr, grad_norm }, true)
    }

    /// Writes the AdamW state (burnpack bytes) to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.inner.into_bytes().map_err(|e| TrainError::RunDir {
            path: path.into(),
            msg: format!("cannot serialise the optimizer state: {e}"),
        })?;
        std::fs::write(path, &bytes[..]).map_err(TrainError::io(path))
    }

    /// Loads the AdamW state written by [`save`](Self::save) and sets the step counter.
    pub fn load(mut self, path: &Path, step: usize) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(TrainError::io(path))?;
        self.inner = self
            .inner
            .from_bytes(heetr_core::burn::tensor::Bytes::from_bytes_vec(bytes))
            .map_err(|e| TrainError::RunDir {
                path: path.into(),
                msg: format!("bad optimizer state: {e}"),
            })?;
        self.step = step;
        Ok(self)
    }
}

struct Ids(Vec<u64>);
impl ModuleVisitor for Ids {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        self.0.push(p.id.val());
    }
}

/// The ids of every float parameter, in visit order.
pub fn param_ids(model: &Heetr) -> Vec<u64> {
    let mut v = Ids(Vec::new());
    model.visit(&mut v);
    v.0
}

struct SetIds<'a>(&'a [u64], usize);
impl ModuleMapper for SetIds<'_> {
    fn map_float<const D: usize>(&mut self, mut p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if let Some(&id) = self.0.get(self.1) {
            p.id = ParamId::from(id);
        }
        self.1 += 1;
        p
    }
}

/// Gives `model`'s parameters the ids in `ids` (from [`param_ids`] of the model that was saved).
pub fn restore_param_ids(model: Heetr, ids: &[u64]) -> Result<Heetr> {
    let n = param_ids(&model).len();
    if n != ids.len() {
        return Err(TrainError::RunDir {
            path: ".".into(),
            msg: format!(
                "checkpoint lists {} parameter ids but the model has {n} parameters",
                ids.len()
            ),
        });
    }
    Ok(model.map(&mut SetIds(ids, 0)))
}
