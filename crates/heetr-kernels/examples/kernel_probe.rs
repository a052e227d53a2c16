//! Per-op probe: HEETR's CPU kernels (`heetr_kernels`) against burn's ops at the encoders'
//! layer shapes, forward + backward on an autodiff device, the two interleaved, best of `reps`;
//! and the largest difference of outputs and gradients between them.
//! `cargo run --release -p heetr-kernels --example kernel_probe -- [paper_batch=62] [small_batch=496] [reps=3]`

use std::time::Instant;

use burn::nn::conv::Conv2dConfig;
use burn::nn::{BatchNormConfig, GroupNormConfig, PaddingConfig2d};
use burn::tensor::{Device, Distribution, Tensor};

/// One layer: its name, a closure running forward + backward, returning (output, grads).
type Run = Box<dyn Fn(Tensor<4>) -> (Tensor<4>, Vec<Tensor<4>>)>;

fn conv(cin: usize, cout: usize, k: usize, s: usize, p: usize, image: bool, dev: &Device) -> Run {
    let c = Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([s, s])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(false)
        .init(dev);
    Box::new(move |x| {
        let x = if image { x } else { x.require_grad() };
        let y = heetr_kernels::conv2d(&c, x.clone());
        let g = (y.clone() * y.clone()).sum().backward();
        let mut grads = vec![c.weight.grad(&g).unwrap()];
        if !image {
            grads.push(x.grad(&g).unwrap());
        }
        (y, grads)
    })
}

fn norm(c: usize, groups: Option<usize>, dev: &Device) -> Run {
    let gn = groups.map(|g| GroupNormConfig::new(g, c).init(dev));
    let bn = BatchNormConfig::new(c).init(dev);
    Box::new(move |x| {
        let x = x.require_grad();
        let y = match &gn {
            Some(gn) => heetr_kernels::group_norm(gn, x.clone(), true),
            None => heetr_kernels::batch_norm(&bn, x.clone(), true),
        };
        let g = (y.clone() * y.clone()).sum().backward();
        (y, vec![x.grad(&g).unwrap()])
    })
}

fn pool() -> Run {
    let p = burn::nn::pool::MaxPool2dConfig::new([3, 3])
        .with_strides([2, 2])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init();
    Box::new(move |x| {
        let x = x.require_grad();
        let y = heetr_kernels::max_pool2d(&p, x.clone());
        let g = (y.clone() * y.clone()).sum().backward();
        (y, vec![x.grad(&g).unwrap()])
    })
}

fn max_diff(a: &Tensor<4>, b: &Tensor<4>) -> f32 {
    (a.clone() - b.clone()).abs().max().into_scalar()
}

fn main() {
    heetr_kernels::retain_freed_memory();
    let arg = |i: usize, d: usize| std::env::args().nth(i).map_or(d, |s| s.parse().unwrap());
    let (pb, sb, reps) = (arg(1, 62), arg(2, 496), arg(3, 3));
    let dev = Device::flex().autodiff();
    // (name, batch, input [c, hw], run); `*`: the image layer (no input gradient).
    let layers: Vec<(&str, usize, [usize; 2], Run)> = vec![
        (
            "stem 7x7/2 3->64*",
            pb,
            [3, 76],
            conv(3, 64, 7, 2, 3, true, &dev),
        ),
        ("BN+ReLU 64x38x38", pb, [64, 38], norm(64, None, &dev)),
        ("maxpool 3x3/2 64x38x38", pb, [64, 38], pool()),
        (
            "l1 3x3 64",
            pb,
            [64, 19],
            conv(64, 64, 3, 1, 1, false, &dev),
        ),
        ("BN+ReLU 64x19x19", pb, [64, 19], norm(64, None, &dev)),
        (
            "l2a 3x3/2 64->128",
            pb,
            [64, 19],
            conv(64, 128, 3, 2, 1, false, &dev),
        ),
        (
            "l2ds 1x1/2 64->128",
            pb,
            [64, 19],
            conv(64, 128, 1, 2, 0, false, &dev),
        ),
        (
            "l2 3x3 128",
            pb,
            [128, 10],
            conv(128, 128, 3, 1, 1, false, &dev),
        ),
        (
            "l3 3x3 256",
            pb,
            [256, 5],
            conv(256, 256, 3, 1, 1, false, &dev),
        ),
        (
            "l4 3x3 512",
            pb,
            [512, 3],
            conv(512, 512, 3, 1, 1, false, &dev),
        ),
        (
            "l4ds 1x1/2 256->512",
            pb,
            [256, 5],
            conv(256, 512, 1, 2, 0, false, &dev),
        ),
        (
            "small1 3x3/2 3->32*",
            sb,
            [3, 64],
            conv(3, 32, 3, 2, 1, true, &dev),
        ),
        ("GN16+ReLU 32x32x32", sb, [32, 32], norm(32, Some(16), &dev)),
        (
            "small2 3x3/2 32->64",
            sb,
            [32, 32],
            conv(32, 64, 3, 2, 1, false, &dev),
        ),
        ("GN16+ReLU 64x16x16", sb, [64, 16], norm(64, Some(16), &dev)),
        (
            "small3 3x3/2 64->64",
            sb,
            [64, 16],
            conv(64, 64, 3, 2, 1, false, &dev),
        ),
    ];
    println!("| layer (fwd+bwd) | batch | burn ms | heetr ms | speedup | max diff (out, grads) |");
    println!("|---|---|---|---|---|---|");
    for (name, b, [c, hw], run) in layers {
        let x = Tensor::<4>::random([b, c, hw, hw], Distribution::Normal(0.0, 1.0), &dev);
        let mut best = [f64::MAX; 2];
        let mut outs = Vec::new();
        for rep in 0..reps {
            for (i, on) in [false, true].into_iter().enumerate() {
                heetr_kernels::set_kernels(on);
                let t0 = Instant::now();
                let (y, grads) = run(x.clone());
                for g in &grads {
                    let _ = g.clone().into_data(); // wait for the values
                }
                best[i] = best[i].min(t0.elapsed().as_secs_f64());
                if rep == 0 {
                    outs.push((y, grads));
                }
            }
        }
        let (a, b2) = (&outs[0], &outs[1]);
        let dg =
            a.1.iter()
                .zip(&b2.1)
                .map(|(p, q)| max_diff(p, q))
                .fold(0f32, f32::max);
        println!(
            "| {name} | {b} | {:.1} | {:.1} | {:.2}x | {:.1e}, {:.1e} |",
            1e3 * best[0],
            1e3 * best[1],
            best[0] / best[1],
            max_diff(&a.0, &b2.0),
            dg
        );
    }
}
