//! Profiling probe: burn's conv2d vs the batch-folded GEMM conv (`kernels::conv2d_gemm`) at the
//! ResNet-18 layer shapes, forward + backward, and their max difference.
//! `cargo run --release -p heetr-core --example conv_probe -- [batch]`

use std::time::Instant;

use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Distribution, Tensor};
use heetr_core::kernels::conv2d_gemm;
use heetr_core::Device;

fn main() {
    let b: usize = std::env::args().nth(1).map_or(62, |s| s.parse().unwrap());
    let dev = Device::flex().autodiff();
    // (name, cin, cout, input hw, k, stride, pad)
    let layers = [
        ("stem 7x7/2*", 3, 64, 76, 7, 2, 3),
        ("small1 3x3/2*", 3, 32, 64, 3, 2, 1),
        ("small2 3x3/2", 32, 64, 32, 3, 2, 1),
        ("small3 3x3/2", 64, 64, 16, 3, 2, 1),
        ("l1 3x3 64", 64, 64, 19, 3, 1, 1),
        ("l2a 3x3/2", 64, 128, 19, 3, 2, 1),
        ("l2 3x3 128", 128, 128, 10, 3, 1, 1),
        ("l3 3x3 256", 256, 256, 5, 3, 1, 1),
        ("l4 3x3 512", 512, 512, 3, 3, 1, 1),
        ("l4ds 1x1/2", 256, 512, 5, 1, 2, 0),
    ];
    for (name, cin, cout, hw, k, s, p) in layers {
        // `*`: the image layer, whose input needs no gradient.
        let first = name.ends_with('*');
        let mut x = Tensor::<4>::random([b, cin, hw, hw], Distribution::Normal(0.0, 1.0), &dev);
        if !first {
            x = x.require_grad();
        }
        let w = Tensor::<4>::random([cout, cin, k, k], Distribution::Normal(0.0, 0.05), &dev)
            .require_grad();
        let mut best = [f64::MAX; 2];
        let mut diff = 0f32;
        for rep in 0..3 {
            for (i, gemm) in [false, true].into_iter().enumerate() {
                let t0 = Instant::now();
                let y = if gemm {
                    conv2d_gemm(x.clone(), w.clone(), None, s, p)
                } else {
                    conv2d(
                        x.clone(),
                        w.clone(),
                        None,
                        ConvOptions::new([s, s], [p, p], [1, 1], 1),
                    )
                };
                let g = y.clone().sum().backward();
                let _ = w.grad(&g).unwrap().into_data();
                if !first {
                    let _ = x.grad(&g).unwrap().into_data();
                }
                best[i] = best[i].min(t0.elapsed().as_secs_f64());
                if rep == 0 && gemm {
                    let y0 = conv2d(
                        x.clone(),
                        w.clone(),
                        None,
                        ConvOptions::new([s, s], [p, p], [1, 1], 1),
                    );
                    diff = (y - y0).abs().max().into_scalar();
                }
            }
        }
        println!(
            "{name:12} burn conv {:7.1} ms   gemm conv {:7.1} ms   speedup {:.2}x   max|diff| {diff:.2e}",
            1e3 * best[0],
            1e3 * best[1],
            best[0] / best[1]
        );
    }
}
