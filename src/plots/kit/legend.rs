//! A figure's header: its title, optional subtitle and the legend of keys (line samples,
//! markers, boxes) laid out in centred rows that fit the width.

use anyhow::Result;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{bold, font, Area, Stroke};

/// A legend key.
#[derive(Clone)]
pub(crate) enum KeyMark {
    Line(u32, Stroke),
    Circle,
    Cross,
    Box,
}

#[derive(Clone)]
pub(crate) struct Key {
    pub(crate) label: String,
    pub(crate) colour: RGBColor,
    pub(crate) mark: KeyMark,
}

impl Key {
    pub(crate) fn line(
        label: impl Into<String>,
        colour: RGBColor,
        width: u32,
        stroke: Stroke,
    ) -> Self {
        Self {
            label: label.into(),
            colour,
            mark: KeyMark::Line(width, stroke),
        }
    }
}

/// Draws the title (and an optional subtitle) and the legend; returns the area below.
pub(crate) fn header<'a>(
    root: &Area<'a>,
    title: &str,
    subtitle: Option<&str>,
    keys: &[Key],
) -> Result<Area<'a>> {
    root.fill(&WHITE)?;
    let (w, _) = root.dim_in_pixel();
    let title_h = 44;
    root.draw_text(
        title,
        &bold(26).pos(Pos::new(HPos::Center, VPos::Center)),
        (w as i32 / 2, 24),
    )?;
    let mut top = title_h;
    if let Some(s) = subtitle {
        root.draw_text(
            s,
            &font(16)
                .color(&RGBColor(90, 90, 90))
                .pos(Pos::new(HPos::Center, VPos::Center)),
            (w as i32 / 2, top + 8),
        )?;
        top += 22;
    }
    let (_, rest) = root.split_vertically(top);
    let h = legend_height(&rest, keys);
    let (leg, body) = rest.split_vertically(h);
    draw_legend(&leg, keys)?;
    Ok(body)
}

pub(crate) const KEY_SAMPLE: i32 = 36;
pub(crate) const KEY_GAP: i32 = 28;
pub(crate) const KEY_ROW: i32 = 26;

pub(crate) fn key_widths(area: &Area, keys: &[Key]) -> Vec<i32> {
    let f = font(17);
    keys.iter()
        .map(|k| {
            let tw = area
                .estimate_text_size(&k.label, &f)
                .map(|(w, _)| w as i32)
                .unwrap_or(8 * k.label.len() as i32);
            KEY_SAMPLE + 8 + tw
        })
        .collect()
}

/// Rows of keys that fit the width.
pub(crate) fn key_rows(area: &Area, keys: &[Key]) -> Vec<Vec<usize>> {
    let width = area.dim_in_pixel().0 as i32 - 40;
    let ws = key_widths(area, keys);
    let mut rows: Vec<Vec<usize>> = Vec::new();
    let mut used = 0;
    for (i, &w) in ws.iter().enumerate() {
        if rows.is_empty() || (used + w > width && !rows.last().is_some_and(|r| r.is_empty())) {
            rows.push(Vec::new());
            used = 0;
        }
        rows.last_mut().expect("pushed").push(i);
        used += w + KEY_GAP;
    }
    rows
}

pub(crate) fn legend_height(area: &Area, keys: &[Key]) -> u32 {
    if keys.is_empty() {
        return 4;
    }
    (key_rows(area, keys).len() as i32 * KEY_ROW + 8) as u32
}

pub(crate) fn draw_legend(area: &Area, keys: &[Key]) -> Result<()> {
    let ws = key_widths(area, keys);
    let (w, _) = area.dim_in_pixel();
    let f = font(17).pos(Pos::new(HPos::Left, VPos::Center));
    for (r, row) in key_rows(area, keys).iter().enumerate() {
        let total: i32 = row.iter().map(|&i| ws[i]).sum::<i32>() + KEY_GAP * (row.len() as i32 - 1);
        let mut x = (w as i32 - total) / 2;
        let y = r as i32 * KEY_ROW + KEY_ROW / 2 + 2;
        for &i in row {
            let k = &keys[i];
            let c = k.colour;
            match k.mark {
                KeyMark::Line(width, Stroke::Solid) => {
                    area.draw(&PathElement::new(
                        vec![(x, y), (x + KEY_SAMPLE, y)],
                        c.stroke_width(width),
                    ))?;
                }
                KeyMark::Line(width, Stroke::Dashed) => {
                    for s in (0..KEY_SAMPLE).step_by(12) {
                        area.draw(&PathElement::new(
                            vec![(x + s, y), (x + (s + 7).min(KEY_SAMPLE), y)],
                            c.stroke_width(width),
                        ))?;
                    }
                }
                KeyMark::Circle => {
                    area.draw(&Circle::new((x + KEY_SAMPLE / 2, y), 6, c.filled()))?;
                    area.draw(&Circle::new(
                        (x + KEY_SAMPLE / 2, y),
                        6,
                        BLACK.stroke_width(1),
                    ))?;
                }
                KeyMark::Cross => {
                    area.draw(&Cross::new((x + KEY_SAMPLE / 2, y), 6, c.stroke_width(3)))?;
                }
                KeyMark::Box => {
                    area.draw(&Rectangle::new(
                        [(x + 6, y - 7), (x + KEY_SAMPLE - 6, y + 7)],
                        c.filled(),
                    ))?;
                }
            }
            area.draw_text(&k.label, &f, (x + KEY_SAMPLE + 8, y))?;
            x += ws[i] + KEY_GAP;
        }
    }
    Ok(())
}
