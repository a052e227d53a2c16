//! Max-pool (square window, one stride, zero padding that never wins: padded cells count as
//! -inf) on NCHW `f32` slices, with the argmax of every output kept for the backward scatter.
//! burn-flex's pool is as slow as PyTorch's here; this one is one pass, parallel over planes.

use rayon::prelude::*;

use crate::alloc::par_collect;

/// Output side of a pool over `len` with window `k`, `stride`, `pad` (floor mode).
fn out_len(len: usize, k: usize, stride: usize, pad: usize) -> usize {
    (len + 2 * pad - k) / stride + 1
}

/// Output `(height, width)` of a pool over `h x w` with window `(k, stride, pad)`.
pub fn out_hw((h, w): (usize, usize), (k, stride, pad): (usize, usize, usize)) -> (usize, usize) {
    (out_len(h, k, stride, pad), out_len(w, k, stride, pad))
}

/// Forward: `x` `[planes, h, w]` -> (`[planes, ho, wo]`, the flat in-plane index of each max).
pub fn forward(
    x: &[f32],
    (planes, h, w): (usize, usize, usize),
    window: (usize, usize, usize),
) -> (Vec<f32>, Vec<u32>) {
    let (ho, wo) = out_hw((h, w), window);
    let mut y = vec![0f32; planes * ho * wo];
    let mut idx = vec![0u32; planes * ho * wo];
    y.par_chunks_mut(ho * wo)
        .zip(idx.par_chunks_mut(ho * wo))
        .enumerate()
        .for_each(|(i, (y, idx))| {
            let plane = &x[i * h * w..][..h * w];
            for (j, (y, idx)) in y.iter_mut().zip(idx).enumerate() {
                let (best, at) = window_max(plane, (h, w), window, (j / wo, j % wo));
                (*y, *idx) = (best, at as u32);
            }
        });
    (y, idx)
}

/// The forward's values alone (inference: no backward will read the argmax), written once.
pub fn forward_values(
    x: &[f32],
    (planes, h, w): (usize, usize, usize),
    window: (usize, usize, usize),
) -> Vec<f32> {
    let (ho, wo) = out_hw((h, w), window);
    par_collect(planes * ho * wo, ho * wo, 1, |i| {
        let plane = &x[i * h * w..][..h * w];
        (0..ho * wo).map(move |j| window_max(plane, (h, w), window, (j / wo, j % wo)).0)
    })
}

/// The max of output `(oy, ox)`'s window over `plane` and its flat index.
fn window_max(
    plane: &[f32],
    (h, w): (usize, usize),
    (k, stride, pad): (usize, usize, usize),
    (oy, ox): (usize, usize),
) -> (f32, usize) {
    let y0 = (oy * stride).saturating_sub(pad);
    let y1 = (oy * stride + k).saturating_sub(pad).min(h);
    let x0 = (ox * stride).saturating_sub(pad);
    let x1 = (ox * stride + k).saturating_sub(pad).min(w);
    let (mut best, mut at) = (f32::NEG_INFINITY, y0 * w + x0);
    for iy in y0..y1 {
        for (j, &v) in plane[iy * w + x0..iy * w + x1].iter().enumerate() {
            // `>` keeps the first maximum, NaN never replaces (as burn-flex).
            if v > best {
                (best, at) = (v, iy * w + x0 + j);
            }
        }
    }
    (best, at)
}

/// Backward: each output's gradient goes to its argmax (summed where windows overlap).
pub fn backward(dy: &[f32], idx: &[u32], (planes, h, w): (usize, usize, usize)) -> Vec<f32> {
    let per = dy.len() / planes.max(1);
    let mut dx = vec![0f32; planes * h * w];
    dx.par_chunks_mut(h * w).enumerate().for_each(|(i, dx)| {
        for (&g, &j) in dy[i * per..][..per].iter().zip(&idx[i * per..][..per]) {
            dx[j as usize] += g;
        }
    });
    dx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pool_takes_the_window_max_and_routes_its_gradient() {
        // One 4x4 plane, 3x3/2 pad 1 -> 2x2.
        let x: Vec<f32> = (0..16).map(|v| ((v * 7) % 16) as f32).collect();
        let (y, idx) = forward(&x, (1, 4, 4), (3, 2, 1));
        for (o, (&v, &i)) in y.iter().zip(&idx).enumerate() {
            let (oy, ox) = (o / 2, o % 2);
            let mut best = f32::NEG_INFINITY;
            for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(4) {
                for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(4) {
                    best = best.max(x[iy * 4 + ix]);
                }
            }
            assert_eq!(v, best);
            assert_eq!(x[i as usize], v);
        }
        assert_eq!(forward_values(&x, (1, 4, 4), (3, 2, 1)), y);
        let dx = backward(&[1.0, 2.0, 3.0, 4.0], &idx, (1, 4, 4));
        assert_eq!(dx.iter().sum::<f32>(), 10.0);
    }
}
