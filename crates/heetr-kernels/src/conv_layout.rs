//! The geometry and buffers both convolution paths share ([`crate::conv`]'s im2col GEMMs and
//! [`crate::conv_avx2`]'s implicit GEMM): the shape of one convolution, where each output
//! pixel's taps sit in a zero-padded plane, the padding itself, and per-thread scratch.

use std::cell::RefCell;

use rayon::prelude::*;

/// The geometry of one convolution (square kernel, same stride and padding on both axes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvShape {
    /// Batch.
    pub n: usize,
    /// Input channels.
    pub c: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub o: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on every side.
    pub pad: usize,
}

impl ConvShape {
    /// Output height and width.
    pub fn out_hw(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }

    /// Rows of the im2col matrix (`c * k * k`, the weight's flattened `[C, k, k]`).
    pub(crate) fn kdim(&self) -> usize {
        self.c * self.k * self.k
    }

    /// Images per GEMM so that the im2col matrix stays under `limit` floats.
    pub(crate) fn chunk(&self, limit: usize) -> usize {
        let (ho, wo) = self.out_hw();
        (limit / (self.kdim() * ho * wo).max(1)).clamp(1, self.n.max(1))
    }
}

thread_local! {
    /// Per-thread scratch (im2col matrix, GEMM-layout output, padded input): reused from call to
    /// call and layer to layer, so a step neither allocates nor zeroes them (every use writes
    /// the part it reads).
    static SCRATCH: RefCell<[Vec<f32>; 3]> = const { RefCell::new([Vec::new(), Vec::new(), Vec::new()]) };
}

/// Runs `f` on three scratch buffers of the given lengths (this thread's pool; fresh ones when
/// the pool is already in use further up the stack).
pub(crate) fn with_scratch<R>(lens: [usize; 3], f: impl FnOnce([&mut [f32]; 3]) -> R) -> R {
    let taken = SCRATCH.with(|s| s.try_borrow_mut().map(|mut s| std::mem::take(&mut *s)).ok());
    let mut bufs = taken.unwrap_or_default();
    for (v, &len) in bufs.iter_mut().zip(&lens) {
        if v.len() < len {
            v.resize(len, 0.0);
        }
    }
    let [a, b, c] = &mut bufs;
    let r = f([&mut a[..lens[0]], &mut b[..lens[1]], &mut c[..lens[2]]]);
    SCRATCH.with(|s| {
        if let Ok(mut s) = s.try_borrow_mut() {
            *s = bufs;
        }
    });
    r
}

/// The padded input side and, per output pixel, its top-left tap's offset in a padded plane:
/// tap `(ky, kx)` of output pixel `p` reads padded index `ky * wp + kx + base[p]`, so im2col and
/// col2im are branch-free gathers and scatters, whatever the map size.
pub(crate) fn taps(s: &ConvShape) -> (usize, usize, Vec<usize>) {
    let (ho, wo) = s.out_hw();
    let (hp, wp) = (s.h + 2 * s.pad, s.w + 2 * s.pad);
    let base = (0..ho * wo)
        .map(|p| (p / wo) * s.stride * wp + (p % wo) * s.stride)
        .collect();
    (hp, wp, base)
}

/// Images `b0..b0+nb` of `x`, zero-padded by `s.pad` on every side, into `xp`.
pub(crate) fn pad_into(x: &[f32], s: &ConvShape, b0: usize, nb: usize, xp: &mut [f32]) {
    let (hp, wp, p) = (s.h + 2 * s.pad, s.w + 2 * s.pad, s.pad);
    let hw_in = s.h * s.w;
    xp[..nb * s.c * hp * wp]
        .par_chunks_mut(hp * wp)
        .enumerate()
        .for_each(|(i, dst)| {
            let src = &x[(b0 * s.c + i) * hw_in..][..hw_in];
            dst[..p * wp].fill(0.0);
            dst[(p + s.h) * wp..].fill(0.0);
            for y in 0..s.h {
                let line = &mut dst[(p + y) * wp..][..wp];
                line[..p].fill(0.0);
                line[p + s.w..].fill(0.0);
                line[p..p + s.w].copy_from_slice(&src[y * s.w..][..s.w]);
            }
        });
}

/// Test support for both paths: a seeded input stream, the direct convolution in f64, and shapes
/// past the edges of the im2col path.
#[cfg(test)]
pub(crate) mod testing {
    use super::ConvShape;

    pub(crate) fn rand(seed: &mut u64, len: usize) -> Vec<f32> {
        (0..len)
            .map(|_| {
                *seed ^= *seed << 13;
                *seed ^= *seed >> 7;
                *seed ^= *seed << 17;
                (*seed % 2001) as f32 / 1000.0 - 1.0
            })
            .collect()
    }

    /// Direct 7-loop convolution in f64.
    pub(crate) fn reference(x: &[f32], w: &[f32], s: &ConvShape) -> Vec<f64> {
        let (ho, wo) = s.out_hw();
        let mut y = vec![0f64; s.n * s.o * ho * wo];
        for b in 0..s.n {
            for o in 0..s.o {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut acc = 0f64;
                        for c in 0..s.c {
                            for ky in 0..s.k {
                                for kx in 0..s.k {
                                    let iy = (oy * s.stride + ky) as isize - s.pad as isize;
                                    let ix = (ox * s.stride + kx) as isize - s.pad as isize;
                                    if iy >= 0
                                        && ix >= 0
                                        && (iy as usize) < s.h
                                        && (ix as usize) < s.w
                                    {
                                        acc += x[((b * s.c + c) * s.h + iy as usize) * s.w
                                            + ix as usize]
                                            as f64
                                            * w[((o * s.c + c) * s.k + ky) * s.k + kx] as f64;
                                    }
                                }
                            }
                        }
                        y[((b * s.o + o) * ho + oy) * wo + ox] = acc;
                    }
                }
            }
        }
        y
    }

    pub(crate) const SHAPES: [ConvShape; 5] = [
        ConvShape {
            n: 2,
            c: 3,
            h: 7,
            w: 7,
            o: 4,
            k: 3,
            stride: 1,
            pad: 1,
        },
        ConvShape {
            n: 1,
            c: 4,
            h: 6,
            w: 5,
            o: 5,
            k: 3,
            stride: 2,
            pad: 1,
        },
        ConvShape {
            n: 3,
            c: 4,
            h: 5,
            w: 5,
            o: 6,
            k: 1,
            stride: 2,
            pad: 0,
        },
        ConvShape {
            n: 2,
            c: 2,
            h: 9,
            w: 9,
            o: 3,
            k: 7,
            stride: 2,
            pad: 3,
        },
        ConvShape {
            n: 1,
            c: 1,
            h: 1,
            w: 1,
            o: 2,
            k: 1,
            stride: 1,
            pad: 0,
        },
    ];
}
