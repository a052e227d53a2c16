//! The loss-curve PNG of a run: one line per training loss (`dataset/loss`, moving average),
//! validation losses as dots, log-scale y axis. Drawn with plotters in the project's chart style
//! (`heetr_data::chart`) and written by heetr-data's PNG writer, the project's one.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::prelude::*;

use crate::error::{Result, TrainError};

const W: u32 = 900;
const H: u32 = 520;

const COLORS: [RGBColor; 8] = heetr_data::chart::PALETTE;

/// Loss name -> (step, value) for values that can go on a log axis.
type Curves = BTreeMap<String, Vec<(f64, f64)>>;

/// One drawn series: its legend label, its points, and whether it is dots (validation).
type Series = (String, Vec<(f64, f64)>, bool);

/// Reads `metrics.jsonl` and draws `out`.
pub fn plot_metrics(metrics: &Path, out: &Path) -> Result<()> {
    let text = std::fs::read_to_string(metrics).map_err(TrainError::io(metrics))?;
    let mut train = Curves::new();
    let mut val = Curves::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let step = v.get("step").and_then(|s| s.as_f64()).unwrap_or(0.0);
        let dest = match v.get("kind").and_then(|k| k.as_str()) {
            Some("train") => &mut train,
            Some("val") => &mut val,
            _ => continue,
        };
        if let Some(ls) = v.get("losses").and_then(|l| l.as_object()) {
            for (k, x) in ls {
                if let Some(x) = x.as_f64().filter(|x| x.is_finite() && *x > 0.0) {
                    dest.entry(k.clone()).or_default().push((step, x));
                }
            }
        }
    }
    let rgb = render(&train, &val).map_err(|msg| TrainError::RunDir {
        path: out.into(),
        msg: format!("drawing the loss curve: {msg}"),
    })?;
    heetr_data::preview::write_png(out, W as usize, H as usize, &rgb)?;
    Ok(())
}

/// A moving average over ~1/50 of the points, so the curve shows the trend, not the noise.
fn smooth(v: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let k = (v.len() / 50).max(1);
    v.windows(k)
        .step_by(k.div_ceil(2))
        .map(|w| {
            let x = w.last().map_or(0.0, |p| p.0);
            let y = w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64;
            (x, y)
        })
        .collect()
}

/// Step range and loss range (a decade around a flat curve; 1e-3..1 with nothing to draw).
fn bounds(series: &[Series]) -> (f64, f64, f64) {
    let (mut x_max, mut lo, mut hi) = (1.0f64, f64::INFINITY, 0.0f64);
    for &(x, y) in series.iter().flat_map(|s| s.1.iter()) {
        x_max = x_max.max(x);
        lo = lo.min(y);
        hi = hi.max(y);
    }
    if !lo.is_finite() {
        return (x_max, 1e-3, 1.0);
    }
    if hi / lo < 1.01 {
        (lo, hi) = (lo / 3.0, hi * 3.0);
    }
    (x_max, lo, hi)
}

fn render(train: &Curves, val: &Curves) -> std::result::Result<Vec<u8>, String> {
    heetr_data::chart::register_font()?;
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let series: Vec<Series> = train
        .iter()
        .map(|(k, v)| (k.clone(), smooth(v), false))
        .chain(
            val.iter()
                .map(|(k, v)| (format!("val {k}"), v.clone(), true)),
        )
        .collect();
    let (x_max, lo, hi) = bounds(&series);
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        let mut chart = ChartBuilder::on(&root)
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..x_max, (lo..hi).log_scale())
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("loss (log scale)")
            .draw()
            .map_err(|x| e(&x))?;
        for (i, (name, pts, dots)) in series.iter().enumerate() {
            let c = COLORS[i % COLORS.len()];
            if *dots {
                let marks = pts.iter().map(|&p| Circle::new(p, 3, c.filled()));
                chart
                    .draw_series(marks)
                    .map_err(|x| e(&x))?
                    .label(name)
                    .legend(move |(x, y)| Circle::new((x + 6, y), 3, c.filled()));
            } else {
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                    .map_err(|x| e(&x))?
                    .label(name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 12, y)], c));
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The curve is drawn: the PNG decodes at the right size and holds the series' colours.
    #[test]
    fn draws_the_losses_into_a_png() {
        let tmp = tempfile::tempdir().unwrap();
        let metrics = tmp.path().join("metrics.jsonl");
        let mut lines = String::new();
        for s in 1..=100 {
            let v = 1.0 / s as f64;
            lines.push_str(&format!(
                "{{\"kind\":\"train\",\"step\":{s},\"losses\":{{\"ms/action\":{v}}}}}\n"
            ));
        }
        lines.push_str("{\"kind\":\"val\",\"step\":100,\"losses\":{\"ms/action\":0.02}}\n");
        std::fs::write(&metrics, lines).unwrap();
        let out = tmp.path().join("loss.png");
        plot_metrics(&metrics, &out).unwrap();
        let (w, h, px) = heetr_data::preview::read_png(&out).unwrap();
        assert_eq!((w, h), (W, H));
        let has = |c: RGBColor| px.chunks(3).any(|p| p == [c.0, c.1, c.2]);
        assert!(has(COLORS[0]) && has(COLORS[1]), "both series drawn");
        let dark = px.chunks(3).filter(|p| p.iter().all(|&v| v < 60)).count();
        assert!(dark > 500, "axes and text drawn ({dark} dark pixels)");
    }
}
