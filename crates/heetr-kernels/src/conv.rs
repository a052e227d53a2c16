//! 2-D convolution on NCHW `f32` slices as batch-folded GEMMs: forward `Y = W · cols(x)`,
//! weight gradient `dW = dY · cols(x)ᵀ`, input gradient `col2im(Wᵀ · dY)`, or at stride 1 the
//! convolution of `dY` with the flipped weight. Where the CPU has AVX2 and FMA and the batch has
//! enough output pixels, the forward (and so the stride-1 input gradient) and the weight gradient
//! run as implicit GEMMs ([`crate::conv_avx2`]); elsewhere, one `gemm`-crate GEMM per chunk of
//! images (as many as keep the im2col matrix under [`COLS_LIMIT`]), so the weight is packed once
//! per chunk instead of once per image (burn-flex's per-image loop). No layout conversion:
//! inputs and outputs stay NCHW.

use gemm::Parallelism;
use rayon::prelude::*;

use crate::conv_layout::{pad_into, taps, with_scratch, ConvShape};

/// Most floats one im2col matrix may hold (4 MiB, an eighth of this machine's shared 32 MiB L3):
/// larger batches go in chunks of images. 1 Mi floats against 8 Mi on the paper model's step,
/// paired over 3 rounds: +24 %, +9 %, -3 % (docs/BENCHMARKS.md).
pub const COLS_LIMIT: usize = 1 << 20;

/// Threads for a GEMM of this size: small ones run on the calling thread (burn-flex's rule).
fn parallelism(m: usize, n: usize, k: usize) -> Parallelism {
    if m * n * k >= 192 * 192 * 192 && rayon::current_num_threads() > 1 {
        Parallelism::Rayon(0)
    } else {
        Parallelism::None
    }
}

/// `dst[m, n] (= dst * acc) + a · b` for row-major matrices given by their row and column
/// strides (a transpose is a swap of strides).
#[allow(clippy::too_many_arguments)]
fn matmul(
    dst: &mut [f32],
    (m, n, kd): (usize, usize, usize),
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    accumulate: bool,
) {
    assert!(dst.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    assert!(kd == 0 || (m - 1) * a_rs + (kd - 1) * a_cs < a.len());
    assert!(kd == 0 || (kd - 1) * b_rs + (n - 1) * b_cs < b.len());
    // SAFETY: the asserts above keep every index the GEMM reads or writes inside the slices;
    // dst does not alias a or b (distinct borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            kd,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism(m, n, kd),
        );
    }
}

/// im2col of images `b0..b0+nb`: `cols[(c, ky, kx), (b, oy, ox)]`, zero outside the image.
/// `xp` is scratch for the padded images (unused without padding).
fn im2col(x: &[f32], s: &ConvShape, b0: usize, nb: usize, cols: &mut [f32], xp: &mut [f32]) {
    let (ho, wo) = s.out_hw();
    let (hp, wp, base) = taps(s);
    let (hw_out, k) = (ho * wo, s.k);
    let src: &[f32] = if s.pad > 0 {
        pad_into(x, s, b0, nb, xp);
        xp
    } else {
        &x[b0 * s.c * hp * wp..]
    };
    let row = nb * hw_out;
    cols[..s.kdim() * row]
        .par_chunks_mut(row)
        .enumerate()
        .for_each(|(r, dst)| {
            let (ci, ky, kx) = (r / (k * k), (r / k) % k, r % k);
            let off = ky * wp + kx;
            for b in 0..nb {
                let plane = &src[(b * s.c + ci) * hp * wp + off..];
                for (d, &i) in dst[b * hw_out..][..hw_out].iter_mut().zip(&base) {
                    *d = plane[i];
                }
            }
        });
}

/// Adds `dcols` (im2col layout of images `b0..b0+nb`) back into `dx`'s planes: each plane
/// (parallel) is accumulated padded in a per-task buffer, then cropped into `dx`.
fn col2im(dcols: &[f32], s: &ConvShape, b0: usize, nb: usize, dx: &mut [f32]) {
    let (ho, wo) = s.out_hw();
    let (hp, wp, base) = taps(s);
    let (hw_in, hw_out, k, p) = (s.h * s.w, ho * wo, s.k, s.pad);
    let row = nb * hw_out;
    dx[b0 * s.c * hw_in..(b0 + nb) * s.c * hw_in]
        .par_chunks_mut(hw_in)
        .enumerate()
        .for_each_init(
            || vec![0f32; hp * wp],
            |acc, (i, plane)| {
                let (b, ci) = (i / s.c, i % s.c);
                acc.fill(0.0);
                for tap in 0..k * k {
                    let g = &dcols[(ci * k * k + tap) * row + b * hw_out..][..hw_out];
                    let dst = &mut acc[(tap / k) * wp + tap % k..];
                    for (&v, &j) in g.iter().zip(&base) {
                        dst[j] += v;
                    }
                }
                for y in 0..s.h {
                    plane[y * s.w..][..s.w].copy_from_slice(&acc[(y + p) * wp + p..][..s.w]);
                }
            },
        );
}

/// NCHW images `b0..b0+nb` of `y` -> the GEMM layout `[O, nb*HW]`.
fn to_gemm_layout(y: &[f32], s: &ConvShape, b0: usize, nb: usize, out: &mut [f32]) {
    let (ho, wo) = s.out_hw();
    let (hw, row) = (ho * wo, nb * ho * wo);
    out[..s.o * row]
        .par_chunks_mut(row)
        .enumerate()
        .for_each(|(o, dst)| {
            for b in 0..nb {
                dst[b * hw..][..hw].copy_from_slice(&y[((b0 + b) * s.o + o) * hw..][..hw]);
            }
        });
}

/// The GEMM layout `[O, nb*HW]` -> NCHW images `b0..b0+nb` of `y`.
fn from_gemm_layout(g: &[f32], s: &ConvShape, b0: usize, nb: usize, y: &mut [f32]) {
    let (ho, wo) = s.out_hw();
    let (hw, row) = (ho * wo, nb * ho * wo);
    y[b0 * s.o * hw..(b0 + nb) * s.o * hw]
        .par_chunks_mut(hw)
        .enumerate()
        .for_each(|(i, dst)| {
            let (b, o) = (i / s.o, i % s.o);
            dst.copy_from_slice(&g[o * row + b * hw..][..hw]);
        });
}

/// Forward: `x` `[n, c, h, w]`, `weight` `[o, c, k, k]` -> `[n, o, ho, wo]`.
/// Runs the implicit GEMM of [`crate::conv_avx2`] where the CPU has AVX2 and FMA and the batch
/// has enough output pixels, the im2col path otherwise.
pub fn forward(x: &[f32], weight: &[f32], s: &ConvShape) -> Vec<f32> {
    #[cfg(target_arch = "x86_64")]
    if fast_forward(s) {
        return crate::conv_avx2::forward(x, weight, s);
    }
    forward_im2col(x, weight, s)
}

/// Forward through an im2col matrix and the `gemm` crate (any CPU).
pub fn forward_im2col(x: &[f32], weight: &[f32], s: &ConvShape) -> Vec<f32> {
    forward_chunked(x, weight, s, s.chunk(COLS_LIMIT))
}

fn forward_chunked(x: &[f32], weight: &[f32], s: &ConvShape, chunk: usize) -> Vec<f32> {
    let (ho, wo) = s.out_hw();
    let (hw, kd) = (ho * wo, s.kdim());
    let mut y = vec![0f32; s.n * s.o * hw];
    let padded = chunk * s.c * (s.h + 2 * s.pad) * (s.w + 2 * s.pad);
    with_scratch(
        [kd * chunk * hw, s.o * chunk * hw, padded],
        |[cols, tmp, xp]| {
            for b0 in (0..s.n).step_by(chunk) {
                let nb = chunk.min(s.n - b0);
                im2col(x, s, b0, nb, cols, xp);
                let cols_n = nb * hw;
                matmul(
                    tmp,
                    (s.o, cols_n, kd),
                    weight,
                    (kd, 1),
                    cols,
                    (cols_n, 1),
                    false,
                );
                from_gemm_layout(tmp, s, b0, nb, &mut y);
            }
        },
    );
    y
}

/// Gradients `(dx, dweight)` from the output gradient `dy`; `dx` only when `need_dx` (the image
/// layer needs none), `dweight` only when `need_dw`.
pub fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    s: &ConvShape,
    need_dx: bool,
    need_dw: bool,
) -> Grads {
    // dX as a convolution of dY, and dW, by the implicit GEMM where it runs.
    let dx_conv = transposed(s).filter(|t| need_dx && fast_forward(t));
    let dw_fast = need_dw.then(|| fast_weight_grad(x, dy, s)).flatten();
    let slow = (need_dx && dx_conv.is_none(), need_dw && dw_fast.is_none());
    let (dx, dw) = if slow.0 || slow.1 {
        backward_chunked(x, weight, dy, s, slow, s.chunk(COLS_LIMIT))
    } else {
        (None, None)
    };
    let dx = dx.or_else(|| dx_conv.map(|t| forward(dy, &flipped(weight, s), &t)));
    (dx, dw.or(dw_fast))
}

/// dW by [`crate::conv_avx2`] when [`forward`] would take it for this shape.
fn fast_weight_grad(x: &[f32], dy: &[f32], s: &ConvShape) -> Option<Vec<f32>> {
    #[cfg(target_arch = "x86_64")]
    if fast_forward(s) {
        return Some(crate::conv_avx2::backward_weight(x, dy, s));
    }
    let _ = (x, dy, s);
    None
}

/// Gradients through im2col/col2im and the `gemm` crate (any CPU).
pub fn backward_im2col(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    s: &ConvShape,
    need_dx: bool,
    need_dw: bool,
) -> Grads {
    backward_chunked(x, weight, dy, s, (need_dx, need_dw), s.chunk(COLS_LIMIT))
}

/// Whether [`forward`] takes the implicit GEMM for this shape.
fn fast_forward(s: &ConvShape) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let (ho, wo) = s.out_hw();
        crate::conv_avx2::available() && s.n * ho * wo >= crate::conv_avx2::MIN_PIXELS
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// At stride 1 the input gradient is itself a convolution: `dY` (padded by `k - 1 - pad`)
/// against the weight flipped in space with its channel axes swapped. Its shape, when the
/// padding allows (`pad <= k - 1`).
fn transposed(s: &ConvShape) -> Option<ConvShape> {
    let (ho, wo) = s.out_hw();
    (s.stride == 1 && s.pad < s.k).then_some(ConvShape {
        n: s.n,
        c: s.o,
        h: ho,
        w: wo,
        o: s.c,
        k: s.k,
        stride: 1,
        pad: s.k - 1 - s.pad,
    })
}

/// `[o, c, ky, kx]` -> `[c, o, k-1-ky, k-1-kx]`.
fn flipped(w: &[f32], s: &ConvShape) -> Vec<f32> {
    let kk = s.k * s.k;
    let mut out = vec![0f32; w.len()];
    out.par_chunks_mut(s.o * kk)
        .enumerate()
        .for_each(|(c, dst)| {
            for o in 0..s.o {
                let src = &w[(o * s.c + c) * kk..][..kk];
                for (t, v) in dst[o * kk..][..kk].iter_mut().enumerate() {
                    *v = src[kk - 1 - t];
                }
            }
        });
    out
}

type Grads = (Option<Vec<f32>>, Option<Vec<f32>>);

fn backward_chunked(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    s: &ConvShape,
    (need_dx, need_dw): (bool, bool),
    chunk: usize,
) -> Grads {
    let (ho, wo) = s.out_hw();
    let (hw, kd) = (ho * wo, s.kdim());
    let mut dx = need_dx.then(|| vec![0f32; s.n * s.c * s.h * s.w]);
    let mut dw = need_dw.then(|| vec![0f32; s.o * kd]);
    let padded = chunk * s.c * (s.h + 2 * s.pad) * (s.w + 2 * s.pad);
    with_scratch(
        [kd * chunk * hw, s.o * chunk * hw, padded],
        |[cols, dyg, xp]| {
            for (i, b0) in (0..s.n).step_by(chunk).enumerate() {
                let nb = chunk.min(s.n - b0);
                let cols_n = nb * hw;
                to_gemm_layout(dy, s, b0, nb, dyg);
                if let Some(dw) = dw.as_mut() {
                    im2col(x, s, b0, nb, cols, xp);
                    // dW[o, kd] += dY[o, cols_n] · cols[kd, cols_n]ᵀ
                    matmul(
                        dw,
                        (s.o, kd, cols_n),
                        dyg,
                        (cols_n, 1),
                        cols,
                        (1, cols_n),
                        i > 0,
                    );
                }
                if let Some(dx) = dx.as_mut() {
                    // dcols[kd, cols_n] = Wᵀ[kd, o] · dY[o, cols_n]
                    matmul(
                        cols,
                        (kd, cols_n, s.o),
                        weight,
                        (1, kd),
                        dyg,
                        (cols_n, 1),
                        false,
                    );
                    col2im(cols, s, b0, nb, dx);
                }
            }
        },
    );
    (dx, dw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv_layout::testing::{rand, reference, SHAPES};

    #[test]
    fn forward_equals_the_direct_convolution() {
        let mut seed = 7;
        for s in SHAPES {
            let x = rand(&mut seed, s.n * s.c * s.h * s.w);
            let w = rand(&mut seed, s.o * s.c * s.k * s.k);
            let y = forward(&x, &w, &s);
            for (a, b) in y.iter().zip(reference(&x, &w, &s)) {
                assert!((*a as f64 - b).abs() < 1e-4, "{s:?}: {a} vs {b}");
            }
        }
    }

    /// Gradients of sum(y * r) against the adjoint identity: <dy, conv(x)> is linear in x and
    /// in w, so <dx, x> and <dw, w> both equal <dy, y> exactly (up to rounding).
    #[test]
    fn gradients_are_the_adjoints_of_the_forward() {
        let mut seed = 11;
        for s in SHAPES {
            let x = rand(&mut seed, s.n * s.c * s.h * s.w);
            let w = rand(&mut seed, s.o * s.c * s.k * s.k);
            let y = reference(&x, &w, &s);
            let dy = rand(&mut seed, y.len());
            let (dx, dw) = backward(&x, &w, &dy, &s, true, true);
            let dot = |a: &[f32], b: &[f32]| {
                a.iter()
                    .zip(b)
                    .map(|(p, q)| *p as f64 * *q as f64)
                    .sum::<f64>()
            };
            let want: f64 = dy.iter().zip(&y).map(|(p, q)| *p as f64 * q).sum();
            assert!((dot(&dx.unwrap(), &x) - want).abs() < 1e-3, "{s:?} dx");
            assert!((dot(&dw.unwrap(), &w) - want).abs() < 1e-3, "{s:?} dw");
        }
    }

    /// The stride-1 input gradient taken as a convolution of `dY` (the implicit GEMM, when the
    /// CPU runs it) equals col2im's, for each padding that path takes (none, same, full).
    #[test]
    fn stride_one_input_gradient_as_a_convolution_equals_col2im() {
        let mut seed = 13;
        for (c, h, o, k, pad) in [
            (5, 11, 7, 3, 1),
            (4, 12, 9, 3, 0),
            (6, 10, 8, 1, 0),
            (3, 13, 5, 5, 2),
        ] {
            let s = ConvShape {
                n: 3,
                c,
                h,
                w: h - 1,
                o,
                k,
                stride: 1,
                pad,
            };
            let t = transposed(&s).unwrap();
            assert_eq!((t.out_hw(), t.c, t.o), ((s.h, s.w), s.o, s.c));
            let x = rand(&mut seed, s.n * s.c * s.h * s.w);
            let w = rand(&mut seed, s.o * s.c * k * k);
            let (ho, wo) = s.out_hw();
            let dy = rand(&mut seed, s.n * s.o * ho * wo);
            let (dx, dw) = backward(&x, &w, &dy, &s, true, true);
            let (dx0, dw0) = backward_im2col(&x, &w, &dy, &s, true, true);
            for (a, b) in dx.unwrap().iter().zip(dx0.unwrap()) {
                assert!((a - b).abs() < 1e-4, "{s:?}: {a} vs {b}");
            }
            for (a, b) in dw.unwrap().iter().zip(dw0.unwrap()) {
                assert!((a - b).abs() < 1e-4, "{s:?}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn chunked_batches_give_the_same_numbers() {
        // Batches split over several GEMMs (chunks of 2 images and of 1) must give the numbers of
        // one GEMM over the whole batch.
        let s = ConvShape {
            n: 5,
            c: 3,
            h: 8,
            w: 8,
            o: 4,
            k: 3,
            stride: 2,
            pad: 1,
        };
        let mut seed = 3;
        let x = rand(&mut seed, s.n * s.c * s.h * s.w);
        let w = rand(&mut seed, s.o * s.c * 9);
        let dy = rand(&mut seed, s.n * s.o * 16);
        let whole = (
            forward_chunked(&x, &w, &s, 5),
            backward_chunked(&x, &w, &dy, &s, (true, true), 5),
        );
        for chunk in [1, 2] {
            let y = forward_chunked(&x, &w, &s, chunk);
            let (dx, dw) = backward_chunked(&x, &w, &dy, &s, (true, true), chunk);
            assert_eq!(y, whole.0);
            assert_eq!(dx, whole.1 .0);
            for (a, b) in dw.unwrap().iter().zip(whole.1 .1.as_ref().unwrap()) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }
    /// The implicit GEMM's weight gradient, element by element, against the im2col path's GEMM
    /// (the adjoint identity checks each against the direct convolution: conv_avx2's tests).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_implicit_gemm_weight_gradient_equals_the_im2col_one() {
        use crate::conv_avx2::{self, tests::EDGES};
        if !conv_avx2::available() {
            eprintln!("no AVX2/FMA on this CPU: conv_avx2 not run");
            return;
        }
        let mut seed = 21;
        for s in SHAPES.iter().chain(&EDGES) {
            let x = rand(&mut seed, s.n * s.c * s.h * s.w);
            let w = rand(&mut seed, s.o * s.c * s.k * s.k);
            let (ho, wo) = s.out_hw();
            let dy = rand(&mut seed, s.n * s.o * ho * wo);
            let dw = conv_avx2::backward_weight(&x, &dy, s);
            let (_, dw0) = backward_im2col(&x, &w, &dy, s, false, true);
            for (a, b) in dw.iter().zip(dw0.unwrap()) {
                assert!((a - b).abs() < 1e-3, "{s:?}: {a} vs {b}");
            }
        }
    }
}
