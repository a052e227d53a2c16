//! Per task x demos x method: mean and sample std of the cells' success rates over seeds.

use std::path::Path;

use serde::Serialize;

use crate::error::{Result, SweepError};
use crate::spec::{Job, JobKind, Spec};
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
    pub rates: Vec<f64>,
    /// Seeds in the grid whose cell has no results yet.
    pub missing: Vec<u64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    pub tasks: Vec<String>,
    pub demos: Vec<u32>,
    /// (name, label) in spec order.
    pub methods: Vec<(String, String)>,
    pub eval_episodes: u32,
    /// Which checkpoint the evals scored (`final` or `best-of-N`), from results.json.
    pub checkpoint: Vec<String>,
    pub points: Vec<Point>,
}

/// A cell's success rate: the (single) group of its eval report.
fn cell_rate(job: &Job) -> Result<Option<(f64, String)>> {
    let p = job.results();
    let bytes = match std::fs::read(&p) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(SweepError::io(&p)(e)),
    };
    let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| SweepError::Parse {
        path: p.clone(),
        msg: e.to_string(),
    })?;
    let g = &v["groups"][0];
    let rate = g["success_rate"]
        .as_f64()
        .ok_or_else(|| SweepError::Parse {
            path: p.clone(),
            msg: "no groups[0].success_rate".into(),
        })?;
    let label = g["checkpoint_label"]
        .as_str()
        .unwrap_or("final")
        .to_string();
    Ok(Some((rate, label)))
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
                    rates: vec![],
                    missing: vec![],
                };
                for j in jobs {
                    if let JobKind::Cell {
                        task: t,
                        demos: d,
                        method,
                        seed,
                        ..
                    } = &j.kind
                    {
                        if t == task && *d == demos && method == &m.name {
                            match cell_rate(j)? {
                                Some((r, l)) => {
                                    p.seeds.push(*seed);
                                    p.rates.push(r);
                                    if !labels.contains(&l) {
                                        labels.push(l);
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
                points.push(p);
            }
        }
    }
    Ok(Figure {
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
        checkpoint: labels,
        points,
    })
}

fn fmt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.4}")).unwrap_or_default()
}

/// Writes `<dir>/figure2.csv` and `<dir>/figure2.json`.
pub fn write(fig: &Figure, dir: &Path) -> Result<()> {
    let mut csv = String::from("task,demos,method,label,mean,std,n,seeds,missing_seeds\n");
    for p in &fig.points {
        let join = |v: &[u64]| {
            v.iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(" ")
        };
        csv.push_str(&format!(
            "{},{},{},\"{}\",{},{},{},{},{}\n",
            p.task,
            p.demos,
            p.method,
            p.label.replace('"', "\"\""),
            fmt(p.mean),
            fmt(p.std),
            p.n,
            join(&p.seeds),
            join(&p.missing)
        ));
    }
    write_atomic(&dir.join("figure2.csv"), csv.as_bytes())?;
    write_atomic(
        &dir.join("figure2.json"),
        &serde_json::to_vec_pretty(fig).expect("serializable"),
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn sample_std() {
        let (m, s) = super::mean_std(&[0.2, 0.4, 0.6]);
        assert!((m - 0.4).abs() < 1e-12);
        assert!((s - 0.2).abs() < 1e-12);
        assert_eq!(super::mean_std(&[0.5]), (0.5, 0.0));
    }
}
