//! The data a figure is drawn from, read from a run folder: `trajectory.csv` split by
//! vessel, the launch-only inputs (`tasks/*.json` timelines, `histograms/*.hgrm`), and the
//! leader's circle reconstructed from the run's configuration.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use flotilla_runtime::metrics::{parse_hgrm, Hgrm};
use flotilla_tasks::reference::Leader;

use super::kit::nice_range;
use crate::config::Config;

/// trajectory.csv split by vessel, column-major, each vessel's rows sorted by time.
pub(crate) struct Trajectory {
    pub(crate) header: Vec<String>,
    /// vessel id -> columns (same order as `header`).
    pub(crate) vessels: BTreeMap<u32, Vec<Vec<f64>>>,
    pub(crate) t_range: Option<(f64, f64)>,
}

impl Trajectory {
    /// Parses trajectory.csv's text with the `csv` crate. Tolerant of a run cut short:
    /// a row of the wrong length (a truncated last line) is skipped, a field that is no
    /// number reads as NaN, a row without a finite time or a whole vessel id is skipped.
    pub(crate) fn parse(text: &str) -> Result<Self> {
        let mut rd = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = rd.records();
        let header: Vec<String> = match records.next() {
            Some(Ok(h)) if !(h.len() == 1 && h[0].is_empty()) => {
                h.iter().map(str::to_string).collect()
            }
            Some(Err(e)) => bail!("unreadable header: {e}"),
            _ => bail!("empty file (no header)"),
        };
        let ix = |name: &str| header.iter().position(|h| h == name);
        let (it, iv) = match (ix("t"), ix("vessel")) {
            (Some(a), Some(b)) => (a, b),
            _ => bail!("header has no `t` and `vessel` columns"),
        };
        let n = header.len();
        let mut vessels: BTreeMap<u32, Vec<Vec<f64>>> = BTreeMap::new();
        let mut row = vec![f64::NAN; n];
        for rec in records {
            let Ok(rec) = rec else {
                continue; // not UTF-8, or otherwise unreadable
            };
            if rec.len() != n {
                continue; // truncated or malformed row
            }
            for (k, field) in rec.iter().enumerate() {
                row[k] = field.parse().unwrap_or(f64::NAN);
            }
            if !row[it].is_finite() {
                continue;
            }
            let v = row[iv];
            if !(v >= 0.0 && v <= u32::MAX as f64 && v.fract() == 0.0) {
                continue;
            }
            let cols = vessels
                .entry(v as u32)
                .or_insert_with(|| vec![Vec::new(); n]);
            for (c, &x) in cols.iter_mut().zip(row.iter()) {
                c.push(x);
            }
        }
        Ok(Self::sorted(header, it, vessels))
    }

    /// trajectory.csv's numbers as the recorder wrote them ([`crate::record_csv`]): the
    /// same as [`Trajectory::parse`] of the file gives, since each number is written as
    /// the shortest text that reads back as the same float (rows of a non-finite time,
    /// which the recorder never writes, are left out as the parser would).
    pub(crate) fn from_columns(mut vessels: crate::record_csv::Columns) -> Self {
        let header: Vec<String> = crate::record::CSV_HEADER
            .split(',')
            .map(str::to_string)
            .collect();
        for cols in vessels.values_mut() {
            if cols[0].iter().any(|t| !t.is_finite()) {
                let keep: Vec<bool> = cols[0].iter().map(|t| t.is_finite()).collect();
                for c in cols.iter_mut() {
                    let mut k = keep.iter();
                    c.retain(|_| *k.next().unwrap_or(&false));
                }
            }
        }
        vessels.retain(|_, c| !c[0].is_empty());
        Self::sorted(header, 0, vessels)
    }

    /// Sorts each vessel's rows by time (column `it`) and finds the time range.
    fn sorted(header: Vec<String>, it: usize, mut vessels: BTreeMap<u32, Vec<Vec<f64>>>) -> Self {
        let mut t_range: Option<(f64, f64)> = None;
        for cols in vessels.values_mut() {
            let t = &cols[it];
            if t.windows(2).any(|w| w[1] < w[0]) {
                let mut order: Vec<usize> = (0..t.len()).collect();
                order.sort_by(|&a, &b| t[a].total_cmp(&t[b]));
                for c in cols.iter_mut() {
                    *c = order.iter().map(|&i| c[i]).collect();
                }
            }
            let t = &cols[it];
            if let (Some(&a), Some(&b)) = (t.first(), t.last()) {
                t_range = Some(match t_range {
                    None => (a, b),
                    Some((lo, hi)) => (lo.min(a), hi.max(b)),
                });
            }
        }
        Self {
            header,
            vessels,
            t_range,
        }
    }

    pub(crate) fn col_ix(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// The named columns of every vessel, or an error naming the first missing one.
    pub(crate) fn require(&self, names: &[&str]) -> Result<Vec<usize>> {
        names
            .iter()
            .map(|n| {
                self.col_ix(n)
                    .ok_or_else(|| anyhow!("trajectory.csv has no `{n}` column"))
            })
            .collect()
    }

    pub(crate) fn nonempty(&self) -> Result<()> {
        if self.vessels.is_empty() {
            bail!("trajectory.csv has no data rows");
        }
        Ok(())
    }

    /// (t, column) per vessel.
    pub(crate) fn series(&self, c: usize) -> impl Iterator<Item = (u32, &[f64], &[f64])> {
        let it = self.col_ix("t").expect("checked in parse");
        self.vessels
            .iter()
            .map(move |(&id, cols)| (id, cols[it].as_slice(), cols[c].as_slice()))
    }

    /// (t, column a - column b) per vessel.
    pub(crate) fn diff(&self, a: usize, b: usize) -> Vec<(u32, Vec<(f64, f64)>)> {
        let it = self.col_ix("t").expect("checked in parse");
        self.vessels
            .iter()
            .map(|(&id, cols)| {
                let pts = cols[it]
                    .iter()
                    .zip(cols[a].iter().zip(&cols[b]))
                    .map(|(&t, (&x, &y))| (t, x - y))
                    .collect();
                (id, pts)
            })
            .collect()
    }

    pub(crate) fn t_range(&self) -> Result<(f64, f64)> {
        let (a, b) = self
            .t_range
            .ok_or_else(|| anyhow!("trajectory.csv has no data rows"))?;
        Ok(if b > a {
            nice_range((a, b))
        } else {
            (a - 0.5, a + 0.5)
        })
    }
}

/// The launch-only inputs: per-task timelines and periods, and the parsed histograms.
pub(crate) struct LaunchData {
    /// (task name, role, period_ns, bucket_s, misses) from tasks/*.json.
    pub(crate) tasks: Vec<TaskInfo>,
    /// (task name, jitter histogram).
    pub(crate) jitter: Vec<(String, Result<Hgrm>)>,
    pub(crate) latency: Option<Result<Hgrm>>,
    pub(crate) pickup: Option<Result<Hgrm>>,
    pub(crate) task_errors: Vec<String>,
}

pub(crate) struct TaskInfo {
    pub(crate) name: String,
    pub(crate) period_ns: Option<u64>,
    pub(crate) bucket_s: f64,
    pub(crate) misses: Vec<u32>,
}

pub(crate) fn read_hgrm(path: &Path) -> Result<Hgrm> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_hgrm(&text).ok_or_else(|| anyhow!("{} is not a percentile histogram", path.display()))
}

/// Sorts task names as plant, sensor, then the rest by role and numeric index.
pub(crate) fn task_order(name: &str) -> (u8, String, u64) {
    let (role, idx) = match name.split_once('.') {
        Some((r, i)) => (r, i.parse::<u64>().unwrap_or(u64::MAX)),
        None => (name, 0),
    };
    let rank = match role {
        "plant" => 0,
        "sensor" => 1,
        "controller" => 2,
        "observer" => 3,
        _ => 4,
    };
    (rank, role.to_string(), idx)
}

impl LaunchData {
    /// `None` unless the folder looks like a launch (report.json, tasks/ or histograms/).
    pub(crate) fn load(dir: &Path) -> Option<Self> {
        let tasks_dir = dir.join("tasks");
        let hist_dir = dir.join("histograms");
        if !dir.join("report.json").is_file() && !tasks_dir.is_dir() && !hist_dir.is_dir() {
            return None;
        }
        let mut tasks = Vec::new();
        let mut task_errors = Vec::new();
        if let Ok(rd) = std::fs::read_dir(&tasks_dir) {
            for e in rd.flatten() {
                let p = e.path();
                if p.extension().and_then(|x| x.to_str()) != Some("json") {
                    continue;
                }
                match Self::task(&p) {
                    Ok(t) => tasks.push(t),
                    Err(e) => task_errors.push(format!("{e:#}")),
                }
            }
        }
        tasks.sort_by_key(|t| task_order(&t.name));
        let mut jitter = Vec::new();
        if let Ok(rd) = std::fs::read_dir(&hist_dir) {
            for e in rd.flatten() {
                let p = e.path();
                let Some(fname) = p.file_name().and_then(|f| f.to_str()) else {
                    continue;
                };
                if let Some(task) = fname.strip_suffix(".jitter.hgrm") {
                    jitter.push((task.to_string(), read_hgrm(&p)));
                }
            }
        }
        jitter.sort_by_key(|(n, _)| task_order(n));
        let opt = |name: &str| {
            let p = hist_dir.join(name);
            p.exists().then(|| read_hgrm(&p))
        };
        Some(Self {
            tasks,
            jitter,
            latency: opt("latency.hgrm"),
            pickup: opt("pickup.hgrm"),
            task_errors,
        })
    }

    pub(crate) fn task(p: &Path) -> Result<TaskInfo> {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{} is not JSON", p.display()))?;
        let name = v["name"]
            .as_str()
            .map(str::to_string)
            .or_else(|| p.file_stem().and_then(|s| s.to_str()).map(str::to_string))
            .unwrap_or_default();
        let tl = &v["timeline"];
        let bucket_s = tl["bucket_s"]
            .as_f64()
            .filter(|b| b.is_finite() && *b > 0.0)
            .ok_or_else(|| anyhow!("{} has no timeline.bucket_s", p.display()))?;
        let misses = tl["misses"]
            .as_array()
            .ok_or_else(|| anyhow!("{} has no timeline.misses", p.display()))?
            .iter()
            .map(|m| m.as_u64().unwrap_or(0).min(u32::MAX as u64) as u32)
            .collect();
        Ok(TaskInfo {
            name,
            period_ns: v["period_ns"].as_u64(),
            bucket_s,
            misses,
        })
    }
}

/// The leader's circle and its pose over the run, when the run's configuration is known.
pub(crate) struct LeaderPath {
    pub(crate) radius: f64,
    pub(crate) circle: Vec<(f64, f64)>,
    pub(crate) run: Vec<(f64, f64)>,
}

/// Finds the run's reference trajectory: `config.resolved.json` (a launch) or the built-in
/// paper configuration, accepted only if its desired poses reproduce the recorded x_d, y_d.
pub(crate) fn leader_circle(dir: &Path, traj: &Trajectory) -> Result<LeaderPath> {
    let mut candidates = Vec::new();
    if let Ok(text) = std::fs::read_to_string(dir.join("config.resolved.json")) {
        if let Ok(c) = serde_json::from_str::<Config>(&text) {
            candidates.push(c);
        }
    }
    candidates.push(Config::paper());
    let ix = traj.require(&["t", "x_d", "y_d"])?;
    let (t0, t1) = traj.t_range()?;
    for cfg in candidates {
        let leader = Leader::new(&cfg.reference);
        let mut worst = 0.0f64;
        let mut checked = 0;
        for (&id, cols) in &traj.vessels {
            let Some(setup) = cfg.vessels.get(id as usize) else {
                worst = f64::INFINITY;
                break;
            };
            let n = cols[ix[0]].len();
            for k in (0..n).step_by((n / 50).max(1)) {
                let (t, xd, yd) = (cols[ix[0]][k], cols[ix[1]][k], cols[ix[2]][k]);
                if !(xd.is_finite() && yd.is_finite()) {
                    continue;
                }
                let d = leader.desired(t, &setup.offset).eta;
                worst = worst.max((d.x - xd).hypot(d.y - yd));
                checked += 1;
            }
        }
        let r = cfg.reference.radius;
        let speed = cfg.reference.speed;
        // A launch's recorded t may lag the time the reference was evaluated at by a step.
        if checked == 0 || worst > 0.05 || !(r.is_finite() && r > 0.0 && speed > 0.0) {
            continue;
        }
        let period = std::f64::consts::TAU * r / speed;
        let pose = |t: f64| {
            let e = leader.at(t).eta;
            (e.x, e.y)
        };
        let circle = (0..=360).map(|k| pose(period * k as f64 / 360.0)).collect();
        let m = 200;
        let run = (0..=m)
            .map(|k| pose(t0 + (t1 - t0) * k as f64 / m as f64))
            .collect();
        return Ok(LeaderPath {
            radius: r,
            circle,
            run,
        });
    }
    bail!("no configuration in the run folder reproduces the recorded desired paths")
}

/// The value at quantile `q` of a parsed histogram (the first row at or above `q`).
pub(crate) fn hgrm_at(h: &Hgrm, q: f64) -> Option<f64> {
    h.rows
        .iter()
        .find(|r| r.percentile >= q)
        .or(h.rows.last())
        .map(|r| r.value)
        .filter(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_short_trajectory_reads_its_whole_rows() {
        let text =
            "t, vessel, x\n0.0,0,1.5\n0.0,1,2.5\n\n0.1,0,x\n0.1,1\n0.2,0,3.5,9\nnan,0,1\n0.2,1,4.";
        let t = Trajectory::parse(text).unwrap();
        assert_eq!(t.header, ["t", "vessel", "x"]);
        // vessel 0: 0.0 and 0.1 (x not a number: NaN); the 4-field and NaN-time rows go.
        let v0 = &t.vessels[&0];
        assert_eq!(v0[0], [0.0, 0.1]);
        assert_eq!(v0[2][0], 1.5);
        assert!(v0[2][1].is_nan());
        // vessel 1: the 2-field row goes; the last line without a newline is whole.
        assert_eq!(t.vessels[&1][2], [2.5, 4.0]);
        assert_eq!(t.t_range, Some((0.0, 0.2)));
        assert!(Trajectory::parse("").is_err());
        assert!(Trajectory::parse("a,b\n1,2\n").is_err());
    }
}
