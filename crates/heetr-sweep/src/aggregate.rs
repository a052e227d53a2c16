//! Per task x demos x method: mean and sample std of the cells' success rates over seeds,
//! written as `<name>.csv`, `<name>.json`, a markdown table `<name>.md` (with the spec's
//! `[reference]` numbers as a last column when it has them, and the spec's paired comparisons)
//! and the figure `<name>.png` (`plot.rs`).

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{Result, SweepError};
use crate::paired::{compare_all, Comparison};
use crate::spec::{Job, JobKind, ReferenceSpec, Spec};
use crate::write_atomic;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Point {
    pub task: String,
    pub demos: u32,
    pub method: String,
    pub label: String,
    /// Mean success rate over the finished seeds (NaN-free: absent when none finished).
    pub mean: Option<f64>,
    /// Sample standard deviation over seeds (0 with one seed).
    pub std: Option<f64>,
    pub n: usize,
    pub seeds: Vec<u64>,
    /// Per finished run, beside `seeds`: the pretraining draw it fine-tuned from (empty without
    /// `grid.pretrain_seeds`). A run is one (draw, seed).
    pub pretrain_seeds: Vec<u64>,
    /// Pretraining draws in the grid for this method (0: no draws, a run is a seed).
    pub draws: usize,
    pub rates: Vec<f64>,
    /// Seeds in the grid whose cell has no results yet.
    pub missing: Vec<u64>,
    /// Per finished seed (where the eval used expert goals): the policy's action MSE along the
    /// expert's trajectories, a graded signal where success rates tie.
    pub action_mse: Vec<f64>,
    /// Mean and sample std of `action_mse` over seeds.
    pub action_mse_mean: Option<f64>,
    pub action_mse_std: Option<f64>,
    /// The yardstick: the same MSE for a policy that always acts 0, mean over seeds.
    pub zero_action_mse: Option<f64>,
    /// Per finished seed whose eval scored every kept checkpoint: PLEX's best-of-N, the max
    /// success over them (selected on the evaluation's own starts: optimistic).
    pub best_of_n: Vec<f64>,
    pub best_of_n_mean: Option<f64>,
    pub best_of_n_std: Option<f64>,
    /// N: how many checkpoints each seed's max was taken over (the least over seeds).
    pub best_of_n_checkpoints: Option<usize>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// File stem of the aggregates (the spec's `name`).
    pub name: String,
    pub tasks: Vec<String>,
    pub demos: Vec<u32>,
    /// (name, label) in spec order.
    pub methods: Vec<(String, String)>,
    pub eval_episodes: u32,
    pub eval_max_steps: u32,
    /// Which checkpoint the evals scored (`final` or `best-of-N`), from results.json.
    pub checkpoint: Vec<String>,
    /// Which split of starts the evals ran on (`test`, `val`, `train`), from results.json.
    pub split: Vec<String>,
    pub points: Vec<Point>,
    /// Published numbers per task (the spec's `[reference]`).
    pub reference: Option<ReferenceSpec>,
    /// The spec's `paired` comparisons (a minus b on the same starts and seeds).
    pub paired: Vec<Comparison>,
}

impl Figure {
    /// The splits of starts the evals ran on, as one label for the table and the plot: "test"
    /// (eval's default) before any cell has reported.
    pub fn splits(&self) -> String {
        match self.split.is_empty() {
            true => "test".to_string(),
            false => self.split.join(", "),
        }
    }
}

/// What aggregation reads from a cell's eval report.
struct CellResult {
    rate: f64,
    label: String,
    split: String,
    action_mse: Option<f64>,
    zero_action_mse: Option<f64>,
    /// PLEX's best-of-N and N, when every kept checkpoint was evaluated.
    best: Option<(f64, usize)>,
}

/// The checkpoint groups of an eval report that scored every kept checkpoint of one run
/// (`heetr eval --every-checkpoint`: each has a `step`), oldest first; None otherwise.
fn step_groups(v: &serde_json::Value) -> Option<Vec<&serde_json::Value>> {
    let g = v["groups"].as_array()?;
    let mut g: Vec<&serde_json::Value> = g.iter().collect();
    if g.len() < 2 || !g.iter().all(|x| x["step"].is_u64()) {
        return None;
    }
    g.sort_by_key(|x| x["step"].as_u64());
    Some(g)
}

/// The group that is a cell's own number: the final checkpoint (the newest step where every
/// kept checkpoint was evaluated), else the report's only group.
pub(crate) fn final_group(v: &serde_json::Value) -> &serde_json::Value {
    final_of(v, step_groups(v).as_deref())
}

fn final_of<'a>(
    v: &'a serde_json::Value,
    steps: Option<&[&'a serde_json::Value]>,
) -> &'a serde_json::Value {
    match steps {
        Some(g) => g[g.len() - 1],
        None => &v["groups"][0],
    }
}

/// A cell's eval report (`results.json`), None while it has none.
pub(crate) fn read_results(job: &Job) -> Result<Option<(PathBuf, serde_json::Value)>> {
    let p = job.results();
    let bytes = match std::fs::read(&p) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(SweepError::io(&p)(e)),
    };
    let v = serde_json::from_slice(&bytes).map_err(|e| SweepError::Parse {
        path: p.clone(),
        msg: e.to_string(),
    })?;
    Ok(Some((p, v)))
}

/// A cell's success rate: the (single) group of its eval report.
fn cell_rate(job: &Job) -> Result<Option<CellResult>> {
    let Some((p, v)) = read_results(job)? else {
        return Ok(None);
    };
    cell_of(&v, &p).map(Some)
}

/// What a cell's report says: its final checkpoint's numbers, and best-of-N where every kept
/// checkpoint was evaluated.
fn cell_of(v: &serde_json::Value, p: &Path) -> Result<CellResult> {
    let steps = step_groups(v);
    let g = final_of(v, steps.as_deref());
    let rate = g["success_rate"]
        .as_f64()
        .ok_or_else(|| SweepError::Parse {
            path: p.to_path_buf(),
            msg: "no success_rate in its final group".into(),
        })?;
    let label = match steps {
        Some(_) => "final".to_string(),
        None => g["checkpoint_label"]
            .as_str()
            .unwrap_or("final")
            .to_string(),
    };
    let best = steps.map(|gs| {
        let max = gs
            .iter()
            .filter_map(|x| x["success_rate"].as_f64())
            .fold(f64::NEG_INFINITY, f64::max);
        (max, gs.len())
    });
    Ok(CellResult {
        rate,
        label,
        split: v["split"].as_str().unwrap_or("test").to_string(),
        action_mse: g["expert_state_action_mse"].as_f64(),
        zero_action_mse: g["zero_action_mse"].as_f64(),
        best,
    })
}

pub fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let var = if x.len() > 1 {
        x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

pub fn figure(spec: &Spec, jobs: &[Job]) -> Result<Figure> {
    let mut points = Vec::new();
    let mut labels = Vec::new();
    let mut splits = Vec::new();
    for task in &spec.grid.tasks {
        for &demos in &spec.grid.demos {
            for m in spec.methods() {
                let mut p = Point {
                    task: task.clone(),
                    demos,
                    method: m.name.clone(),
                    label: m.label.clone().unwrap_or_else(|| m.name.clone()),
                    mean: None,
                    std: None,
                    n: 0,
                    seeds: vec![],
                    pretrain_seeds: vec![],
                    draws: spec.draws(m).iter().flatten().count(),
                    rates: vec![],
                    missing: vec![],
                    action_mse: vec![],
                    action_mse_mean: None,
                    action_mse_std: None,
                    zero_action_mse: None,
                    best_of_n: vec![],
                    best_of_n_mean: None,
                    best_of_n_std: None,
                    best_of_n_checkpoints: None,
                };
                let mut zero = Vec::new();
                for j in jobs {
                    if let JobKind::Cell {
                        task: t,
                        demos: d,
                        method,
                        seed,
                        pretrain_seed,
                        ..
                    } = &j.kind
                    {
                        if t == task && *d == demos && method == &m.name {
                            match cell_rate(j)? {
                                Some(c) => {
                                    p.seeds.push(*seed);
                                    p.pretrain_seeds.extend(*pretrain_seed);
                                    p.rates.push(c.rate);
                                    p.action_mse.extend(c.action_mse);
                                    zero.extend(c.zero_action_mse);
                                    if let Some((b, k)) = c.best {
                                        p.best_of_n.push(b);
                                        p.best_of_n_checkpoints =
                                            Some(p.best_of_n_checkpoints.map_or(k, |n| n.min(k)));
                                    }
                                    if !splits.contains(&c.split) {
                                        splits.push(c.split.clone());
                                    }
                                    if !labels.contains(&c.label) {
                                        labels.push(c.label);
                                    }
                                }
                                None => p.missing.push(*seed),
                            }
                        }
                    }
                }
                p.n = p.rates.len();
                if p.n > 0 {
                    let (mean, std) = mean_std(&p.rates);
                    p.mean = Some(mean);
                    p.std = Some(std);
                }
                if !p.action_mse.is_empty() {
                    let (mean, std) = mean_std(&p.action_mse);
                    p.action_mse_mean = Some(mean);
                    p.action_mse_std = Some(std);
                }
                if !zero.is_empty() {
                    p.zero_action_mse = Some(mean_std(&zero).0);
                }
                if !p.best_of_n.is_empty() {
                    let (mean, std) = mean_std(&p.best_of_n);
                    p.best_of_n_mean = Some(mean);
                    p.best_of_n_std = Some(std);
                }
                points.push(p);
            }
        }
    }
    Ok(Figure {
        name: spec.name().to_string(),
        tasks: spec.grid.tasks.clone(),
        demos: spec.grid.demos.clone(),
        methods: spec
            .methods()
            .iter()
            .map(|m| {
                (
                    m.name.clone(),
                    m.label.clone().unwrap_or_else(|| m.name.clone()),
                )
            })
            .collect(),
        eval_episodes: spec.eval.episodes,
        eval_max_steps: spec.eval.max_steps,
        checkpoint: labels,
        split: splits,
        points,
        reference: spec.reference.clone(),
        paired: compare_all(spec, jobs)?,
    })
}

fn fmt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.4}")).unwrap_or_default()
}

/// A success rate in percent with one decimal.
fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

/// The text of a table's last column for (task, demos).
type LastColumn<'a> = &'a dyn Fn(&str, u32) -> String;

/// A markdown table: one row per task x demos, one column per method filled by `cell`, then
/// the extra column `last` (named in `head`'s last entry when `head` has one more).
fn table(
    fig: &Figure,
    head: &[String],
    cell: impl Fn(&Point) -> String,
    last: Option<LastColumn<'_>>,
) -> String {
    let mut md = format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
    for task in &fig.tasks {
        for &demos in &fig.demos {
            let mut row = vec![task.clone(), demos.to_string()];
            for (name, _) in &fig.methods {
                let p = fig
                    .points
                    .iter()
                    .find(|p| &p.task == task && p.demos == demos && &p.method == name);
                row.push(p.map_or_else(|| "-".into(), &cell));
            }
            if let Some(last) = last {
                row.push(last(task, demos));
            }
            md.push_str(&format!("| {} |\n", row.join(" | ")));
        }
    }
    md
}

/// Success rate in % (mean +- sample std over seeds) and how many seeds that is; with
/// pretraining draws, over runs (draw x seed), and how many draws they came from.
fn success_cell(p: &Point) -> String {
    let total = p.n + p.missing.len();
    let unit = if p.draws == 0 { "seed" } else { "run" };
    let mut seeds = match (p.n, p.missing.len()) {
        (1, 0) => format!("1 {unit}"),
        (n, 0) => format!("{n} {unit}s"),
        (n, _) => format!("{n} of {total} {unit}{}", if total == 1 { "" } else { "s" }),
    };
    let draws: std::collections::BTreeSet<u64> = p.pretrain_seeds.iter().copied().collect();
    if !draws.is_empty() {
        seeds.push_str(&format!(", {} pretrainings", draws.len()));
    }
    match (p.mean, p.std) {
        (Some(m), Some(s)) => format!("{} +- {} ({seeds})", pct(m), pct(s)),
        _ => format!("- ({seeds})"),
    }
}

/// The markdown tables: success (one row per task x demos, one column per method label, mean +-
/// sample std over seeds in %, then the reference column), and where the evals measured it, the
/// expert-state action MSE; a caption line under each says what the numbers are.
pub fn markdown(fig: &Figure) -> String {
    let mut head = vec!["task".to_string(), "demos".to_string()];
    head.extend(fig.methods.iter().map(|(_, label)| label.clone()));
    let methods_head = head.clone();
    let reference = fig.reference.as_ref().map(|r| {
        head.push(r.label.clone());
        move |task: &str, _: u32| r.success.get(task).map(|&v| pct(v)).unwrap_or("-".into())
    });
    let last = reference
        .as_ref()
        .map(|f| f as &dyn Fn(&str, u32) -> String);
    let mut md = table(fig, &head, success_cell, last);
    let checkpoint = if fig.checkpoint.is_empty() {
        "none evaluated yet".to_string()
    } else {
        fig.checkpoint.join(", ")
    };
    let over = if fig.points.iter().any(|p| p.draws > 0) {
        "training seeds (with pretraining draws: over runs, draw x seed)"
    } else {
        "training seeds"
    };
    let split = fig.splits();
    let starts = match split.as_str() {
        "test" => "held-out test".to_string(),
        _ => split.clone(),
    };
    md.push_str(&format!(
        "\nSuccess rate in %, mean +- sample std over {over}; {} eval episodes per seed, \
         at most {} steps each, on the {starts} starts; checkpoint: {checkpoint}.\n",
        fig.eval_episodes, fig.eval_max_steps
    ));
    if let Some(n) = fig
        .points
        .iter()
        .filter_map(|p| p.best_of_n_checkpoints)
        .min()
    {
        let best = |p: &Point| match (p.best_of_n_mean, p.best_of_n_std) {
            (Some(m), Some(s)) => {
                let unit = if p.draws == 0 { "seeds" } else { "runs" };
                format!("{} +- {} ({} {unit})", pct(m), pct(s), p.best_of_n.len())
            }
            _ => "-".into(),
        };
        md.push('\n');
        md.push_str(&table(fig, &methods_head, best, None));
        md.push_str(&format!(
            "\nbest-of-{n} (PLEX's protocol): per seed the highest success rate over the {n} \
             checkpoints each run kept, all evaluated on the same {starts} starts, then mean +- sample \
             std over seeds. The maximum is chosen on the starts it is reported on, so it is \
             optimistic; the table above (final checkpoint) is ours.\n"
        ));
    }
    if fig.points.iter().any(|p| p.action_mse_mean.is_some()) {
        let mut head = methods_head;
        head.push("always 0".into());
        let zero = |task: &str, demos: u32| {
            fig.points
                .iter()
                .filter(|p| p.task == task && p.demos == demos)
                .find_map(|p| p.zero_action_mse)
                .map_or("-".into(), |z| format!("{z:.4}"))
        };
        let mse = |p: &Point| match (p.action_mse_mean, p.action_mse_std) {
            (Some(m), Some(s)) => format!("{m:.4} +- {s:.4}"),
            _ => "-".into(),
        };
        md.push('\n');
        md.push_str(&table(fig, &head, mse, Some(&zero)));
        md.push_str(&format!(
            "\nAction MSE (lower is better), mean +- sample std over training seeds: the policy's \
             actions against the scripted expert's along the expert's own trajectory from each \
             eval episode's start to its goal ({starts} starts); `always 0` is the MSE of \
             a policy that always acts 0.\n",
        ));
    }
    md.push_str(&crate::paired::markdown(&fig.paired));
    md
}

/// Writes `<dir>/<name>.csv`, `.json`, `.md` and the figure `.png`; returns their paths.
pub fn write(fig: &Figure, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut csv = String::from(
        "task,demos,method,label,mean,std,n,seeds,missing_seeds,action_mse_mean,action_mse_std,zero_action_mse,best_of_n_mean,best_of_n_std,best_of_n_checkpoints,pretrain_seeds\n",
    );
    for p in &fig.points {
        let join = |v: &[u64]| {
            v.iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(" ")
        };
        csv.push_str(&format!(
            "{},{},{},\"{}\",{},{},{},{},{},{},{},{},{},{},{},{}\n",
            p.task,
            p.demos,
            p.method,
            p.label.replace('"', "\"\""),
            fmt(p.mean),
            fmt(p.std),
            p.n,
            join(&p.seeds),
            join(&p.missing),
            fmt(p.action_mse_mean),
            fmt(p.action_mse_std),
            fmt(p.zero_action_mse),
            fmt(p.best_of_n_mean),
            fmt(p.best_of_n_std),
            p.best_of_n_checkpoints
                .map_or(String::new(), |n| n.to_string()),
            join(&p.pretrain_seeds),
        ));
    }
    let paths: Vec<PathBuf> = ["csv", "json", "md", "png"]
        .iter()
        .map(|ext| dir.join(format!("{}.{ext}", fig.name)))
        .collect();
    write_atomic(&paths[0], csv.as_bytes())?;
    write_atomic(
        &paths[1],
        &serde_json::to_vec_pretty(fig).expect("serializable"),
    )?;
    write_atomic(&paths[2], markdown(fig).as_bytes())?;
    crate::plot::draw(fig, &paths[3])?;
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(task: &str, rates: &[f64], missing: &[u64]) -> Point {
        let (mean, std) = match rates.is_empty() {
            true => (None, None),
            false => {
                let (m, s) = mean_std(rates);
                (Some(m), Some(s))
            }
        };
        Point {
            task: task.into(),
            demos: 75,
            method: "bc".into(),
            label: "BC".into(),
            mean,
            std,
            n: rates.len(),
            seeds: (0..rates.len() as u64).collect(),
            pretrain_seeds: vec![],
            draws: 0,
            rates: rates.to_vec(),
            missing: missing.to_vec(),
            action_mse: vec![],
            action_mse_mean: None,
            action_mse_std: None,
            zero_action_mse: None,
            best_of_n: vec![],
            best_of_n_mean: None,
            best_of_n_std: None,
            best_of_n_checkpoints: None,
        }
    }

    #[test]
    fn every_checkpoint_reports_the_final_one_and_best_of_n_beside_it() {
        let p = Path::new("results.json");
        // groups in any order: the final one is the newest step, best-of-N the max over all
        let v = serde_json::json!({"groups": [
            {"step": 2000, "success_rate": 0.4, "checkpoint_label": "step-002000",
             "expert_state_action_mse": 0.05, "episodes": []},
            {"step": 1500, "success_rate": 0.7, "checkpoint_label": "step-001500", "episodes": []},
        ]});
        let c = cell_of(&v, p).unwrap();
        assert_eq!(
            (c.rate, c.label.as_str(), c.best),
            (0.4, "final", Some((0.7, 2)))
        );
        assert_eq!(c.action_mse, Some(0.05));
        assert_eq!(final_group(&v)["step"], 2000);
        // one group (final or best-val): no best-of-N
        let v = serde_json::json!({"groups": [
            {"success_rate": 0.5, "checkpoint_label": "best-val", "episodes": []}]});
        let c = cell_of(&v, p).unwrap();
        assert_eq!((c.rate, c.label.as_str(), c.best), (0.5, "best-val", None));
        let v = serde_json::json!({"groups": [{"step": 10, "episodes": []}]});
        assert!(cell_of(&v, p).is_err());

        // the table of best-of-N appears once a point has it, named with its N
        let mut with = point("Lift", &[0.4, 0.6], &[]);
        with.best_of_n = vec![0.7, 0.6];
        with.best_of_n_mean = Some(0.65);
        with.best_of_n_std = Some(0.0707);
        with.best_of_n_checkpoints = Some(2);
        let fig = |points| Figure {
            name: "f".into(),
            tasks: vec!["Lift".into()],
            demos: vec![75],
            methods: vec![("bc".into(), "BC".into())],
            eval_episodes: 10,
            eval_max_steps: 100,
            checkpoint: vec!["final".into()],
            split: vec!["test".into()],
            points,
            reference: None,
            paired: vec![],
        };
        let md = markdown(&fig(vec![with]));
        assert!(md.contains("| Lift | 75 | 65.0 +- 7.1 (2 seeds) |"), "{md}");
        assert!(md.contains("best-of-2 (PLEX's protocol)"), "{md}");
        let md = markdown(&fig(vec![point("Lift", &[0.4], &[])]));
        assert!(!md.contains("best-of"), "{md}");
    }

    #[test]
    fn pretrained_points_count_runs_and_pretrainings_also_before_any_finished() {
        let mut p = point("Lift", &[], &[0, 1, 2, 0, 1, 2]);
        p.draws = 2;
        assert_eq!(success_cell(&p), "- (0 of 6 runs)");
        let mut p = point("Lift", &[0.5, 0.7], &[2]);
        (p.draws, p.seeds, p.pretrain_seeds) = (2, vec![0, 1], vec![0, 1]);
        assert_eq!(
            success_cell(&p),
            "60.0 +- 14.1 (2 of 3 runs, 2 pretrainings)"
        );
        assert_eq!(
            success_cell(&point("Lift", &[], &[0, 1])),
            "- (0 of 2 seeds)"
        );
    }

    #[test]
    fn markdown_table_with_reference_and_missing_seeds() {
        let fig = Figure {
            name: "robosuite_table".into(),
            tasks: vec!["Lift".into(), "Stack".into(), "Door".into()],
            demos: vec![75],
            methods: vec![("bc".into(), "BC".into())],
            eval_episodes: 50,
            eval_max_steps: 700,
            checkpoint: vec!["final".into()],
            split: vec!["test".into()],
            points: vec![
                point("Lift", &[0.9, 1.0], &[]),
                point("Stack", &[0.5], &[1, 2]),
                point("Door", &[], &[0]),
            ],
            reference: Some(ReferenceSpec {
                label: "paper".into(),
                success: [("Lift".to_string(), 0.976), ("Stack".to_string(), 0.84)].into(),
            }),
            paired: vec![],
        };
        let md = markdown(&fig);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| task | demos | BC | paper |");
        assert_eq!(lines[1], "|---|---|---|---|");
        assert_eq!(lines[2], "| Lift | 75 | 95.0 +- 7.1 (2 seeds) | 97.6 |");
        assert_eq!(
            lines[3],
            "| Stack | 75 | 50.0 +- 0.0 (1 of 3 seeds) | 84.0 |"
        );
        assert_eq!(lines[4], "| Door | 75 | - (0 of 1 seed) | - |");
        assert!(lines[6].contains(
            "50 eval episodes per seed, at most 700 steps each, on the held-out test starts; checkpoint: final"
        ));
        let val = markdown(&Figure {
            split: vec!["val".into()],
            ..fig.clone()
        });
        assert!(
            val.contains("on the val starts;") && !val.contains("held-out test"),
            "{val}"
        );
        assert!(
            !md.contains("Action MSE"),
            "no MSE table without MSE values"
        );

        // With expert-state action errors, a second table (mean +- std over seeds).
        let mut with_mse = fig.clone();
        let lift = &mut with_mse.points[0];
        lift.action_mse = vec![0.1, 0.3];
        (lift.action_mse_mean, lift.action_mse_std) = (Some(0.2), Some(0.1414));
        lift.zero_action_mse = Some(0.6);
        let md2 = markdown(&with_mse);
        assert!(md2.starts_with(&md), "the success table is unchanged");
        assert!(
            md2.contains("| Lift | 75 | 0.2000 +- 0.1414 | 0.6000 |"),
            "{md2}"
        );
        assert!(
            md2.contains("| Stack | 75 | - | - |") && md2.contains("Action MSE (lower is better)")
        );

        let dir = tempfile::tempdir().unwrap();
        let paths = write(&fig, dir.path()).unwrap();
        let names: Vec<String> = paths
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "robosuite_table.csv",
                "robosuite_table.json",
                "robosuite_table.md",
                "robosuite_table.png"
            ]
        );
        assert_eq!(std::fs::read_to_string(&paths[2]).unwrap(), md);
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&paths[1]).unwrap()).unwrap();
        assert_eq!(json["reference"]["success"]["Lift"], 0.976);
        assert_eq!(json["eval_max_steps"], 700);
    }

    #[test]
    fn sample_std() {
        let (m, s) = super::mean_std(&[0.2, 0.4, 0.6]);
        assert!((m - 0.4).abs() < 1e-12);
        assert!((s - 0.2).abs() < 1e-12);
        assert_eq!(super::mean_std(&[0.5]), (0.5, 0.0));
    }
}
