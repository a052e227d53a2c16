//! Representation health: the effective rank of a batch of image embeddings (Roy & Vetterli:
//! exp of the entropy of the normalised singular values of the centred embedding matrix). A
//! collapsing encoder maps every frame to nearly the same point, and the rank falls toward 1;
//! the paper names this risk for video-only batches (section 2).

use faer::Mat;

/// Singular values of the row-centred `[n, d]` matrix `x` (row-major), largest first.
pub fn singular_values(x: &[f32], n: usize, d: usize) -> Vec<f64> {
    if n == 0 || d == 0 {
        return Vec::new();
    }
    let mut mean = vec![0f64; d];
    for r in 0..n {
        for c in 0..d {
            mean[c] += x[r * d + c] as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let m = Mat::<f64>::from_fn(n, d, |r, c| x[r * d + c] as f64 - mean[c]);
    m.singular_values().unwrap_or_default()
}

/// exp(H(p)) with p_i = s_i / sum(s): 1 for a rank-one matrix, min(n, d) for a flat spectrum;
/// 0 when every row is the same point.
pub fn effective_rank(singular: &[f64]) -> f64 {
    let total: f64 = singular.iter().sum();
    if total.is_nan() || total <= 1e-12 {
        return 0.0;
    }
    let h: f64 = singular
        .iter()
        .map(|s| s / total)
        .filter(|&p| p > 0.0)
        .map(|p| -p * p.ln())
        .sum();
    h.exp()
}

/// Tracks the best rank seen; says when the latest one dropped sharply below it.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct CollapseMonitor {
    /// Highest effective rank so far.
    pub best: f64,
}

impl CollapseMonitor {
    /// Records `rank`; `Some(best)` when it fell below `drop * best`.
    pub fn observe(&mut self, rank: f64, drop: f64) -> Option<f64> {
        let warn = self.best > 0.0 && rank < drop * self.best;
        let best = self.best;
        self.best = self.best.max(rank);
        warn.then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_of_known_matrices() {
        // Rows on a line through the mean: rank one.
        let x: Vec<f32> = (0..8)
            .flat_map(|i| [i as f32, 2.0 * i as f32, 0.0])
            .collect();
        let r = effective_rank(&singular_values(&x, 8, 3));
        assert!((r - 1.0).abs() < 1e-6, "{r}");
        // +-e_i in 4 dims: a flat spectrum.
        let mut y = vec![0f32; 8 * 4];
        for i in 0..4 {
            y[(2 * i) * 4 + i] = 1.0;
            y[(2 * i + 1) * 4 + i] = -1.0;
        }
        let r = effective_rank(&singular_values(&y, 8, 4));
        assert!((r - 4.0).abs() < 1e-6, "{r}");
        assert_eq!(effective_rank(&singular_values(&[1.0; 12], 4, 3)), 0.0);
        let mut m = CollapseMonitor::default();
        assert!(m.observe(10.0, 0.5).is_none());
        assert!(m.observe(6.0, 0.5).is_none());
        assert_eq!(m.observe(4.0, 0.5), Some(10.0));
    }
}
