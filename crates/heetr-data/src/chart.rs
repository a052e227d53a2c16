//! The look every chart of the project shares (the loss curves, the sweep figures): one palette
//! and the embedded DejaVu Sans, so drawing needs no system fonts. Charts go out through
//! `preview::write_png`, the project's one PNG writer.

use std::sync::OnceLock;

use plotters::style::{FontStyle, RGBColor};

/// matplotlib's tab10 order, so a method keeps its colour from one chart to the next.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Registers the embedded font as plotters' `sans-serif`, once per process.
pub fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    ok.then_some(())
        .ok_or_else(|| "the embedded DejaVu Sans font did not load".into())
}
