//! The first surface (tracking) errors z inside their bounds (paper Figs 9, 14).

use std::path::Path;

use anyhow::{bail, Result};
use plotters::prelude::*;

use super::kit::{any_finite, stacked, vessel_colour, Key, Line, Panel, Stroke};
use super::read::Trajectory;
use super::series::vessel_keys;

pub(crate) fn plot_tracking(path: &Path, traj: &Trajectory) -> Result<()> {
    traj.nonempty()?;
    let axes = [
        ("z_x", "lo_x", "hi_x", "z_x [m]"),
        ("z_y", "lo_y", "hi_y", "z_y [m]"),
        ("z_psi", "lo_psi", "hi_psi", "z_ψ [rad]"),
    ];
    let it = traj.require(&["t"])?[0];
    let mut panels = Vec::new();
    for (z, lo, hi, desc) in axes {
        let ix = traj.require(&[z, lo, hi])?;
        let mut lines = Vec::new();
        let mut bounds: Vec<(&Vec<f64>, &Vec<f64>, &Vec<f64>)> = Vec::new();
        for c in traj.vessels.values() {
            let b = (&c[it], &c[ix[1]], &c[ix[2]]);
            if !bounds.iter().any(|o| o == &b) {
                bounds.push(b);
            }
        }
        for (t, lo, hi) in bounds {
            for v in [lo, hi] {
                let pts = t.iter().copied().zip(v.iter().copied()).collect();
                lines.push(Line::new(BLACK, 4, Stroke::Solid, pts));
            }
        }
        for (id, t, y) in traj.series(ix[0]) {
            let pts = t.iter().copied().zip(y.iter().copied()).collect();
            lines.push(Line::new(vessel_colour(id), 2, Stroke::Solid, pts));
        }
        panels.push(Panel {
            y_desc: desc.into(),
            lines,
        });
    }
    if !any_finite(&panels) {
        bail!("no finite tracking errors");
    }
    let mut keys = vessel_keys(traj);
    keys.push(Key::line("bounds lo, hi", BLACK, 4, Stroke::Solid));
    stacked(
        path,
        "First surface (tracking) errors z inside their bounds (paper Figs 9, 14)",
        None,
        &keys,
        &panels,
        traj.t_range()?,
    )
}
