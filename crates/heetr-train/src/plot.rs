//! The loss-curve PNG, drawn with the `png` crate alone (no font or plotting dependency): one
//! line per training loss (`dataset/loss`, moving average), validation losses as dots, log-scale
//! y axis, a legend in a built-in 5x7 pixel font.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Result, TrainError};

const W: usize = 900;
const H: usize = 520;
const LEFT: usize = 70;
const RIGHT: usize = 20;
const TOP: usize = 20;
const BOTTOM: usize = 40;

const COLORS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            px: vec![255; W * H * 3],
        }
    }
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            self.set(x.round() as i64, y.round() as i64, c);
            self.set(x.round() as i64, y.round() as i64 + 1, c);
        }
    }
    fn rect(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx as i64, yy as i64, c);
            }
        }
    }
    fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (1 << (4 - col)) != 0 {
                        self.set((x + k * 6 + col) as i64, (y + row) as i64, c);
                    }
                }
            }
        }
    }
}

/// 5x7 glyphs: 7 rows, bit 4 = leftmost column. Unknown characters draw as a box.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_lowercase() {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [31, 2, 4, 2, 1, 17, 14],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        'a' => [0, 0, 14, 1, 15, 17, 15],
        'b' => [16, 16, 22, 25, 17, 17, 30],
        'c' => [0, 0, 14, 16, 16, 17, 14],
        'd' => [1, 1, 13, 19, 17, 17, 15],
        'e' => [0, 0, 14, 17, 31, 16, 14],
        'f' => [6, 9, 8, 28, 8, 8, 8],
        'g' => [0, 15, 17, 17, 15, 1, 14],
        'h' => [16, 16, 22, 25, 17, 17, 17],
        'i' => [4, 0, 12, 4, 4, 4, 14],
        'j' => [2, 0, 6, 2, 2, 18, 12],
        'k' => [16, 16, 18, 20, 24, 20, 18],
        'l' => [12, 4, 4, 4, 4, 4, 14],
        'm' => [0, 0, 26, 21, 21, 17, 17],
        'n' => [0, 0, 22, 25, 17, 17, 17],
        'o' => [0, 0, 14, 17, 17, 17, 14],
        'p' => [0, 0, 30, 17, 30, 16, 16],
        'q' => [0, 0, 13, 19, 15, 1, 1],
        'r' => [0, 0, 22, 25, 16, 16, 16],
        's' => [0, 0, 14, 16, 14, 1, 30],
        't' => [8, 8, 28, 8, 8, 9, 6],
        'u' => [0, 0, 17, 17, 17, 19, 13],
        'v' => [0, 0, 17, 17, 17, 10, 4],
        'w' => [0, 0, 17, 17, 21, 21, 10],
        'x' => [0, 0, 17, 10, 4, 10, 17],
        'y' => [0, 0, 17, 17, 15, 1, 14],
        'z' => [0, 0, 31, 2, 4, 8, 31],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        '-' => [0, 0, 0, 14, 0, 0, 0],
        '+' => [0, 4, 4, 31, 4, 4, 0],
        '/' => [0, 1, 2, 4, 8, 16, 0],
        '_' => [0, 0, 0, 0, 0, 0, 31],
        ':' => [0, 12, 12, 0, 12, 12, 0],
        '(' => [2, 4, 8, 8, 8, 4, 2],
        ')' => [8, 4, 2, 2, 2, 4, 8],
        ' ' => [0; 7],
        _ => [31, 17, 17, 17, 17, 17, 31],
    }
}

fn fmt_num(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e4) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// Reads `metrics.jsonl` and writes the plot to `out`.
pub fn plot_metrics(metrics: &Path, out: &Path) -> Result<()> {
    let text = std::fs::read_to_string(metrics).map_err(TrainError::io(metrics))?;
    let mut train: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut val: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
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
    let png = render(&train, &val);
    write_png(out, &png)
}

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

fn render(
    train: &BTreeMap<String, Vec<(f64, f64)>>,
    val: &BTreeMap<String, Vec<(f64, f64)>>,
) -> Vec<u8> {
    let mut c = Canvas::new();
    type Series = (String, Vec<(f64, f64)>, bool);
    let series: Vec<Series> = train
        .iter()
        .map(|(k, v)| (k.clone(), smooth(v), false))
        .chain(
            val.iter()
                .map(|(k, v)| (format!("val {k}"), v.clone(), true)),
        )
        .collect();
    let pts = series.iter().flat_map(|s| s.1.iter());
    let (mut x_max, mut y_lo, mut y_hi) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts {
        x_max = x_max.max(x);
        y_lo = y_lo.min(y.log10());
        y_hi = y_hi.max(y.log10());
    }
    if !y_lo.is_finite() {
        (y_lo, y_hi) = (0.0, 1.0);
    }
    if y_hi - y_lo < 1e-3 {
        y_hi += 0.5;
        y_lo -= 0.5;
    }
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let map = |x: f64, y: f64| {
        (
            LEFT as f64 + x / x_max * pw,
            TOP as f64 + (1.0 - (y.log10() - y_lo) / (y_hi - y_lo)) * ph,
        )
    };
    let grey = [120, 120, 120];
    let black = [0, 0, 0];
    // Axes box and ticks.
    let (l, r, t, b) = (
        LEFT as f64,
        (W - RIGHT) as f64,
        TOP as f64,
        (H - BOTTOM) as f64,
    );
    c.line((l, t), (l, b), black);
    c.line((l, b), (r, b), black);
    c.line((r, t), (r, b), grey);
    c.line((l, t), (r, t), grey);
    for i in 0..=4 {
        let f = i as f64 / 4.0;
        let y = t + f * (b - t);
        c.line((l - 4.0, y), (l, y), black);
        let v = 10f64.powf(y_hi - f * (y_hi - y_lo));
        c.text(2, y as usize - 3, &fmt_num(v), black);
        let x = l + f * (r - l);
        c.line((x, b), (x, b + 4.0), black);
        let s = format!("{}", (f * x_max).round() as u64);
        c.text(
            (x as usize).saturating_sub(s.len() * 3),
            b as usize + 8,
            &s,
            black,
        );
    }
    c.text(W / 2 - 12, H - 14, "step", black);
    c.text(LEFT + 6, 6, "loss (log scale)", black);
    // Series.
    for (i, (name, pts, dots)) in series.iter().enumerate() {
        let col = COLORS[i % COLORS.len()];
        if *dots {
            for &(x, y) in pts {
                let (px, py) = map(x, y);
                c.rect(
                    (px as usize).saturating_sub(2),
                    (py as usize).saturating_sub(2),
                    5,
                    5,
                    col,
                );
            }
        } else {
            for w in pts.windows(2) {
                c.line(map(w[0].0, w[0].1), map(w[1].0, w[1].1), col);
            }
        }
        let ly = TOP + 8 + i * 12;
        let lx = W - RIGHT - 8 - 6 * name.len() - 16;
        c.rect(lx, ly, 10, if *dots { 5 } else { 2 }, col);
        c.text(lx + 14, ly.saturating_sub(2), name, black);
    }
    c.px
}

fn write_png(path: &Path, rgb: &[u8]) -> Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, W as u32, H as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| TrainError::RunDir {
            path: path.into(),
            msg: e.to_string(),
        })?;
        w.write_image_data(rgb).map_err(|e| TrainError::RunDir {
            path: path.into(),
            msg: e.to_string(),
        })?;
    }
    heetr_data::write_atomic(path, &bytes)?;
    Ok(())
}
