//! The observers' figures: the high-gain observer's velocity errors (paper Fig 5) and the
//! disturbance observer's estimate against the true disturbance with its error (paper Figs
//! 7, 8, 12, 13).

use std::path::Path;

use anyhow::{bail, Result};
use plotters::prelude::*;

use super::kit::{
    any_finite, draw_panel, header, save_png, stacked, vessel_colour, Key, Line, Panel, Stroke,
};
use super::read::Trajectory;
use super::series::vessel_keys;

pub(crate) fn diff_panels(traj: &Trajectory, cols: &[(&str, &str, &str)]) -> Result<Vec<Panel>> {
    traj.nonempty()?;
    let mut panels = Vec::new();
    for (a, b, desc) in cols {
        let ix = traj.require(&[a, b])?;
        panels.push(Panel {
            y_desc: desc.to_string(),
            lines: traj
                .diff(ix[0], ix[1])
                .into_iter()
                .map(|(id, pts)| Line::new(vessel_colour(id), 2, Stroke::Solid, pts))
                .collect(),
        });
    }
    if !any_finite(&panels) {
        bail!("no finite values");
    }
    Ok(panels)
}

pub(crate) fn plot_hgo(path: &Path, traj: &Trajectory) -> Result<()> {
    let panels = diff_panels(
        traj,
        &[
            ("u_hat", "u", "surge error u_hat − u [m/s]"),
            ("v_hat", "v", "sway error v_hat − v [m/s]"),
            ("r_hat", "r", "yaw-rate error r_hat − r [rad/s]"),
        ],
    )?;
    stacked(
        path,
        "High-gain observer velocity errors (paper Fig 5)",
        None,
        &vessel_keys(traj),
        &panels,
        traj.t_range()?,
    )
}

pub(crate) fn plot_disturbance(path: &Path, traj: &Trajectory) -> Result<()> {
    traj.nonempty()?;
    let axes = [
        (
            "taud_u",
            "taud_hat_u",
            "surge τ_d,u [N]",
            "surge error τ_d,hat − τ_d [N]",
        ),
        (
            "taud_v",
            "taud_hat_v",
            "sway τ_d,v [N]",
            "sway error τ_d,hat − τ_d [N]",
        ),
        (
            "taud_r",
            "taud_hat_r",
            "yaw τ_d,r [N·m]",
            "yaw error τ_d,hat − τ_d [N·m]",
        ),
    ];
    let it = traj.require(&["t"])?[0];
    let mut left = Vec::new();
    let mut right = Vec::new();
    let mut shared_truth = true;
    for (tcol, hcol, ldesc, rdesc) in axes {
        let ix = traj.require(&[tcol, hcol])?;
        let mut lines = Vec::new();
        // The true disturbance: drawn once in black when every vessel has the same one.
        let first = traj.vessels.values().next().expect("nonempty");
        let same = traj.vessels.values().all(|c| {
            c[ix[0]].len() == first[ix[0]].len()
                && c[ix[0]]
                    .iter()
                    .zip(&first[ix[0]])
                    .all(|(a, b)| a == b || (a - b).abs() <= 1e-9 * a.abs().max(1.0))
        });
        shared_truth &= same;
        for (&id, c) in &traj.vessels {
            let est = c[it]
                .iter()
                .copied()
                .zip(c[ix[1]].iter().copied())
                .collect();
            lines.push(Line::new(vessel_colour(id), 2, Stroke::Solid, est));
        }
        for (&id, c) in &traj.vessels {
            let truth: Vec<(f64, f64)> = c[it]
                .iter()
                .copied()
                .zip(c[ix[0]].iter().copied())
                .collect();
            if same {
                lines.push(Line::new(BLACK, 2, Stroke::Dashed, truth));
                break;
            }
            lines.push(Line::new(vessel_colour(id), 3, Stroke::Dashed, truth));
        }
        left.push(Panel {
            y_desc: ldesc.into(),
            lines,
        });
        right.push(Panel {
            y_desc: rdesc.into(),
            lines: traj
                .diff(ix[1], ix[0])
                .into_iter()
                .map(|(id, pts)| Line::new(vessel_colour(id), 2, Stroke::Solid, pts))
                .collect(),
        });
    }
    if !any_finite(&left) {
        bail!("no finite disturbance values");
    }
    let mut keys = vessel_keys(traj);
    keys.push(Key::line(
        "estimate τ_d,hat (solid)",
        RGBColor(60, 60, 60),
        2,
        Stroke::Solid,
    ));
    if shared_truth {
        keys.push(Key::line(
            "true τ_d (all vessels)",
            BLACK,
            2,
            Stroke::Dashed,
        ));
    } else {
        keys.push(Key::line(
            "true τ_d (dashed, vessel colour)",
            RGBColor(60, 60, 60),
            3,
            Stroke::Dashed,
        ));
    }
    let t = traj.t_range()?;
    save_png(path, (1800, 1080), |root| {
        let body = header(root, "Disturbance observer: true τ_d and estimate τ_d,hat (Figs 7, 12) · error τ_d,hat − τ_d (Figs 8, 13)", None, &keys)?;
        let (l, r) = body.split_horizontally(900);
        let la = l.split_evenly((3, 1));
        let ra = r.split_evenly((3, 1));
        for i in 0..3 {
            let xd = (i == 2).then_some("time t [s]");
            draw_panel(&la[i], &left[i], t, xd)?;
            draw_panel(&ra[i], &right[i], t, xd)?;
        }
        Ok(())
    })
}
