//! Conv probe on raw slices at the paper encoder's shapes (ResNet-18 on 76x76 crops, 62 images:
//! one batch-2 training step): forward, input gradient and weight gradient, each by the path
//! `kernels::conv` takes on this CPU and by the im2col path, alternating in one process, best of
//! `reps`; GFLOP/s.
//! `cargo run --release -p heetr-kernels --example conv_probe -- [images=62] [reps=5]`

use std::hint::black_box;
use std::time::Instant;

use heetr_kernels::conv;
use heetr_kernels::conv_layout::ConvShape;

fn secs(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

fn data(len: usize, mul: usize) -> Vec<f32> {
    (0..len)
        .map(|i| ((i * mul) % 1000) as f32 / 1000.0 - 0.5)
        .collect()
}

fn main() {
    heetr_kernels::retain_freed_memory();
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("arguments: [images] [reps]"))
        .collect();
    let n = args.first().copied().unwrap_or(62);
    let reps = args.get(1).copied().unwrap_or(5);
    // (name, c, h, o, k, stride, pad)
    let layers = [
        ("stem 7x7/2 3->64", 3, 76, 64, 7, 2, 3),
        ("l1 3x3 64", 64, 19, 64, 3, 1, 1),
        ("l2a 3x3/2 64->128", 64, 19, 128, 3, 2, 1),
        ("l2 3x3 128", 128, 10, 128, 3, 1, 1),
        ("l3a 3x3/2 128->256", 128, 10, 256, 3, 2, 1),
        ("l3 3x3 256", 256, 5, 256, 3, 1, 1),
        ("l4a 3x3/2 256->512", 256, 5, 512, 3, 2, 1),
        ("l4 3x3 512", 512, 3, 512, 3, 1, 1),
    ];
    println!("| layer | fwd ms | im2col fwd ms | dX ms | im2col dX ms | dW ms | im2col dW ms | fwd GFLOP/s | im2col fwd GFLOP/s |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, c, h, o, k, stride, pad) in layers {
        let s = ConvShape {
            n,
            c,
            h,
            w: h,
            o,
            k,
            stride,
            pad,
        };
        let (ho, wo) = s.out_hw();
        let x = data(n * c * h * h, 7919);
        let w = data(o * c * k * k, 104729);
        let dy = data(n * o * ho * wo, 31);
        let runs: [&dyn Fn(); 6] = [
            &|| drop(black_box(conv::forward(&x, &w, &s))),
            &|| drop(black_box(conv::forward_im2col(&x, &w, &s))),
            &|| drop(black_box(conv::backward(&x, &w, &dy, &s, true, false))),
            &|| {
                drop(black_box(conv::backward_im2col(
                    &x, &w, &dy, &s, true, false,
                )))
            },
            &|| drop(black_box(conv::backward(&x, &w, &dy, &s, false, true))),
            &|| {
                drop(black_box(conv::backward_im2col(
                    &x, &w, &dy, &s, false, true,
                )))
            },
        ];
        let mut best = [f64::INFINITY; 6];
        for _ in 0..reps {
            for (b, run) in best.iter_mut().zip(&runs) {
                *b = b.min(secs(run));
            }
        }
        let gflops = |t: f64| 2.0 * (n * o * ho * wo * c * k * k) as f64 / t / 1e9;
        let ms: Vec<String> = best.iter().map(|t| format!("{:.1}", t * 1e3)).collect();
        println!(
            "| {name} | {} | {:.0} | {:.0} |",
            ms.join(" | "),
            gflops(best[0]),
            gflops(best[1])
        );
    }
}
