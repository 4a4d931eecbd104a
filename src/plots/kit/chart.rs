//! Charts of a few x-y series (lines, lines with point markers, or bars) laid out in a grid
//! of panels under one title and saved as a PNG with the figures' look: the public way to
//! draw a chart for callers that have a handful of points rather than a run folder, such
//! as a benchmark.

use std::path::Path;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{
    bold, draw_legend, finite_runs, font, font_ready, header, legend_height, log_range,
    padded_range, save_png, tick, trim_num, Key, KeyMark, Stroke, GRID, LIGHT_GRID,
};

/// How a chart's y axis maps values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scale {
    /// Equal steps for equal differences.
    #[default]
    Linear,
    /// Equal steps for equal ratios; values at or below zero are not drawn.
    Log,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mark {
    /// A line through the points, broken where a value is not finite.
    #[default]
    Line,
    /// A line with a dot on each point.
    LinePoints,
    /// A bar from the bottom of the axis (0 on a linear axis) up to each point; the bar
    /// series of a chart stand side by side around each x.
    Bars,
}

/// One series of an [`XyChart`]: a labelled set of (x, y) points in one colour.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label (a legend is drawn when the chart has more than one series).
    pub label: String,
    /// Colour of the line, dots or bars.
    pub colour: RGBColor,
    /// How the points are drawn.
    pub mark: Mark,
    /// The (x, y) points, in x order for lines.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series of `points` drawn as `mark` in `colour`.
    pub fn new(
        label: impl Into<String>,
        colour: RGBColor,
        mark: Mark,
        points: Vec<(f64, f64)>,
    ) -> Self {
        Self {
            label: label.into(),
            colour,
            mark,
            points,
        }
    }
}

/// One panel of a [`Figure`]: a title, two described axes and the series drawn on them.
#[derive(Debug, Clone, Default)]
pub struct XyChart {
    /// Caption above the panel.
    pub title: String,
    /// Label of the x axis (empty for none).
    pub x_desc: String,
    /// Label of the y axis (empty for none).
    pub y_desc: String,
    /// How the y axis maps values.
    pub y_scale: Scale,
    /// The x range; `None` for the points' finite range padded by 5 %.
    pub x_range: Option<(f64, f64)>,
    /// The y range; `None` for the points' finite range padded by 5 % (linear) or covering
    /// their positive values with headroom (log).
    pub y_range: Option<(f64, f64)>,
    /// What is drawn.
    pub series: Vec<Series>,
}

/// A PNG of [`XyChart`]s in a grid, under a bold title and an optional subtitle.
#[derive(Debug, Clone)]
pub struct Figure {
    /// The title.
    pub title: String,
    /// A line under the title, in grey.
    pub subtitle: Option<String>,
    /// Width and height in pixels.
    pub size: (u32, u32),
    /// Charts per row; the charts fill rows left to right, top to bottom.
    pub columns: usize,
    /// The panels.
    pub charts: Vec<XyChart>,
}

impl Figure {
    /// Draws the figure into the PNG at `path`, creating its folder if needed. Fails when
    /// there are no charts, the embedded font cannot be registered, a chart's values span
    /// more than an axis can hold (a diverged run), or the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<()> {
        if self.charts.is_empty() {
            bail!("nothing to plot");
        }
        if !font_ready() {
            bail!("the embedded DejaVu Sans font could not be registered");
        }
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        save_png(path, self.size, |root| {
            let body = header(root, &self.title, self.subtitle.as_deref(), &[])?;
            let cols = self.columns.clamp(1, self.charts.len());
            let rows = self.charts.len().div_ceil(cols);
            for (area, chart) in body.split_evenly((rows, cols)).iter().zip(&self.charts) {
                draw_chart(area, chart)?;
            }
            Ok(())
        })
    }
}

/// Draws one chart: caption, legend (for more than one series), mesh and series.
fn draw_chart(area: &super::Area, c: &XyChart) -> Result<()> {
    let (w, _) = area.dim_in_pixel();
    area.draw_text(
        &c.title,
        &bold(20).pos(Pos::new(HPos::Center, VPos::Center)),
        (w as i32 / 2, 16),
    )?;
    let (_, rest) = area.split_vertically(32);
    let keys: Vec<Key> = if c.series.len() > 1 {
        c.series
            .iter()
            .map(|s| Key {
                label: s.label.clone(),
                colour: s.colour,
                mark: match s.mark {
                    Mark::Bars => KeyMark::Box,
                    Mark::Line | Mark::LinePoints => KeyMark::Line(3, Stroke::Solid),
                },
            })
            .collect()
    } else {
        Vec::new()
    };
    let (leg, plot) = if keys.is_empty() {
        rest.split_vertically(0)
    } else {
        rest.split_vertically(legend_height(&rest, &keys))
    };
    if !keys.is_empty() {
        draw_legend(&leg, &keys)?;
    }

    let pts = || c.series.iter().flat_map(|s| s.points.iter().copied());
    let x = match c.x_range {
        Some(r) => r,
        None => padded_range(pts().map(|p| p.0))?.unwrap_or((0.0, 1.0)),
    };
    let y = match (c.y_range, c.y_scale) {
        (Some(r), _) => Some(r),
        (None, Scale::Linear) => padded_range(pts().map(|p| p.1))?,
        (None, Scale::Log) => log_range(pts().map(|p| p.1)),
    };
    let mut b = ChartBuilder::on(&plot);
    b.margin_left(10)
        .margin_right(24)
        .margin_top(8)
        .margin_bottom(4)
        .x_label_area_size(if c.x_desc.is_empty() { 30 } else { 52 })
        .y_label_area_size(if c.y_desc.is_empty() { 70 } else { 96 });
    let Some((y0, y1)) = y else {
        let (w, h) = plot.dim_in_pixel();
        plot.draw_text(
            "no values to draw",
            &font(20).pos(Pos::new(HPos::Center, VPos::Center)),
            (w as i32 / 2, h as i32 / 2),
        )?;
        return Ok(());
    };
    let xf = move |v: &f64| tick(*v, x.1 - x.0);
    // Bars stand on the bottom of the axis, or on 0 when the axis holds it.
    let floor = if c.y_scale == Scale::Linear && y0 < 0.0 && y1 > 0.0 {
        0.0
    } else {
        y0
    };
    let bars: Vec<&Series> = c.series.iter().filter(|s| s.mark == Mark::Bars).collect();
    let bar_w = bar_width(&bars, x);
    // The same drawing on either kind of y axis (their coordinate types differ).
    macro_rules! draw_on {
        ($chart:expr, $yf:expr) => {{
            let mut chart = $chart;
            let mut m = chart.configure_mesh();
            m.light_line_style(LIGHT_GRID)
                .bold_line_style(GRID)
                .label_style(font(15))
                .axis_desc_style(font(18))
                .x_label_formatter(&xf)
                .y_label_formatter(&$yf)
                .x_labels(12)
                .y_labels(6);
            if !c.x_desc.is_empty() {
                m.x_desc(c.x_desc.as_str());
            }
            if !c.y_desc.is_empty() {
                m.y_desc(c.y_desc.as_str());
            }
            m.draw()?;
            for (k, s) in bars.iter().enumerate() {
                let off = (k as f64 - (bars.len() as f64 - 1.0) / 2.0) * bar_w;
                for &(px, py) in &s.points {
                    if !(px.is_finite() && py.is_finite() && py > floor) {
                        continue;
                    }
                    let x0 = px + off - bar_w / 2.0;
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x0 + 0.05 * bar_w, floor), (x0 + 0.95 * bar_w, py)],
                        s.colour.filled(),
                    )))?;
                }
            }
            for s in c.series.iter().filter(|s| s.mark != Mark::Bars) {
                let style = s.colour.stroke_width(3);
                let drawable = |p: &(f64, f64)| c.y_scale == Scale::Linear || p.1 > 0.0;
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .map(|&p| if drawable(&p) { p } else { (p.0, f64::NAN) })
                    .collect();
                for run in finite_runs(&pts) {
                    if run.len() > 1 {
                        chart.draw_series(LineSeries::new(run.iter().copied(), style))?;
                    } else if s.mark == Mark::Line {
                        chart.draw_series(std::iter::once(Circle::new(
                            run[0],
                            3,
                            s.colour.filled(),
                        )))?;
                    }
                    if s.mark == Mark::LinePoints {
                        chart.draw_series(
                            run.iter().map(|&p| Circle::new(p, 5, s.colour.filled())),
                        )?;
                    }
                }
            }
        }};
    }
    match c.y_scale {
        Scale::Linear => {
            let yf = move |v: &f64| tick(*v, y1 - y0);
            draw_on!(b.build_cartesian_2d(x.0..x.1, y0..y1)?, yf)
        }
        Scale::Log => {
            let yf = |v: &f64| trim_num(*v);
            draw_on!(b.build_cartesian_2d(x.0..x.1, (y0..y1).log_scale())?, yf)
        }
    }
    Ok(())
}

/// The width of one bar: the bar series share 80 % of the narrowest gap between x values
/// (or of a tenth of the x range when there is a single x).
fn bar_width(bars: &[&Series], x: (f64, f64)) -> f64 {
    if bars.is_empty() {
        return 0.0;
    }
    let mut xs: Vec<f64> = bars
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|v| v.is_finite())
        .collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let gap = xs
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let gap = if gap.is_finite() {
        gap
    } else {
        (x.1 - x.0) / 10.0
    };
    0.8 * gap / bars.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_png(tag: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!(
            "flotilla-kit-{tag}-{}/chart.png",
            std::process::id()
        ))
    }

    #[test]
    fn a_figure_of_lines_and_bars_is_saved_as_a_png() {
        let path = temp_png("ok");
        let pts = |f: fn(f64) -> f64| (1..=5).map(|n| (n as f64, f(n as f64))).collect();
        let charts = vec![
            XyChart {
                title: "lines, log y".into(),
                x_desc: "N".into(),
                y_scale: Scale::Log,
                series: vec![
                    Series::new(
                        "a",
                        super::super::PALETTE[0],
                        Mark::LinePoints,
                        pts(|x| x * 10.0),
                    ),
                    Series::new("b", super::super::PALETTE[1], Mark::Line, pts(|x| x)),
                ],
                ..XyChart::default()
            },
            XyChart {
                title: "bars".into(),
                y_desc: "count".into(),
                series: vec![Series::new("c", super::super::GREY, Mark::Bars, pts(|x| x))],
                ..XyChart::default()
            },
            XyChart {
                title: "nothing".into(),
                ..XyChart::default()
            },
        ];
        let fig = Figure {
            title: "kit test".into(),
            subtitle: Some("three panels".into()),
            size: (900, 600),
            columns: 2,
            charts,
        };
        fig.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn a_span_no_axis_can_hold_is_refused_not_drawn() {
        let path = temp_png("diverged");
        let fig = Figure {
            title: "diverged".into(),
            subtitle: None,
            size: (400, 300),
            columns: 1,
            charts: vec![XyChart {
                series: vec![Series::new(
                    "x",
                    super::super::GREY,
                    Mark::Line,
                    vec![(0.0, -1e308), (1.0, 1e308)],
                )],
                ..XyChart::default()
            }],
        };
        let e = fig.save(&path).unwrap_err();
        assert!(e.to_string().contains("diverged"), "{e}");
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }
}
