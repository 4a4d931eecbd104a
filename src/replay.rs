//! `flotilla replay DIR`: re-runs the timing a real-time run recorded, in one process.
//!
//! The runtime's generic replay (`flotilla_runtime::exec::replay`) re-runs every task step
//! of a real-time run on exactly the samples it used, with its recorded clock: the plant
//! runs the same sea code on the recorded release and publication times. The replayed
//! `output_digest` is compared with the run's, and the replayed `trajectory.csv` with the
//! recorded one, value by value.
//!
//! A run in which a task was restarted cannot be replayed (the restart resumed from a
//! state the log does not hold), nor a lockstep or `sim` run (they have no timing log:
//! lockstep already equals the in-process run).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::json;

use crate::config::Config;
use crate::paper::{env, Paper};
use crate::record::RecorderTask;

/// Options of `flotilla replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// Run folder of a real-time `flotilla launch` (config.resolved.json, timing/,
    /// trajectory.csv).
    pub dir: PathBuf,
    /// Folder for the replay's files (default: DIR/replay).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Largest absolute difference accepted between a replayed and a recorded value.
    #[arg(long, default_value_t = 1e-9)]
    pub tolerance: f64,
}

/// What a replay found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Comparison {
    /// Data rows of the recorded trajectory.csv.
    pub rows_recorded: usize,
    /// Data rows the replay produced.
    pub rows_replayed: usize,
    /// Rows compared (the shorter of the two).
    pub rows_compared: usize,
    /// Compared rows identical as text.
    pub rows_identical: usize,
    /// Largest absolute difference of any value.
    pub max_abs_diff: f64,
    /// The first value that differs by more than the tolerance: (row, column, recorded,
    /// replayed).
    pub first_mismatch: Option<(usize, String, String, String)>,
}

/// Compares two trajectory.csv files value by value.
pub fn compare_csv(recorded: &Path, replayed: &Path, tolerance: f64) -> Result<Comparison> {
    let a = std::fs::read_to_string(recorded)
        .with_context(|| format!("cannot read {}", recorded.display()))?;
    let b = std::fs::read_to_string(replayed)
        .with_context(|| format!("cannot read {}", replayed.display()))?;
    let (mut la, mut lb) = (a.lines(), b.lines());
    let (ha, hb) = (la.next().unwrap_or(""), lb.next().unwrap_or(""));
    if ha != hb {
        bail!(
            "{} and {} have different columns",
            recorded.display(),
            replayed.display()
        );
    }
    let names: Vec<&str> = ha.split(',').collect();
    let ra: Vec<&str> = la.collect();
    let rb: Vec<&str> = lb.collect();
    let mut c = Comparison {
        rows_recorded: ra.len(),
        rows_replayed: rb.len(),
        rows_compared: ra.len().min(rb.len()),
        rows_identical: 0,
        max_abs_diff: 0.0,
        first_mismatch: None,
    };
    for (r, (x, y)) in ra.iter().zip(&rb).enumerate() {
        if x == y {
            c.rows_identical += 1;
            continue;
        }
        let (fx, fy): (Vec<&str>, Vec<&str>) = (x.split(',').collect(), y.split(',').collect());
        for (j, name) in names.iter().enumerate() {
            let (sx, sy) = (
                fx.get(j).copied().unwrap_or(""),
                fy.get(j).copied().unwrap_or(""),
            );
            let d = match (sx.parse::<f64>(), sy.parse::<f64>()) {
                (Ok(u), Ok(v)) if u == v || (u.is_nan() && v.is_nan()) => 0.0,
                (Ok(u), Ok(v)) => (u - v).abs(),
                _ if sx == sy => 0.0,
                _ => f64::INFINITY,
            };
            let d = if d.is_nan() { f64::INFINITY } else { d };
            c.max_abs_diff = c.max_abs_diff.max(d);
            if d > tolerance && c.first_mismatch.is_none() {
                c.first_mismatch = Some((r + 1, name.to_string(), sx.into(), sy.into()));
            }
        }
    }
    Ok(c)
}

/// `flotilla replay`: returns whether the replay reproduced the recorded trajectory.
pub fn replay(a: &ReplayArgs) -> Result<bool> {
    if !(a.tolerance.is_finite() && a.tolerance >= 0.0) {
        bail!(
            "--tolerance must be a finite number >= 0, not {}",
            a.tolerance
        );
    }
    let dir = &a.dir;
    let cfg_path = dir.join("config.resolved.json");
    if !cfg_path.exists() {
        bail!(
            "{} is not a run folder of `flotilla launch` (cannot read {})",
            dir.display(),
            cfg_path.display()
        );
    }
    // A run folder is untrusted input: validated exactly as a user's file.
    let cfg = Config::load_resolved(&cfg_path)?;
    // Another build may round differently in the last bits, and those bits grow.
    let recorded_by = std::fs::read(dir.join("report.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|r| r["build_id"].as_str().map(str::to_string));
    let this_build = crate::launch::build_id();
    let same_build = match (&recorded_by, &this_build) {
        (Some(a), Some(b)) => Some(a == b),
        _ => None,
    };
    if same_build == Some(false) {
        eprintln!(
            "flotilla: warning: {} was recorded by another build of flotilla (build {}, this is {}): expect differences in the last bits that the loop's gains amplify",
            dir.display(),
            recorded_by.as_deref().unwrap_or("?"),
            this_build.as_deref().unwrap_or("?")
        );
    }
    let out = a.out.clone().unwrap_or_else(|| dir.join("replay"));
    // A replay folder may be replayed into again (its files are derived), a run's may not.
    crate::sim::refuse_if_holds(
        &out,
        &[
            "report.json",
            "summary.json",
            "config.resolved.json",
            "sweep.json",
            "compare.json",
        ],
    )?;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;

    let (graph, mut tasks) = flotilla_runtime::app::build::<Paper>(&cfg, &env(Some(&out), None))
        .map_err(anyhow::Error::from)?;
    for t in &graph.spec.tasks {
        let p = flotilla_runtime::exec::timing_log::path(dir, &t.name);
        if !p.exists() {
            bail!(
                "{} has no timing log for task {} ({}): replay needs a real-time run of \
                 `flotilla launch` with graph.timing_log_s > 0 (lockstep and sim runs have none)",
                dir.display(),
                t.name,
                p.display()
            );
        }
    }
    let inject = <Paper as flotilla_runtime::app::App>::run_options(&cfg).inject;
    let r = flotilla_runtime::exec::replay::replay(&graph, &mut tasks, dir, &inject)?;
    let truncated = r.truncated;
    let steps: u64 = r.steps.iter().sum();
    let recorded_digest = std::fs::read(dir.join("report.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|r| r["output_digest"].as_str().map(str::to_string));
    let fleet = tasks
        .last()
        .and_then(|t| t.as_any().downcast_ref::<RecorderTask>())
        .and_then(|t| t.result())
        .map(|r| r.fleet.clone())
        .context("the replayed recorder reported nothing")?;
    let c = compare_csv(
        &dir.join("trajectory.csv"),
        &out.join("trajectory.csv"),
        a.tolerance,
    )?;
    let covered = c.rows_compared == c.rows_recorded || (truncated && c.rows_compared > 0);
    let digest_matched = recorded_digest.as_deref().map(|d| d == r.output_digest);
    let matched = covered && c.first_mismatch.is_none() && digest_matched != Some(false);
    let doc = json!({
        "run": dir.display().to_string(),
        "events": steps,
        "output_digest": r.output_digest,
        "recorded_output_digest": recorded_digest,
        "digest_matched": digest_matched,
        "log_truncated": truncated,
        "same_build": same_build,
        "tolerance": a.tolerance,
        "comparison": c,
        "matched": matched,
        "metrics": crate::sim::metrics_json(&fleet),
    });
    crate::sim::write_json(&out.join("replay.json"), &doc)?;
    println!(
        "replayed {} task steps of {}{} in-process: output digest {} (recorded {})",
        steps,
        dir.display(),
        if truncated {
            " up to where the timing log ends"
        } else {
            ""
        },
        r.output_digest,
        recorded_digest.as_deref().unwrap_or("none")
    );
    println!(
        "trajectory.csv: {} of {} recorded rows compared, {} identical, max |difference| {:e} (tolerance {:e})",
        c.rows_compared, c.rows_recorded, c.rows_identical, c.max_abs_diff, a.tolerance
    );
    if let Some((r, col, x, y)) = &c.first_mismatch {
        println!("first difference: row {r}, column {col}: recorded {x}, replayed {y}");
    }
    if !covered {
        println!(
            "the replay produced {} rows where the run recorded {}",
            c.rows_replayed, c.rows_recorded
        );
    }
    println!(
        "{}: wrote {}/replay.json and trajectory.csv",
        if matched {
            "reproduced"
        } else {
            "NOT reproduced"
        },
        out.display()
    );
    Ok(matched)
}
