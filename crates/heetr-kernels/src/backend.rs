//! The kernels as a burn backend extension: a forward on `Flex` and, on `Autodiff<Flex>`, the
//! same forward recorded with its own backward step (burn's `Backward` trait), so the autodiff
//! graph holds one node per conv or norm instead of the dozens of small ops burn composes.

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, ExtensionType, Flex, TensorMetadata};
use burn::tensor::{Shape, TensorData};

use crate::conv;
use crate::conv_layout::ConvShape;
use crate::norm::{self, NormStats};
use crate::pool;
use std::sync::Arc;

/// A training-mode BatchNorm's output and the batch statistics its running averages take.
#[derive(ExtensionType)]
pub struct BatchNormOut<B: Backend> {
    /// Normalised (and ReLU'd, when asked) activations.
    pub y: FloatTensor<B>,
    /// Per-channel batch mean.
    pub mean: FloatTensor<B>,
    /// Per-channel biased batch variance.
    pub var: FloatTensor<B>,
}

/// HEETR's CPU kernels (see the crate docs).
#[backend_extension(Flex, Autodiff)]
pub trait KernelOps: Backend {
    /// Square-kernel conv2d without bias, NCHW.
    fn heetr_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self>;
    /// GroupNorm with affine parameters, optionally followed by ReLU.
    fn heetr_group_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        eps: f64,
        relu: bool,
    ) -> FloatTensor<Self>;
    /// Training-mode BatchNorm, optionally followed by ReLU.
    fn heetr_batch_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
        relu: bool,
    ) -> BatchNormOut<Self>;
    /// Max-pool with a square window, one stride and zero padding on both axes.
    fn heetr_max_pool2d(
        x: FloatTensor<Self>,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self>;
    /// `x * scale[c] + shift[c]`, then ReLU when `relu`: BatchNorm on running statistics,
    /// folded into one pass. The default body (burn's ops) is what `Autodiff` runs.
    fn heetr_channel_affine(
        x: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        relu: bool,
    ) -> FloatTensor<Self> {
        let c = scale.shape()[0];
        let scale = Self::float_reshape(scale, Shape::new([1, c, 1, 1]));
        let shift = Self::float_reshape(shift, Shape::new([1, c, 1, 1]));
        let y = Self::float_add(Self::float_mul(x, scale), shift);
        if relu {
            Self::relu(y)
        } else {
            y
        }
    }
}

/// The tensor as one contiguous f32 buffer (a copy only when it is a strided view).
fn contiguous(t: FlexTensor) -> FlexTensor {
    if t.as_slice::<f32>().is_some() {
        t
    } else {
        t.to_contiguous()
    }
}

fn f32s(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>()
        .expect("heetr kernels take contiguous f32 tensors (kernels::supported checks)")
}

fn tensor(data: Vec<f32>, shape: impl Into<Shape>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape.into()))
}

fn conv_shape(x: &FlexTensor, w: &FlexTensor, stride: usize, pad: usize) -> ConvShape {
    let [n, c, h, wd] = x.shape().dims();
    let [o, _, k, _] = w.shape().dims();
    ConvShape {
        n,
        c,
        h,
        w: wd,
        o,
        k,
        stride,
        pad,
    }
}

/// `[n, c, h*w]` of an NCHW tensor.
fn nchw(x: &FlexTensor) -> (usize, usize, usize) {
    let d = x.shape();
    (d[0], d[1], d.num_elements() / (d[0] * d[1]).max(1))
}

fn conv_forward(x: &FlexTensor, w: &FlexTensor, stride: usize, pad: usize) -> FlexTensor {
    let s = conv_shape(x, w, stride, pad);
    let (ho, wo) = s.out_hw();
    tensor(conv::forward(f32s(x), f32s(w), &s), [s.n, s.o, ho, wo])
}

fn group_norm_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    (groups, eps, relu): (usize, f64, bool),
) -> (FlexTensor, NormStats) {
    let (n, c, hw) = nchw(x);
    let (y, stats) = norm::group_norm_forward(
        f32s(x),
        n,
        c,
        hw,
        groups,
        f32s(gamma),
        f32s(beta),
        eps as f32,
        relu,
    );
    (tensor(y, x.shape()), stats)
}

fn batch_norm_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    (eps, relu): (f64, bool),
) -> (FlexTensor, NormStats, FlexTensor, FlexTensor) {
    let (n, c, hw) = nchw(x);
    let (y, stats, var) =
        norm::batch_norm_forward(f32s(x), n, c, hw, f32s(gamma), f32s(beta), eps as f32, relu);
    let mean = tensor(stats.mean.clone(), [c]);
    (tensor(y, x.shape()), stats, mean, tensor(var, [c]))
}

/// Max-pool forward: the output and the argmax of each output.
fn pool_forward(x: &FlexTensor, (k, stride, pad): (usize, usize, usize)) -> (FlexTensor, Vec<u32>) {
    let [n, c, h, w] = x.shape().dims();
    let (y, idx) = pool::forward(f32s(x), (n * c, h, w), (k, stride, pad));
    let (ho, wo) = pool::out_hw((h, w), (k, stride, pad));
    (tensor(y, [n, c, ho, wo]), idx)
}

impl KernelOps for Flex {
    fn heetr_max_pool2d(x: FlexTensor, k: usize, stride: usize, pad: usize) -> FlexTensor {
        let x = contiguous(x);
        let [n, c, h, w] = x.shape().dims();
        let y = pool::forward_values(f32s(&x), (n * c, h, w), (k, stride, pad));
        let (ho, wo) = pool::out_hw((h, w), (k, stride, pad));
        tensor(y, [n, c, ho, wo])
    }

    fn heetr_conv2d(x: FlexTensor, weight: FlexTensor, stride: usize, pad: usize) -> FlexTensor {
        conv_forward(&contiguous(x), &contiguous(weight), stride, pad)
    }

    fn heetr_group_norm(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        groups: usize,
        eps: f64,
        relu: bool,
    ) -> FlexTensor {
        let (x, g, b) = (contiguous(x), contiguous(gamma), contiguous(beta));
        group_norm_forward(&x, &g, &b, (groups, eps, relu)).0
    }

    fn heetr_batch_norm(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        eps: f64,
        relu: bool,
    ) -> BatchNormOut<Self> {
        let (x, g, b) = (contiguous(x), contiguous(gamma), contiguous(beta));
        let (y, _, mean, var) = batch_norm_forward(&x, &g, &b, (eps, relu));
        BatchNormOut { y, mean, var }
    }

    fn heetr_channel_affine(
        x: FlexTensor,
        scale: FlexTensor,
        shift: FlexTensor,
        relu: bool,
    ) -> FlexTensor {
        let (mut x, scale, shift) = (contiguous(x), contiguous(scale), contiguous(shift));
        let (n, c, hw) = nchw(&x);
        let (scale, shift) = (f32s(&scale), f32s(&shift));
        // In place when `x` is the conv output it usually is (no other owner, no offset).
        let whole = x.layout().contiguous_offsets() == Some((0, n * c * hw));
        if let Some(buf) = x
            .try_storage_mut::<f32>()
            .filter(|b| whole && b.len() == n * c * hw)
        {
            norm::channel_affine_in_place(buf, (n, c, hw), scale, shift, relu);
            return x;
        }
        let y = norm::channel_affine(f32s(&x), n, c, hw, scale, shift, relu);
        tensor(y, x.shape())
    }
}

#[derive(Debug)]
struct ConvBackward;

impl Backward<Flex, 2> for ConvBackward {
    /// Input, weight, stride, pad.
    type State = (FlexTensor, FlexTensor, usize, usize);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let dy = contiguous(grads.consume::<Flex>(&ops.node));
        let (x, w, stride, pad) = ops.state;
        let s = conv_shape(&x, &w, stride, pad);
        let (dx, dw) = conv::backward(
            f32s(&x),
            f32s(&w),
            f32s(&dy),
            &s,
            node_x.is_some(),
            node_w.is_some(),
        );
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<Flex>(node.id, tensor(dx, x.shape()));
        }
        if let (Some(node), Some(dw)) = (node_w, dw) {
            grads.register::<Flex>(node.id, tensor(dw, w.shape()));
        }
    }
}

/// Which norm a [`NormBackward`] differentiates.
#[derive(Debug, Clone, Copy)]
enum NormKind {
    Group(usize),
    Batch,
}

#[derive(Debug)]
struct NormBackward;

impl Backward<Flex, 3> for NormBackward {
    /// Input, gamma, beta, the forward's statistics, which norm, ReLU.
    type State = (
        FlexTensor,
        FlexTensor,
        FlexTensor,
        NormStats,
        NormKind,
        bool,
    );

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_g, node_b] = ops.parents;
        let dy = contiguous(grads.consume::<Flex>(&ops.node));
        let (x, gamma, beta, stats, kind, relu) = ops.state;
        let (n, c, hw) = nchw(&x);
        let (x_s, dy_s, g_s, b_s) = (f32s(&x), f32s(&dy), f32s(&gamma), f32s(&beta));
        let (dx, dg, db) = match kind {
            NormKind::Group(groups) => {
                norm::group_norm_backward(x_s, dy_s, n, c, hw, groups, g_s, b_s, &stats, relu)
            }
            NormKind::Batch => {
                norm::batch_norm_backward(x_s, dy_s, n, c, hw, g_s, b_s, &stats, relu)
            }
        };
        for (node, g, shape) in [
            (node_x, dx, x.shape()),
            (node_g, dg, gamma.shape()),
            (node_b, db, beta.shape()),
        ] {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, tensor(g, shape));
            }
        }
    }
}

#[derive(Debug)]
struct PoolBackward;

impl Backward<Flex, 1> for PoolBackward {
    /// Input shape, the forward's argmax per output.
    type State = (Shape, Arc<Vec<u32>>);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let dy = contiguous(grads.consume::<Flex>(&ops.node));
        let (shape, idx) = ops.state;
        if let Some(node) = node_x {
            let [n, c, h, w] = shape.dims();
            let dx = pool::backward(f32s(&dy), &idx, (n * c, h, w));
            grads.register::<Flex>(node.id, tensor(dx, shape));
        }
    }
}

type Ad<C> = Autodiff<Flex, C>;

/// Runs a norm's `forward` on the primitives of `[x, gamma, beta]` and records it on the graph
/// with [`NormBackward`] (when any input is tracked); returns the output and `forward`'s extra.
fn tracked_norm<C: CheckpointStrategy, T>(
    [x, gamma, beta]: [FloatTensor<Ad<C>>; 3],
    kind: NormKind,
    relu: bool,
    forward: impl FnOnce(&FlexTensor, &FlexTensor, &FlexTensor) -> (FlexTensor, NormStats, T),
) -> (FloatTensor<Ad<C>>, T) {
    let prep = NormBackward
        .prepare::<C>([x.node(), gamma.node(), beta.node()])
        .compute_bound()
        .stateful();
    let [xp, gp, bp] = [x, gamma, beta].map(|t| contiguous(t.into_primitive()));
    let (y, stats, extra) = forward(&xp, &gp, &bp);
    let y = match prep {
        OpsKind::Tracked(prep) => prep.finish((xp, gp, bp, stats, kind, relu), y),
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    (y, extra)
}

impl<C: CheckpointStrategy> KernelOps for Ad<C> {
    fn heetr_max_pool2d(
        x: FloatTensor<Self>,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self> {
        let prep = PoolBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        let xp = contiguous(x.into_primitive());
        let (y, idx) = pool_forward(&xp, (k, stride, pad));
        match prep {
            OpsKind::Tracked(prep) => prep.finish((xp.shape(), Arc::new(idx)), y),
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }

    fn heetr_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        pad: usize,
    ) -> FloatTensor<Self> {
        let prep = ConvBackward
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful();
        let (xp, wp) = (
            contiguous(x.into_primitive()),
            contiguous(weight.into_primitive()),
        );
        let y = conv_forward(&xp, &wp, stride, pad);
        match prep {
            OpsKind::Tracked(prep) => prep.finish((xp, wp, stride, pad), y),
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }

    fn heetr_group_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        eps: f64,
        relu: bool,
    ) -> FloatTensor<Self> {
        let kind = NormKind::Group(groups);
        tracked_norm::<C, _>([x, gamma, beta], kind, relu, |x, g, b| {
            let (y, stats) = group_norm_forward(x, g, b, (groups, eps, relu));
            (y, stats, ())
        })
        .0
    }

    fn heetr_batch_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
        relu: bool,
    ) -> BatchNormOut<Self> {
        let (y, (mean, var)) =
            tracked_norm::<C, _>([x, gamma, beta], NormKind::Batch, relu, |x, g, b| {
                let (y, stats, mean, var) = batch_norm_forward(x, g, b, (eps, relu));
                (y, stats, (mean, var))
            });
        // The statistics leave the graph (burn detaches them too): plain tensors on y's device.
        let dev = y.device();
        BatchNormOut {
            y,
            mean: Self::float_from_data(mean.into_data(), &dev),
            var: Self::float_from_data(var.into_data(), &dev),
        }
    }
}
