//! Time-series panels: one y quantity over the shared time axis, with its mesh, and the
//! figure that stacks such panels under a header.

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{
    draw_line, font, header, padded_range, save_png, tick, Area, Chart, Key, Line, GRID, LIGHT_GRID,
};

/// A time-series panel: y label with units, lines, and optionally the x label.
pub(crate) struct Panel {
    pub(crate) y_desc: String,
    pub(crate) lines: Vec<Line>,
}

pub(crate) fn draw_panel(
    area: &Area,
    p: &Panel,
    x: (f64, f64),
    x_desc: Option<&str>,
) -> Result<()> {
    let y = padded_range(p.lines.iter().flat_map(|l| l.pts.iter().map(|q| q.1)))?;
    let mut b = ChartBuilder::on(area);
    b.margin_left(10)
        .margin_right(24)
        .margin_top(8)
        .margin_bottom(4)
        .x_label_area_size(if x_desc.is_some() { 52 } else { 30 })
        .y_label_area_size(96);
    let Some((y0, y1)) = y else {
        let mut chart = b.build_cartesian_2d(x.0..x.1, -1.0..1.0)?;
        mesh(&mut chart, x_desc, &p.y_desc)?;
        let (w, h) = area.dim_in_pixel();
        area.draw_text(
            "no finite values",
            &font(20).pos(Pos::new(HPos::Center, VPos::Center)),
            (w as i32 / 2, h as i32 / 2),
        )?;
        return Ok(());
    };
    let mut chart = b.build_cartesian_2d(x.0..x.1, y0..y1)?;
    mesh(&mut chart, x_desc, &p.y_desc)?;
    for l in &p.lines {
        draw_line(&mut chart, l)?;
    }
    Ok(())
}

pub(crate) fn mesh(chart: &mut Chart, x_desc: Option<&str>, y_desc: &str) -> Result<()> {
    let (xr, yr) = (chart.x_range(), chart.y_range());
    let (xs, ys) = (xr.end - xr.start, yr.end - yr.start);
    let xf = move |v: &f64| tick(*v, xs);
    let yf = move |v: &f64| tick(*v, ys);
    let mut m = chart.configure_mesh();
    m.light_line_style(LIGHT_GRID)
        .bold_line_style(GRID)
        .label_style(font(15))
        .axis_desc_style(font(18))
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .y_desc(y_desc)
        .x_labels(12)
        .y_labels(6);
    if let Some(d) = x_desc {
        m.x_desc(d);
    }
    m.draw()?;
    Ok(())
}

/// A figure of time-series panels stacked vertically over a shared time axis.
pub(crate) fn stacked(
    path: &Path,
    title: &str,
    subtitle: Option<&str>,
    keys: &[Key],
    panels: &[Panel],
    t: (f64, f64),
) -> Result<()> {
    let h = 150 + 300 * panels.len() as u32;
    save_png(path, (1400, h), |root| {
        let body = header(root, title, subtitle, keys)?;
        let areas = body.split_evenly((panels.len(), 1));
        for (i, (a, p)) in areas.iter().zip(panels).enumerate() {
            let xd = (i + 1 == panels.len()).then_some("time t [s]");
            draw_panel(a, p, t, xd)?;
        }
        Ok(())
    })
}

pub(crate) fn any_finite(panels: &[Panel]) -> bool {
    panels
        .iter()
        .flat_map(|p| &p.lines)
        .flat_map(|l| &l.pts)
        .any(|(x, y)| x.is_finite() && y.is_finite())
}
