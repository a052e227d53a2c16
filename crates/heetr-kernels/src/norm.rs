//! Fused GroupNorm / BatchNorm (+ optional ReLU) forward and backward on plain `f32` NCHW
//! slices. burn composes these norms from many elementwise and reduction ops, each a full pass
//! over memory with its own allocation; here forward is one statistics pass plus one write pass,
//! and backward one gradient-sum pass plus one write pass, with the ReLU mask recomputed from `x`
//! so the activation need not be kept.
//!
//! Results are deterministic for any rayon thread count: every float reduction is done by a
//! fixed sequential loop over a fixed partition (per-block or per-plane partials, summed in
//! index order), never by rayon's `reduce`.

use rayon::prelude::*;

use crate::alloc::par_collect;

/// f32 accumulator lanes: independent sums that LLVM turns into SIMD registers.
const LANES: usize = 8;
/// Elements summed in f32 lanes before flushing into the f64 totals (bounds f32 rounding error).
const FLUSH: usize = 1024;
/// Smallest amount of work (elements) worth a rayon task.
const MIN_TASK: usize = 1 << 14;

/// Saved per-group (GroupNorm: len n*groups) or per-channel (BatchNorm: len c) statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct NormStats {
    pub mean: Vec<f32>,
    pub rstd: Vec<f32>,
}

/// Items per rayon task so that tiny blocks/planes are batched rather than scheduled one by one.
fn min_len(elems_per_item: usize) -> usize {
    (MIN_TASK / elems_per_item.max(1)).max(1)
}

/// `(sum(x - k), sum((x - k)^2))`. Shifting by a value from the data keeps the one-pass
/// variance free of the cancellation E[x^2] - E[x]^2 suffers when |mean| >> std.
fn shifted_moments(x: &[f32], k: f32) -> (f64, f64) {
    let (mut s, mut q) = (0f64, 0f64);
    for chunk in x.chunks(FLUSH) {
        let (body, tail) = chunk.as_chunks::<LANES>();
        let (mut sl, mut ql) = ([0f32; LANES], [0f32; LANES]);
        for v in body {
            for i in 0..LANES {
                let d = v[i] - k;
                sl[i] += d;
                ql[i] += d * d;
            }
        }
        for &v in tail {
            let d = v - k;
            sl[0] += d;
            ql[0] += d * d;
        }
        s += sl.iter().map(|&v| v as f64).sum::<f64>();
        q += ql.iter().map(|&v| v as f64).sum::<f64>();
    }
    (s, q)
}

/// `(mean, rstd, biased var)` from shifted sums over `m` elements.
fn finish_stats((s, q): (f64, f64), k: f32, m: usize, eps: f32) -> (f32, f32, f32) {
    let m = m as f64;
    let d = s / m;
    let var = ((q - s * d) / m).max(0.0);
    let rstd = 1.0 / (var + eps as f64).sqrt();
    ((k as f64 + d) as f32, rstd as f32, var as f32)
}

/// Pre-activation `(x - mean) * a + beta` with `a = gamma * rstd`. Forward and backward both
/// use it so the recomputed ReLU mask matches the forward output bit for bit; centring before
/// scaling (not `x * a + (beta - mean * a)`) avoids cancellation when |mean| * rstd is large.
#[inline(always)]
fn pre(xc: f32, a: f32, beta: f32) -> f32 {
    xc * a + beta
}

/// Per-channel constants shared by the forward write and the backward passes.
#[derive(Clone, Copy)]
struct Affine {
    mean: f32,
    a: f32,
    beta: f32,
}

impl Affine {
    fn new(gamma: f32, beta: f32, mean: f32, rstd: f32) -> Self {
        Affine {
            mean,
            a: gamma * rstd,
            beta,
        }
    }
}

fn apply<const RELU: bool>(x: &[f32], y: &mut [f32], t: Affine) {
    for (yo, &xi) in y.iter_mut().zip(x) {
        let v = pre(xi - t.mean, t.a, t.beta);
        *yo = if !RELU || v > 0.0 { v } else { 0.0 };
    }
}

#[inline]
fn apply_dispatch(relu: bool, x: &[f32], y: &mut [f32], t: Affine) {
    if relu {
        apply::<true>(x, y, t)
    } else {
        apply::<false>(x, y, t)
    }
}

/// `(sum g, sum g * (x - mean))` with `g = dy`, masked by `pre > 0` under ReLU. The masked `g`
/// goes through a small stack buffer: as a plain elementwise loop LLVM vectorises the select,
/// while inside the lane-unrolled sum it scalarises it into per-lane branches (mispredicted half
/// the time on a ReLU mask; the backward ran 2-5x slower).
fn grad_moments<const RELU: bool>(x: &[f32], dy: &[f32], t: Affine) -> (f64, f64) {
    let (mut s, mut q) = (0f64, 0f64);
    let mut gbuf = [0f32; FLUSH];
    for (xk, dk) in x.chunks(FLUSH).zip(dy.chunks(FLUSH)) {
        let gk: &[f32] = if RELU {
            let gb = &mut gbuf[..xk.len()];
            for ((o, &xi), &di) in gb.iter_mut().zip(xk).zip(dk) {
                *o = if pre(xi - t.mean, t.a, t.beta) > 0.0 {
                    di
                } else {
                    0.0
                };
            }
            gb
        } else {
            dk
        };
        let (xb, xt) = xk.as_chunks::<LANES>();
        let (gl, gt) = gk.as_chunks::<LANES>();
        let (mut sl, mut ql) = ([0f32; LANES], [0f32; LANES]);
        for (xv, gv) in xb.iter().zip(gl) {
            for i in 0..LANES {
                sl[i] += gv[i];
                ql[i] += gv[i] * (xv[i] - t.mean);
            }
        }
        for (&xi, &gi) in xt.iter().zip(gt) {
            sl[0] += gi;
            ql[0] += gi * (xi - t.mean);
        }
        s += sl.iter().map(|&v| v as f64).sum::<f64>();
        q += ql.iter().map(|&v| v as f64).sum::<f64>();
    }
    (s, q)
}

#[inline]
fn grad_moments_dispatch(relu: bool, x: &[f32], dy: &[f32], t: Affine) -> (f64, f64) {
    if relu {
        grad_moments::<true>(x, dy, t)
    } else {
        grad_moments::<false>(x, dy, t)
    }
}

/// Constants of `dx = g * ka + (x - mean) * kb + kc` for one channel.
#[derive(Clone, Copy)]
struct DxCoef {
    t: Affine,
    ka: f32,
    kb: f32,
    kc: f32,
}

impl DxCoef {
    /// `m1 = mean_S(g * gamma)`, `m2 = mean_S(g * gamma * xhat)`.
    fn new(t: Affine, rstd: f32, m1: f64, m2: f64) -> Self {
        let r = rstd as f64;
        DxCoef {
            t,
            ka: t.a,
            kb: (-r * r * m2) as f32,
            kc: (-r * m1) as f32,
        }
    }
}

fn grad_apply<const RELU: bool>(x: &[f32], dy: &[f32], dx: &mut [f32], k: DxCoef) {
    for ((o, &xi), &di) in dx.iter_mut().zip(x).zip(dy) {
        let xc = xi - k.t.mean;
        let keep = !RELU || pre(xc, k.t.a, k.t.beta) > 0.0;
        let g = if keep { di } else { 0.0 };
        *o = g * k.ka + xc * k.kb + k.kc;
    }
}

#[inline]
fn grad_apply_dispatch(relu: bool, x: &[f32], dy: &[f32], dx: &mut [f32], k: DxCoef) {
    if relu {
        grad_apply::<true>(x, dy, dx, k)
    } else {
        grad_apply::<false>(x, dy, dx, k)
    }
}

fn check_shapes(what: &str, x: &[f32], n: usize, c: usize, hw: usize, gamma: &[f32], beta: &[f32]) {
    assert_eq!(
        x.len(),
        n * c * hw,
        "{what}: x.len() must be n*c*hw = {n}*{c}*{hw}"
    );
    assert_eq!(gamma.len(), c, "{what}: gamma.len() must be c = {c}");
    assert_eq!(beta.len(), c, "{what}: beta.len() must be c = {c}");
}

fn check_groups(what: &str, c: usize, groups: usize) {
    assert!(
        groups > 0 && c.is_multiple_of(groups),
        "{what}: channels ({c}) must be a positive multiple of groups ({groups})"
    );
}

/// y = gamma[c] * (x - mean_g) * rstd_g + beta[c], then max(0, .) when `relu`.
/// Statistics over each (sample, group): group g holds channels g*C/G .. (g+1)*C/G, biased variance.
#[allow(clippy::too_many_arguments)]
pub fn group_norm_forward(
    x: &[f32],
    n: usize,
    c: usize,
    hw: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    relu: bool,
) -> (Vec<f32>, NormStats) {
    check_groups("group_norm_forward", c, groups);
    check_shapes("group_norm_forward", x, n, c, hw, gamma, beta);
    let cpg = c / groups;
    let bs = cpg * hw;
    let nb = n * groups;
    let mut y = vec![0f32; x.len()];
    let mut mean = vec![0f32; nb];
    let mut rstd = vec![(1.0 / (eps as f64).sqrt()) as f32; nb];
    if bs > 0 {
        y.par_chunks_mut(bs)
            .zip(x.par_chunks(bs))
            .zip(mean.par_iter_mut().zip(rstd.par_iter_mut()))
            .enumerate()
            .with_min_len(min_len(bs))
            .for_each(|(blk, ((yb, xb), (m, r)))| {
                let (mu, rs, _) = finish_stats(shifted_moments(xb, xb[0]), xb[0], bs, eps);
                (*m, *r) = (mu, rs);
                let c0 = (blk % groups) * cpg;
                for (ci, (yp, xp)) in yb.chunks_mut(hw).zip(xb.chunks(hw)).enumerate() {
                    let t = Affine::new(gamma[c0 + ci], beta[c0 + ci], mu, rs);
                    apply_dispatch(relu, xp, yp, t);
                }
            });
    }
    (y, NormStats { mean, rstd })
}

/// Gradients (dx, dgamma, dbeta) of group_norm_forward, given dy and the saved stats; with
/// `relu` the ReLU mask is recomputed from x (y > 0), so the output need not be kept.
#[allow(clippy::too_many_arguments)]
pub fn group_norm_backward(
    x: &[f32],
    dy: &[f32],
    n: usize,
    c: usize,
    hw: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    stats: &NormStats,
    relu: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    check_groups("group_norm_backward", c, groups);
    check_shapes("group_norm_backward", x, n, c, hw, gamma, beta);
    assert_eq!(
        dy.len(),
        x.len(),
        "group_norm_backward: dy.len() must equal x.len()"
    );
    let nb = n * groups;
    assert!(
        stats.mean.len() == nb && stats.rstd.len() == nb,
        "group_norm_backward: stats must hold n*groups = {nb} entries"
    );
    let cpg = c / groups;
    let bs = cpg * hw;
    let mut dx = vec![0f32; x.len()];
    // Per (sample, channel) partials of dbeta and dgamma, summed over samples in order below.
    let mut pb = vec![0f64; n * c];
    let mut pg = vec![0f64; n * c];
    if bs > 0 {
        dx.par_chunks_mut(bs)
            .zip(x.par_chunks(bs).zip(dy.par_chunks(bs)))
            .zip(pb.par_chunks_mut(cpg).zip(pg.par_chunks_mut(cpg)))
            .enumerate()
            .with_min_len(min_len(2 * bs))
            .for_each(|(blk, ((dxb, (xb, db)), (pbb, pgb)))| {
                let (mu, rs) = (stats.mean[blk], stats.rstd[blk]);
                let c0 = (blk % groups) * cpg;
                let (mut t1, mut t2) = (0f64, 0f64);
                for ci in 0..cpg {
                    let ch = c0 + ci;
                    let p = ci * hw..(ci + 1) * hw;
                    let t = Affine::new(gamma[ch], beta[ch], mu, rs);
                    let (sg, sgx) = grad_moments_dispatch(relu, &xb[p.clone()], &db[p], t);
                    let sgxhat = sgx * rs as f64;
                    pbb[ci] = sg;
                    pgb[ci] = sgxhat;
                    t1 += gamma[ch] as f64 * sg;
                    t2 += gamma[ch] as f64 * sgxhat;
                }
                let (m1, m2) = (t1 / bs as f64, t2 / bs as f64);
                for ci in 0..cpg {
                    let ch = c0 + ci;
                    let p = ci * hw..(ci + 1) * hw;
                    let k = DxCoef::new(Affine::new(gamma[ch], beta[ch], mu, rs), rs, m1, m2);
                    grad_apply_dispatch(relu, &xb[p.clone()], &db[p.clone()], &mut dxb[p], k);
                }
            });
    }
    let (dgamma, dbeta) = sum_over_samples(&pg, &pb, n, c);
    (dx, dgamma, dbeta)
}

/// Column sums of two `[n, c]` partial tables, in sample order (deterministic).
fn sum_over_samples(pg: &[f64], pb: &[f64], n: usize, c: usize) -> (Vec<f32>, Vec<f32>) {
    let mut g = vec![0f64; c];
    let mut b = vec![0f64; c];
    for s in 0..n {
        for ch in 0..c {
            g[ch] += pg[s * c + ch];
            b[ch] += pb[s * c + ch];
        }
    }
    (
        g.into_iter().map(|v| v as f32).collect(),
        b.into_iter().map(|v| v as f32).collect(),
    )
}

/// Per-plane partial sums (`[n * c]`, sample-major) summed per channel, in sample order.
fn per_channel(partial: &[(f64, f64)], n: usize, c: usize) -> Vec<(f64, f64)> {
    (0..c)
        .map(|ch| {
            (0..n).fold((0.0, 0.0), |(s, q), sm| {
                let (a, b) = partial[sm * c + ch];
                (s + a, q + b)
            })
        })
        .collect()
}

/// Training-mode BatchNorm: statistics per channel over (n, hw), biased variance for the
/// normalisation. Returns y and the stats; `batch_var` (biased) is also returned for the
/// caller's running-variance update.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_forward(
    x: &[f32],
    n: usize,
    c: usize,
    hw: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    relu: bool,
) -> (Vec<f32>, NormStats, Vec<f32> /*batch_var biased*/) {
    check_shapes("batch_norm_forward", x, n, c, hw, gamma, beta);
    let mut y = vec![0f32; x.len()];
    if x.is_empty() {
        let r = (1.0 / (eps as f64).sqrt()) as f32;
        let stats = NormStats {
            mean: vec![0.0; c],
            rstd: vec![r; c],
        };
        return (y, stats, vec![0.0; c]);
    }
    // Shift per channel: its first element (sample 0).
    let shift = |ch: usize| x[ch * hw];
    // Per-plane partials in memory order (contiguous reads, parallel even when c is small),
    // then summed per channel over samples in order.
    let partial: Vec<(f64, f64)> = x
        .par_chunks(hw)
        .enumerate()
        .with_min_len(min_len(hw))
        .map(|(i, p)| shifted_moments(p, shift(i % c)))
        .collect();
    let m = n * hw;
    let mut mean = Vec::with_capacity(c);
    let mut rstd = Vec::with_capacity(c);
    let mut var = Vec::with_capacity(c);
    for (ch, sums) in per_channel(&partial, n, c).into_iter().enumerate() {
        let (mu, rs, v) = finish_stats(sums, shift(ch), m, eps);
        mean.push(mu);
        rstd.push(rs);
        var.push(v);
    }
    let ab: Vec<Affine> = (0..c)
        .map(|ch| Affine::new(gamma[ch], beta[ch], mean[ch], rstd[ch]))
        .collect();
    y.par_chunks_mut(hw)
        .zip(x.par_chunks(hw))
        .enumerate()
        .with_min_len(min_len(hw))
        .for_each(|(i, (yp, xp))| {
            apply_dispatch(relu, xp, yp, ab[i % c]);
        });
    (y, NormStats { mean, rstd }, var)
}

/// Gradients (dx, dgamma, dbeta) of batch_norm_forward, given dy and the saved stats; with
/// `relu` the ReLU mask is recomputed from x (y > 0), so the output need not be kept.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_backward(
    x: &[f32],
    dy: &[f32],
    n: usize,
    c: usize,
    hw: usize,
    gamma: &[f32],
    beta: &[f32],
    stats: &NormStats,
    relu: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    check_shapes("batch_norm_backward", x, n, c, hw, gamma, beta);
    assert_eq!(
        dy.len(),
        x.len(),
        "batch_norm_backward: dy.len() must equal x.len()"
    );
    assert!(
        stats.mean.len() == c && stats.rstd.len() == c,
        "batch_norm_backward: stats must hold c = {c} entries"
    );
    let mut dx = vec![0f32; x.len()];
    if x.is_empty() {
        return (dx, vec![0.0; c], vec![0.0; c]);
    }
    let ab: Vec<Affine> = (0..c)
        .map(|ch| Affine::new(gamma[ch], beta[ch], stats.mean[ch], stats.rstd[ch]))
        .collect();
    let partial: Vec<(f64, f64)> = x
        .par_chunks(hw)
        .zip(dy.par_chunks(hw))
        .enumerate()
        .with_min_len(min_len(2 * hw))
        .map(|(i, (xp, dp))| grad_moments_dispatch(relu, xp, dp, ab[i % c]))
        .collect();
    let m = (n * hw) as f64;
    let mut dgamma = Vec::with_capacity(c);
    let mut dbeta = Vec::with_capacity(c);
    let mut coef = Vec::with_capacity(c);
    for (ch, (sg, sgx)) in per_channel(&partial, n, c).into_iter().enumerate() {
        let rs = stats.rstd[ch];
        let sgxhat = sgx * rs as f64;
        let gm = gamma[ch] as f64;
        dgamma.push(sgxhat as f32);
        dbeta.push(sg as f32);
        coef.push(DxCoef::new(ab[ch], rs, gm * sg / m, gm * sgxhat / m));
    }
    dx.par_chunks_mut(hw)
        .zip(x.par_chunks(hw).zip(dy.par_chunks(hw)))
        .enumerate()
        .with_min_len(min_len(2 * hw))
        .for_each(|(i, (dxp, (xp, dp)))| grad_apply_dispatch(relu, xp, dp, dxp, coef[i % c]));
    (dx, dgamma, dbeta)
}

/// Inference BatchNorm folded to `x * scale[c] + shift[c]` (then ReLU when `relu`), one pass,
/// parallel over (sample, channel) planes.
#[allow(clippy::too_many_arguments)]
pub fn channel_affine(
    x: &[f32],
    n: usize,
    c: usize,
    hw: usize,
    scale: &[f32],
    shift: &[f32],
    relu: bool,
) -> Vec<f32> {
    assert!(x.len() == n * c * hw && scale.len() == c && shift.len() == c);
    par_collect(x.len(), hw, min_len(hw), |i| {
        let (a, b) = (scale[i % c], shift[i % c]);
        x[i * hw..][..hw]
            .iter()
            .map(move |&x| affine(x, a, b, relu))
    })
}

/// `x * a + b`, then ReLU when `relu`: one element of [`channel_affine`].
fn affine(x: f32, a: f32, b: f32, relu: bool) -> f32 {
    let y = x * a + b;
    if relu {
        y.max(0.0)
    } else {
        y
    }
}

/// [`channel_affine`] over `y` itself.
pub fn channel_affine_in_place(
    y: &mut [f32],
    (n, c, hw): (usize, usize, usize),
    scale: &[f32],
    shift: &[f32],
    relu: bool,
) {
    assert!(y.len() == n * c * hw && scale.len() == c && shift.len() == c);
    y.par_chunks_mut(hw.max(1))
        .with_min_len(min_len(hw))
        .enumerate()
        .for_each(|(i, y)| {
            let (a, b) = (scale[i % c], shift[i % c]);
            y.iter_mut().for_each(|v| *v = affine(*v, a, b, relu));
        });
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // index loops read as the reference formulas
mod tests {
    use super::*;

    /// xorshift64*: tiny deterministic generator for test data.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, lo: f64, hi: f64, len: usize) -> Vec<f32> {
            (0..len)
                .map(|_| (lo + (hi - lo) * self.next()) as f32)
                .collect()
        }
    }

    #[derive(Clone, Copy, Debug)]
    enum Kind {
        Group(usize),
        Batch,
    }

    #[derive(Clone, Copy, Debug)]
    struct Case {
        kind: Kind,
        n: usize,
        c: usize,
        hw: usize,
        relu: bool,
        offset: f64,
    }

    impl Case {
        fn set(&self, s: usize, ch: usize) -> usize {
            match self.kind {
                Kind::Group(g) => s * g + ch / (self.c / g),
                Kind::Batch => ch,
            }
        }
        fn nsets(&self) -> usize {
            match self.kind {
                Kind::Group(g) => self.n * g,
                Kind::Batch => self.c,
            }
        }
    }

    const EPS: f32 = 1e-5;

    struct Data {
        x: Vec<f32>,
        gamma: Vec<f32>,
        beta: Vec<f32>,
        dy: Vec<f32>,
    }

    fn data(cs: &Case, seed: u64) -> Data {
        let mut r = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
        let len = cs.n * cs.c * cs.hw;
        let mut x = r.uniform(-2.0, 2.0, len);
        // Per-channel mean shifts so the sets are not all centred at zero.
        for (i, v) in x.iter_mut().enumerate() {
            *v += (cs.offset * (1.0 + ((i / cs.hw) % cs.c) as f64 * 0.1)) as f32;
        }
        let mut gamma = r.uniform(0.5, 1.5, cs.c);
        for (i, g) in gamma.iter_mut().enumerate() {
            if i % 3 == 2 {
                *g = -*g;
            }
        }
        Data {
            x,
            gamma,
            beta: r.uniform(-0.5, 0.5, cs.c),
            dy: r.uniform(-1.0, 1.0, len),
        }
    }

    fn idx(cs: &Case, s: usize, ch: usize, p: usize) -> usize {
        (s * cs.c + ch) * cs.hw + p
    }

    /// f64 reference forward: (y, mean per set, rstd per set).
    fn ref_forward(
        cs: &Case,
        x: &[f64],
        gamma: &[f64],
        beta: &[f64],
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let ns = cs.nsets();
        let (mut sum, mut cnt) = (vec![0f64; ns], vec![0f64; ns]);
        for s in 0..cs.n {
            for ch in 0..cs.c {
                for p in 0..cs.hw {
                    sum[cs.set(s, ch)] += x[idx(cs, s, ch, p)];
                    cnt[cs.set(s, ch)] += 1.0;
                }
            }
        }
        let mean: Vec<f64> = sum.iter().zip(&cnt).map(|(s, c)| s / c).collect();
        let mut sq = vec![0f64; ns];
        for s in 0..cs.n {
            for ch in 0..cs.c {
                for p in 0..cs.hw {
                    let k = cs.set(s, ch);
                    sq[k] += (x[idx(cs, s, ch, p)] - mean[k]).powi(2);
                }
            }
        }
        let rstd: Vec<f64> = sq
            .iter()
            .zip(&cnt)
            .map(|(q, c)| 1.0 / (q / c + EPS as f64).sqrt())
            .collect();
        let mut y = vec![0f64; x.len()];
        for s in 0..cs.n {
            for ch in 0..cs.c {
                let k = cs.set(s, ch);
                for p in 0..cs.hw {
                    let i = idx(cs, s, ch, p);
                    let v = gamma[ch] * (x[i] - mean[k]) * rstd[k] + beta[ch];
                    y[i] = if cs.relu { v.max(0.0) } else { v };
                }
            }
        }
        (y, mean, rstd)
    }

    /// f64 reference backward with the given ReLU mask: (dx, dgamma, dbeta).
    fn ref_backward(
        cs: &Case,
        x: &[f64],
        dy: &[f64],
        gamma: &[f64],
        beta: &[f64],
        mask: &[bool],
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (_, mean, rstd) = ref_forward(cs, x, gamma, beta);
        let ns = cs.nsets();
        let (mut m1, mut m2, mut cnt) = (vec![0f64; ns], vec![0f64; ns], vec![0f64; ns]);
        let (mut dg, mut db) = (vec![0f64; cs.c], vec![0f64; cs.c]);
        let g = |i: usize| if cs.relu && !mask[i] { 0.0 } else { dy[i] };
        for s in 0..cs.n {
            for ch in 0..cs.c {
                let k = cs.set(s, ch);
                for p in 0..cs.hw {
                    let i = idx(cs, s, ch, p);
                    let xhat = (x[i] - mean[k]) * rstd[k];
                    m1[k] += g(i) * gamma[ch];
                    m2[k] += g(i) * gamma[ch] * xhat;
                    cnt[k] += 1.0;
                    db[ch] += g(i);
                    dg[ch] += g(i) * xhat;
                }
            }
        }
        let mut dx = vec![0f64; x.len()];
        for s in 0..cs.n {
            for ch in 0..cs.c {
                let k = cs.set(s, ch);
                for p in 0..cs.hw {
                    let i = idx(cs, s, ch, p);
                    let xhat = (x[i] - mean[k]) * rstd[k];
                    dx[i] = rstd[k] * (g(i) * gamma[ch] - m1[k] / cnt[k] - xhat * m2[k] / cnt[k]);
                }
            }
        }
        (dx, dg, db)
    }

    struct Out {
        y: Vec<f32>,
        stats: NormStats,
        var: Option<Vec<f32>>,
        dx: Vec<f32>,
        dgamma: Vec<f32>,
        dbeta: Vec<f32>,
    }

    fn run(cs: &Case, d: &Data) -> Out {
        let (n, c, hw, relu) = (cs.n, cs.c, cs.hw, cs.relu);
        match cs.kind {
            Kind::Group(g) => {
                let (y, stats) =
                    group_norm_forward(&d.x, n, c, hw, g, &d.gamma, &d.beta, EPS, relu);
                let (dx, dgamma, dbeta) =
                    group_norm_backward(&d.x, &d.dy, n, c, hw, g, &d.gamma, &d.beta, &stats, relu);
                Out {
                    y,
                    stats,
                    var: None,
                    dx,
                    dgamma,
                    dbeta,
                }
            }
            Kind::Batch => {
                let (y, stats, var) =
                    batch_norm_forward(&d.x, n, c, hw, &d.gamma, &d.beta, EPS, relu);
                let (dx, dgamma, dbeta) =
                    batch_norm_backward(&d.x, &d.dy, n, c, hw, &d.gamma, &d.beta, &stats, relu);
                Out {
                    y,
                    stats,
                    var: Some(var),
                    dx,
                    dgamma,
                    dbeta,
                }
            }
        }
    }

    fn f64s(v: &[f32]) -> Vec<f64> {
        v.iter().map(|&v| v as f64).collect()
    }

    fn assert_close(what: &str, cs: &Case, got: &[f32], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len(), "{what} {cs:?}: length");
        let scale = want.iter().fold(1f64, |m, v| m.max(v.abs()));
        for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g as f64 - w).abs() <= tol * scale,
                "{what} {cs:?}: [{i}] got {g}, want {w} (scale {scale})"
            );
        }
    }

    fn cases() -> Vec<Case> {
        let g = |n, c, hw, groups, relu, offset| Case {
            kind: Kind::Group(groups),
            n,
            c,
            hw,
            relu,
            offset,
        };
        let b = |n, c, hw, relu, offset| Case {
            kind: Kind::Batch,
            n,
            c,
            hw,
            relu,
            offset,
        };
        vec![
            g(2, 6, 35, 3, true, 0.0),
            g(2, 6, 35, 3, false, 3.0),
            g(1, 8, 7, 1, true, 0.0),
            g(3, 5, 6, 5, true, 1.0),
            g(1, 4, 1, 4, false, 0.0),
            g(2, 3, 1, 1, true, 0.0),
            g(4, 12, 9, 4, false, 0.0),
            g(2, 16, 1100, 4, true, 2.0),
            g(2, 8, 300, 2, true, 50.0), // |mean| >> std
            b(2, 3, 35, true, 0.0),
            b(2, 3, 35, false, 3.0),
            b(1, 4, 1, false, 0.0),
            b(1, 5, 7, true, 0.0),
            b(7, 3, 1, true, 1.0),
            b(3, 2, 1500, false, 2.0),
            b(5, 6, 9, true, 0.0),
            b(4, 3, 500, false, 50.0), // |mean| >> std
        ]
    }

    #[test]
    fn matches_f64_reference() {
        for (seed, cs) in cases().iter().enumerate() {
            let d = data(cs, seed as u64 + 1);
            let out = run(cs, &d);
            let (x, gamma, beta) = (f64s(&d.x), f64s(&d.gamma), f64s(&d.beta));
            let (y, mean, rstd) = ref_forward(cs, &x, &gamma, &beta);
            assert_close("y", cs, &out.y, &y, 1e-5);
            assert_close("mean", cs, &out.stats.mean, &mean, 1e-6);
            // rstd is 1/sqrt(eps) ~ 316 for single-element sets; relative check.
            assert_close("rstd", cs, &out.stats.rstd, &rstd, 1e-5);
            if let Some(var) = &out.var {
                let want: Vec<f64> = rstd.iter().map(|r| 1.0 / (r * r) - EPS as f64).collect();
                assert_close("batch_var", cs, var, &want, 1e-5);
            }
            // The kernel's own output defines the ReLU mask (y > 0).
            let mask: Vec<bool> = out.y.iter().map(|&v| v > 0.0).collect();
            let (dx, dg, db) = ref_backward(cs, &x, &f64s(&d.dy), &gamma, &beta, &mask);
            assert_close("dx", cs, &out.dx, &dx, 2e-5);
            assert_close("dgamma", cs, &out.dgamma, &dg, 2e-5);
            assert_close("dbeta", cs, &out.dbeta, &db, 2e-5);
        }
    }

    /// Gradients of L = sum(y * r) against central differences of the f64 reference.
    #[test]
    fn matches_finite_differences() {
        let h = 1e-5;
        for (seed, cs) in cases().iter().enumerate() {
            let d = data(cs, seed as u64 + 100);
            let out = run(cs, &d); // d.dy plays r
            let (x, gamma, beta, r) = (f64s(&d.x), f64s(&d.gamma), f64s(&d.beta), f64s(&d.dy));
            let loss = |x: &[f64], gamma: &[f64], beta: &[f64]| -> f64 {
                let (y, _, _) = ref_forward(cs, x, gamma, beta);
                y.iter().zip(&r).map(|(a, b)| a * b).sum()
            };
            let fd = |v: &mut Vec<f64>, i: usize, f: &dyn Fn(&[f64]) -> f64| -> f64 {
                let o = v[i];
                v[i] = o + h;
                let lp = f(v);
                v[i] = o - h;
                let lm = f(v);
                v[i] = o;
                (lp - lm) / (2.0 * h)
            };
            let check = |what: &str, got: f32, want: f64| {
                assert!(
                    (got as f64 - want).abs() <= 1e-3 * (1.0 + want.abs()),
                    "{what} {cs:?}: got {got}, finite difference {want}"
                );
            };
            let len = x.len();
            for i in [0, len / 3, len / 2, len - 1] {
                let want = fd(&mut x.clone(), i, &|xv| loss(xv, &gamma, &beta));
                check(&format!("dx[{i}]"), out.dx[i], want);
            }
            for ch in [0, cs.c / 2, cs.c - 1] {
                let want = fd(&mut gamma.clone(), ch, &|gv| loss(&x, gv, &beta));
                check(&format!("dgamma[{ch}]"), out.dgamma[ch], want);
                let want = fd(&mut beta.clone(), ch, &|bv| loss(&x, &gamma, bv));
                check(&format!("dbeta[{ch}]"), out.dbeta[ch], want);
            }
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn identical_for_any_thread_count() {
        let shapes = [
            Case {
                kind: Kind::Group(4),
                n: 9,
                c: 16,
                hw: 300,
                relu: true,
                offset: 1.0,
            },
            Case {
                kind: Kind::Group(2),
                n: 64,
                c: 4,
                hw: 1,
                relu: false,
                offset: 0.0,
            },
            Case {
                kind: Kind::Batch,
                n: 9,
                c: 5,
                hw: 777,
                relu: true,
                offset: 1.0,
            },
            Case {
                kind: Kind::Batch,
                n: 3000,
                c: 3,
                hw: 1,
                relu: true,
                offset: 0.0,
            },
        ];
        for (seed, cs) in shapes.iter().enumerate() {
            let d = data(cs, seed as u64 + 7);
            let outs: Vec<Out> = [1, 2, 3]
                .iter()
                .map(|&k| {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(k)
                        .build()
                        .unwrap();
                    pool.install(|| run(cs, &d))
                })
                .collect();
            for o in &outs[1..] {
                let a = &outs[0];
                assert_eq!(bits(&o.y), bits(&a.y), "y {cs:?}");
                assert_eq!(bits(&o.stats.mean), bits(&a.stats.mean), "mean {cs:?}");
                assert_eq!(bits(&o.stats.rstd), bits(&a.stats.rstd), "rstd {cs:?}");
                assert_eq!(
                    o.var.as_deref().map(bits),
                    a.var.as_deref().map(bits),
                    "var {cs:?}"
                );
                assert_eq!(bits(&o.dx), bits(&a.dx), "dx {cs:?}");
                assert_eq!(bits(&o.dgamma), bits(&a.dgamma), "dgamma {cs:?}");
                assert_eq!(bits(&o.dbeta), bits(&a.dbeta), "dbeta {cs:?}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "multiple of groups")]
    fn rejects_groups_not_dividing_channels() {
        let x = vec![0f32; 6];
        let _ = group_norm_forward(&x, 1, 6, 1, 4, &[1.0; 6], &[0.0; 6], EPS, false);
    }

    /// Single-threaded forward+backward timings (median of 5):
    /// `cargo test --release norm::tests::timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn timing() {
        let shapes = [
            Case {
                kind: Kind::Batch,
                n: 62,
                c: 64,
                hw: 38 * 38,
                relu: true,
                offset: 0.0,
            },
            Case {
                kind: Kind::Group(16),
                n: 496,
                c: 32,
                hw: 32 * 32,
                relu: true,
                offset: 0.0,
            },
            Case {
                kind: Kind::Group(16),
                n: 496,
                c: 64,
                hw: 16 * 16,
                relu: false,
                offset: 0.0,
            },
        ];
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let median = |f: &mut dyn FnMut()| -> f64 {
            let mut t: Vec<f64> = (0..6)
                .map(|_| {
                    let s = std::time::Instant::now();
                    f();
                    s.elapsed().as_secs_f64() * 1e3
                })
                .skip(1)
                .collect();
            t.sort_by(f64::total_cmp);
            t[2]
        };
        for cs in &shapes {
            let d = data(cs, 1);
            let total = median(&mut || {
                std::hint::black_box(pool.install(|| run(cs, &d)));
            });
            // Floor: first touch of two fresh output buffers (y, dx) of the same size.
            let len = d.x.len();
            let alloc = median(&mut || {
                let (mut a, mut b) = (vec![0f32; len], vec![0f32; len]);
                a.iter_mut().chain(b.iter_mut()).for_each(|v| *v = 1.0);
                std::hint::black_box((a, b));
            });
            println!("{cs:?}: fwd+bwd median {total:.2} ms (allocating+touching 2 outputs alone: {alloc:.2} ms)");
        }
    }
}
