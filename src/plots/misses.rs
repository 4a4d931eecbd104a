//! Deadline misses over time (a launch's task timelines, stacked by role) beside the
//! disturbance observer's worst estimation error in the same buckets.

use std::path::Path;

use anyhow::{bail, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::kit::{
    font, header, log_range, save_png, styled_mesh, tick, trim_num, us_fmt, Key, KeyMark, Stroke,
    PALETTE,
};
use super::read::{LaunchData, Trajectory};

/// Deadline misses per bucket summed over tasks, beside the worst DO estimation error.
pub(crate) fn plot_misses(path: &Path, l: &LaunchData, traj: &Trajectory) -> Result<()> {
    if l.tasks.is_empty() {
        let why = if l.task_errors.is_empty() {
            "no tasks/*.json".to_string()
        } else {
            l.task_errors.join("; ")
        };
        bail!("{why}");
    }
    let bucket = l.tasks[0].bucket_s;
    let nb = l.tasks.iter().map(|t| t.misses.len()).max().unwrap_or(0);
    // Misses stacked by role.
    let roles = ["plant", "sensor", "controller", "observer"];
    let role_of = |name: &str| {
        let r = name.split('.').next().unwrap_or(name);
        roles.iter().position(|x| *x == r).unwrap_or(roles.len())
    };
    let mut by_role = vec![vec![0u64; nb]; roles.len() + 1];
    for t in &l.tasks {
        let r = role_of(&t.name);
        for (b, &m) in t.misses.iter().enumerate() {
            // Tasks with another bucket width are re-binned by bucket start time.
            let bb = ((b as f64 * t.bucket_s / bucket).round() as usize).min(nb - 1);
            by_role[r][bb] += m as u64;
        }
    }
    let total: Vec<u64> = (0..nb)
        .map(|b| by_role.iter().map(|r| r[b]).sum())
        .collect();
    let role_colours = [PALETTE[0], PALETTE[1], PALETTE[2], PALETTE[4], PALETTE[7]];

    // Worst |estimate - truth| over vessels per bucket and axis.
    let axes = [
        ("taud_u", "taud_hat_u"),
        ("taud_v", "taud_hat_v"),
        ("taud_r", "taud_hat_r"),
    ];
    let it = traj.require(&["t"])?[0];
    let mut err = vec![vec![f64::NAN; nb]; 3];
    for (k, (a, b)) in axes.iter().enumerate() {
        let Ok(ix) = traj.require(&[a, b]) else {
            continue;
        };
        for c in traj.vessels.values() {
            for ((&t, &x), &y) in c[it].iter().zip(&c[ix[0]]).zip(&c[ix[1]]) {
                let e = (y - x).abs();
                if !(e.is_finite() && t >= 0.0) {
                    continue;
                }
                let bb = (t / bucket) as usize;
                if bb < nb {
                    let cur = &mut err[k][bb];
                    *cur = if cur.is_nan() { e } else { cur.max(e) };
                }
            }
        }
    }
    let t_end = nb as f64 * bucket;
    let t_end = match traj.t_range() {
        Ok((_, b)) => t_end.min((b / bucket).ceil() * bucket + bucket).max(bucket),
        Err(_) => t_end,
    };
    let shown = ((t_end / bucket).round() as usize).min(nb);

    let mut keys = Vec::new();
    for (i, r) in roles.iter().chain(["other"].iter()).enumerate() {
        if by_role[i].iter().any(|&m| m > 0)
            || i < 4 && l.tasks.iter().any(|t| role_of(&t.name) == i)
        {
            keys.push(Key {
                label: format!("misses: {r}"),
                colour: role_colours[i],
                mark: KeyMark::Box,
            });
        }
    }
    let err_cols = [
        RGBColor(0, 0, 0),
        RGBColor(214, 39, 40),
        RGBColor(23, 140, 160),
    ];
    let err_labels = [
        "DO error surge [N]",
        "DO error sway [N]",
        "DO error yaw [N·m]",
    ];
    for k in 0..3 {
        keys.push(Key::line(err_labels[k], err_cols[k], 2, Stroke::Solid));
    }
    let total_misses: u64 = total.iter().sum();
    let subtitle = format!(
        "{total_misses} deadline misses in all; buckets of {} s; bottom: max over vessels of |τ_d,hat − τ_d| per axis in the same buckets",
        trim_num(bucket)
    );
    save_png(path, (1400, 900), |root| {
        let body = header(
            root,
            "Deadline misses over time vs disturbance-observer error",
            Some(&subtitle),
            &keys,
        )?;
        let (top, bottom) = body.split_vertically(body.dim_in_pixel().1 / 2);

        let tf = |v: &f64| tick(*v, t_end);
        let ymax = total[..shown].iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;
        let mut chart = ChartBuilder::on(&top)
            .margin_left(10)
            .margin_right(24)
            .margin_top(8)
            .x_label_area_size(30)
            .y_label_area_size(96)
            .build_cartesian_2d(0.0..t_end, 0.0..ymax)?;
        styled_mesh!(chart)
            .x_label_formatter(&tf)
            .y_label_formatter(&|v: &f64| tick(*v, ymax))
            .y_desc("deadline misses per bucket [count]")
            .draw()?;
        for b in 0..shown {
            let mut base = 0.0;
            let (x0, x1) = (b as f64 * bucket, (b as f64 + 0.9) * bucket);
            for (r, counts) in by_role.iter().enumerate() {
                let m = counts[b] as f64;
                if m > 0.0 {
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x0, base), (x1, base + m)],
                        role_colours[r].filled(),
                    )))?;
                    base += m;
                }
            }
        }

        let vals = err.iter().flat_map(|e| e[..shown].iter().copied());
        match log_range(vals) {
            Some((y0, y1)) => {
                let mut chart = ChartBuilder::on(&bottom)
                    .margin_left(10)
                    .margin_right(24)
                    .margin_top(8)
                    .x_label_area_size(52)
                    .y_label_area_size(96)
                    .build_cartesian_2d(0.0..t_end, (y0..y1).log_scale())?;
                styled_mesh!(chart)
                    .x_label_formatter(&tf)
                    .y_label_formatter(&us_fmt)
                    .x_desc("time t [s]")
                    .y_desc("max |τ_d,hat − τ_d| [N, N·m] (log)")
                    .draw()?;
                for (k, e) in err.iter().enumerate() {
                    // A step line over each bucket; gaps where a bucket has no rows.
                    let mut run: Vec<(f64, f64)> = Vec::new();
                    let flush =
                        |run: &mut Vec<(f64, f64)>, chart: &mut ChartContext<_, _>| -> Result<()> {
                            if !run.is_empty() {
                                chart.draw_series(LineSeries::new(
                                    run.drain(..),
                                    err_cols[k].stroke_width(2),
                                ))?;
                            }
                            Ok(())
                        };
                    for (b, &v) in e[..shown].iter().enumerate() {
                        if v.is_finite() && v > 0.0 {
                            run.push((b as f64 * bucket, v));
                            run.push(((b + 1) as f64 * bucket, v));
                        } else {
                            flush(&mut run, &mut chart)?;
                        }
                    }
                    flush(&mut run, &mut chart)?;
                }
            }
            None => {
                let (w, h) = bottom.dim_in_pixel();
                bottom.draw_text(
                    "no finite disturbance-observer errors in trajectory.csv",
                    &font(20).pos(Pos::new(HPos::Center, VPos::Center)),
                    (w as i32 / 2, h as i32 / 2),
                )?;
            }
        }
        Ok(())
    })
}
