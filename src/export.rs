//! `flotilla export DIR --mcap`: an existing run folder (trajectory.csv, report.json or
//! summary.json, config.resolved.json, timing logs) as `record.mcap`, with the channels a
//! recording has ([`crate::record_mcap`]), also for a folder made before MCAP existed.
//!
//! The CSV holds no publish times: log time is the run's start (trajectory.csv's
//! modification time minus the run's duration) plus the logical time.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use flotilla_runtime::mcap_sink::{McapSink, Sinks, FILE_NAME};

use crate::config::Config;
use crate::record::CSV_HEADER;
use crate::record_mcap::{finalize, PaperMcap, RowValues, Stamps};

/// `flotilla export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The run folder.
    pub dir: PathBuf,
    /// Write `DIR/record.mcap` (the only format so far; required).
    #[arg(long)]
    pub mcap: bool,
    /// Replace a `record.mcap` the folder already holds.
    #[arg(long)]
    pub force: bool,
}

/// Runs `flotilla export`.
pub fn export(a: &ExportArgs) -> Result<()> {
    if !a.mcap {
        bail!("export: say which format: --mcap (the only one so far)");
    }
    let dir = &a.dir;
    let out = dir.join(FILE_NAME);
    if out.exists() && !a.force {
        bail!(
            "{} exists (the run's own recording?); --force replaces it",
            out.display()
        );
    }
    let cfg = Config::load_resolved(&dir.join("config.resolved.json"))?;
    let csv = dir.join("trajectory.csv");
    let start = std::fs::metadata(&csv)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
        .saturating_sub((cfg.duration * 1e9) as u64);
    let tmp = dir.join("record.mcap.export");
    let sinks = Sinks {
        file: Some(McapSink::create(&tmp)?),
        file_every: 1,
        live_every: 1,
        ..Default::default()
    };
    let n = cfg.vessels.len();
    let mut m = PaperMcap::new(sinks, n, cfg.step, start)?;
    let rows = write_rows(&csv, &cfg, &mut m)?;
    let (messages, errors, error) = m.finish();
    if let Some(e) = error {
        bail!("{errors} messages not written to {}: {e}", tmp.display());
    }
    std::fs::rename(&tmp, &out)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), out.display()))?;
    let report = if dir.join("report.json").exists() {
        "report.json"
    } else {
        "summary.json"
    };
    let f = finalize(dir, &cfg, report)?;
    println!(
        "wrote {} ({} steps of {} vessels from trajectory.csv: {} messages, {} of timing; {:.2} MB)",
        out.display(),
        rows,
        n,
        f.messages,
        f.timing_messages,
        f.bytes as f64 / 1e6
    );
    debug_assert!(messages <= f.messages);
    Ok(())
}

/// Streams `csv` into `m`, one step per group of rows with the same `t`; returns the
/// number of steps.
fn write_rows(csv: &Path, cfg: &Config, m: &mut PaperMcap) -> Result<u64> {
    let f = std::fs::File::open(csv).with_context(|| format!("cannot open {}", csv.display()))?;
    let mut lines = std::io::BufReader::new(f).lines();
    let header = lines
        .next()
        .transpose()?
        .with_context(|| format!("{}: empty (no header)", csv.display()))?;
    if header.trim() != CSV_HEADER {
        bail!(
            "{}: the header is not that of a trajectory.csv (expected `t,vessel,x,y,psi,...`)",
            csv.display()
        );
    }
    let n = cfg.vessels.len();
    let mut rows: Vec<RowValues> = vec![[0.0; 33]; n];
    let mut seen = vec![false; n];
    let mut cur_t: Option<f64> = None;
    let mut steps = 0u64;
    let stamps = Stamps {
        dist: vec![0; n],
        cmd: vec![0; n],
        ..Default::default()
    };
    let mut flush = |t: f64, rows: &[RowValues], seen: &mut [bool]| {
        if seen.iter().all(|&s| s) {
            let k = (t / cfg.step).round() as u64;
            m.step(k, t, &stamps, rows);
            steps += 1;
        }
        seen.iter_mut().for_each(|s| *s = false);
    };
    for (ln, line) in lines.enumerate() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let mut it = line.split(',');
        let bad = || format!("{} line {}: not a trajectory row", csv.display(), ln + 2);
        let t: f64 = it.next().and_then(|x| x.parse().ok()).with_context(bad)?;
        let v: usize = it.next().and_then(|x| x.parse().ok()).with_context(bad)?;
        if v >= n {
            bail!("{}: vessel {v} but the configuration has {n}", bad());
        }
        if cur_t.is_some_and(|c| c != t) {
            flush(cur_t.unwrap_or(0.0), &rows, &mut seen);
        }
        cur_t = Some(t);
        for x in rows[v].iter_mut() {
            *x = it.next().and_then(|x| x.parse().ok()).with_context(bad)?;
        }
        seen[v] = true;
    }
    if let Some(t) = cur_t {
        flush(t, &rows, &mut seen);
    }
    Ok(steps)
}
