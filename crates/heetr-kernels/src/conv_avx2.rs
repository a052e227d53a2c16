//! Conv2d forward and weight gradient as implicit GEMMs on x86-64 AVX2 + FMA, with no im2col
//! matrix: `Y[o, p] = Σ_r W[o, r] · X̃[r, p]` and `dW[o, r] = Σ_p dY[o, p] · X̃[r, p]`. Each
//! thread packs a small block of `X̃` (a few hundred taps × pixels, L2-sized) straight from the
//! zero-padded batch ([`Gather`]; at stride 1, whole runs of a row at a time) and multiplies it
//! with a 6x16 register-tile microkernel that reads the weight in place.
//! The im2col path pays a memory pass to write the matrix and the GEMM another to pack it, and
//! the `gemm` crate runs the 64-channel shapes (the stem, layer 1) at half its speed on larger
//! ones; this path does neither (docs/BENCHMARKS.md, the conv probe).

use std::arch::x86_64::*;

use rayon::prelude::*;

use crate::alloc::par_collect;
use crate::conv_layout::{pad_into, taps, with_scratch, ConvShape};

/// Output channels per register tile (rows, broadcast from the weight).
const MR: usize = 6;
/// Output pixels per register tile (columns, two 8-float vectors).
const NR: usize = 16;
/// Most taps per packed block: a block of `KC x NR` floats (16 KiB) stays in L1.
const KC: usize = 256;
/// Pixel tiles per packed block: `KC x NR x TILES` floats (192 KiB) stay in L2.
const TILES: usize = 12;

/// Fewest output pixels (over the batch) this path takes: below it, packing the whole weight
/// costs more than the multiply saves (one 3x3 image of the last ResNet stage: 9 pixels), and
/// the im2col path runs.
pub const MIN_PIXELS: usize = 8 * NR;

/// Whether this CPU runs the kernel (checked once; otherwise the im2col path runs).
pub fn available() -> bool {
    use std::sync::OnceLock;
    static YES: OnceLock<bool> = OnceLock::new();
    *YES.get_or_init(|| is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
}

/// A buffer that tasks writing disjoint register tiles of it may share (its pointer and length).
#[derive(Clone, Copy)]
struct Out(*mut f32, usize);
// SAFETY: every task writes only its own tiles of the buffer ([`tile`]).
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

impl Out {
    fn new(g: &mut [f32]) -> Self {
        Out(g.as_mut_ptr(), g.len())
    }
}

/// Register tile `(i, j)` of `out` (row stride `ldc`) `=` (or `+=` when `acc`) the `MR` rows
/// of `a` (row stride `lda`, `kq` taps each) times the column panel `b` (`[kq][NR]`), checked
/// against both operands and the buffer.
///
/// # Safety
/// AVX2 and FMA must be present, and no other task may touch tile `(i, j)` meanwhile.
unsafe fn tile(
    (a, lda): (&[f32], usize),
    b: &[f32],
    out: Out,
    (i, j): (usize, usize),
    ldc: usize,
    acc: bool,
) {
    let kq = b.len() / NR;
    assert!(b.len() == kq * NR && kq <= lda && (MR - 1) * lda + kq <= a.len());
    assert!(j * NR + NR <= ldc && (i * MR + MR - 1) * ldc + j * NR + NR <= out.1);
    kernel(
        kq,
        (a.as_ptr(), lda),
        b.as_ptr(),
        out.0.add(i * MR * ldc + j * NR),
        ldc,
        acc,
    );
}

/// The weight `[o, kd]` as the GEMM's row operand: row tiles read in place (row stride `kd`),
/// except a last partial tile, copied with zero rows below it so that the kernel never reads
/// past the weight. (Packing the whole weight per call cost 5 % of the uncached eval step.)
struct Rows<'a> {
    w: &'a [f32],
    tail: Vec<f32>,
    kd: usize,
}

impl<'a> Rows<'a> {
    fn new(w: &'a [f32], o: usize, kd: usize) -> Self {
        let full = o / MR * MR;
        let mut tail = vec![0f32; if full < o { MR * kd } else { 0 }];
        tail[..(o - full) * kd].copy_from_slice(&w[full * kd..o * kd]);
        Rows { w, tail, kd }
    }

    /// Row tile `i` from tap `r0` on, and its row stride.
    fn at(&self, i: usize, r0: usize) -> (&[f32], usize) {
        let full = self.w.len() / (MR * self.kd);
        let src = if i < full {
            &self.w[i * MR * self.kd..(i + 1) * MR * self.kd]
        } else {
            &self.tail[..]
        };
        (&src[r0..], self.kd)
    }
}

/// `c[MR][NR]` (row stride `ldc`) `=` (or `+=` when `acc`) `a[MR][kc] · b[kc][NR]`, `a`'s rows
/// `lda` apart.
///
/// # Safety
/// AVX2 and FMA must be present; `a` holds `MR` rows of `kc` floats, `b` `kc` panels of `NR`;
/// `c` has `MR` rows of `NR` floats.
#[target_feature(enable = "avx2,fma")]
unsafe fn kernel(
    kc: usize,
    (a, lda): (*const f32, usize),
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    acc: bool,
) {
    let rows: [*const f32; MR] = std::array::from_fn(|m| a.add(m * lda));
    let mut t = [[_mm256_setzero_ps(); 2]; MR];
    let step = |t: &mut [[__m256; 2]; MR], k: usize| {
        let b0 = _mm256_loadu_ps(b.add(k * NR));
        let b1 = _mm256_loadu_ps(b.add(k * NR + 8));
        for (row, &am) in t.iter_mut().zip(&rows) {
            let am = _mm256_broadcast_ss(&*am.add(k));
            row[0] = _mm256_fmadd_ps(am, b0, row[0]);
            row[1] = _mm256_fmadd_ps(am, b1, row[1]);
        }
    };
    let mut k = 0;
    while k + 4 <= kc {
        step(&mut t, k);
        step(&mut t, k + 1);
        step(&mut t, k + 2);
        step(&mut t, k + 3);
        k += 4;
    }
    while k < kc {
        step(&mut t, k);
        k += 1;
    }
    for (m, row) in t.iter().enumerate() {
        let p = c.add(m * ldc);
        let (mut r0, mut r1) = (row[0], row[1]);
        if acc {
            r0 = _mm256_add_ps(r0, _mm256_loadu_ps(p));
            r1 = _mm256_add_ps(r1, _mm256_loadu_ps(p.add(8)));
        }
        _mm256_storeu_ps(p, r0);
        _mm256_storeu_ps(p.add(8), r1);
    }
}

/// Forward: `x` `[n, c, h, w]`, `weight` `[o, c, k, k]` -> `[n, o, ho, wo]`.
///
/// # Panics
/// When [`available`] is false.
pub fn forward(x: &[f32], weight: &[f32], s: &ConvShape) -> Vec<f32> {
    assert!(available(), "conv_avx2::forward needs AVX2 and FMA");
    let (ho, wo) = s.out_hw();
    let (hw, kd) = (ho * wo, s.c * s.k * s.k);
    let kc = kd.div_ceil(kd.div_ceil(KC));
    let a = Rows::new(weight, s.o, kd);
    let mt = s.o.div_ceil(MR);
    let ldc = (s.n * hw).div_ceil(NR) * NR;
    with_scratch([mt * MR * ldc, Gather::scratch(s), 0], |[g, xp, _]| {
        let im = Gather::new(x, s, xp);
        // Runs only where they are few per tile and the guard zones cover their loads.
        let runs = (s.stride == 1 && wo >= 8 && s.pad > 0).then(|| runs(&im, ldc / NR));
        multiply(&im, runs.as_deref(), &a, (mt, kc), g, ldc);
        let g = &*g;
        par_collect(s.n * s.o * hw, hw, 1, |i| {
            let (b, o) = (i / s.o, i % s.o);
            g[o * ldc + b * hw..][..hw].iter().copied()
        })
    })
}

/// The batch as the GEMM operand `X̃` without building it: tap `r = (ci, ky, kx)` of output
/// pixel `j` is `src[roff[r] + poff[j]]`, `src` the zero-padded batch (between two guard zones)
/// or, without padding, `x` itself.
struct Gather<'a> {
    src: &'a [f32],
    roff: Vec<usize>,
    poff: Vec<usize>,
}

impl<'a> Gather<'a> {
    /// Scratch floats [`Gather::new`] needs for the padded batch.
    fn scratch(s: &ConvShape) -> usize {
        let plane = (s.h + 2 * s.pad) * (s.w + 2 * s.pad);
        if s.pad > 0 {
            GUARD + s.n * s.c * plane + GUARD
        } else {
            0
        }
    }

    fn new(x: &'a [f32], s: &ConvShape, xp: &'a mut [f32]) -> Self {
        let (ho, wo) = s.out_hw();
        let (hw, kk) = (ho * wo, s.k * s.k);
        let (hp, wp, base) = taps(s);
        let plane = hp * wp;
        let (src, front) = if s.pad > 0 {
            xp[..GUARD].fill(0.0);
            xp[GUARD + s.n * s.c * plane..].fill(0.0);
            pad_into(x, s, 0, s.n, &mut xp[GUARD..]);
            (&*xp, GUARD)
        } else {
            (x, 0)
        };
        let roff: Vec<usize> = (0..s.c * kk)
            .map(|r| (r / kk) * plane + (r % kk / s.k) * wp + r % s.k)
            .collect();
        let poff: Vec<usize> = (0..s.n * hw)
            .map(|j| front + (j / hw) * s.c * plane + base[j % hw])
            .collect();
        assert!(roff[roff.len() - 1] + poff[poff.len() - 1] < src.len());
        Gather { src, roff, poff }
    }
}

/// Zero floats before and after the padded batch, so that a run's full 16-float loads stay
/// inside the buffer.
const GUARD: usize = NR;

/// One pixel tile as at most three runs of pixels contiguous in the padded batch (a tile spans
/// at most three output rows when rows have 8 pixels or more): lanes `start..end` of run `i`
/// read `src[tap + base + lane]`.
#[derive(Clone, Copy)]
struct Runs {
    n: usize,
    runs: [(usize, usize, usize); 3],
}

/// The runs of every pixel tile (lanes past the last pixel are in no run: zero), checked to
/// reach no further than `im.src` for every tap (what [`pack_runs`] relies on).
fn runs(im: &Gather, n_tiles: usize) -> Vec<Runs> {
    let poff = &im.poff;
    let tiles: Vec<Runs> = (0..n_tiles)
        .map(|t| {
            let mut r = Runs {
                n: 0,
                runs: [(0, 0, 0); 3],
            };
            for l in 0..NR.min(poff.len() - t * NR) {
                let j = t * NR + l;
                if l == 0 || poff[j] != poff[j - 1] + 1 {
                    assert!(r.n < 3, "a tile of more than three runs");
                    r.runs[r.n] = (l, l, poff[j] - l);
                    r.n += 1;
                }
                r.runs[r.n - 1].1 = l + 1;
            }
            r
        })
        .collect();
    let far = tiles.iter().flat_map(|t| &t.runs[..t.n]).map(|r| r.2).max();
    assert!(far.unwrap_or(0) + NR + im.roff[im.roff.len() - 1] <= im.src.len());
    tiles
}

/// Packs taps `roff` of one tile given by its runs into `dst` (`[taps][NR]`): per tap and run,
/// two 8-float loads blended into the lanes the run covers.
///
/// # Safety
/// AVX2 must be present; `base + NR + tap` stays inside `src` for every run and tap.
#[target_feature(enable = "avx2")]
unsafe fn pack_runs(src: &[f32], roff: &[usize], tile: &Runs, dst: &mut [f32]) {
    assert!(dst.len() >= roff.len() * NR);
    let lane =
        |l0: i32| _mm256_setr_epi32(l0, l0 + 1, l0 + 2, l0 + 3, l0 + 4, l0 + 5, l0 + 6, l0 + 7);
    let (lo, hi) = (lane(0), lane(8));
    let mask = |lanes, (a, b): (usize, usize)| {
        let ge = _mm256_cmpgt_epi32(lanes, _mm256_set1_epi32(a as i32 - 1));
        let lt = _mm256_cmpgt_epi32(_mm256_set1_epi32(b as i32), lanes);
        _mm256_castsi256_ps(_mm256_and_si256(ge, lt))
    };
    let mut m = [(_mm256_setzero_ps(), _mm256_setzero_ps(), 0usize); 3];
    for (slot, &(a, b, base)) in m.iter_mut().zip(&tile.runs[..tile.n]) {
        *slot = (mask(lo, (a, b)), mask(hi, (a, b)), base);
    }
    let (p, d) = (src.as_ptr(), dst.as_mut_ptr());
    for (r, &ro) in roff.iter().enumerate() {
        let (mut v0, mut v1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        for &(m0, m1, base) in &m[..tile.n] {
            let q = p.add(ro + base);
            v0 = _mm256_blendv_ps(v0, _mm256_loadu_ps(q), m0);
            v1 = _mm256_blendv_ps(v1, _mm256_loadu_ps(q.add(8)), m1);
        }
        _mm256_storeu_ps(d.add(r * NR), v0);
        _mm256_storeu_ps(d.add(r * NR + 8), v1);
    }
}

/// `g[mt*MR, ldc] = A · X̃`: pixel tiles in parallel blocks, each block's taps packed `kc` at a
/// time and multiplied against every row tile of the weight `a`.
fn multiply(
    im: &Gather,
    runs: Option<&[Runs]>,
    a: &Rows,
    (mt, kc): (usize, usize),
    g: &mut [f32],
    ldc: usize,
) {
    let kd = im.roff.len();
    let n_tiles = ldc / NR;
    // A multiple of the thread count, so that no thread idles while another runs a last block.
    let threads = rayon::current_num_threads();
    let blocks = (n_tiles.div_ceil(TILES).div_ceil(threads) * threads).min(n_tiles);
    let per = n_tiles.div_ceil(blocks);
    let out = Out::new(g);
    (0..n_tiles.div_ceil(per)).into_par_iter().for_each_init(
        || vec![0f32; kc * NR * per],
        |bp, blk| {
            let t0 = blk * per;
            let nt = per.min(n_tiles - t0);
            for (q, r0) in (0..kd).step_by(kc).enumerate() {
                let kq = kc.min(kd - r0);
                let taps = &im.roff[r0..r0 + kq];
                match runs {
                    // SAFETY: `available()` holds; `runs` checked every run's reach.
                    Some(runs) => (0..nt).for_each(|t| unsafe {
                        pack_runs(im.src, taps, &runs[t0 + t], &mut bp[t * kq * NR..]);
                    }),
                    None => pack_pixels(im.src, taps, &im.poff, t0, nt, bp),
                }
                for i in 0..mt {
                    for t in 0..nt {
                        let b = &bp[t * kq * NR..][..kq * NR];
                        // SAFETY: `available()` holds; pixel tile t0 + t is this task's alone.
                        unsafe { tile(a.at(i, r0), b, out, (i, t0 + t), ldc, q > 0) };
                    }
                }
            }
        },
    );
}

/// Weight gradient `dW[o, r] = Σ_j dY[o, j] · X̃[r, j]` over the batch's output pixels `j`, in
/// blocks of `KC` pixels: `dY`'s rows are the broadcast panel, the taps the vector panel. Tasks
/// own disjoint tap tiles of `dW` and sum the pixel blocks in order, so the result is the same
/// for any thread count.
///
/// # Panics
/// When [`available`] is false.
pub fn backward_weight(x: &[f32], dy: &[f32], s: &ConvShape) -> Vec<f32> {
    assert!(available(), "conv_avx2::backward_weight needs AVX2 and FMA");
    let (ho, wo) = s.out_hw();
    let (hw, kd) = (ho * wo, s.c * s.k * s.k);
    let n_px = s.n * hw;
    let (mt, ut) = (s.o.div_ceil(MR), kd.div_ceil(NR));
    let ldc = ut * NR;
    let mut dw = vec![0f32; s.o * kd];
    with_scratch([mt * MR * ldc, Gather::scratch(s), 0], |[g, xp, _]| {
        let im = Gather::new(x, s, xp);
        // Pixel j of output channel o is dy[doff[j] + o * hw].
        let doff: Vec<usize> = (0..n_px).map(|j| (j / hw) * s.o * hw + j % hw).collect();
        assert!(doff[n_px - 1] + (s.o - 1) * hw < dy.len());
        let out = Out::new(g);
        let threads = rayon::current_num_threads();
        let per = ut.div_ceil(threads.min(ut));
        (0..ut.div_ceil(per)).into_par_iter().for_each_init(
            || (vec![0f32; mt * MR * KC], vec![0f32; per * NR * KC]),
            |(ap, bp), task| {
                let u0 = task * per;
                let nu = per.min(ut - u0);
                for (q, j0) in (0..n_px).step_by(KC).enumerate() {
                    let kq = KC.min(n_px - j0);
                    pack_rows(dy, &doff[j0..j0 + kq], (s.o, hw), mt, ap);
                    pack_taps(im.src, &im.roff, &im.poff[j0..j0 + kq], (u0, nu), bp);
                    for c0 in (0..nu).step_by(TILES) {
                        for i in 0..mt {
                            for u in c0..nu.min(c0 + TILES) {
                                let a = (&ap[i * MR * kq..][..MR * kq], kq);
                                let b = &bp[u * kq * NR..][..kq * NR];
                                // SAFETY: `available()` holds; tap tile u0 + u is this task's.
                                unsafe { tile(a, b, out, (i, u0 + u), ldc, q > 0) };
                            }
                        }
                    }
                }
            },
        );
        dw.par_chunks_mut(kd)
            .enumerate()
            .for_each(|(o, row)| row.copy_from_slice(&g[o * ldc..][..kd]));
    });
    dw
}

/// Packs `dY`'s output channels at pixels `doff` into `mt` panels of `[MR][pixels]` (channels
/// past `o` zero).
fn pack_rows(dy: &[f32], doff: &[usize], (o, hw): (usize, usize), mt: usize, ap: &mut [f32]) {
    let kq = doff.len();
    for (i, panel) in ap[..mt * MR * kq].chunks_exact_mut(MR * kq).enumerate() {
        for (m, dst) in panel.chunks_exact_mut(kq).enumerate() {
            let ch = i * MR + m;
            if ch < o {
                let row = &dy[ch * hw..];
                dst.iter_mut().zip(doff).for_each(|(v, &d)| *v = row[d]);
            } else {
                dst.fill(0.0);
            }
        }
    }
}

/// Packs tap tiles `u0..u0+nu` at pixels `poff` into `nu` panels of `[pixels][NR]` (taps past
/// the last zero).
fn pack_taps(
    src: &[f32],
    roff: &[usize],
    poff: &[usize],
    (u0, nu): (usize, usize),
    bp: &mut [f32],
) {
    let kq = poff.len();
    for u in 0..nu {
        let taps = &roff[(u0 + u) * NR..roff.len().min((u0 + u + 1) * NR)];
        let panel = &mut bp[u * kq * NR..][..kq * NR];
        for (dst, &p) in panel.chunks_exact_mut(NR).zip(poff) {
            let s = &src[p..];
            for (d, &r) in dst.iter_mut().zip(taps) {
                *d = s[r];
            }
            dst[taps.len()..].fill(0.0);
        }
    }
}

/// Packs taps `roff` of pixel tiles `t0..t0+nt` into `bp` as `nt` panels of `[taps][NR]`,
/// zero past the last pixel.
fn pack_pixels(src: &[f32], roff: &[usize], poff: &[usize], t0: usize, nt: usize, bp: &mut [f32]) {
    let kq = roff.len();
    for t in 0..nt {
        let j0 = (t0 + t) * NR;
        let px = &poff[j0..poff.len().min(j0 + NR)];
        let panel = &mut bp[t * kq * NR..][..kq * NR];
        for (dst, &ro) in panel.chunks_exact_mut(NR).zip(roff) {
            let s = &src[ro..];
            for (d, &p) in dst.iter_mut().zip(px) {
                *d = s[p];
            }
            dst[px.len()..].fill(0.0);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::conv_layout::testing::{rand, reference, SHAPES};

    /// Shapes past every edge of the tiling: output channels not a multiple of `MR`, pixels not a
    /// multiple of `NR` or of a block, taps over several `KC` blocks (uneven), no padding, stride
    /// 2, 7x7, a single pixel, rows of 8 and of 19 pixels (the stride-1 runs).
    pub(crate) const EDGES: [ConvShape; 5] = [
        ConvShape {
            n: 3,
            c: 40,
            h: 9,
            w: 7,
            o: 13,
            k: 3,
            stride: 1,
            pad: 1,
        },
        ConvShape {
            n: 2,
            c: 3,
            h: 23,
            w: 21,
            o: 64,
            k: 7,
            stride: 2,
            pad: 3,
        },
        ConvShape {
            n: 5,
            c: 70,
            h: 6,
            w: 6,
            o: 7,
            k: 1,
            stride: 2,
            pad: 0,
        },
        ConvShape {
            n: 1,
            c: 64,
            h: 19,
            w: 19,
            o: 65,
            k: 3,
            stride: 1,
            pad: 1,
        },
        // rows of 8 pixels (three runs to a tile), 216 pixels (a half tile at the end)
        ConvShape {
            n: 3,
            c: 5,
            h: 9,
            w: 8,
            o: 7,
            k: 3,
            stride: 1,
            pad: 1,
        },
    ];

    #[test]
    fn forward_equals_the_direct_convolution() {
        if !available() {
            eprintln!("no AVX2/FMA on this CPU: conv_avx2 not run");
            return;
        }
        let mut seed = 5;
        for s in SHAPES.iter().chain(&EDGES) {
            let x = rand(&mut seed, s.n * s.c * s.h * s.w);
            let w = rand(&mut seed, s.o * s.c * s.k * s.k);
            let y = forward(&x, &w, s);
            let want = reference(&x, &w, s);
            assert_eq!(y.len(), want.len(), "{s:?}");
            for (a, b) in y.iter().zip(want) {
                assert!((*a as f64 - b).abs() < 1e-3, "{s:?}: {a} vs {b}");
            }
        }
    }

    /// dW against the adjoint identity `<dW, W> = <dY, conv(x, W)>` with the direct convolution.
    #[test]
    fn weight_gradient_is_the_adjoint_of_the_forward() {
        if !available() {
            return;
        }
        let mut seed = 21;
        for s in SHAPES.iter().chain(&EDGES) {
            let x = rand(&mut seed, s.n * s.c * s.h * s.w);
            let w = rand(&mut seed, s.o * s.c * s.k * s.k);
            let y = reference(&x, &w, s);
            let dy = rand(&mut seed, y.len());
            let dw = backward_weight(&x, &dy, s);
            let got: f64 = dw.iter().zip(&w).map(|(a, b)| *a as f64 * *b as f64).sum();
            let want: f64 = dy.iter().zip(&y).map(|(a, b)| *a as f64 * b).sum();
            assert!(
                (got - want).abs() < 1e-3 * want.abs().max(1.0),
                "{s:?}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn one_thread_and_two_give_the_same_numbers() {
        if !available() {
            return;
        }
        let s = EDGES[0];
        let mut seed = 9;
        let x = rand(&mut seed, s.n * s.c * s.h * s.w);
        let w = rand(&mut seed, s.o * s.c * 9);
        let pool = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
        };
        let one = pool(1).install(|| forward(&x, &w, &s));
        let two = pool(2).install(|| forward(&x, &w, &s));
        assert_eq!(one, two);
        let (ho, wo) = s.out_hw();
        let dy = rand(&mut seed, s.n * s.o * ho * wo);
        let one = pool(1).install(|| backward_weight(&x, &dy, &s));
        let two = pool(2).install(|| backward_weight(&x, &dy, &s));
        assert_eq!(one, two);
    }
}
