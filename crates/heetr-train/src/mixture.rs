//! Suggesting the pretraining mixture p_D: kernel mean matching (Huang et al., NIPS 2006) on
//! the simplex.
//!
//! Each dataset is a cloud of frame embeddings (the frozen encoder's centre crop, as the
//! embedding cache holds them). With an RBF kernel k, the candidates mixed with weights w have
//! the mean embedding sum_i w_i mu_i in k's feature space, and its squared distance to the
//! target's mean mu_T (the squared MMD) is a quadratic in w:
//!
//! ```text
//! D(w) = w' K w - 2 w' kappa + k_TT,   K_ij = mean k(x in i, y in j),  kappa_i = mean k(x in i, t in T)
//! ```
//!
//! So the closest weights solve a small QP over the simplex, with an optional floor and cap per
//! dataset and a least total share for the MS datasets (their action loss is what keeps the
//! representation from collapsing); clarabel solves it. Bandwidth: k(x, y) = exp(-|x - y|^2 /
//! m), m the median squared distance between the pooled points (the median heuristic).

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use heetr_data::Dataset;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::{Result, TrainError};

/// The median is taken over the pairs of at most this many pooled points (evenly spaced).
const MEDIAN_POINTS: usize = 2000;

fn bad(msg: impl Into<String>) -> TrainError {
    TrainError::Mixture(msg.into())
}

/// One dataset's embeddings, row-major `n x dim`.
pub struct Cloud<'a> {
    pub name: &'a str,
    pub points: &'a [f32],
    /// Holds actions (its batches carry the action loss).
    pub ms: bool,
}

/// Per-candidate floor and cap on the weight, and the least total weight of the MS candidates.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    pub floor: Vec<f64>,
    pub cap: Vec<f64>,
    pub ms_min: f64,
}

impl Bounds {
    /// No floor, no cap, no MS share, for `n` candidates.
    pub fn free(n: usize) -> Self {
        Self {
            floor: vec![0.0; n],
            cap: vec![1.0; n],
            ms_min: 0.0,
        }
    }

    /// The first bound `w` breaks, in words (None: `w` is inside every bound).
    pub fn violation(&self, names: &[&str], ms: &[bool], w: &[f64]) -> Option<String> {
        const EPS: f64 = 1e-9;
        for (i, n) in names.iter().enumerate() {
            if w[i] < self.floor[i] - EPS {
                return Some(format!("{n} {:.4} < its floor {}", w[i], self.floor[i]));
            }
            if w[i] > self.cap[i] + EPS {
                return Some(format!("{n} {:.4} > its cap {}", w[i], self.cap[i]));
            }
        }
        let share: f64 = (0..w.len()).filter(|&i| ms[i]).map(|i| w[i]).sum();
        (share < self.ms_min - EPS)
            .then(|| format!("MS share {share:.4} < --ms-min {}", self.ms_min))
    }
}

/// What [`suggest`] found.
#[derive(Debug, Clone, Serialize)]
pub struct Suggestion {
    pub names: Vec<String>,
    pub weights: Vec<f64>,
    /// The kernel's m: the median squared distance between the pooled points.
    pub median_sq_dist: f64,
    /// Squared MMD to the target of the suggested mixture, of uniform weights, and of each
    /// candidate alone.
    pub distance: f64,
    pub uniform_distance: f64,
    /// Which bound uniform weights break (None: inside them), so a uniform mixture closer to
    /// the target than the suggestion reads as what it is.
    pub uniform_outside: Option<String>,
    pub single_distance: Vec<f64>,
    /// Points per cloud: target first, then the candidates.
    pub points: Vec<usize>,
    /// Seconds for the kernel means and the QP (not the embedding).
    pub solve_s: f64,
    /// clarabel's status (`Solved` or `AlmostSolved`).
    pub status: String,
    /// The QP, to score other weights (e.g. a config's own) on the same kernel.
    #[serde(skip)]
    pub problem: Problem,
}

/// The QP's data: D(w) = w' K w - 2 w' kappa + k_tt.
#[derive(Debug, Clone)]
pub struct Problem {
    pub k: Vec<Vec<f64>>,
    pub kappa: Vec<f64>,
    pub k_tt: f64,
}

impl Problem {
    pub fn new(target: &[f32], cands: &[&[f32]], dim: usize, m: f64) -> Self {
        let c = cands.len();
        let mut k = vec![vec![0.0; c]; c];
        for i in 0..c {
            for j in i..c {
                k[i][j] = mean_kernel(cands[i], cands[j], dim, m);
                k[j][i] = k[i][j];
            }
        }
        Self {
            k,
            kappa: cands
                .iter()
                .map(|x| mean_kernel(x, target, dim, m))
                .collect(),
            k_tt: mean_kernel(target, target, dim, m),
        }
    }

    /// Squared MMD between the mixture `w` and the target (clamped at 0 against rounding).
    pub fn distance(&self, w: &[f64]) -> f64 {
        let mut d = self.k_tt;
        for (i, wi) in w.iter().enumerate() {
            d -= 2.0 * wi * self.kappa[i];
            for (j, wj) in w.iter().enumerate() {
                d += wi * wj * self.k[i][j];
            }
        }
        d.max(0.0)
    }
}

fn sq_dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = (x - y) as f64;
            d * d
        })
        .sum()
}

/// Mean of exp(-|x - y|^2 / m) over all pairs of rows of `a` and `b`.
fn mean_kernel(a: &[f32], b: &[f32], dim: usize, m: f64) -> f64 {
    let mut s = 0.0;
    for x in a.chunks_exact(dim) {
        for y in b.chunks_exact(dim) {
            s += (-sq_dist(x, y) / m).exp();
        }
    }
    s / ((a.len() / dim) * (b.len() / dim)) as f64
}

/// The median squared distance between distinct pooled points (at most [`MEDIAN_POINTS`] of
/// them, evenly spaced, so every cloud is represented in proportion).
pub fn median_sq_distance(clouds: &[&[f32]], dim: usize) -> f64 {
    let pooled: Vec<&[f32]> = clouds.iter().flat_map(|c| c.chunks_exact(dim)).collect();
    let stride = pooled.len().div_ceil(MEDIAN_POINTS).max(1);
    let pts: Vec<&[f32]> = pooled.into_iter().step_by(stride).collect();
    let mut d = Vec::with_capacity(pts.len() * pts.len().saturating_sub(1) / 2);
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            d.push(sq_dist(pts[i], pts[j]));
        }
    }
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    *d.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Says what makes the bounds infeasible or meaningless, before anything is solved.
pub fn check_bounds(names: &[&str], ms: &[bool], b: &Bounds) -> Result<()> {
    for (i, n) in names.iter().enumerate() {
        let (f, c) = (b.floor[i], b.cap[i]);
        if !(0.0..=1.0).contains(&f) || !(0.0..=1.0).contains(&c) || f > c {
            return Err(bad(format!(
                "candidate {n}: floor {f} and cap {c} must satisfy 0 <= floor <= cap <= 1"
            )));
        }
    }
    let floors: f64 = b.floor.iter().sum();
    let caps: f64 = b.cap.iter().sum();
    if floors > 1.0 + 1e-12 {
        return Err(bad(format!(
            "the floors add up to {floors}, over 1: lower some --floor"
        )));
    }
    if caps < 1.0 - 1e-12 {
        return Err(bad(format!(
            "the caps add up to {caps}, under 1: raise some --cap"
        )));
    }
    if !(0.0..=1.0).contains(&b.ms_min) {
        return Err(bad(format!("--ms-min {} is not in [0, 1]", b.ms_min)));
    }
    if b.ms_min > 0.0 {
        let ms_caps: f64 = (0..names.len()).filter(|&i| ms[i]).map(|i| b.cap[i]).sum();
        if !ms.iter().any(|&m| m) {
            return Err(bad(format!(
                "--ms-min {}: no candidate holds actions (MS); add one or pass --ms-min 0",
                b.ms_min
            )));
        }
        if ms_caps < b.ms_min - 1e-12 {
            return Err(bad(format!(
                "--ms-min {} is over the MS candidates' caps ({ms_caps})",
                b.ms_min
            )));
        }
        let md_floors: f64 = (0..names.len())
            .filter(|&i| !ms[i])
            .map(|i| b.floor[i])
            .sum();
        if md_floors + b.ms_min > 1.0 + 1e-12 {
            return Err(bad(format!(
                "--ms-min {} plus the MD candidates' floors ({md_floors}) is over 1",
                b.ms_min
            )));
        }
    }
    Ok(())
}

/// min_w D(w) over the simplex within `b` (clarabel; `ms` marks the MS candidates).
pub fn solve(p: &Problem, ms: &[bool], b: &Bounds) -> Result<(Vec<f64>, String)> {
    let n = p.kappa.len();
    // clarabel: min 1/2 x'Px + q'x  s.t.  Ax + s = b, s in the cones
    let pm: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if j >= i { 2.0 * p.k[i][j] } else { 0.0 })
                .collect()
        })
        .collect();
    let q: Vec<f64> = p.kappa.iter().map(|k| -2.0 * k).collect();
    let mut rows = vec![vec![1.0; n]];
    let mut rhs = vec![1.0];
    for i in 0..n {
        let mut r = vec![0.0; n];
        r[i] = -1.0;
        rows.push(r);
        rhs.push(-b.floor[i]);
    }
    for i in (0..n).filter(|&i| b.cap[i] < 1.0) {
        let mut r = vec![0.0; n];
        r[i] = 1.0;
        rows.push(r);
        rhs.push(b.cap[i]);
    }
    if b.ms_min > 0.0 {
        rows.push(ms.iter().map(|&m| if m { -1.0 } else { 0.0 }).collect());
        rhs.push(-b.ms_min);
    }
    let cones = [ZeroConeT(1), NonnegativeConeT(rows.len() - 1)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .map_err(|e| bad(format!("clarabel settings: {e}")))?;
    let pm = CscMatrix::from(&pm);
    let am = CscMatrix::from(&rows);
    let mut solver = DefaultSolver::new(&pm, &q, &am, &rhs, &cones, settings)
        .map_err(|e| bad(format!("clarabel rejected the problem: {e:?}")))?;
    solver.solve();
    let status = solver.solution.status;
    if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return Err(bad(format!("clarabel did not solve the QP: {status:?}")));
    }
    // interior-point answers sit within ~1e-9 of the bounds: clip and renormalise
    let mut w: Vec<f64> = solver.solution.x.iter().map(|x| x.max(0.0)).collect();
    let s: f64 = w.iter().sum();
    w.iter_mut().for_each(|x| *x /= s);
    Ok((w, format!("{status:?}")))
}

/// The weights of `cands` whose mixture is closest to `target` (see the module doc).
pub fn suggest(target: &Cloud, cands: &[Cloud], dim: usize, b: &Bounds) -> Result<Suggestion> {
    if cands.len() < 2 {
        return Err(bad(format!(
            "{} candidate dataset(s): a mixture needs at least two (one gets weight 1)",
            cands.len()
        )));
    }
    for c in std::iter::once(target).chain(cands) {
        if c.points.is_empty() || dim == 0 || c.points.len() % dim != 0 {
            return Err(bad(format!(
                "{}: no frame embeddings (a dataset without video, or an empty one)",
                c.name
            )));
        }
        if c.points.iter().any(|x| !x.is_finite()) {
            return Err(bad(format!(
                "{}: the encoder's embeddings hold NaN or infinity: the checkpoint is broken",
                c.name
            )));
        }
    }
    let names: Vec<&str> = cands.iter().map(|c| c.name).collect();
    let ms: Vec<bool> = cands.iter().map(|c| c.ms).collect();
    check_bounds(&names, &ms, b)?;
    let all: Vec<&[f32]> = std::iter::once(target.points)
        .chain(cands.iter().map(|c| c.points))
        .collect();
    let m = median_sq_distance(&all, dim);
    if m <= 0.0 {
        return Err(bad(
            "every embedding is the same point: the encoder has collapsed, no mixture can be told apart",
        ));
    }
    let t0 = Instant::now();
    let p = Problem::new(target.points, &all[1..], dim, m);
    let (weights, status) = solve(&p, &ms, b)?;
    let solve_s = t0.elapsed().as_secs_f64();
    let n = cands.len();
    let single = (0..n)
        .map(|i| {
            p.distance(
                &(0..n)
                    .map(|j| f64::from(u8::from(i == j)))
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    Ok(Suggestion {
        names: names.iter().map(|s| s.to_string()).collect(),
        distance: p.distance(&weights),
        uniform_distance: p.distance(&vec![1.0 / n as f64; n]),
        uniform_outside: b.violation(&names, &ms, &vec![1.0 / n as f64; n]),
        single_distance: single,
        points: all.iter().map(|c| c.len() / dim).collect(),
        weights,
        median_sq_dist: m,
        solve_s,
        status,
        problem: p,
    })
}

/// Up to `n` frames of `ds`, drawn uniformly over the steps of its video episodes (seeded), as
/// one byte buffer per camera of `cameras` (matched by name, as training matches them).
pub fn sample_frames(
    ds: &Dataset,
    cameras: &[String],
    image_size: usize,
    n: usize,
    seed: u64,
) -> Result<Vec<Vec<u8>>> {
    let mut steps: Vec<(usize, usize)> = Vec::new();
    for (i, e) in ds.episodes().iter().enumerate() {
        if e.meta.has.video {
            steps.extend((0..e.meta.num_steps as usize).map(|t| (i, t)));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    steps.shuffle(&mut rng);
    steps.truncate(n);
    steps.sort_unstable();
    let mut out = vec![Vec::new(); cameras.len()];
    let mut at = 0;
    while at < steps.len() {
        let ep = steps[at].0;
        let data = heetr_data::EpisodeReader::open(ds.path_of(ep))?.decode()?;
        let info = &data.meta.info.cameras;
        let map = cameras
            .iter()
            .map(|cam| {
                let j = info.iter().position(|c| &c.name == cam).ok_or_else(|| {
                    bad(format!(
                        "{}: no camera `{cam}` (the checkpoint's encoders need {cameras:?})",
                        ds.path_of(ep).display()
                    ))
                })?;
                if (info[j].height, info[j].width) != (image_size as u32, image_size as u32) {
                    return Err(bad(format!(
                        "{}: camera `{cam}` frames are {}x{}, the checkpoint's image_size is {image_size}",
                        ds.path_of(ep).display(),
                        info[j].height,
                        info[j].width
                    )));
                }
                Ok(j)
            })
            .collect::<Result<Vec<_>>>()?;
        while at < steps.len() && steps[at].0 == ep {
            for (c, &j) in map.iter().enumerate() {
                out[c].extend_from_slice(data.frame(j, steps[at].1));
            }
            at += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    const DIM: usize = 4;

    /// `n` points around `centre` (uniform noise of std 1).
    fn cloud(centre: f32, n: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n * DIM)
            .map(|_| centre + rng.gen_range(-1.732f32..1.732))
            .collect()
    }

    fn clouds<'a>(names: &[&'a str], pts: &'a [Vec<f32>], ms: &[bool]) -> Vec<Cloud<'a>> {
        names
            .iter()
            .zip(pts)
            .zip(ms)
            .map(|((n, p), &ms)| Cloud {
                name: n,
                points: p,
                ms,
            })
            .collect()
    }

    #[test]
    fn the_qp_agrees_with_the_closed_form_on_two_datasets() {
        let (a, b) = (cloud(0.0, 150, 1), cloud(3.0, 150, 2));
        // target: 30 % a, 70 % b, drawn afresh
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (ta, tb) = (cloud(0.0, 150, 4), cloud(3.0, 150, 5));
        let t: Vec<f32> = (0..150)
            .flat_map(|i| {
                let src = if rng.gen_bool(0.3) { &ta } else { &tb };
                src[i * DIM..(i + 1) * DIM].to_vec()
            })
            .collect();
        let m = median_sq_distance(&[&t, &a, &b], DIM);
        let p = Problem::new(&t, &[&a, &b], DIM, m);
        let (k, kap) = (&p.k, &p.kappa);
        let w1 = ((k[1][1] - k[0][1] + kap[0] - kap[1]) / (k[0][0] - 2.0 * k[0][1] + k[1][1]))
            .clamp(0.0, 1.0);
        let (w, status) = solve(&p, &[false, false], &Bounds::free(2)).unwrap();
        assert_eq!(status, "Solved");
        assert!((w[0] - w1).abs() < 1e-5, "qp {w:?} vs closed form {w1}");
        assert!((w1 - 0.3).abs() < 0.12, "near the target's 30 %: {w1}");
        assert!(p.distance(&w) <= p.distance(&[0.5, 0.5]) + 1e-12);
    }

    #[test]
    fn weights_stay_on_the_simplex_within_floor_cap_and_ms_share() {
        let pts = vec![cloud(0.0, 80, 1), cloud(2.0, 80, 2), cloud(4.0, 80, 3)];
        let t = cloud(0.0, 80, 4); // all the pull is towards the first
        let c = clouds(&["a", "b", "ms"], &pts, &[false, false, true]);
        let b = Bounds {
            floor: vec![0.0, 0.1, 0.0],
            cap: vec![0.5, 1.0, 1.0],
            ms_min: 0.3,
        };
        let s = suggest(
            &Cloud {
                name: "t",
                points: &t,
                ms: false,
            },
            &c,
            DIM,
            &b,
        )
        .unwrap();
        let w = &s.weights;
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{w:?}");
        assert!(w[0] <= 0.5 + 1e-6 && w[0] > 0.45, "capped at 0.5: {w:?}");
        assert!(w[1] >= 0.1 - 1e-6, "floor: {w:?}");
        assert!(w[2] >= 0.3 - 1e-6, "ms share: {w:?}");
        assert!(s.distance < s.uniform_distance, "{s:?}");
        assert_eq!(s.uniform_outside, None, "1/3 each is inside these bounds");
        assert_eq!(
            b.violation(&["a", "b", "ms"], &[false, false, true], w),
            None
        );
        let names = ["a", "b", "ms"];
        let ms = [false, false, true];
        let v = |w: &[f64]| b.violation(&names, &ms, w).unwrap_or_default();
        assert!(
            v(&[0.6, 0.1, 0.3]).starts_with("a 0.6000 > its cap"),
            "{}",
            v(&[0.6, 0.1, 0.3])
        );
        assert!(v(&[0.45, 0.05, 0.5]).starts_with("b 0.0500 < its floor"));
        assert_eq!(v(&[0.5, 0.3, 0.2]), "MS share 0.2000 < --ms-min 0.3");
    }

    #[test]
    fn a_target_drawn_from_one_candidate_gets_nearly_all_the_weight_and_duplicates_split_it() {
        let pts = vec![cloud(0.0, 100, 1), cloud(2.5, 100, 2), cloud(-2.5, 100, 3)];
        let t = cloud(2.5, 100, 9); // the second's distribution, another sample
        let tc = Cloud {
            name: "t",
            points: &t,
            ms: false,
        };
        let c = clouds(&["a", "b", "c"], &pts, &[false; 3]);
        let s = suggest(&tc, &c, DIM, &Bounds::free(3)).unwrap();
        assert!(s.weights[1] > 0.9, "{:?}", s.weights);
        assert!(s.single_distance[1] < s.single_distance[0]);

        let dup = vec![pts[0].clone(), pts[1].clone(), pts[1].clone()];
        let c = clouds(&["a", "b", "b2"], &dup, &[false; 3]);
        let s2 = suggest(&tc, &c, DIM, &Bounds::free(3)).unwrap();
        let w = &s2.weights;
        assert!((w[1] - w[2]).abs() < 1e-3, "split evenly: {w:?}");
        let alone = suggest(
            &tc,
            &clouds(&["a", "b"], &pts[..2], &[false; 2]),
            DIM,
            &Bounds::free(2),
        )
        .unwrap();
        assert!(
            (w[1] + w[2] - alone.weights[1]).abs() < 1e-3,
            "{w:?} vs {:?}",
            alone.weights
        );
    }

    #[test]
    fn bad_inputs_get_one_clear_line() {
        let pts = vec![cloud(0.0, 10, 1), cloud(1.0, 10, 2)];
        let t = cloud(0.0, 10, 3);
        let tc = Cloud {
            name: "target",
            points: &t,
            ms: false,
        };
        let err = |c: &[Cloud], b: &Bounds| suggest(&tc, c, DIM, b).unwrap_err().to_string();
        let two = clouds(&["a", "b"], &pts, &[false, true]);
        assert!(err(&two[..1], &Bounds::free(1)).contains("at least two"));
        let empty: Vec<f32> = vec![];
        let c = [
            Cloud {
                name: "empty",
                points: &empty,
                ms: false,
            },
            Cloud {
                name: "b",
                points: &pts[1],
                ms: false,
            },
        ];
        assert!(err(&c, &Bounds::free(2)).contains("empty: no frame embeddings"));
        let mut nan = pts[0].clone();
        nan[5] = f32::NAN;
        let c = [
            Cloud {
                name: "nan",
                points: &nan,
                ms: false,
            },
            Cloud {
                name: "b",
                points: &pts[1],
                ms: false,
            },
        ];
        assert!(err(&c, &Bounds::free(2)).contains("nan: the encoder's embeddings hold NaN"));
        let over = Bounds {
            floor: vec![0.6, 0.6],
            ..Bounds::free(2)
        };
        assert!(err(&two, &over).contains("floors add up to 1.2"));
        let under = Bounds {
            cap: vec![0.3, 0.3],
            ..Bounds::free(2)
        };
        assert!(err(&two, &under).contains("caps add up to 0.6"));
        let none_ms = clouds(&["a", "b"], &pts, &[false, false]);
        let ms = Bounds {
            ms_min: 0.5,
            ..Bounds::free(2)
        };
        assert!(err(&none_ms, &ms).contains("no candidate holds actions"));
        let same = vec![vec![1.0f32; 4 * DIM], vec![1.0f32; 4 * DIM]];
        let ones = vec![1.0f32; 4 * DIM];
        let c = clouds(&["a", "b"], &same, &[false; 2]);
        let e = suggest(
            &Cloud {
                name: "t",
                points: &ones,
                ms: false,
            },
            &c,
            DIM,
            &Bounds::free(2),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("collapsed"), "{e}");
    }
}
