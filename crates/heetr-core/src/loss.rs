//! Losses (paper section 2): L_A, the action MSE over present, real steps; L_V^(k), the MSE
//! between the embedding predicted at t and the encoder's embedding at t + k, over steps where
//! the sample has video and both t and t + k are real. Each is a mean over the counted steps of
//! the per-step mean squared error (PLEX: `mean(dim=-1)`, masked, then `.mean()`).

use burn::tensor::{Tensor, TensorData};

use crate::input::ModelInput;
use crate::model::Outputs;

/// Loss weights (λ per loss). `video = None` skips L_V entirely.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossWeights {
    /// λ_A.
    pub action: f64,
    /// (λ_V, k): weight and prediction horizon of L_V^(k).
    pub video: Option<(f64, usize)>,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            action: 1.0,
            video: Some((1.0, 1)),
        }
    }
}

/// Each loss as a scalar tensor (shape [1]) for per-dataset logging, plus their weighted sum.
#[derive(Debug, Clone)]
pub struct Losses {
    /// Weighted sum: backpropagate this.
    pub total: Tensor<1>,
    /// L_A (zero when no step counts).
    pub action: Tensor<1>,
    /// L_V^(k), when requested.
    pub video: Option<Tensor<1>>,
    /// Steps counted in L_A.
    pub action_steps: usize,
    /// Steps counted in L_V.
    pub video_steps: usize,
}

/// Masked mean over rows of the per-row mean squared error. `pred`, `target`: [B, T, D];
/// `mask`: B*T flags. Zero (still in the graph) when nothing counts.
fn masked_mse(pred: Tensor<3>, target: Tensor<3>, mask: Vec<f32>) -> (Tensor<1>, usize) {
    let [b, t, _] = pred.dims();
    let dev = pred.device();
    let count = mask.iter().filter(|&&m| m > 0.0).count();
    let m = Tensor::<2>::from_data(TensorData::new(mask, [b, t]), &dev);
    let per_step = (pred - target).square().mean_dim(2).reshape([b, t]);
    let loss = (per_step * m).sum().div_scalar(count.max(1) as f64);
    (loss.reshape([1]), count)
}

/// Computes the losses. `stop_grad`: detach the L_V target (PLEX's default), so L_V trains the
/// transformer and heads but never pulls the encoder toward collapse; `false` passes the
/// gradient through the target's encoder too (the paper's collapse discussion).
pub fn losses(out: &Outputs, input: &ModelInput, weights: LossWeights, stop_grad: bool) -> Losses {
    let (b, w) = (input.batch, input.window);
    let real = &input.valid;
    let am: Vec<f32> = (0..b * w)
        .map(|i| (input.presence.action[i / w] && real[i]) as u8 as f32)
        .collect();
    let target = Tensor::<3>::from_data(
        TensorData::new(input.action.clone(), [b, w, input.action.len() / (b * w)]),
        &out.action_pred.device(),
    );
    let (action, action_steps) = masked_mse(out.action_pred.clone(), target, am);
    let mut total = action.clone().mul_scalar(weights.action);
    let (mut video, mut video_steps) = (None, 0);
    if let Some((wv, k)) = weights.video {
        if k >= 1 && k < w {
            let t = w - k;
            let vm = video_mask(input, k);
            let pred = out.embed_pred.clone().narrow(1, 0, t);
            let mut tgt = out.embed_target.clone().narrow(1, k, t);
            if stop_grad {
                tgt = tgt.detach();
            }
            let (lv, n) = masked_mse(pred, tgt, vm);
            total = total + lv.clone().mul_scalar(wv);
            video = Some(lv);
            video_steps = n;
        } else {
            // No (t, t+k) pair fits in the window: an empty loss rather than an error.
            video = Some(action.clone().mul_scalar(0.0));
        }
    }
    Losses {
        total,
        action,
        video,
        action_steps,
        video_steps,
    }
}

/// The L_V mask: steps t < W - k where the sample has video and both t and t + k are real.
fn video_mask(input: &ModelInput, k: usize) -> Vec<f32> {
    let (b, w, real) = (input.batch, input.window, &input.valid);
    let mut vm = Vec::with_capacity(b * (w - k));
    for bi in 0..b {
        for ti in 0..w - k {
            let ok = input.presence.video[bi] && real[bi * w + ti] && real[bi * w + ti + k];
            vm.push(ok as u8 as f32);
        }
    }
    vm
}

/// L_V^(k) of copying: predicting e_{t+k} by e_t, over the steps L_V counts. Every model has its
/// own embedding space, so raw L_V values do not compare across models; L_V / copy does (below 1:
/// the model predicts more of the change than standing still). `None` when no pair fits.
pub fn copy_video_loss(out: &Outputs, input: &ModelInput, k: usize) -> Option<(Tensor<1>, usize)> {
    let w = input.window;
    if k == 0 || k >= w {
        return None;
    }
    let e = out.embed_target.clone().detach();
    let (now, later) = (e.clone().narrow(1, 0, w - k), e.narrow(1, k, w - k));
    Some(masked_mse(now, later, video_mask(input, k)))
}
