//! Global-norm gradient clipping, as `torch.nn.utils.clip_grad_norm_` (PLEX clips at 0.25).
//! burn's built-in clipping is per tensor, which changes the update direction.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

struct SqNorms<'a> {
    grads: &'a GradientsParams,
    parts: Vec<Tensor<1>>,
}
impl ModuleVisitor for SqNorms<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(p.id) {
            self.parts.push(g.square().sum());
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    scale: f64,
}
impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(p.id) {
            self.grads.register::<D>(p.id, g.mul_scalar(self.scale));
        }
    }
}

/// The global L2 norm of all gradients of `module` present in `grads`.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    let mut v = SqNorms {
        grads,
        parts: Vec::new(),
    };
    module.visit(&mut v);
    if v.parts.is_empty() {
        return 0.0;
    }
    // One host read for the whole model.
    let sq: f32 = Tensor::cat(v.parts, 0).sum().into_scalar();
    (sq as f64).sqrt()
}

/// Scales all gradients by `max_norm / (norm + 1e-6)` when the global norm exceeds `max_norm`
/// (torch's formula). Returns the norm before clipping.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let norm = global_norm(module, grads);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        module.visit(&mut Scale { grads, scale: coef });
    }
    norm
}

struct PerParam<'a> {
    grads: &'a GradientsParams,
    out: Vec<(burn::module::ParamId, f64)>,
}
impl ModuleVisitor for PerParam<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(p.id) {
            let sq: f32 = g.square().sum().into_scalar();
            self.out.push((p.id, (sq as f64).sqrt()));
        }
    }
}

/// L2 norm of each parameter's gradient, for the parameters that have one (diagnostics: which
/// groups learn). One host read per parameter; not for the hot loop.
pub fn per_param_norms<M: Module>(
    module: &M,
    grads: &GradientsParams,
) -> std::collections::HashMap<burn::module::ParamId, f64> {
    let mut v = PerParam {
        grads,
        out: Vec::new(),
    };
    module.visit(&mut v);
    v.out.into_iter().collect()
}
