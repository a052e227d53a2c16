//! Compute paths of our own beside burn's ops: the same maths, faster on the CPU backend for the
//! shapes the encoders have, each behind a process-wide A/B switch so benchmarks can compare it
//! with burn's op. Kept apart from the model definitions so that a burn release that is fast
//! enough replaces them by deleting this module.

use std::sync::atomic::{AtomicBool, Ordering};

use burn::tensor::Tensor;

/// Output maps of at most this many pixels use [`conv2d_gemm`] (measured 1.7-1.9x faster there
/// on burn-flex, fwd+bwd; slower above ~25 pixels; `examples/conv_probe.rs`). The small
/// encoder's 3x3 image layer (no input gradient) uses it too (1.3-1.45x). Same maths, same
/// parameters: only the compute path differs.
pub const GEMM_CONV_MAX_PIXELS: usize = 9;

static GEMM_CONV: AtomicBool = AtomicBool::new(true);

/// Turns the [`conv2d_gemm`] path on or off process-wide (for A/B benchmarks; on by default).
pub fn set_gemm_conv(enabled: bool) {
    GEMM_CONV.store(enabled, Ordering::Relaxed);
}

/// Whether [`set_gemm_conv`] left the GEMM path on.
pub fn gemm_conv_enabled() -> bool {
    GEMM_CONV.load(Ordering::Relaxed)
}

/// Convolution as one batch-folded GEMM: `k*k` strided slices of the padded input form the
/// im2col matrix `[B*Ho*Wo, C*k*k]`, multiplied once by the `[C*k*k, O]` weight. burn-flex runs
/// convs per image with the weight re-packed each time, which is slow when Ho*Wo is small (the
/// deep ResNet layers); this path is differentiable through plain slices and one matmul.
pub fn conv2d_gemm(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    stride: usize,
    pad: usize,
) -> Tensor<4> {
    use burn::tensor::ops::PadMode;
    use burn::tensor::Slice;
    let [b, c, h, w] = x.dims();
    let [o, _, k, _] = weight.dims();
    let ho = (h + 2 * pad - k) / stride + 1;
    let wo = (w + 2 * pad - k) / stride + 1;
    let xp = if pad > 0 {
        x.pad((pad, pad, pad, pad), PadMode::Constant(0.0))
    } else {
        x
    };
    let y = if k == 1 && stride == 1 {
        xp.permute([0, 2, 3, 1]).reshape([b * ho * wo, c])
    } else {
        let mut cols = Vec::with_capacity(k * k);
        for dy in 0..k {
            for dx in 0..k {
                let sy = Slice::new(
                    dy as isize,
                    Some((dy + stride * (ho - 1) + 1) as isize),
                    stride as isize,
                );
                let sx = Slice::new(
                    dx as isize,
                    Some((dx + stride * (wo - 1) + 1) as isize),
                    stride as isize,
                );
                cols.push(xp.clone().slice([Slice::full(), Slice::full(), sy, sx]));
            }
        }
        // [B, C, k*k, Ho, Wo] -> [B, Ho, Wo, C, k*k]: row = output pixel, column = (c, ky, kx),
        // the order of the weight's flattened [C, k, k].
        Tensor::stack::<5>(cols, 2)
            .permute([0, 3, 4, 1, 2])
            .reshape([b * ho * wo, c * k * k])
    };
    let mut y = y.matmul(weight.reshape([o, c * k * k]).transpose());
    if let Some(bias) = bias {
        y = y + bias.reshape([1, o]);
    }
    y.reshape([b, ho, wo, o]).permute([0, 3, 1, 2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    #[test]
    fn gemm_conv_equals_burn_conv() {
        use burn::tensor::module::conv2d;
        use burn::tensor::ops::ConvOptions;
        use burn::tensor::Distribution;
        let dev = Device::flex();
        for (c, o, hw, k, s, p) in [
            (3, 4, 7, 3, 1, 1),
            (4, 5, 6, 3, 2, 1),
            (4, 6, 5, 1, 2, 0),
            (2, 3, 9, 7, 2, 3),
        ] {
            let x = Tensor::<4>::random([2, c, hw, hw], Distribution::Normal(0.0, 1.0), &dev);
            let w = Tensor::<4>::random([o, c, k, k], Distribution::Normal(0.0, 1.0), &dev);
            let bias = Tensor::<1>::random([o], Distribution::Normal(0.0, 1.0), &dev);
            let a = conv2d(
                x.clone(),
                w.clone(),
                Some(bias.clone()),
                ConvOptions::new([s, s], [p, p], [1, 1], 1),
            );
            let b = conv2d_gemm(x, w, Some(bias), s, p);
            assert_eq!(a.dims(), b.dims());
            let d: f32 = (a - b).abs().max().into_scalar();
            assert!(d < 1e-4, "{d}");
        }
    }
}
