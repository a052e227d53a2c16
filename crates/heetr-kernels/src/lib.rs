//! heetr-kernels: HEETR's CPU kernels for what the image encoder spends its time on: conv2d
//! forward and both backward passes as batch-folded GEMMs ([`conv`]; on x86-64 with AVX2 an
//! implicit GEMM that never builds the im2col matrix, [`conv_avx2`]; the geometry both share,
//! [`conv_layout`]), GroupNorm and BatchNorm fused with the ReLU that follows them, forward and
//! backward ([`norm`]), max-pool ([`pool`]). They run behind burn's backend extension point
//! ([`backend`]: a `Flex` forward, an `Autodiff<Flex>` forward with its own backward), on NCHW
//! buffers (no layout conversion per call). Dropout masks come from the model's own
//! counter-based stream ([`dropout`]), not from burn-flex's process-wide RNG.
//!
//! The model (heetr-core) calls [`conv2d`], [`group_norm`], [`batch_norm`], [`max_pool2d`] and
//! [`dropout()`] on any device; each takes these kernels on a CPU (`flex`) f32 tensor while
//! [`set_kernels`] leaves them on, and burn's own op otherwise (GPU devices, other dtypes, A/B
//! benchmarks). Same maths, same parameters, same checkpoints: a burn release that is fast
//! enough replaces them by deleting this crate's calls. The crate knows nothing of the model's
//! meaning: it sees layers and tensors.

pub mod alloc;
pub mod backend;
pub mod conv;
#[cfg(target_arch = "x86_64")]
pub mod conv_avx2;
pub mod conv_layout;
pub mod dropout;
pub mod norm;
pub mod pool;

pub use alloc::retain_freed_memory;
pub use dropout::DropoutRng;

use std::sync::atomic::{AtomicBool, Ordering};

use burn::backend::{DType, Dispatch, DispatchDevice};
use burn::nn::conv::Conv2d;
use burn::nn::pool::MaxPool2d;
use burn::nn::{BatchNorm, Dropout, GroupNorm, PaddingConfig2d};
use burn::tensor::activation::relu as relu_op;
use burn::tensor::{Tensor, TensorData};

use backend::KernelOps;

static KERNELS: AtomicBool = AtomicBool::new(true);

/// Turns HEETR's kernels on or off process-wide (off: burn's ops everywhere, for A/B
/// benchmarks and as the reference in tests; on by default).
pub fn set_kernels(enabled: bool) {
    KERNELS.store(enabled, Ordering::Relaxed);
}

/// Whether [`set_kernels`] left the kernels on.
pub fn kernels_enabled() -> bool {
    KERNELS.load(Ordering::Relaxed)
}

/// An `HEETR_KERNELS` value other than `heetr` or `burn`.
#[derive(Debug, thiserror::Error)]
#[error("HEETR_KERNELS={0}: expected `heetr` (the default) or `burn`")]
pub struct UnknownKernels(pub String);

/// Applies `HEETR_KERNELS` (`heetr`, the default, or `burn`: burn's own ops, the A/B of the
/// kernels) to [`set_kernels`]; any other value is an error naming the variable and its values.
pub fn set_kernels_from_env() -> Result<(), UnknownKernels> {
    match std::env::var("HEETR_KERNELS").as_deref() {
        Err(_) | Ok("heetr") => set_kernels(true),
        Ok("burn") => set_kernels(false),
        Ok(other) => return Err(UnknownKernels(other.to_string())),
    }
    Ok(())
}

/// The kernels serve `x` when they are on and `x` is an f32 tensor on the CPU backend.
fn serves<const D: usize>(x: &Tensor<D>) -> bool {
    kernels_enabled()
        && x.dtype() == DType::F32
        && matches!(x.device().inner().as_dispatch(), DispatchDevice::Flex(_))
}

/// ReLU when `relu`: what follows a norm when no kernel fuses it.
pub fn maybe_relu(x: Tensor<4>, relu: bool) -> Tensor<4> {
    if relu {
        relu_op(x)
    } else {
        x
    }
}

/// The padding on all four sides, when it is the same everywhere.
fn uniform_pad(p: &PaddingConfig2d) -> Option<usize> {
    match *p {
        PaddingConfig2d::Valid => Some(0),
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => Some(t),
        _ => None,
    }
}

/// `conv.forward(x)`: the kernel serves square kernels with one stride and one padding on both
/// axes, no dilation or groups (every conv of the encoders); burn's op serves the rest.
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let weight = conv.weight.val();
    let [_, _, k, k2] = weight.dims();
    let (stride, pad) = (conv.stride[0], uniform_pad(&conv.padding));
    let plain = k == k2
        && conv.stride[1] == stride
        && conv.dilation == [1, 1]
        && conv.groups == 1
        && pad.is_some();
    if !(plain && serves(&x)) {
        return conv.forward(x);
    }
    let pad = pad.unwrap_or(0);
    let y = Tensor::<4>::from_dispatch(<Dispatch as KernelOps>::heetr_conv2d(
        x.into_dispatch(),
        weight.into_dispatch(),
        stride,
        pad,
    ));
    match &conv.bias {
        Some(b) => {
            let o = b.dims()[0];
            y + b.val().reshape([1, o, 1, 1])
        }
        None => y,
    }
}

/// `drop.forward(x)` (same rule for when it is active), its mask from `rng` instead of the
/// process-wide RNG of burn-flex, which burn's op still uses off the kernels.
pub fn dropout<const D: usize>(drop: &Dropout, x: Tensor<D>, rng: &DropoutRng) -> Tensor<D> {
    if !drop.training.is_enabled() || !x.device().is_autodiff() || drop.prob == 0.0 {
        return x;
    }
    if !serves(&x) {
        return drop.forward(x);
    }
    let shape = x.shape();
    let m = dropout::mask(shape.num_elements(), drop.prob, rng.next_key());
    let m = Tensor::<D>::from_data(TensorData::new(m, shape), &x.device());
    x * m
}

/// `pool.forward(x)`: the kernel serves square windows with one stride and one padding, no
/// dilation, floor mode (the ResNet stem's pool); burn's op serves the rest.
pub fn max_pool2d(pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    let [k, k2] = pool.kernel_size;
    let pad = uniform_pad(&pool.padding);
    let plain = k == k2
        && pool.stride[0] == pool.stride[1]
        && pool.dilation == [1, 1]
        && !pool.ceil_mode
        && pad.is_some_and(|p| 2 * p <= k);
    if !(plain && serves(&x)) {
        return pool.forward(x);
    }
    Tensor::from_dispatch(<Dispatch as KernelOps>::heetr_max_pool2d(
        x.into_dispatch(),
        k,
        pool.stride[0],
        pad.unwrap_or(0),
    ))
}

/// `gn(x)`, then ReLU when `relu`.
pub fn group_norm(gn: &GroupNorm, x: Tensor<4>, relu: bool) -> Tensor<4> {
    let (Some(gamma), Some(beta), true) = (&gn.gamma, &gn.beta, serves(&x)) else {
        return maybe_relu(gn.forward(x), relu);
    };
    Tensor::from_dispatch(<Dispatch as KernelOps>::heetr_group_norm(
        x.into_dispatch(),
        gamma.val().into_dispatch(),
        beta.val().into_dispatch(),
        gn.num_groups,
        gn.epsilon,
        relu,
    ))
}

/// `bn(x)` on its running statistics (evaluation, or `train = false` on an autodiff device),
/// then ReLU when `relu`.
pub fn batch_norm_running(bn: &BatchNorm, x: Tensor<4>, relu: bool) -> Tensor<4> {
    let dev = x.device();
    let mean = bn.running_mean.value_sync().to_device(&dev);
    let var = bn.running_var.value_sync().to_device(&dev);
    if !serves(&x) {
        let y = burn::tensor::module::batch_norm(
            x,
            bn.gamma.val(),
            bn.beta.val(),
            mean,
            var,
            bn.epsilon,
        );
        return maybe_relu(y, relu);
    }
    let scale = bn.gamma.val() * var.add_scalar(bn.epsilon).sqrt().recip();
    let shift = bn.beta.val() - mean * scale.clone();
    Tensor::from_dispatch(<Dispatch as KernelOps>::heetr_channel_affine(
        x.into_dispatch(),
        scale.into_dispatch(),
        shift.into_dispatch(),
        relu,
    ))
}

/// `bn(x)` as burn's `BatchNorm::forward` decides (batch statistics on an autodiff device when
/// the layer is not frozen, updating the running averages the same way; running statistics
/// otherwise), then ReLU when `relu`.
pub fn batch_norm(bn: &BatchNorm, x: Tensor<4>, relu: bool) -> Tensor<4> {
    if !(x.device().is_autodiff() && bn.training.is_enabled()) {
        return batch_norm_running(bn, x, relu);
    }
    if !serves(&x) {
        return maybe_relu(bn.forward(x), relu);
    }
    let dev = x.device();
    let out = <Dispatch as KernelOps>::heetr_batch_norm(
        x.into_dispatch(),
        bn.gamma.val().into_dispatch(),
        bn.beta.val().into_dispatch(),
        bn.epsilon,
        relu,
    );
    let (mean, var) = (
        Tensor::<1>::from_dispatch(out.mean),
        Tensor::<1>::from_dispatch(out.var),
    );
    let m = bn.momentum;
    let running_mean = bn.running_mean.value_sync().to_device(&dev);
    let running_var = bn.running_var.value_sync().to_device(&dev);
    bn.running_mean.update(
        running_mean
            .mul_scalar(1.0 - m)
            .add(mean.detach().mul_scalar(m))
            .detach(),
    );
    bn.running_var.update(
        running_var
            .mul_scalar(1.0 - m)
            .add(var.detach().mul_scalar(m))
            .detach(),
    );
    Tensor::from_dispatch(out.y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::nn::conv::Conv2dConfig;
    use burn::nn::{BatchNormConfig, GroupNormConfig};
    use burn::tensor::{Device, Distribution};
    use std::sync::Mutex;

    /// The switch is process-wide: tests that flip it run one at a time.
    pub(crate) static SWITCH: Mutex<()> = Mutex::new(());

    fn close(a: Tensor<4>, b: Tensor<4>, what: &str) {
        let scale: f32 = b.clone().abs().max().into_scalar();
        let d: f32 = (a - b).abs().max().into_scalar();
        assert!(
            d <= 1e-4 * scale.max(1.0),
            "{what}: max diff {d} (scale {scale})"
        );
    }

    /// Runs `f` with the kernels on and with burn's ops, returning both results.
    fn both<T>(f: impl Fn() -> T) -> (T, T) {
        let _guard = SWITCH.lock().unwrap_or_else(|e| e.into_inner());
        set_kernels(true);
        let ours = f();
        set_kernels(false);
        let burns = f();
        set_kernels(true);
        (ours, burns)
    }

    #[test]
    fn conv2d_forward_and_gradients_equal_burns() {
        let dev = Device::flex().autodiff();
        // (batch, cin, cout, h, w, k, stride, pad, bias, input grad)
        for (n, c, o, h, w, k, s, p, bias, dx) in [
            (2, 3, 4, 7, 7, 3, 1, 1, false, true),
            (1, 4, 5, 6, 5, 3, 2, 1, true, true),
            (3, 4, 6, 5, 5, 1, 2, 0, false, true),
            (2, 2, 3, 9, 11, 7, 2, 3, false, false),
            (1, 5, 2, 3, 3, 3, 1, 1, true, true),
            (2, 3, 8, 13, 13, 3, 2, 1, false, false),
            // enough output pixels for the implicit GEMM (conv_avx2), stride 1 and 2
            (3, 5, 7, 12, 10, 3, 1, 1, false, true),
            (2, 3, 16, 20, 18, 3, 2, 1, true, true),
        ] {
            let conv = Conv2dConfig::new([c, o], [k, k])
                .with_stride([s, s])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .with_bias(bias)
                .init(&dev);
            let x0 = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let r =
                Tensor::<4>::random(conv.forward(x0.clone()).dims(), Distribution::Default, &dev);
            let ((y, gx, gw), (y0, gx0, gw0)) = both(|| {
                let x = if dx {
                    x0.clone().require_grad()
                } else {
                    x0.clone()
                };
                let y = conv2d(&conv, x.clone());
                let g = (y.clone() * r.clone()).sum().backward();
                (y, x.grad(&g), conv.weight.grad(&g).unwrap())
            });
            let what = format!("conv n{n} c{c} o{o} {h}x{w} k{k} s{s} p{p}");
            close(y, y0, &what);
            close(gw, gw0, &format!("{what} dW"));
            assert_eq!(gx.is_some(), dx);
            if let (Some(a), Some(b)) = (gx, gx0) {
                close(a, b, &format!("{what} dX"));
            }
        }
    }

    #[test]
    fn a_conv_the_kernel_does_not_serve_falls_back_to_burn() {
        let dev = Device::flex();
        let conv = Conv2dConfig::new([4, 4], [3, 3]).with_groups(2).init(&dev);
        let x = Tensor::<4>::random([1, 4, 5, 5], Distribution::Default, &dev);
        close(conv2d(&conv, x.clone()), conv.forward(x), "grouped conv");
    }

    fn affine(g: &mut Param<Tensor<1>>, b: &mut Param<Tensor<1>>, c: usize, dev: &Device) {
        // Non-trivial gamma and beta, so their gradients and the ReLU mask are exercised.
        *g = Param::from_tensor(Tensor::random([c], Distribution::Normal(1.0, 0.5), dev));
        *b = Param::from_tensor(Tensor::random([c], Distribution::Normal(0.0, 0.5), dev));
    }

    #[test]
    fn norms_forward_and_gradients_equal_burns() {
        let dev = Device::flex().autodiff();
        // (batch, channels, h, w, groups (None: BatchNorm), relu)
        for (n, c, h, w, groups, relu) in [
            (2, 8, 5, 7, Some(4), true),
            (1, 6, 3, 3, Some(1), false),
            (3, 4, 1, 1, Some(4), true),
            (1, 16, 9, 9, Some(16), false),
            (2, 8, 5, 7, None, true),
            (1, 3, 4, 4, None, false),
            (5, 6, 1, 1, None, true),
        ] {
            let mut gn = GroupNormConfig::new(groups.unwrap_or(1), c).init(&dev);
            let mut bn = BatchNormConfig::new(c).init(&dev);
            affine(
                gn.gamma.as_mut().unwrap(),
                gn.beta.as_mut().unwrap(),
                c,
                &dev,
            );
            affine(&mut bn.gamma, &mut bn.beta, c, &dev);
            let (gamma0, beta0) = (bn.gamma.val(), bn.beta.val());
            let x0 = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.5, 2.0), &dev);
            let r = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let ((y, gx, gg, gb, rm, rv), (y0, gx0, gg0, gb0, rm0, rv0)) = both(|| {
                // A fresh BatchNorm per run (clones share their running statistics).
                let mut bn = BatchNormConfig::new(c).init(&dev);
                bn.gamma = Param::from_tensor(gamma0.clone());
                bn.beta = Param::from_tensor(beta0.clone());
                let x = x0.clone().require_grad();
                let y = match groups {
                    Some(_) => group_norm(&gn, x.clone(), relu),
                    None => batch_norm(&bn, x.clone(), relu),
                };
                let g = (y.clone() * r.clone()).sum().backward();
                let (gamma, beta) = match groups {
                    Some(_) => (gn.gamma.as_ref().unwrap(), gn.beta.as_ref().unwrap()),
                    None => (&bn.gamma, &bn.beta),
                };
                let (gg, gb) = (gamma.grad(&g).unwrap(), beta.grad(&g).unwrap());
                let stats = |t: Tensor<1>| t.reshape([1, c, 1, 1]);
                let (rm, rv) = (bn.running_mean.value_sync(), bn.running_var.value_sync());
                (
                    y,
                    x.grad(&g).unwrap(),
                    stats(gg),
                    stats(gb),
                    stats(rm),
                    stats(rv),
                )
            });
            let what = format!("n{n} c{c} {h}x{w} groups {groups:?} relu {relu}");
            close(y, y0, &what);
            close(gx, gx0, &format!("{what} dX"));
            close(gg, gg0, &format!("{what} dgamma"));
            close(gb, gb0, &format!("{what} dbeta"));
            close(rm, rm0, &format!("{what} running mean"));
            close(rv, rv0, &format!("{what} running var"));
        }
    }

    #[test]
    fn batchnorm_on_running_statistics_equals_burns() {
        for dev in [Device::flex(), Device::flex().autodiff()] {
            let c = 6;
            let mut bn = BatchNormConfig::new(c).init(&dev);
            affine(&mut bn.gamma, &mut bn.beta, c, &dev);
            bn.running_mean = burn::module::RunningState::new(Tensor::random(
                [c],
                Distribution::Normal(0.0, 1.0),
                &dev,
            ));
            bn.running_var = burn::module::RunningState::new(Tensor::random(
                [c],
                Distribution::Uniform(0.5, 2.0),
                &dev,
            ));
            let x0 = Tensor::<4>::random([2, c, 5, 3], Distribution::Normal(0.0, 2.0), &dev);
            let before = x0.to_data();
            // A fresh input (the kernel writes it in place) and one shared with `x0` (it must not).
            for (relu, fresh) in [(false, false), (true, false), (false, true), (true, true)] {
                let ((y, gx), (y0, gx0)) = both(|| {
                    if !dev.is_autodiff() {
                        let x = if fresh {
                            x0.clone().add_scalar(0.0)
                        } else {
                            x0.clone()
                        };
                        return (batch_norm_running(&bn, x, relu), None);
                    }
                    let x = x0.clone().require_grad();
                    let y = batch_norm_running(&bn, x.clone(), relu);
                    let gx = x.grad(&(y.clone() * y.clone()).sum().backward()).unwrap();
                    (y, Some(gx))
                });
                close(y, y0, &format!("running-stat BN relu {relu} fresh {fresh}"));
                assert_eq!(x0.to_data(), before, "BN wrote into a shared input");
                if let (Some(a), Some(b)) = (gx, gx0) {
                    close(a, b, &format!("running-stat BN relu {relu} dX"));
                }
            }
        }
    }

    #[test]
    fn max_pool_forward_and_gradient_equal_burns() {
        use burn::nn::pool::MaxPool2dConfig;
        // (batch, channels, h, w, window, stride, pad)
        for dev in [Device::flex(), Device::flex().autodiff()] {
            for (n, c, h, w, k, s, p) in [
                (2, 3, 9, 9, 3, 2, 1),
                (1, 2, 7, 6, 3, 2, 1),
                (1, 1, 5, 5, 2, 2, 0),
                (3, 2, 4, 4, 3, 1, 1),
                (1, 4, 1, 1, 1, 1, 0),
            ] {
                let pool = MaxPool2dConfig::new([k, k])
                    .with_strides([s, s])
                    .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                    .init();
                let x0 = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.0, 1.0), &dev);
                let r = Tensor::<4>::random(
                    pool.forward(x0.clone()).dims(),
                    Distribution::Default,
                    &dev,
                );
                let ((y, gx), (y0, gx0)) = both(|| {
                    if !dev.is_autodiff() {
                        // inference: the values alone (pool::forward_values)
                        return (max_pool2d(&pool, x0.clone()), None);
                    }
                    let x = x0.clone().require_grad();
                    let y = max_pool2d(&pool, x.clone());
                    let g = (y.clone() * r.clone()).sum().backward();
                    (y, Some(x.grad(&g).unwrap()))
                });
                let what = format!("pool n{n} c{c} {h}x{w} k{k} s{s} p{p} on {dev:?}");
                close(y, y0, &what);
                if let (Some(gx), Some(gx0)) = (gx, gx0) {
                    close(gx, gx0, &format!("{what} dX"));
                }
            }
        }
    }
}
