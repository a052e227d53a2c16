//! Paired comparisons of two methods: the same starts, the same training seeds, the difference
//! of their success rates with an interval, per task x demos and pooled over tasks.
//!
//! The unit is one eval start of one training seed: (seed, variation) of a cell, present in both
//! methods' results. The interval is a two-level bootstrap (resample seeds within each task x
//! demos stratum, then starts within each drawn seed), so it carries the spread between training
//! seeds and not only between starts; the exact McNemar test (a two-sided sign test on the
//! discordant pairs) is beside it, which treats units as independent and so is the looser guard.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::aggregate::{final_group, read_results};
use crate::error::{Result, SweepError};
use crate::spec::{Job, JobKind, Spec};

/// Bootstrap resamples per interval; seeded, so the aggregate is reproducible.
const RESAMPLES: usize = 10_000;
const BOOTSTRAP_SEED: u64 = 0;

/// One row: a stratum (task x demos), or pooled over tasks (`task` None) at one demo count or
/// over everything (`demos` None too).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PairedRow {
    pub task: Option<String>,
    pub demos: Option<u32>,
    /// Paired units (seed x start) and the training seeds they come from.
    pub units: usize,
    pub seeds: usize,
    pub a_successes: usize,
    pub b_successes: usize,
    /// Discordant units: only a succeeded / only b succeeded.
    pub a_only: usize,
    pub b_only: usize,
    /// Success rate of a minus b over the units.
    pub diff: f64,
    /// Two-level bootstrap 95 % interval of `diff` (percentiles).
    pub ci95: (f64, f64),
    /// Exact McNemar two-sided p-value.
    pub p_mcnemar: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Comparison {
    pub a: String,
    pub b: String,
    pub a_label: String,
    pub b_label: String,
    pub rows: Vec<PairedRow>,
}

/// Per training seed: (a succeeded, b succeeded) for each start both evaluated.
type Stratum = BTreeMap<u64, Vec<(bool, bool)>>;

/// Each evaluated cell's variation -> success, keyed by (task, demos, method, seed).
type Cells<'a> = BTreeMap<(&'a str, u32, &'a str, u64), BTreeMap<u64, bool>>;

/// The spec's `paired` comparisons over the cells that have results.
pub fn compare_all(spec: &Spec, jobs: &[Job]) -> Result<Vec<Comparison>> {
    let label = |name: &str| {
        spec.method
            .iter()
            .find(|m| m.name == name)
            .and_then(|m| m.label.clone())
            .unwrap_or_else(|| name.to_string())
    };
    // every cell's report read once, however many pairs it takes part in
    let mut cells = Cells::new();
    if !spec.paired.is_empty() {
        for j in jobs {
            if let JobKind::Cell {
                task,
                demos,
                method,
                seed,
                ..
            } = &j.kind
            {
                if let Some(eps) = episodes(j)? {
                    cells.insert((task.as_str(), *demos, method.as_str(), *seed), eps);
                }
            }
        }
    }
    let mut out = Vec::new();
    for [a, b] in &spec.paired {
        let mut strata = BTreeMap::new();
        for task in &spec.grid.tasks {
            for &demos in &spec.grid.demos {
                strata.insert((task.clone(), demos), stratum(&cells, task, demos, a, b));
            }
        }
        out.push(Comparison {
            a: a.clone(),
            b: b.clone(),
            a_label: label(a),
            b_label: label(b),
            rows: rows(&spec.grid.demos, &strata),
        });
    }
    Ok(out)
}

/// Rows per stratum, then pooled per demo count, then (with several counts) over everything.
fn rows(demos: &[u32], strata: &BTreeMap<(String, u32), Stratum>) -> Vec<PairedRow> {
    let mut rows = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(BOOTSTRAP_SEED);
    for ((task, d), s) in strata {
        rows.push(row(Some(task.clone()), Some(*d), &[s], &mut rng));
    }
    for &d in demos {
        let group: Vec<&Stratum> = strata
            .iter()
            .filter(|((_, k), _)| *k == d)
            .map(|(_, s)| s)
            .collect();
        rows.push(row(None, Some(d), &group, &mut rng));
    }
    if demos.len() > 1 {
        let all: Vec<&Stratum> = strata.values().collect();
        rows.push(row(None, None, &all, &mut rng));
    }
    rows
}

fn row(
    task: Option<String>,
    demos: Option<u32>,
    group: &[&Stratum],
    rng: &mut impl Rng,
) -> PairedRow {
    let units: Vec<(bool, bool)> = group
        .iter()
        .flat_map(|s| s.values().flatten().copied())
        .collect();
    let count = |f: &dyn Fn(&(bool, bool)) -> bool| units.iter().filter(|u| f(u)).count();
    let (a_only, b_only) = (count(&|u| u.0 && !u.1), count(&|u| !u.0 && u.1));
    PairedRow {
        task,
        demos,
        units: units.len(),
        seeds: group.iter().map(|s| s.len()).sum(),
        a_successes: count(&|u| u.0),
        b_successes: count(&|u| u.1),
        a_only,
        b_only,
        diff: if units.is_empty() {
            0.0
        } else {
            (a_only as f64 - b_only as f64) / units.len() as f64
        },
        ci95: bootstrap(group, rng),
        p_mcnemar: mcnemar_exact(a_only, b_only),
    }
}

/// Percentile interval of the pooled difference: per resample, each stratum draws its seeds
/// with replacement and each drawn seed its starts with replacement.
fn bootstrap(group: &[&Stratum], rng: &mut impl Rng) -> (f64, f64) {
    let strata: Vec<Vec<&Vec<(bool, bool)>>> = group
        .iter()
        .map(|s| s.values().filter(|v| !v.is_empty()).collect())
        .filter(|v: &Vec<_>| !v.is_empty())
        .collect();
    if strata.is_empty() {
        return (0.0, 0.0);
    }
    let mut diffs = Vec::with_capacity(RESAMPLES);
    for _ in 0..RESAMPLES {
        let (mut sum, mut n) = (0i64, 0usize);
        for seeds in &strata {
            for _ in 0..seeds.len() {
                let starts = seeds[rng.gen_range(0..seeds.len())];
                for _ in 0..starts.len() {
                    let (a, b) = starts[rng.gen_range(0..starts.len())];
                    sum += a as i64 - b as i64;
                    n += 1;
                }
            }
        }
        diffs.push(sum as f64 / n as f64);
    }
    diffs.sort_by(f64::total_cmp);
    let at = |q: f64| diffs[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
    (at(0.025), at(0.975))
}

/// Exact two-sided McNemar: P(at least as unbalanced) for Binomial(n01 + n10, 1/2).
pub fn mcnemar_exact(n01: usize, n10: usize) -> f64 {
    let n = n01 + n10;
    if n == 0 {
        return 1.0;
    }
    let k = n01.min(n10);
    let mut p = 0.5f64.powi(n as i32);
    let mut tail = 0.0;
    for i in 0..=k {
        tail += p;
        p *= (n - i) as f64 / (i + 1) as f64;
    }
    (2.0 * tail).min(1.0)
}

/// Per seed, the starts both methods' cells of (task, demos) evaluated, matched by variation.
fn stratum(cells: &Cells, task: &str, demos: u32, a: &str, b: &str) -> Stratum {
    let mut s = Stratum::new();
    for ((t, d, m, seed), ea) in cells {
        if (*t, *d, *m) != (task, demos, a) {
            continue;
        }
        if let Some(eb) = cells.get(&(task, demos, b, *seed)) {
            let pairs = ea
                .iter()
                .filter_map(|(v, sa)| eb.get(v).map(|sb| (*sa, *sb)))
                .collect();
            s.insert(*seed, pairs);
        }
    }
    s
}

/// variation -> success of a cell's eval report, None when it has none yet.
fn episodes(job: &Job) -> Result<Option<BTreeMap<u64, bool>>> {
    let Some((p, v)) = read_results(job)? else {
        return Ok(None);
    };
    let parse = |msg: &str| SweepError::Parse {
        path: p.clone(),
        msg: msg.into(),
    };
    let eps = final_group(&v)["episodes"]
        .as_array()
        .ok_or_else(|| parse("no episodes in its final group"))?;
    eps.iter()
        .map(
            |e| match (e["variation"].as_u64(), e["success"].as_bool()) {
                (Some(v), Some(s)) => Ok((v, s)),
                _ => Err(parse("an episode without variation or success")),
            },
        )
        .collect::<Result<_>>()
        .map(Some)
}

/// The markdown section: one table per comparison.
pub fn markdown(cmps: &[Comparison]) -> String {
    let mut md = String::new();
    for c in cmps {
        md.push_str(&format!(
            "\n### Paired: {} minus {}\n\n| task | demos | units (seeds) | {} | {} | only {} / only {} | difference | bootstrap 95 % | McNemar p |\n|---|---|---|---|---|---|---|---|---|\n",
            c.a_label, c.b_label, c.a_label, c.b_label, c.a_label, c.b_label
        ));
        for r in &c.rows {
            let task = r
                .task
                .as_deref()
                .map_or("**pooled**".to_string(), |t| t.to_string());
            let demos = r.demos.map_or("all".to_string(), |d| d.to_string());
            if r.units == 0 {
                md.push_str(&format!(
                    "| {task} | {demos} | 0 | - | - | - | - | - | - |\n"
                ));
                continue;
            }
            md.push_str(&format!(
                "| {task} | {demos} | {} ({}) | {}/{} | {}/{} | {} / {} | {:+.1} pp | {:+.1} to {:+.1} pp | {:.3} |\n",
                r.units, r.seeds, r.a_successes, r.units, r.b_successes, r.units, r.a_only, r.b_only,
                100.0 * r.diff, 100.0 * r.ci95.0, 100.0 * r.ci95.1, r.p_mcnemar
            ));
        }
        md.push_str(
            "\nUnits: one eval start of one training seed, scored by both methods (same starts, \
             same seeds). Interval: two-level bootstrap (seeds within each task x demos, then \
             starts within a seed; 10,000 resamples, seed 0). McNemar: exact, on the discordant \
             units, which it treats as independent.\n",
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mcnemar_matches_the_binomial() {
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        // 0 vs 5 discordant: 2 * 0.5^5
        assert!((mcnemar_exact(0, 5) - 0.0625).abs() < 1e-12);
        // 2 vs 8: 2 * P(X <= 2), X ~ Bin(10, 1/2) = 2 * 56/1024
        assert!((mcnemar_exact(8, 2) - 112.0 / 1024.0).abs() < 1e-12);
        assert_eq!(mcnemar_exact(4, 4), 1.0);
    }

    fn stratum_of(seeds: &[&[(bool, bool)]]) -> Stratum {
        seeds
            .iter()
            .enumerate()
            .map(|(i, s)| (i as u64, s.to_vec()))
            .collect()
    }

    #[test]
    fn a_clear_win_has_an_interval_above_zero_and_a_tie_one_around_it() {
        let win: Vec<(bool, bool)> = (0..10).map(|i| (true, i < 3)).collect();
        let strata: BTreeMap<(String, u32), Stratum> =
            [(("t".to_string(), 10), stratum_of(&[&win, &win, &win]))].into();
        let r = rows(&[10], &strata);
        assert_eq!(
            r.len(),
            2,
            "the stratum and pooled at 10 demos (one count: no 'all' row)"
        );
        let s = &r[0];
        assert_eq!((s.units, s.seeds, s.a_only, s.b_only), (30, 3, 21, 0));
        assert!((s.diff - 0.7).abs() < 1e-12);
        assert!(s.ci95.0 > 0.4 && s.ci95.1 <= 1.0, "{:?}", s.ci95);
        assert!(s.p_mcnemar < 1e-5);

        let tie: Vec<(bool, bool)> = (0..10).map(|i| (i % 2 == 0, i % 2 == 1)).collect();
        let strata: BTreeMap<(String, u32), Stratum> =
            [(("t".to_string(), 10), stratum_of(&[&tie, &tie]))].into();
        let s = &rows(&[10], &strata)[0];
        assert_eq!(s.diff, 0.0);
        assert!(s.ci95.0 < 0.0 && s.ci95.1 > 0.0, "{:?}", s.ci95);
        assert_eq!(s.p_mcnemar, 1.0);

        // A stratum with no paired units says so instead of printing a zero difference.
        let empty: BTreeMap<(String, u32), Stratum> =
            [(("t".to_string(), 10), Stratum::new())].into();
        let cmp = Comparison {
            a: "a".into(),
            b: "b".into(),
            a_label: "A".into(),
            b_label: "B".into(),
            rows: rows(&[10], &empty),
        };
        assert!(markdown(&[cmp]).contains("| t | 10 | 0 | - | - | - | - | - | - |"));
    }

    #[test]
    fn seeds_that_disagree_widen_the_interval() {
        // Same units overall, but one seed carries all of the difference: resampling seeds
        // must give a wider interval than if the wins were spread over seeds.
        let all: Vec<(bool, bool)> = vec![(true, false); 10];
        let none: Vec<(bool, bool)> = vec![(false, false); 10];
        let spread: Vec<(bool, bool)> = (0..10).map(|i| (i < 3, false)).collect();
        let width = |s: Stratum| {
            let strata: BTreeMap<(String, u32), Stratum> = [(("t".to_string(), 5), s)].into();
            let r = &rows(&[5], &strata)[0];
            r.ci95.1 - r.ci95.0
        };
        let lumped = width(stratum_of(&[&all, &none, &none]));
        let even = width(stratum_of(&[&spread, &spread, &spread]));
        assert!(lumped > 2.0 * even, "lumped {lumped} vs spread {even}");
    }
}
