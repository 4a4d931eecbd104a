//! The real-time timing of a launch from its histograms: release jitter per task (grouped
//! bars) and the latency percentile distribution.

use std::path::Path;

use anyhow::{bail, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::kit::{
    font, header, log_range, save_png, styled_mesh, trim_num, us_fmt, Key, KeyMark, Stroke, PALETTE,
};
use super::read::{hgrm_at, LaunchData};

/// Grouped bars of release-jitter p50 / p99 / p99.9 / max per task, log scale.
pub(crate) fn plot_jitter(path: &Path, l: &LaunchData) -> Result<()> {
    let mut rows: Vec<(String, [f64; 4])> = Vec::new();
    let mut bad = Vec::new();
    for (name, h) in &l.jitter {
        match h {
            Ok(h) if h.total_count > 0 => {
                let p = |q| hgrm_at(h, q).unwrap_or(f64::NAN);
                rows.push((name.clone(), [p(0.5), p(0.99), p(0.999), h.max]));
            }
            Ok(_) => bad.push(format!("{name}: empty")),
            Err(e) => bad.push(format!("{name}: {e:#}")),
        }
    }
    if rows.is_empty() {
        bail!(
            "no usable histograms/*.jitter.hgrm{}",
            if bad.is_empty() {
                String::new()
            } else {
                format!(" ({})", bad.join("; "))
            }
        );
    }
    let periods: Vec<u64> = l.tasks.iter().filter_map(|t| t.period_ns).collect();
    let period_us = (!periods.is_empty() && periods.iter().all(|&p| p == periods[0]))
        .then(|| periods[0] as f64 / 1e3);
    let Some((y0, y1)) = log_range(rows.iter().flat_map(|r| r.1).chain(period_us)) else {
        bail!("no positive jitter values");
    };
    let shades = [
        RGBColor(158, 202, 225),
        RGBColor(66, 146, 198),
        RGBColor(8, 81, 156),
        RGBColor(8, 48, 107),
    ];
    let labels = ["p50", "p99", "p99.9", "max"];
    let mut keys: Vec<Key> = labels
        .iter()
        .zip(shades)
        .map(|(s, c)| Key {
            label: (*s).into(),
            colour: c,
            mark: KeyMark::Box,
        })
        .collect();
    if let Some(p) = period_us {
        keys.push(Key::line(
            format!("period {} µs", trim_num(p)),
            RED,
            2,
            Stroke::Dashed,
        ));
    }
    let subtitle = (!bad.is_empty()).then(|| format!("not plotted: {}", bad.join("; ")));
    save_png(path, (1500, 820), |root| {
        let body = header(
            root,
            "Release jitter per task (wake − release)",
            subtitle.as_deref(),
            &keys,
        )?;
        let n = rows.len();
        let mut chart = ChartBuilder::on(&body)
            .margin_left(10)
            .margin_right(24)
            .margin_top(10)
            .x_label_area_size(70)
            .y_label_area_size(96)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), (y0..y1).log_scale())?;
        styled_mesh!(chart)
            .disable_x_mesh()
            .disable_x_axis()
            .y_label_formatter(&us_fmt)
            .y_desc("release jitter [µs] (log scale)")
            .draw()?;
        let bw = 0.8 / 4.0;
        for (i, (_, v)) in rows.iter().enumerate() {
            for (k, &val) in v.iter().enumerate() {
                if !(val.is_finite() && val > 0.0) {
                    continue;
                }
                let x0 = i as f64 - 0.4 + k as f64 * bw;
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x0 + 0.01, y0), (x0 + bw - 0.01, val)],
                    shades[k].filled(),
                )))?;
            }
        }
        if let Some(p) = period_us {
            chart.draw_series(DashedLineSeries::new(
                vec![(-0.5, p), (n as f64 - 0.5, p)],
                10,
                7,
                RED.stroke_width(2),
            ))?;
        }
        // Task names under their groups, in pixel coordinates of the body area.
        let base = body.get_base_pixel();
        for (i, (name, _)) in rows.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64, y0));
            body.draw_text(
                name,
                &font(16).pos(Pos::new(HPos::Center, VPos::Top)),
                (px - base.0, py - base.1 + 10),
            )?;
        }
        let (px, py) = chart.backend_coord(&((n as f64 - 1.0) / 2.0, y0));
        body.draw_text(
            "task",
            &font(18).pos(Pos::new(HPos::Center, VPos::Top)),
            (px - base.0, py - base.1 + 38),
        )?;
        Ok(())
    })
}

/// Percentile curves of the sensor-to-actuator latency (and the plant's pick-up delay).
pub(crate) fn plot_latency(path: &Path, l: &LaunchData) -> Result<()> {
    let mut curves = Vec::new();
    let mut bad = Vec::new();
    let defs = [
        (
            &l.latency,
            "sensor sample → command published (latency.hgrm)",
            PALETTE[0],
        ),
        (
            &l.pickup,
            "command published → picked up by the plant (pickup.hgrm)",
            PALETTE[1],
        ),
    ];
    for (h, label, colour) in defs {
        match h {
            Some(Ok(h)) if h.total_count > 0 => {
                let pts: Vec<(f64, f64)> = h
                    .rows
                    .iter()
                    .filter(|r| r.percentile < 1.0 && r.value.is_finite() && r.value > 0.0)
                    .map(|r| (1.0 / (1.0 - r.percentile), r.value))
                    .collect();
                if !pts.is_empty() {
                    curves.push((label, colour, pts, h.max));
                }
            }
            Some(Ok(_)) => bad.push(format!("{label}: empty")),
            Some(Err(e)) => bad.push(format!("{e:#}")),
            None => {}
        }
    }
    if curves.is_empty() {
        bail!(
            "no usable histograms/latency.hgrm{}",
            if bad.is_empty() {
                String::new()
            } else {
                format!(" ({})", bad.join("; "))
            }
        );
    }
    let xmax = curves
        .iter()
        .flat_map(|c| c.2.iter().map(|p| p.0))
        .fold(10.0f64, f64::max);
    let xmax = 10f64.powf(xmax.log10().ceil());
    let Some((y0, y1)) = log_range(
        curves
            .iter()
            .flat_map(|c| c.2.iter().map(|p| p.1).chain([c.3])),
    ) else {
        bail!("no positive latency values");
    };
    let mut keys = Vec::new();
    for (label, colour, _, max) in &curves {
        keys.push(Key::line(
            format!("{label}, max {} µs", trim_num(*max)),
            *colour,
            3,
            Stroke::Solid,
        ));
    }
    let periods: Vec<u64> = l.tasks.iter().filter_map(|t| t.period_ns).collect();
    let period_us = (!periods.is_empty() && periods.iter().all(|&p| p == periods[0]))
        .then(|| periods[0] as f64 / 1e3);
    let (y0, y1) = match period_us {
        Some(p) if p > 0.0 => (y0.min(p / 2.0), y1.max(p * 1.8)),
        _ => (y0, y1),
    };
    if let Some(p) = period_us {
        keys.push(Key::line(
            format!("period {} µs", trim_num(p)),
            RED,
            1,
            Stroke::Dashed,
        ));
    }
    keys.push(Key::line(
        "max (dashed)",
        RGBColor(60, 60, 60),
        2,
        Stroke::Dashed,
    ));
    let subtitle = (!bad.is_empty()).then(|| format!("not plotted: {}", bad.join("; ")));
    save_png(path, (1400, 820), |root| {
        let body = header(
            root,
            "Latency percentile distribution",
            subtitle.as_deref(),
            &keys,
        )?;
        let mut chart = ChartBuilder::on(&body)
            .margin_left(10)
            .margin_right(30)
            .margin_top(10)
            .x_label_area_size(56)
            .y_label_area_size(96)
            .build_cartesian_2d((1.0..xmax).log_scale(), (y0..y1).log_scale())?;
        let pct = |x: &f64| {
            let p = 100.0 * (1.0 - 1.0 / x);
            let digits = (x.log10().round() as i32 - 2).max(0) as usize;
            format!("{p:.digits$}%")
        };
        styled_mesh!(chart)
            .x_label_formatter(&pct)
            .y_label_formatter(&us_fmt)
            .x_desc("percentile (log scale of 1/(1 − p))")
            .y_desc("latency [µs] (log scale)")
            .draw()?;
        if let Some(p) = period_us {
            chart.draw_series(DashedLineSeries::new(
                vec![(1.0, p), (xmax, p)],
                6,
                6,
                RED.stroke_width(1),
            ))?;
        }
        for (_, colour, pts, max) in &curves {
            chart.draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(3)))?;
            if max.is_finite() && *max > 0.0 {
                chart.draw_series(DashedLineSeries::new(
                    vec![(1.0, *max), (xmax, *max)],
                    10,
                    7,
                    colour.stroke_width(2),
                ))?;
            }
        }
        Ok(())
    })
}
