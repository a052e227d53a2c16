//! The figure of an aggregate, `<name>.png`: one panel per task, success rate against the number
//! of demos, one curve per method with a band of +- one std over seeds; where the evals measured
//! it, a second row with the action MSE on the expert's trajectories (error bars: std over seeds;
//! black: a policy that always acts 0). Drawn in Rust (plotters), so a sweep needs nothing that
//! the setup did not install.

use std::path::Path;

use heetr_data::chart::{register_font, PALETTE};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::aggregate::{Figure, Point};
use crate::error::{Result, SweepError};

const PANEL_W: u32 = 330;
const PANEL_H: u32 = 300;
const TITLE_H: u32 = 40;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = std::result::Result<(), String>;

/// Draws `fig` into `path` (PNG).
pub fn draw(fig: &Figure, path: &Path) -> Result<()> {
    let mse = fig.points.iter().any(|p| p.action_mse_mean.is_some());
    let (cols, rows) = (fig.tasks.len().max(1) as u32, if mse { 2 } else { 1 });
    // at least two panels wide, so the title fits over a one-task figure
    let (w, h) = ((PANEL_W * cols).max(2 * PANEL_W), PANEL_H * rows + TITLE_H);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    render(fig, &mut buf, (w, h), mse).map_err(|msg| SweepError::Parse {
        path: path.into(),
        msg: format!("drawing the figure: {msg}"),
    })?;
    heetr_data::preview::write_png(path, w as usize, h as usize, &buf)?;
    Ok(())
}

fn render(fig: &Figure, buf: &mut [u8], size: (u32, u32), mse: bool) -> DrawResult {
    register_font()?;
    let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
    let (title, body) = root.split_vertically(TITLE_H);
    let checkpoint = match fig.checkpoint.is_empty() {
        true => "none evaluated".to_string(),
        false => fig.checkpoint.join(", "),
    };
    title
        .titled(
            &format!(
                "{}: {} eval episodes per seed ({} starts), mean +- std over seeds, checkpoint {checkpoint}",
                fig.name,
                fig.eval_episodes,
                fig.splits()
            ),
            ("sans-serif", 17),
        )
        .map_err(|e| e.to_string())?;
    let panels = body.split_evenly((if mse { 2 } else { 1 }, fig.tasks.len().max(1)));
    for (i, task) in fig.tasks.iter().enumerate() {
        success_panel(fig, task, &panels[i], i == 0)?;
        if mse {
            mse_panel(fig, task, &panels[fig.tasks.len() + i], i == 0)?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

/// The x axis is categorical: the grid's demo counts at 0, 1, ... (evenly spaced, as the
/// paper's panels), each method shifted a little so bars at one count do not hide each other.
fn x_range(fig: &Figure) -> std::ops::Range<f64> {
    -0.5..(fig.demos.len().max(1) as f64 - 0.5)
}

/// Where `demos` sits on the x axis.
fn slot(fig: &Figure, demos: u32) -> f64 {
    fig.demos.iter().position(|&d| d == demos).unwrap_or(0) as f64
}

/// Method `k`'s point at `demos`: its slot, shifted by the method's place in the legend.
fn x_of(fig: &Figure, demos: u32, k: usize) -> f64 {
    let m = fig.methods.len().max(1) as f64;
    slot(fig, demos) + (k as f64 - (m - 1.0) / 2.0) * 0.06
}

/// Tick labels: the demo count at each category, nothing between.
fn x_label(fig: &Figure, x: f64) -> String {
    let i = x.round();
    match (x - i).abs() < 1e-6 && i >= 0.0 {
        true => fig
            .demos
            .get(i as usize)
            .map_or(String::new(), |d| d.to_string()),
        false => String::new(),
    }
}

/// A method's points on one task, by demo count, with `value` present.
fn curve<'a>(
    fig: &'a Figure,
    task: &str,
    method: &str,
    value: fn(&Point) -> Option<f64>,
) -> Vec<&'a Point> {
    let mut pts: Vec<&Point> = fig
        .points
        .iter()
        .filter(|p| p.task == task && p.method == method && value(p).is_some())
        .collect();
    pts.sort_by_key(|p| p.demos);
    pts
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A panel's axes: demo categories along x, `y` up, the mesh drawn.
fn axes<'a, 'b>(
    fig: &Figure,
    area: &'a Area<'b>,
    caption: Option<&str>,
    y: std::ops::Range<f64>,
    y_desc: &str,
) -> std::result::Result<Chart<'a, 'b>, String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let mut b = ChartBuilder::on(area);
    if let Some(c) = caption {
        b.caption(c, ("sans-serif", 16));
    }
    let mut chart = b
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(52)
        .build_cartesian_2d(x_range(fig), y)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("demos")
        .y_desc(y_desc)
        .x_labels(4 * fig.demos.len() + 1)
        .x_label_formatter(&|x| x_label(fig, *x))
        .y_labels(6)
        .light_line_style(WHITE)
        .draw()
        .map_err(|x| e(&x))?;
    Ok(chart)
}

/// The series' labels in a box at `pos`.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, pos: SeriesLabelPosition) -> DrawResult {
    chart
        .configure_series_labels()
        .position(pos)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

fn success_panel(fig: &Figure, task: &str, area: &Area, legend_here: bool) -> DrawResult {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let caption = task.trim_end_matches("-v3");
    let mut chart = axes(fig, area, Some(caption), -0.02..1.02, "success rate")?;
    for (k, (name, label)) in fig.methods.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let pts = curve(fig, task, name, |p| p.mean);
        let xy = |p: &&Point, s: f64| {
            let (m, sd) = (p.mean.unwrap_or(0.0), p.std.unwrap_or(0.0));
            (x_of(fig, p.demos, k), (m + s * sd).clamp(0.0, 1.0))
        };
        if pts.len() > 1 {
            let band: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| xy(p, 1.0))
                .chain(pts.iter().rev().map(|p| xy(p, -1.0)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))
                .map_err(|x| e(&x))?;
        } else {
            let bars = pts.iter().map(|p| {
                PathElement::new(vec![xy(p, -1.0), xy(p, 1.0)], c.mix(0.5).stroke_width(6))
            });
            chart.draw_series(bars).map_err(|x| e(&x))?;
        }
        let line = pts.iter().map(|p| xy(p, 0.0));
        let s = chart
            .draw_series(LineSeries::new(line, c.stroke_width(2)))
            .map_err(|x| e(&x))?;
        s.label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2)));
        let marks = pts.iter().map(|p| Circle::new(xy(p, 0.0), 3, c.filled()));
        chart.draw_series(marks).map_err(|x| e(&x))?;
    }
    match legend_here {
        true => legend(&mut chart, SeriesLabelPosition::UpperLeft),
        false => Ok(()),
    }
}

fn mse_panel(fig: &Figure, task: &str, area: &Area, legend_here: bool) -> DrawResult {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let top = fig
        .points
        .iter()
        .filter(|p| p.task == task)
        .flat_map(|p| {
            [
                p.action_mse_mean
                    .map(|m| m + p.action_mse_std.unwrap_or(0.0)),
                p.zero_action_mse,
            ]
        })
        .flatten()
        .fold(0.0f64, f64::max);
    let y = 0f64..(top * 1.8).max(1e-3);
    let mut chart = axes(fig, area, None, y, "action MSE, expert trajectories")?;
    for (k, (name, label)) in fig.methods.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let pts = curve(fig, task, name, |p| p.action_mse_mean);
        let at = |p: &&Point, s: f64| {
            let (m, sd) = (
                p.action_mse_mean.unwrap_or(0.0),
                p.action_mse_std.unwrap_or(0.0),
            );
            (x_of(fig, p.demos, k), (m + s * sd).max(0.0))
        };
        let bars = pts
            .iter()
            .map(|p| PathElement::new(vec![at(p, -1.0), at(p, 1.0)], c.stroke_width(1)));
        chart.draw_series(bars).map_err(|x| e(&x))?;
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| at(p, 0.0)),
                c.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2)));
        let marks = pts.iter().map(|p| Circle::new(at(p, 0.0), 3, c.filled()));
        chart.draw_series(marks).map_err(|x| e(&x))?;
    }
    let mut zero: Vec<(f64, f64)> = fig
        .points
        .iter()
        .filter(|p| p.task == task)
        .filter_map(|p| p.zero_action_mse.map(|z| (slot(fig, p.demos), z)))
        .collect();
    zero.sort_by(|a, b| a.0.total_cmp(&b.0));
    zero.dedup_by(|a, b| a.0 == b.0);
    if !zero.is_empty() {
        let marks = zero
            .iter()
            .map(|&p| Cross::new(p, 4, BLACK.stroke_width(2)));
        chart
            .draw_series(marks)
            .map_err(|x| e(&x))?
            .label("always 0")
            .legend(|(x, y)| Cross::new((x + 7, y), 4, BLACK.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(zero.iter().copied(), BLACK.mix(0.6)))
            .map_err(|x| e(&x))?;
    }
    match legend_here {
        true => legend(&mut chart, SeriesLabelPosition::UpperRight),
        false => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(task: &str, demos: u32, method: &str, mean: f64) -> Point {
        Point {
            task: task.into(),
            demos,
            method: method.into(),
            label: method.into(),
            mean: Some(mean),
            std: Some(0.1),
            n: 3,
            seeds: vec![0, 1, 2],
            pretrain_seeds: vec![],
            draws: 0,
            rates: vec![mean; 3],
            missing: vec![],
            action_mse: vec![0.1; 3],
            action_mse_mean: Some(0.1 + mean / 10.0),
            action_mse_std: Some(0.01),
            zero_action_mse: Some(0.6),
            best_of_n: vec![],
            best_of_n_mean: None,
            best_of_n_std: None,
            best_of_n_checkpoints: None,
        }
    }

    /// Five panels in two rows at the expected size, each method's colour on the canvas.
    #[test]
    fn draws_a_panel_per_task_with_a_curve_per_method() {
        let tasks: Vec<String> = ["a-v3", "b-v3", "c-v3", "d-v3", "e-v3"]
            .map(String::from)
            .into();
        let methods = vec![
            ("m0".to_string(), "M0".to_string()),
            ("m1".into(), "M1".into()),
        ];
        let mut points = vec![];
        for t in &tasks {
            for d in [5, 10, 25] {
                points.push(point(t, d, "m0", 0.2));
                points.push(point(t, d, "m1", 0.3 + d as f64 / 100.0));
            }
        }
        let fig = Figure {
            name: "figure2".into(),
            tasks,
            demos: vec![5, 10, 25],
            methods,
            eval_episodes: 10,
            eval_max_steps: 250,
            checkpoint: vec!["final".into()],
            split: vec!["test".into()],
            points,
            reference: None,
            paired: vec![],
        };
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("figure2.png");
        draw(&fig, &out).unwrap();
        let (w, h, px) = heetr_data::preview::read_png(&out).unwrap();
        assert_eq!((w, h), (5 * PANEL_W, 2 * PANEL_H + TITLE_H));
        for c in &PALETTE[..2] {
            let n = px.chunks(3).filter(|p| *p == [c.0, c.1, c.2]).count();
            assert!(n > 500, "colour {c:?} drawn on {n} pixels");
        }
        // every panel column holds ink of the first method
        let w = w as usize;
        for col in 0..5 {
            let ink = px
                .chunks(3)
                .enumerate()
                .filter(|(i, p)| {
                    (i % w) / PANEL_W as usize == col
                        && *p == [PALETTE[0].0, PALETTE[0].1, PALETTE[0].2]
                })
                .count();
            assert!(ink > 50, "panel {col}: {ink} pixels of the first curve");
        }
    }
}
