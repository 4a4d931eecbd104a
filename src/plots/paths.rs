//! The formation's paths in the plane (paper Fig 3): actual and desired paths per vessel,
//! their starts, and the leader's circle when the run's configuration reproduces it.

use std::path::Path;

use anyhow::{bail, Result};
use plotters::prelude::*;

use super::kit::{
    darker, draw_line, header, padded_range, save_png, styled_mesh, thin, tick, trim_num,
    vessel_colour, Key, KeyMark, Line, Stroke, GREY,
};
use super::read::{LeaderPath, Trajectory};
use super::series::vessel_keys;

pub(crate) fn plot_paths(
    path: &Path,
    traj: &Trajectory,
    leader: &Result<LeaderPath>,
) -> Result<()> {
    traj.nonempty()?;
    let ix = traj.require(&["x", "y", "x_d", "y_d"])?;
    let mut lines = Vec::new();
    let mut starts = Vec::new();
    let mut keys = vessel_keys(traj);
    for (&id, cols) in &traj.vessels {
        let c = vessel_colour(id);
        let act: Vec<(f64, f64)> = cols[ix[0]]
            .iter()
            .copied()
            .zip(cols[ix[1]].iter().copied())
            .collect();
        let des: Vec<(f64, f64)> = cols[ix[2]]
            .iter()
            .copied()
            .zip(cols[ix[3]].iter().copied())
            .collect();
        let first = |v: &[(f64, f64)]| {
            v.iter()
                .copied()
                .find(|(x, y)| x.is_finite() && y.is_finite())
        };
        starts.push((c, first(&act), first(&des)));
        lines.push(Line::new(c, 3, Stroke::Solid, act));
        lines.push(Line::new(darker(c), 2, Stroke::Dashed, des));
    }
    if !lines
        .iter()
        .flat_map(|l| &l.pts)
        .any(|(x, y)| x.is_finite() && y.is_finite())
    {
        bail!("no finite positions");
    }
    let mut extra = Vec::new();
    let subtitle = match leader {
        Ok(l) => {
            extra.push(Line::new(GREY, 1, Stroke::Solid, l.circle.clone()));
            extra.push(Line::new(BLACK, 2, Stroke::Solid, l.run.clone()));
            None
        }
        Err(e) => Some(format!("leader's circle not drawn: {e}")),
    };
    keys.push(Key::line("actual (x, y)", GREY, 3, Stroke::Solid));
    keys.push(Key::line(
        "desired (x_d, y_d)",
        RGBColor(60, 60, 60),
        2,
        Stroke::Dashed,
    ));
    keys.push(Key {
        label: "start (actual)".into(),
        colour: GREY,
        mark: KeyMark::Circle,
    });
    keys.push(Key {
        label: "start (desired)".into(),
        colour: RGBColor(60, 60, 60),
        mark: KeyMark::Cross,
    });
    if let Ok(l) = leader {
        keys.push(Key::line(
            format!("leader's circle, R = {} m", trim_num(l.radius)),
            GREY,
            1,
            Stroke::Solid,
        ));
        keys.push(Key::line(
            "leader η_0 during the run",
            BLACK,
            2,
            Stroke::Solid,
        ));
        keys.push(Key {
            label: "leader start".into(),
            colour: BLACK,
            mark: KeyMark::Circle,
        });
    }

    save_png(path, (1200, 1200), |root| {
        let body = header(
            root,
            "Formation paths in the plane (paper Fig 3)",
            subtitle.as_deref(),
            &keys,
        )?;
        let all = lines.iter().chain(&extra).flat_map(|l| l.pts.iter());
        let xs = padded_range(all.clone().map(|p| p.0))?.unwrap_or((-1.0, 1.0));
        let ys = padded_range(all.map(|p| p.1))?.unwrap_or((-1.0, 1.0));
        let build = |xs: (f64, f64), ys: (f64, f64)| {
            ChartBuilder::on(&body)
                .margin(20)
                .x_label_area_size(56)
                .y_label_area_size(80)
                .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
        };
        // Equal scales on both axes: widen the narrower range to the plotting area's aspect.
        let (pw, ph) = build(xs, ys)?.plotting_area().dim_in_pixel();
        let (sx, sy) = (
            (xs.1 - xs.0) / pw.max(1) as f64,
            (ys.1 - ys.0) / ph.max(1) as f64,
        );
        let (xs, ys) = if sx > sy {
            let (c, half) = ((ys.0 + ys.1) / 2.0, sx * ph as f64 / 2.0);
            (xs, (c - half, c + half))
        } else {
            let (c, half) = ((xs.0 + xs.1) / 2.0, sy * pw as f64 / 2.0);
            ((c - half, c + half), ys)
        };
        let mut chart = build(xs, ys)?;
        let xf = |v: &f64| tick(*v, xs.1 - xs.0);
        let yf = |v: &f64| tick(*v, ys.1 - ys.0);
        styled_mesh!(chart)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .x_desc("x (north) [m]")
            .y_desc("y (east) [m]")
            .draw()?;
        // Points closer than about a pixel add nothing but ragged dashes.
        let min_step = (xs.1 - xs.0) / 1500.0;
        for l in extra.iter().chain(&lines) {
            let pts = thin(&l.pts, min_step);
            draw_line(&mut chart, &Line { pts, ..*l })?;
        }
        for (c, a, d) in starts {
            if let Some(p) = d {
                chart.draw_series(std::iter::once(Cross::new(p, 7, c.stroke_width(3))))?;
            }
            if let Some(p) = a {
                chart.draw_series(std::iter::once(Circle::new(p, 7, c.filled())))?;
                chart.draw_series(std::iter::once(Circle::new(p, 7, BLACK.stroke_width(1))))?;
            }
        }
        if let Ok(l) = leader {
            if let Some(&p) = l.run.first() {
                chart.draw_series(std::iter::once(Circle::new(p, 7, BLACK.filled())))?;
            }
        }
        Ok(())
    })
}
