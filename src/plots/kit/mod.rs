//! The drawing kit shared by every figure: the embedded font, the colours, and (in the
//! submodules) axis ranges and tick labels, lines, legends and stacked time-series panels,
//! all drawn with plotters into PNG files.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use std::sync::OnceLock;

mod axes;
mod legend;
mod lines;
mod panel;

pub(crate) use axes::*;
pub(crate) use legend::*;
pub(crate) use lines::*;
pub(crate) use panel::*;

/// A drawing area of a PNG being drawn.
pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// A chart with linear axes on a PNG being drawn.
pub(crate) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Font family name the embedded font is registered under.
pub(crate) const FONT: &str = "sans-serif";
/// Most points drawn per line; longer series are reduced by per-bucket min/max, which keeps
/// peaks and chattering envelopes.
pub(crate) const MAX_POINTS: usize = 3000;

/// Colours of vessels 0, 1, ... (Tableau 10), the same in every plot.
pub(crate) const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
pub(crate) const GRID: RGBColor = RGBColor(222, 222, 222);
pub(crate) const LIGHT_GRID: RGBColor = RGBColor(243, 243, 243);
pub(crate) const GREY: RGBColor = RGBColor(150, 150, 150);

/// A darker shade of `c`, for a vessel's desired path drawn over its actual one.
pub(crate) fn darker(c: RGBColor) -> RGBColor {
    RGBColor(
        (c.0 as f64 * 0.55) as u8,
        (c.1 as f64 * 0.55) as u8,
        (c.2 as f64 * 0.55) as u8,
    )
}

/// The colour of vessel `id` in every plot.
pub fn vessel_colour(id: u32) -> RGBColor {
    PALETTE[id as usize % PALETTE.len()]
}

pub(crate) fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    })
}

pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().into()
}

pub(crate) fn bold(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().style(FontStyle::Bold).into()
}
