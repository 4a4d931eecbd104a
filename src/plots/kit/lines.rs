//! Lines of data: colour, width and stroke, and how they are drawn: split at non-finite
//! points, reduced to what the pixels can show (per pixel column, [`column_envelope`]; or
//! at most [`MAX_POINTS`] by per-bucket min/max where no pixels are known), thinned,
//! dashed.

use anyhow::Result;
use plotters::coord::CoordTranslate;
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

/// Of each stretch of consecutive points in one pixel column (`column` of a point: the
/// column it is drawn in), keeps the first, the lowest, the highest and the last, in
/// their order. Every segment between two points of such a stretch lies in that column,
/// so the line through the points kept covers in every column the same pixels from the
/// same lowest to the same highest as the full line, and the segments between columns
/// are the same: the picture of 20 000 samples from the 1 000-odd columns they fall in.
pub(crate) fn column_envelope(
    pts: &[(f64, f64)],
    column: impl Fn(&(f64, f64)) -> i32,
) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(pts.len().min(4 * 2048));
    let mut i = 0;
    while i < pts.len() {
        let c = column(&pts[i]);
        let (mut lo, mut hi) = (i, i);
        let mut j = i + 1;
        while j < pts.len() && column(&pts[j]) == c {
            if pts[j].1 < pts[lo].1 {
                lo = j;
            }
            if pts[j].1 > pts[hi].1 {
                hi = j;
            }
            j += 1;
        }
        let last = j - 1;
        let (a, b) = (lo.min(hi), lo.max(hi));
        let mut pushed = usize::MAX;
        for k in [i, a, b, last] {
            if k != pushed {
                out.push(pts[k]);
                pushed = k;
            }
        }
        i = j;
    }
    out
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
    let runs: Vec<Vec<(f64, f64)>> = {
        let spec = chart.as_coord_spec();
        l.pts
            .split(|(x, y)| !(x.is_finite() && y.is_finite()))
            .filter(|s| !s.is_empty())
            .map(|s| column_envelope(s, |p| spec.translate(p).0))
            .collect()
    };
    for run in runs {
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

    /// 20 000 samples of a slow wave with chattering on top and a spike, as a run's
    /// control inputs look.
    fn chattering() -> Vec<(f64, f64)> {
        let mut g: u64 = 0x2545_f491_4f6c_dd1d;
        (0..20_000)
            .map(|k| {
                g ^= g << 13;
                g ^= g >> 7;
                g ^= g << 17;
                let t = k as f64 * 1e-3;
                let noise = (g >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                let spike = if k == 12_345 { 40.0 } else { 0.0 };
                (t, (t * 0.9).sin() * 10.0 + noise * (1.0 + t) + spike)
            })
            .collect()
    }

    /// Per pixel column, the lowest and highest pixel row the line through `px` reaches
    /// (its points and the segments between them), and the segments that cross columns.
    #[allow(clippy::type_complexity)]
    fn envelope(
        px: &[(i32, i32)],
    ) -> (
        std::collections::BTreeMap<i32, (i32, i32)>,
        Vec<((i32, i32), (i32, i32))>,
    ) {
        let mut cols = std::collections::BTreeMap::new();
        for &(x, y) in px {
            let e = cols.entry(x).or_insert((y, y));
            e.0 = e.0.min(y);
            e.1 = e.1.max(y);
        }
        let crossing = px
            .windows(2)
            .filter(|w| w[0].0 != w[1].0)
            .map(|w| (w[0], w[1]))
            .collect();
        (cols, crossing)
    }

    #[test]
    fn the_decimated_line_has_the_full_lines_envelope_in_every_pixel_column() {
        let pts = chattering();
        for width in [1000u32, 1263, 333] {
            let (x0, x1) = (-0.5, 20.5);
            let (y0, y1) = (-20.0, 45.0);
            let map = |p: &(f64, f64)| {
                let f = |v: f64, a: f64, b: f64, n: u32| {
                    (f64::from(n) * (v - a) / (b - a) + 1e-3).floor() as i32
                };
                (f(p.0, x0, x1, width), 300 - f(p.1, y0, y1, 300))
            };
            let d = column_envelope(&pts, |p| map(p).0);
            assert!(d.len() <= 4 * width as usize, "{} points", d.len());
            assert!(d.len() < pts.len() / 4, "{} points", d.len());
            assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "order kept");
            assert_eq!(d.first(), pts.first());
            assert_eq!(d.last(), pts.last());
            assert!(d.contains(&pts[12_345]), "the spike is kept");
            let full: Vec<(i32, i32)> = pts.iter().map(map).collect();
            let kept: Vec<(i32, i32)> = d.iter().map(map).collect();
            assert_eq!(envelope(&kept), envelope(&full));
        }
    }

    #[test]
    fn a_one_pixel_line_drawn_decimated_is_the_same_picture() {
        let pts = chattering();
        let size = (900u32, 400u32);
        let draw = |buf: &mut [u8], decimated: bool| {
            let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
            root.fill(&WHITE).unwrap();
            let mut chart = ChartBuilder::on(&root)
                .margin(10)
                .build_cartesian_2d(-0.5..20.5, -20.0..45.0)
                .unwrap();
            let spec = chart.as_coord_spec().clone();
            let line = if decimated {
                column_envelope(&pts, |p| spec.translate(p).0)
            } else {
                pts.clone()
            };
            chart
                .draw_series(LineSeries::new(line, BLACK.stroke_width(1)))
                .unwrap();
            root.present().unwrap();
        };
        let n = (size.0 * size.1 * 3) as usize;
        let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
        draw(&mut a, false);
        draw(&mut b, true);
        assert!(a.contains(&0), "something was drawn");
        assert!(a == b, "the pictures differ");
    }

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
