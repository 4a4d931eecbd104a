//! Lines of data: colour, width and stroke, and how they are drawn: split at non-finite
//! points, reduced to at most [`MAX_POINTS`] by per-bucket min/max, thinned, dashed.

use anyhow::Result;
use plotters::prelude::*;

use super::{Chart, MAX_POINTS};

#[derive(Clone, Copy, PartialEq)]
pub(crate) enum Stroke {
    Solid,
    Dashed,
}

/// One line of a panel.
pub(crate) struct Line {
    pub(crate) colour: RGBColor,
    pub(crate) width: u32,
    pub(crate) stroke: Stroke,
    pub(crate) pts: Vec<(f64, f64)>,
}

impl Line {
    pub(crate) fn new(colour: RGBColor, width: u32, stroke: Stroke, pts: Vec<(f64, f64)>) -> Self {
        Self {
            colour,
            width,
            stroke,
            pts,
        }
    }
}

/// Splits at non-finite points and reduces each piece to at most [`MAX_POINTS`].
pub(crate) fn finite_runs(pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    pts.split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|s| !s.is_empty())
        .map(|s| decimate(s, MAX_POINTS))
        .collect()
}

/// Drops points closer than `step` to the last kept one (non-finite points are kept, to
/// keep breaking the line).
pub(crate) fn thin(pts: &[(f64, f64)], step: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    for (i, &p) in pts.iter().enumerate() {
        let keep = match out.last() {
            Some(&q)
                if q.0.is_finite() && q.1.is_finite() && p.0.is_finite() && p.1.is_finite() =>
            {
                (p.0 - q.0).hypot(p.1 - q.1) >= step || i + 1 == pts.len()
            }
            _ => true,
        };
        if keep {
            out.push(p);
        }
    }
    out
}

/// Keeps the min and max of each of max/2 index buckets, in order.
pub(crate) fn decimate(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if pts.len() <= max {
        return pts.to_vec();
    }
    let buckets = (max / 2).max(1);
    let n = pts.len();
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(pts[0]);
    for b in 0..buckets {
        let (lo, hi) = (
            b * n / buckets,
            ((b + 1) * n / buckets).max(b * n / buckets + 1),
        );
        let s = &pts[lo..hi.min(n)];
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in s.iter().enumerate() {
            if p.1 < s[imin].1 {
                imin = i;
            }
            if p.1 > s[imax].1 {
                imax = i;
            }
        }
        let (a, b) = (imin.min(imax), imin.max(imax));
        out.push(s[a]);
        if b != a {
            out.push(s[b]);
        }
    }
    out.push(pts[n - 1]);
    out
}

pub(crate) fn draw_line(chart: &mut Chart, l: &Line) -> Result<()> {
    let style = l.colour.stroke_width(l.width);
    for run in finite_runs(&l.pts) {
        if run.len() == 1 {
            chart.draw_series(std::iter::once(Circle::new(run[0], 3, l.colour.filled())))?;
            continue;
        }
        match l.stroke {
            Stroke::Solid => {
                chart.draw_series(LineSeries::new(run, style))?;
            }
            Stroke::Dashed => {
                let (xr, yr) = (chart.x_range(), chart.y_range());
                let (pw, ph) = chart.plotting_area().dim_in_pixel();
                let scale = (
                    pw as f64 / (xr.end - xr.start),
                    ph as f64 / (yr.end - yr.start),
                );
                for dash in dashes(&run, scale, 10.0, 7.0) {
                    chart.draw_series(LineSeries::new(dash, style))?;
                }
            }
        }
    }
    Ok(())
}

/// Cuts a polyline into dashes `on` pixels long with `off`-pixel gaps, measuring length in
/// pixels through `scale` (pixels per data unit on each axis), so dense data still gives
/// clean dashes.
pub(crate) fn dashes(
    pts: &[(f64, f64)],
    scale: (f64, f64),
    on: f64,
    off: f64,
) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let (mut drawing, mut left) = (true, on);
    if let Some(&p) = pts.first() {
        cur.push(p);
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b.0 - a.0) * scale.0).hypot((b.1 - a.1) * scale.1);
        if !len.is_finite() {
            continue;
        }
        let mut at = 0.0;
        while len - at > left {
            at += left;
            let f = at / len;
            let p = (a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f);
            if drawing {
                cur.push(p);
                out.push(std::mem::take(&mut cur));
            } else {
                cur.push(p);
            }
            drawing = !drawing;
            left = if drawing { on } else { off };
        }
        left -= len - at;
        if drawing {
            cur.push(b);
        } else {
            cur.clear();
        }
    }
    if drawing && cur.len() > 1 {
        out.push(cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_order() {
        let pts: Vec<(f64, f64)> = (0..100_000)
            .map(|k| (k as f64, if k == 51_234 { 9.0 } else { (k % 7) as f64 }))
            .collect();
        let d = decimate(&pts, 1000);
        assert!(d.len() <= 1002);
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        assert!(d.contains(&(51_234.0, 9.0)));
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
    }
}
