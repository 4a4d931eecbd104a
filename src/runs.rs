//! `flotilla runs`: the recorded runs of a folder (default `runs/`), newest first, each
//! with its kind, start, outcome (and soak verdict) and headline figures: the
//! deadline-miss rate, the worst true |z|/bound (the barrier's ratio), the fleet's IAE.
//!
//! The files are read as JSON values, not as the typed reports: a run of an older or
//! newer build, a placeholder left by a killed launcher, a half-written or foreign folder
//! each get a row that says what was found, never an error for the whole listing.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use chrono::{DateTime, Local};
use flotilla_runtime::run_folder;
use serde_json::Value;

/// `flotilla runs`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunsArgs {
    /// The folder holding the run folders.
    #[arg(long, default_value = run_folder::DEFAULT_RUNS)]
    pub dir: PathBuf,
}

/// One row of the listing.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// The folder's name.
    pub name: String,
    /// The kind: from the files inside when they tell, else from the name.
    pub kind: String,
    /// When the run started: from the name, else the folder's modification time.
    pub started: Option<DateTime<Local>>,
    /// How it ended (`completed`, `failed: ...`, ...), with the soak verdict, or what is
    /// wrong with the folder.
    pub outcome: String,
    /// Deadline misses per million cycles (real-time and lockstep runs).
    pub miss_ppm: Option<f64>,
    /// The worst true |z|/bound (the barrier holds below 1).
    pub ratio: Option<f64>,
    /// The fleet's IAE, mean of x, y, psi.
    pub iae: Option<f64>,
}

fn read_json(p: &Path) -> Option<Result<Value, String>> {
    let bytes = std::fs::read(p).ok()?;
    Some(serde_json::from_slice(&bytes).map_err(|e| format!("{} unreadable: {e}", p.display())))
}

fn iae_mean(m: &Value) -> Option<f64> {
    let i = m.get("iae")?;
    let v: Vec<f64> = ["x", "y", "psi"]
        .iter()
        .filter_map(|k| i.get(k)?.as_f64())
        .collect();
    (v.len() == 3).then(|| v.iter().sum::<f64>() / 3.0)
}

/// The worst of the finite true ratios given (the plant's and the recorder's).
fn worst(xs: &[Option<f64>]) -> Option<f64> {
    xs.iter().flatten().copied().reduce(f64::max)
}

/// Reads one run folder into a row; `None` for anything that is not a folder.
pub fn read_row(dir: &Path) -> Option<RunRow> {
    if !dir.is_dir() {
        return None;
    }
    let name = dir.file_name()?.to_string_lossy().into_owned();
    let info = run_folder::parse_name(&name);
    let started = info.as_ref().map(|i| i.started).or_else(|| {
        let t = std::fs::metadata(dir).ok()?.modified().ok()?;
        Some(DateTime::<Local>::from(t))
    });
    let mut row = RunRow {
        kind: info.map(|i| i.kind).unwrap_or_else(|| "?".into()),
        name,
        started,
        outcome: String::new(),
        miss_ppm: None,
        ratio: None,
        iae: None,
    };
    let get = |f: &str| read_json(&dir.join(f));
    if let Some(r) = get("report.json") {
        match r {
            Err(e) => row.outcome = e,
            Ok(r) => {
                let s = |k: &str| r.get(k).and_then(Value::as_str);
                row.outcome = s("outcome").unwrap_or("? (no outcome)").to_string();
                if r.get("placeholder").and_then(Value::as_bool) == Some(true) {
                    row.outcome = "unfinished (the launcher's placeholder report)".into();
                }
                if let Some(soak) = r.get("soak").filter(|s| !s.is_null()) {
                    row.kind = "soak".into();
                    let checks = soak.get("checks").and_then(Value::as_array);
                    let failed = checks.map_or(0, |c| {
                        c.iter()
                            .filter(|c| c.get("pass").and_then(Value::as_bool) != Some(true))
                            .count()
                    });
                    row.outcome += &match failed {
                        0 => ", every soak check passed".to_string(),
                        n => format!(", {n} soak check(s) FAILED"),
                    };
                } else if let Some(m) = s("mode") {
                    if row.kind == "?" || row.kind == "launch" {
                        row.kind = format!("launch {m}");
                    }
                }
                // The paper's totals, else the runtime's plain rows.
                let (cycles, misses) = match (
                    r.get("cycles_total").and_then(Value::as_u64),
                    r.get("deadline_misses_total").and_then(Value::as_u64),
                ) {
                    (Some(c), Some(m)) => (c, m),
                    _ => r
                        .get("tasks")
                        .and_then(Value::as_array)
                        .map(|ts| {
                            ts.iter().fold((0, 0), |(c, m), t| {
                                let f = |k| t.get(k).and_then(Value::as_u64).unwrap_or(0);
                                (c + f("cycles"), m + f("deadline_misses"))
                            })
                        })
                        .unwrap_or((0, 0)),
                };
                row.miss_ppm = (cycles > 0).then(|| misses as f64 * 1e6 / cycles as f64);
                let m = r.get("metrics").filter(|m| !m.is_null());
                row.ratio = worst(&[
                    r.get("true_constraint_ratio").and_then(Value::as_f64),
                    m.and_then(|m| m.get("true_constraint_ratio")?.as_f64()),
                ]);
                row.iae = m.and_then(iae_mean);
            }
        }
    } else if let Some(r) = get("summary.json") {
        match r {
            Err(e) => row.outcome = e,
            Ok(r) => {
                row.kind = "sim".into();
                row.outcome = r
                    .get("outcome")
                    .and_then(Value::as_str)
                    .unwrap_or("? (no outcome)")
                    .to_string();
                let m = r.get("metrics").filter(|m| !m.is_null());
                row.ratio = m.and_then(|m| m.get("true_constraint_ratio")?.as_f64());
                row.iae = m.and_then(iae_mean);
            }
        }
    } else if let Some(r) = get("sweep.json") {
        row.kind = "sweep".into();
        row.outcome = match r {
            Err(e) => e,
            Ok(r) => format!(
                "{} points",
                r.get("points")
                    .and_then(Value::as_array)
                    .map_or(0, Vec::len)
            ),
        };
    } else if let Some(r) = get("compare.json") {
        row.kind = "compare".into();
        row.outcome = match r {
            Err(e) => e,
            Ok(_) => "Tables I and II (compare.json)".into(),
        };
    } else if dir.join("trajectory.csv").exists() || dir.join("config.resolved.json").exists() {
        row.outcome = "partial: no report (killed before it was written?)".into();
    } else {
        row.outcome = "no run files".into();
    }
    Some(row)
}

/// Every run folder in `dir`, newest first (folders without a start time last).
pub fn list(dir: &Path) -> Result<Vec<RunRow>> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot list runs in {}", dir.display()))?;
    let mut rows: Vec<RunRow> = entries
        .flatten()
        .filter_map(|e| read_row(&e.path()))
        .collect();
    rows.sort_by(|a, b| b.started.cmp(&a.started).then_with(|| b.name.cmp(&a.name)));
    Ok(rows)
}

fn fig(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".into(), |x| format!("{x:.digits$}"))
}

/// `flotilla runs`: prints the table.
pub fn runs(a: &RunsArgs) -> Result<()> {
    let rows = list(&a.dir)?;
    if rows.is_empty() {
        println!("no runs in {}", a.dir.display());
        return Ok(());
    }
    println!(
        "{:<19}  {:<16} {:>10} {:>9} {:>8}  {:<34}  outcome",
        "started", "kind", "miss ppm", "|z|/bound", "IAE", "folder"
    );
    for r in &rows {
        println!(
            "{:<19}  {:<16} {:>10} {:>9} {:>8}  {:<34}  {}",
            r.started
                .map_or("?".into(), |t| t.format("%Y-%m-%d %H:%M:%S").to_string()),
            r.kind,
            fig(r.miss_ppm, 0),
            fig(r.ratio, 4),
            fig(r.iae, 4),
            r.name,
            r.outcome
        );
    }
    println!("{} runs in {}", rows.len(), a.dir.display());
    Ok(())
}
