//! The sweep's noise axis (issue 15): the paper's setup with Gaussian position noise of
//! each standard deviation of `--noise` on x and y (`hgo.noise_std`; the heading's stays
//! the configuration's), run in-process over the seeds, with the measured and the true
//! constraint ratio side by side, the observers' first convergence and time in band, and
//! from the trajectory after 5 s the median DO error and the share of saturated commands.

use std::path::Path;

use anyhow::{Context, Result};

use crate::exec::inprocess;

/// One noise level, averaged over seeds (worst seed for the ratios).
#[derive(Debug, Clone, serde::Serialize)]
pub struct NoisePoint {
    /// Standard deviation of the x and y measurement noise (m).
    pub noise_std_m: f64,
    /// Seeds run.
    pub seeds: u64,
    /// Worst seed's max |z|/bound of the measured error (what the controllers see).
    pub constraint_ratio: f64,
    /// Worst seed's max |z|/bound of the true pose (the barrier's verdict).
    pub true_constraint_ratio: f64,
    /// Mean IAE over the three components (measured error).
    pub iae: f64,
    /// Mean DO first convergence over the seeds where it converged (s).
    pub do_convergence_s: Option<f64>,
    /// Seeds where the DO never converged into its bands.
    pub do_failed: u64,
    /// Mean share of the time after the first convergence the DO spent in band.
    pub do_in_band_fraction: Option<f64>,
    /// Mean HGO first convergence over the seeds where it converged (s).
    pub hgo_convergence_s: Option<f64>,
    /// Median over samples after 5 s (every recorded step, every vessel, first seed) of
    /// max_j abs(tau_d_hat - tau_d)_j (N or N m).
    pub do_error_median_after_5s: Option<f64>,
    /// Share of those samples with a command component at its limit `tau_max`.
    pub saturated_share_after_5s: Option<f64>,
}

/// Parses `--noise`: standard deviations in m, each finite and in [0, 1]; `none` for no
/// noise axis.
pub fn parse(v: &[String]) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for s in v.iter().map(|s| s.trim()) {
        if s == "none" || s.is_empty() {
            continue;
        }
        let x: f64 = s
            .parse()
            .with_context(|| format!("--noise: {s:?} is not a number of metres (or none)"))?;
        if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
            anyhow::bail!(
                "--noise: {s}: a standard deviation is a finite number of metres in [0, 1]"
            );
        }
        out.push(x);
    }
    Ok(out)
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The median DO error and the saturated share after 5 s, from a trajectory.csv.
fn after_5s(csv: &Path, tau_max: &[f64; 3]) -> Result<(Option<f64>, Option<f64>)> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("cannot read {}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| *h == n)
            .with_context(|| format!("{}: no column {n}", csv.display()))
    };
    let t = col("t")?;
    let tau = [col("tau_u")?, col("tau_v")?, col("tau_r")?];
    let td = [col("taud_u")?, col("taud_v")?, col("taud_r")?];
    let tdh = [col("taud_hat_u")?, col("taud_hat_v")?, col("taud_hat_r")?];
    let (mut errs, mut sat, mut n) = (Vec::new(), 0u64, 0u64);
    for l in lines {
        let v: Vec<f64> = l
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        if v.len() < header.len() || v[t] < 5.0 {
            continue;
        }
        n += 1;
        let e = (0..3)
            .map(|j| (v[tdh[j]] - v[td[j]]).abs())
            .fold(0.0, f64::max);
        errs.push(e);
        sat += (0..3).any(|j| v[tau[j]].abs() >= tau_max[j] * (1.0 - 1e-9)) as u64;
    }
    if n == 0 {
        return Ok((None, None));
    }
    errs.sort_by(f64::total_cmp);
    Ok((Some(errs[errs.len() / 2]), Some(sat as f64 / n as f64)))
}

/// Runs the noise axis; the first seed's trajectory of each level goes to
/// `dir/noise/<level>/` for the after-5-s figures and is removed after.
pub fn run(
    cfg: &crate::config::Config,
    levels: &[f64],
    seeds: u64,
    dir: &Path,
) -> Result<Vec<NoisePoint>> {
    let mut out = Vec::new();
    for &sd in levels {
        let (mut meas, mut tru, mut iae, mut dos, mut fr, mut hgos) =
            (0.0f64, 0.0f64, vec![], vec![], vec![], vec![]);
        let mut do_failed = 0;
        let mut tail = (None, None);
        for seed in 0..seeds.max(1) {
            let mut c = cfg.clone();
            c.hgo.noise_std[0] = sd;
            c.hgo.noise_std[1] = sd;
            c.hgo.seed = cfg.hgo.seed.wrapping_add(seed);
            c.validate("the sweep's noise point")?;
            let run_dir = dir.join("noise").join(format!("{sd}"));
            let keep = seed == 0;
            if keep {
                std::fs::create_dir_all(&run_dir)
                    .with_context(|| format!("cannot create {}", run_dir.display()))?;
            }
            let r = inprocess::run(&c, keep.then_some(run_dir.as_path()))?;
            if keep {
                let csv = run_dir.join("trajectory.csv");
                tail = after_5s(&csv, &c.controller.tau_max)?;
                let _ = std::fs::remove_file(&csv);
                let _ = std::fs::remove_dir(&run_dir);
            }
            let m = &r.fleet;
            meas = meas.max(m.constraint_ratio);
            tru = tru.max(m.true_constraint_ratio);
            iae.push((m.iae.x + m.iae.y + m.iae.psi) / 3.0);
            match m.do_convergence_s {
                Some(t) => dos.push(t),
                None => do_failed += 1,
            }
            if let Some(f) = m.convergence.do_in_band_fraction {
                fr.push(f);
            }
            if let Some(t) = m.hgo_convergence_s {
                hgos.push(t);
            }
        }
        out.push(NoisePoint {
            noise_std_m: sd,
            seeds: seeds.max(1),
            constraint_ratio: meas,
            true_constraint_ratio: tru,
            iae: mean(&iae).unwrap_or(f64::NAN),
            do_convergence_s: mean(&dos),
            do_failed,
            do_in_band_fraction: mean(&fr),
            hgo_convergence_s: mean(&hgos),
            do_error_median_after_5s: tail.0,
            saturated_share_after_5s: tail.1,
        });
    }
    let _ = std::fs::remove_dir(dir.join("noise"));
    Ok(out)
}

/// Prints the noise table.
pub fn print(points: &[NoisePoint]) {
    if points.is_empty() {
        return;
    }
    let opt = |x: Option<f64>, d: usize| x.map_or("never".to_string(), |v| format!("{v:.d$}"));
    println!(
        "sensor noise (x and y position, in-process; ratios: worst seed; after 5 s: first seed):"
    );
    println!(
        "{:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>9} {:>8} {:>11} {:>9}",
        "noise m",
        "ratio",
        "true rat.",
        "IAE",
        "DO s",
        "DO fails",
        "DO in band",
        "HGO s",
        "DO err med",
        "saturated"
    );
    for p in points {
        println!(
            "{:>9} {:>9.4} {:>9.4} {:>9.5} {:>8} {:>5}/{} {:>9} {:>8} {:>11} {:>9}",
            p.noise_std_m,
            p.constraint_ratio,
            p.true_constraint_ratio,
            p.iae,
            opt(p.do_convergence_s, 3),
            p.do_failed,
            p.seeds,
            p.do_in_band_fraction
                .map_or("-".into(), |f| format!("{:.1} %", f * 100.0)),
            opt(p.hgo_convergence_s, 3),
            opt(p.do_error_median_after_5s, 2),
            p.saturated_share_after_5s
                .map_or("-".into(), |f| format!("{:.1} %", f * 100.0)),
        );
    }
}
