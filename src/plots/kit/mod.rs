//! The drawing kit shared by every figure, public so that other code (a benchmark) can draw
//! a chart with the same look: the embedded font, the colours, axis ranges and tick labels
//! (including the check that refuses a span no axis can hold), and [`Figure`], a grid of
//! line or bar charts saved as a PNG. The submodules hold lines, legends and stacked
//! time-series panels, which the figures of a run folder use directly.
//!
//! ```no_run
//! use flotilla::plots::kit::{Figure, Mark, Series, XyChart, PALETTE};
//! let chart = XyChart {
//!     title: "latency p99 (us)".into(),
//!     x_desc: "vessels N".into(),
//!     series: vec![Series::new("p99", PALETTE[0], Mark::LinePoints, vec![(1.0, 40.0), (5.0, 55.0)])],
//!     ..XyChart::default()
//! };
//! let fig = Figure { title: "scale".into(), subtitle: None, size: (800, 500), columns: 1, charts: vec![chart] };
//! fig.save(std::path::Path::new("/tmp/scale.png")).unwrap();
//! ```

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use std::cell::RefCell;
use std::io::Write;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result};

mod axes;
mod chart;
mod legend;
mod lines;
mod panel;

pub use axes::{log_range, nice_range, padded_range, tick, trim_num};
pub use chart::{Figure, Mark, Scale, Series, XyChart};
/// An RGB colour, as the kit's colours and [`Series::colour`] take it (plotters' type).
pub use plotters::style::RGBColor;

pub(crate) use axes::us_fmt;
pub(crate) use legend::*;

/// `$chart.configure_mesh()` in the figures' one style (grid colours, label and axis
/// fonts); the caller adds its formatters and descriptions and draws.
macro_rules! styled_mesh {
    ($chart:expr) => {
        $chart
            .configure_mesh()
            .light_line_style($crate::plots::kit::LIGHT_GRID)
            .bold_line_style($crate::plots::kit::GRID)
            .label_style($crate::plots::kit::font(15))
            .axis_desc_style($crate::plots::kit::font(18))
    };
}
pub(crate) use styled_mesh;

pub(crate) use lines::*;
pub(crate) use panel::*;

/// A drawing area of a PNG being drawn.
pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// A chart with linear axes on a PNG being drawn.
pub(crate) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Font family name the embedded font is registered under (by [`font_ready`]).
pub const FONT: &str = "sans-serif";
/// Most points drawn per line; longer series are reduced by per-bucket min/max, which keeps
/// peaks and chattering envelopes.
pub(crate) const MAX_POINTS: usize = 3000;

/// Colours of vessels 0, 1, ... (Tableau 10), the same in every plot; also the kit's
/// colours for series that are not vessels.
pub const PALETTE: [RGBColor; 10] = [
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
/// Colour of the major grid lines.
pub const GRID: RGBColor = RGBColor(222, 222, 222);
/// Colour of the minor grid lines.
pub const LIGHT_GRID: RGBColor = RGBColor(243, 243, 243);
/// Grey for context lines (a reference circle, sample keys).
pub const GREY: RGBColor = RGBColor(150, 150, 150);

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
/// Registers the embedded DejaVu Sans (regular and bold) under [`FONT`], once; false if
/// plotters refused it. Call before drawing text; [`Figure::save`] does.
pub fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    })
}

/// Draws a `size` picture with `draw` and writes it to `path` as a PNG. The pixels are
/// drawn into a buffer this thread keeps for its next picture (a run's figures are several
/// megabytes each: allocating, faulting in and freeing one per figure is time), and
/// encoded with one fixed PNG filter and fast compression rather than trying every filter
/// on every row; the picture is the same, the file a little larger.
pub(crate) fn save_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<()>,
) -> Result<()> {
    thread_local! {
        static PIXELS: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
    }
    PIXELS.with(|cell| {
        let mut pixels = cell.borrow_mut();
        let n = size.0 as usize * size.1 as usize * 3;
        // Every figure fills its whole picture first (`header`), so old pixels may stay.
        pixels.resize(n, 255);
        {
            let root = BitMapBackend::with_buffer(&mut pixels[..n], size).into_drawing_area();
            draw(&root)?;
            root.present()?;
        }
        write_png(path, size, &pixels[..n])
    })
}

/// Encodes 8-bit RGB `pixels` of `size` as a PNG file at `path`.
fn write_png(path: &Path, size: (u32, u32), pixels: &[u8]) -> Result<()> {
    let mut bytes = Vec::with_capacity(pixels.len() / 16);
    {
        let mut enc = png::Encoder::new(&mut bytes, size.0, size.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        enc.set_filter(PNG_FILTER);
        enc.set_adaptive_filter(png::AdaptiveFilterType::NonAdaptive);
        let mut w = enc.write_header()?;
        w.write_image_data(pixels)?;
        w.finish()?;
    }
    let mut f =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    f.write_all(&bytes)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// The PNG filter of every row: a figure is mostly white and flat colour, whose rows
/// repeat the row above.
const PNG_FILTER: png::FilterType = png::FilterType::Paeth;

/// The regular text style of `size` pixels in the embedded font.
pub fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().into()
}

/// The bold text style of `size` pixels in the embedded font.
pub fn bold(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().style(FontStyle::Bold).into()
}
