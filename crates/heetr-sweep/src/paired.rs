//! Paired comparisons of two methods: the same starts, the same training seeds, the difference
//! of their success rates with an interval, per task x demos and pooled over tasks.
//!
//! The unit is one eval start of one run: (seed, variation) of a cell, present in both methods'
//! results; with `grid.pretrain_seeds` a run is (pretraining draw, seed), and two cells pair when
//! their draws match (a method trained from scratch, without draws, pairs with every draw). The
//! interval is a bootstrap over the levels the runs were drawn at: the pretraining draws (once per
//! resample for every stratum, since one pretraining serves every task and demo count), then the
//! seeds within each task x demos stratum and draw, then the starts within each drawn seed. So it
//! carries the spread between pretrainings and training seeds and not only between starts; the
//! exact McNemar test (a two-sided sign test on the discordant pairs) is beside it, which treats
//! units as independent and so is the looser guard.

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
    /// Paired units (run x start), the runs (draw x seed) they come from, and the pretraining
    /// draws among those (0 without `grid.pretrain_seeds`).
    pub units: usize,
    pub seeds: usize,
    pub pretrainings: usize,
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

/// A run: (pretraining draw, training seed); no draw without `grid.pretrain_seeds`.
type Run = (Option<u64>, u64);

/// Per run: (a succeeded, b succeeded) for each start both evaluated.
type Stratum = BTreeMap<Run, Vec<(bool, bool)>>;

/// Each evaluated cell's variation -> success, keyed by (task, demos, method, draw, seed).
type Cells<'a> = BTreeMap<(&'a str, u32, &'a str, Option<u64>, u64), BTreeMap<u64, bool>>;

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
                pretrain_seed,
                ..
            } = &j.kind
            {
                if let Some(eps) = episodes(j)? {
                    let key = (
                        task.as_str(),
                        *demos,
                        method.as_str(),
                        *pretrain_seed,
                        *seed,
                    );
                    cells.insert(key, eps);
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
    let draws: std::collections::BTreeSet<u64> = group
        .iter()
        .flat_map(|s| s.keys().filter_map(|r| r.0))
        .collect();
    PairedRow {
        task,
        demos,
        units: units.len(),
        seeds: group.iter().map(|s| s.len()).sum(),
        pretrainings: draws.len(),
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

/// Percentile interval of the pooled difference: per resample, the pretraining draws are drawn
/// with replacement (the same draws for every stratum; skipped with one draw, so the runs without
/// draws resample as before), then in each stratum each drawn draw's seeds with replacement, and
/// each drawn seed's starts with replacement.
fn bootstrap(group: &[&Stratum], rng: &mut impl Rng) -> (f64, f64) {
    // per stratum, per draw: its seeds' units
    type ByDraw<'a> = BTreeMap<Option<u64>, Vec<&'a Vec<(bool, bool)>>>;
    let strata: Vec<ByDraw> = group
        .iter()
        .map(|s| {
            let mut by = ByDraw::new();
            for ((draw, _), units) in s.iter().filter(|(_, v)| !v.is_empty()) {
                by.entry(*draw).or_default().push(units);
            }
            by
        })
        .filter(|by| !by.is_empty())
        .collect();
    let draws: Vec<Option<u64>> = strata
        .iter()
        .flat_map(|by| by.keys().copied())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    if strata.is_empty() {
        return (0.0, 0.0);
    }
    let mut diffs = Vec::with_capacity(RESAMPLES);
    let mut drawn = draws.clone();
    for _ in 0..RESAMPLES {
        if draws.len() > 1 {
            for d in drawn.iter_mut() {
                *d = draws[rng.gen_range(0..draws.len())];
            }
        }
        let (mut sum, mut n) = (0i64, 0usize);
        for by in &strata {
            for seeds in drawn.iter().filter_map(|d| by.get(d)) {
                for _ in 0..seeds.len() {
                    let starts = seeds[rng.gen_range(0..seeds.len())];
                    for _ in 0..starts.len() {
                        let (a, b) = starts[rng.gen_range(0..starts.len())];
                        sum += a as i64 - b as i64;
                        n += 1;
                    }
                }
            }
        }
        diffs.push(sum as f64 / n.max(1) as f64);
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

/// Per run, the starts both methods' cells of (task, demos) evaluated, matched by variation.
/// Cells pair on the same seed and the same draw; a cell without a draw (trained from scratch)
/// pairs with the other method's cell of every draw, and the run takes that draw.
fn stratum(cells: &Cells, task: &str, demos: u32, a: &str, b: &str) -> Stratum {
    let of = |m: &str| -> Vec<(Option<u64>, u64, &BTreeMap<u64, bool>)> {
        cells
            .iter()
            .filter(|((t, d, mm, _, _), _)| (*t, *d, *mm) == (task, demos, m))
            .map(|((_, _, _, draw, seed), e)| (*draw, *seed, e))
            .collect()
    };
    let bs = of(b);
    let mut s = Stratum::new();
    for (da, seed, ea) in of(a) {
        let matching = bs
            .iter()
            .filter(|(db, sb, _)| *sb == seed && (da == *db || da.is_none() || db.is_none()));
        for &(db, _, eb) in matching {
            let pairs = ea
                .iter()
                .filter_map(|(v, sa)| eb.get(v).map(|sb| (*sa, *sb)))
                .collect();
            s.insert((da.or(db), seed), pairs);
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
            let runs = match r.pretrainings {
                0 => r.seeds.to_string(),
                p => format!("{} runs, {p} pretrainings", r.seeds),
            };
            md.push_str(&format!(
                "| {task} | {demos} | {} ({runs}) | {}/{} | {}/{} | {} / {} | {:+.1} pp | {:+.1} to {:+.1} pp | {:.3} |\n",
                r.units, r.a_successes, r.units, r.b_successes, r.units, r.a_only, r.b_only,
                100.0 * r.diff, 100.0 * r.ci95.0, 100.0 * r.ci95.1, r.p_mcnemar
            ));
        }
        let (units, interval) = if c.rows.iter().any(|r| r.pretrainings > 0) {
            (
                "one run (pretraining draw x training seed), scored by both methods (same starts, \
                 same seeds, same draw index; a method without pretraining pairs with every draw)",
                "three-level bootstrap (the pretraining draws, shared by every task and demo \
                 count, then seeds within each task x demos and draw, then starts within a seed",
            )
        } else {
            (
                "one training seed, scored by both methods (same starts, same seeds)",
                "two-level bootstrap (seeds within each task x demos, then starts within a seed",
            )
        };
        md.push_str(&format!(
            "\nUnits: one eval start of {units}. Interval: {interval}; 10,000 resamples, seed 0). \
             McNemar: exact, on the discordant units, which it treats as independent.\n"
        ));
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
            .map(|(i, s)| ((None, i as u64), s.to_vec()))
            .collect()
    }

    /// Runs keyed by (draw, seed): `draws[p][s]` is seed s of draw p.
    fn drawn_stratum(draws: &[&[&[(bool, bool)]]]) -> Stratum {
        let mut s = Stratum::new();
        for (p, seeds) in draws.iter().enumerate() {
            for (i, units) in seeds.iter().enumerate() {
                s.insert((Some(p as u64), i as u64), units.to_vec());
            }
        }
        s
    }

    #[test]
    fn pretraining_draws_that_disagree_widen_the_interval_across_strata() {
        // Two strata (demo counts) fine-tuned from the same three draws. When one draw carries
        // the whole difference in both strata, the pooled interval must be wider than when every
        // draw carries a third of it: the draws are resampled together, not per stratum.
        let win: Vec<(bool, bool)> = vec![(true, false); 10];
        let tie: Vec<(bool, bool)> = vec![(false, false); 10];
        let third: Vec<(bool, bool)> = (0..10).map(|i| (i < 3, false)).collect();
        let width = |s: Stratum| {
            let strata: BTreeMap<(String, u32), Stratum> = [
                (("t".to_string(), 5), s.clone()),
                (("t".to_string(), 10), s),
            ]
            .into();
            let r = rows(&[5, 10], &strata);
            let all = r.last().unwrap();
            assert_eq!((all.units, all.seeds, all.pretrainings), (120, 12, 3));
            all.ci95.1 - all.ci95.0
        };
        let lumped = width(drawn_stratum(&[
            &[&win, &win],
            &[&tie, &tie],
            &[&tie, &tie],
        ]));
        let even = width(drawn_stratum(&[
            &[&third, &third],
            &[&third, &third],
            &[&third, &third],
        ]));
        assert!(lumped > 0.6, "one draw in three wins everything: {lumped}");
        assert!(lumped > 3.0 * even, "lumped {lumped} vs spread {even}");
    }

    #[test]
    fn cells_pair_on_the_draw_and_scratch_pairs_with_every_draw() {
        let ok: BTreeMap<u64, bool> = [(0, true), (1, true)].into();
        let no: BTreeMap<u64, bool> = [(0, false), (1, false)].into();
        let mut cells = Cells::new();
        for p in [0, 1] {
            cells.insert(("t", 5, "heetr", Some(p), 0), ok.clone());
            cells.insert(("t", 5, "no-video", Some(p), 0), no.clone());
        }
        cells.insert(("t", 5, "no-video", Some(2), 0), no.clone()); // no HEETR draw 2: unpaired
        cells.insert(("t", 5, "scratch", None, 0), no.clone());
        let s = stratum(&cells, "t", 5, "heetr", "no-video");
        assert_eq!(
            s.keys().copied().collect::<Vec<_>>(),
            [(Some(0), 0), (Some(1), 0)]
        );
        assert!(s.values().all(|v| v == &vec![(true, false); 2]));
        let s = stratum(&cells, "t", 5, "scratch", "heetr");
        assert_eq!(
            s.keys().copied().collect::<Vec<_>>(),
            [(Some(0), 0), (Some(1), 0)]
        );
        assert!(s.values().all(|v| v == &vec![(false, true); 2]));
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
