//! Per-vessel time series: the vessel keys and one-column-per-panel figures every
//! time-series plot starts from, and the two figures made of nothing else: the control
//! inputs τ (paper Fig 4) and the RBF weight norms (paper Fig 11).

use std::path::Path;

use anyhow::{bail, Result};

use super::kit::{any_finite, stacked, vessel_colour, Key, Line, Panel, Stroke};
use super::read::Trajectory;

pub(crate) fn vessel_keys(traj: &Trajectory) -> Vec<Key> {
    traj.vessels
        .keys()
        .map(|&id| Key::line(format!("vessel {id}"), vessel_colour(id), 3, Stroke::Solid))
        .collect()
}

/// One panel per column: each vessel's column over time.
pub(crate) fn vessel_panels(traj: &Trajectory, cols: &[(&str, &str)]) -> Result<Vec<Panel>> {
    traj.nonempty()?;
    let names: Vec<&str> = cols.iter().map(|c| c.0).collect();
    let ix = traj.require(&names)?;
    let panels: Vec<Panel> = ix
        .iter()
        .zip(cols)
        .map(|(&c, (_, desc))| Panel {
            y_desc: desc.to_string(),
            lines: traj
                .series(c)
                .map(|(id, t, y)| {
                    let pts = t.iter().copied().zip(y.iter().copied()).collect();
                    Line::new(vessel_colour(id), 2, Stroke::Solid, pts)
                })
                .collect(),
        })
        .collect();
    if !any_finite(&panels) {
        bail!("no finite values in {}", names.join(", "));
    }
    Ok(panels)
}

pub(crate) fn plot_control(path: &Path, traj: &Trajectory) -> Result<()> {
    let panels = vessel_panels(
        traj,
        &[
            ("tau_u", "surge force τ_u [N]"),
            ("tau_v", "sway force τ_v [N]"),
            ("tau_r", "yaw moment τ_r [N·m]"),
        ],
    )?;
    stacked(
        path,
        "Control inputs τ (paper Fig 4)",
        None,
        &vessel_keys(traj),
        &panels,
        traj.t_range()?,
    )
}

pub(crate) fn plot_weights(path: &Path, traj: &Trajectory) -> Result<()> {
    let panels = vessel_panels(
        traj,
        &[
            ("theta_u", "‖θ_u‖ (surge) [–]"),
            ("theta_v", "‖θ_v‖ (sway) [–]"),
            ("theta_r", "‖θ_r‖ (yaw) [–]"),
        ],
    )?;
    stacked(
        path,
        "Norms of the RBF network weights (paper Fig 11)",
        None,
        &vessel_keys(traj),
        &panels,
        traj.t_range()?,
    )
}
