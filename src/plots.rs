//! PNG plots of a run folder, after the paper's Figs 3-14, and of the real-time timing of a
//! `flotilla launch` run.
//!
//! [`write_plots`] reads what is in the folder (`trajectory.csv` always; `report.json`,
//! `tasks/*.json` and `histograms/*.hgrm` when present, i.e. after a launch) and writes
//! `plots/*.png`. Text is drawn with DejaVu Sans embedded from the `dejavu` crate through
//! plotters' `ab_glyph` backend, so no system font is needed. A plot whose data are missing
//! or unusable is skipped with a reason ([`plot_run`] returns them) rather than failing the
//! others; non-finite values break a line instead of poisoning its axis range.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{anyhow, bail, Context, Result};
use flotilla_runtime::metrics::{parse_hgrm, Hgrm};
use flotilla_tasks::reference::Leader;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::config::Config;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// Draws one plot into the given file.
type Job<'a> = Box<dyn Fn(&Path) -> Result<()> + 'a>;

/// Font family name the embedded font is registered under.
const FONT: &str = "sans-serif";
/// Most points drawn per line; longer series are reduced by per-bucket min/max, which keeps
/// peaks and chattering envelopes.
const MAX_POINTS: usize = 3000;

/// Colours of vessels 0, 1, ... (Tableau 10), the same in every plot.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const GRID: RGBColor = RGBColor(222, 222, 222);
const LIGHT_GRID: RGBColor = RGBColor(243, 243, 243);
const GREY: RGBColor = RGBColor(150, 150, 150);

/// A darker shade of `c`, for a vessel's desired path drawn over its actual one.
fn darker(c: RGBColor) -> RGBColor {
    RGBColor(
        (c.0 as f64 * 0.55) as u8,
        (c.1 as f64 * 0.55) as u8,
        (c.2 as f64 * 0.55) as u8,
    )
}

/// The colour of vessel `id` in every plot.
pub fn vessel_colour(id: u32) -> RGBColor {
    PALETTE[id as usize % PALETTE.len()]
}

/// A plot that was not written, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// File name of the plot (`control.png`).
    pub plot: String,
    /// Why it was skipped.
    pub reason: String,
}

/// What [`plot_run`] did.
#[derive(Debug, Clone, Default)]
pub struct PlotOutcome {
    /// PNGs written, in order.
    pub written: Vec<PathBuf>,
    /// Plots skipped, with reasons.
    pub skipped: Vec<Skipped>,
}

/// Writes the plots of the run folder `dir` into `dir/plots/` and returns the PNGs written.
/// Plots that cannot be drawn (missing columns or files, no finite data) are skipped with a
/// warning on stderr; use [`plot_run`] to get the reasons instead. Fails only when
/// `trajectory.csv` cannot be read or `dir/plots` cannot be created.
pub fn write_plots(dir: &Path) -> Result<Vec<PathBuf>> {
    let out = plot_run(dir)?;
    for s in &out.skipped {
        eprintln!("plot {} skipped: {}", s.plot, s.reason);
    }
    Ok(out.written)
}

/// [`write_plots`], returning the skipped plots with their reasons instead of printing them.
pub fn plot_run(dir: &Path) -> Result<PlotOutcome> {
    let csv = dir.join("trajectory.csv");
    let text =
        std::fs::read_to_string(&csv).with_context(|| format!("cannot read {}", csv.display()))?;
    let traj = Trajectory::parse(&text).with_context(|| format!("in {}", csv.display()))?;
    let out_dir = dir.join("plots");
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let leader = leader_circle(dir, &traj);
    let launch = LaunchData::load(dir);

    let mut jobs: Vec<(&str, Job)> = vec![
        ("paths.png", Box::new(|p| plot_paths(p, &traj, &leader))),
        ("control.png", Box::new(|p| plot_control(p, &traj))),
        ("hgo_errors.png", Box::new(|p| plot_hgo(p, &traj))),
        ("disturbance.png", Box::new(|p| plot_disturbance(p, &traj))),
        ("tracking_errors.png", Box::new(|p| plot_tracking(p, &traj))),
        ("weights.png", Box::new(|p| plot_weights(p, &traj))),
    ];
    if let Some(l) = &launch {
        jobs.push(("jitter.png", Box::new(move |p| plot_jitter(p, l))));
        jobs.push(("latency.png", Box::new(move |p| plot_latency(p, l))));
        jobs.push(("misses.png", Box::new(|p| plot_misses(p, l, &traj))));
    }

    let mut outcome = PlotOutcome::default();
    if !font_ready() {
        for (name, _) in &jobs {
            outcome.skipped.push(Skipped {
                plot: name.to_string(),
                reason: "the embedded DejaVu Sans font could not be registered".into(),
            });
        }
        return Ok(outcome);
    }
    for (name, job) in jobs {
        let path = out_dir.join(name);
        // A plotting library panic (odd data we did not foresee) skips that plot only.
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(&path)))
            .unwrap_or_else(|p| {
                let msg = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into());
                Err(anyhow!("plotting panicked: {msg}"))
            });
        match r {
            Ok(()) => outcome.written.push(path),
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                outcome.skipped.push(Skipped {
                    plot: name.to_string(),
                    reason: format!("{e:#}"),
                });
            }
        }
    }
    Ok(outcome)
}

pub(crate) fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    })
}

pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().into()
}

pub(crate) fn bold(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().style(FontStyle::Bold).into()
}

// ---------------------------------------------------------------------------------------
// Data
// ---------------------------------------------------------------------------------------

/// trajectory.csv split by vessel, column-major, each vessel's rows sorted by time.
struct Trajectory {
    header: Vec<String>,
    /// vessel id -> columns (same order as `header`).
    vessels: BTreeMap<u32, Vec<Vec<f64>>>,
    t_range: Option<(f64, f64)>,
}

impl Trajectory {
    fn parse(text: &str) -> Result<Self> {
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| anyhow!("empty file (no header)"))?
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let ix = |name: &str| header.iter().position(|h| h == name);
        let (it, iv) = match (ix("t"), ix("vessel")) {
            (Some(a), Some(b)) => (a, b),
            _ => bail!("header has no `t` and `vessel` columns"),
        };
        let n = header.len();
        let mut vessels: BTreeMap<u32, Vec<Vec<f64>>> = BTreeMap::new();
        let mut row = vec![f64::NAN; n];
        for line in lines {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let mut count = 0;
            for (k, field) in line.split(',').enumerate() {
                if k < n {
                    row[k] = field.trim().parse().unwrap_or(f64::NAN);
                }
                count += 1;
            }
            if count != n || !row[it].is_finite() {
                continue; // truncated or malformed row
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
        Ok(Self {
            header,
            vessels,
            t_range,
        })
    }

    fn col_ix(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// The named columns of every vessel, or an error naming the first missing one.
    fn require(&self, names: &[&str]) -> Result<Vec<usize>> {
        names
            .iter()
            .map(|n| {
                self.col_ix(n)
                    .ok_or_else(|| anyhow!("trajectory.csv has no `{n}` column"))
            })
            .collect()
    }

    fn nonempty(&self) -> Result<()> {
        if self.vessels.is_empty() {
            bail!("trajectory.csv has no data rows");
        }
        Ok(())
    }

    /// (t, column) per vessel.
    fn series(&self, c: usize) -> impl Iterator<Item = (u32, &[f64], &[f64])> {
        let it = self.col_ix("t").expect("checked in parse");
        self.vessels
            .iter()
            .map(move |(&id, cols)| (id, cols[it].as_slice(), cols[c].as_slice()))
    }

    /// (t, column a - column b) per vessel.
    fn diff(&self, a: usize, b: usize) -> Vec<(u32, Vec<(f64, f64)>)> {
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

    fn t_range(&self) -> Result<(f64, f64)> {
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
struct LaunchData {
    /// (task name, role, period_ns, bucket_s, misses) from tasks/*.json.
    tasks: Vec<TaskInfo>,
    /// (task name, jitter histogram).
    jitter: Vec<(String, Result<Hgrm>)>,
    latency: Option<Result<Hgrm>>,
    pickup: Option<Result<Hgrm>>,
    task_errors: Vec<String>,
}

struct TaskInfo {
    name: String,
    period_ns: Option<u64>,
    bucket_s: f64,
    misses: Vec<u32>,
}

fn read_hgrm(path: &Path) -> Result<Hgrm> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_hgrm(&text).ok_or_else(|| anyhow!("{} is not a percentile histogram", path.display()))
}

/// Sorts task names as plant, sensor, then the rest by role and numeric index.
fn task_order(name: &str) -> (u8, String, u64) {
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
    fn load(dir: &Path) -> Option<Self> {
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

    fn task(p: &Path) -> Result<TaskInfo> {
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
struct LeaderPath {
    radius: f64,
    circle: Vec<(f64, f64)>,
    run: Vec<(f64, f64)>,
}

/// Finds the run's reference trajectory: `config.resolved.json` (a launch) or the built-in
/// paper configuration, accepted only if its desired poses reproduce the recorded x_d, y_d.
fn leader_circle(dir: &Path, traj: &Trajectory) -> Result<LeaderPath> {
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

// ---------------------------------------------------------------------------------------
// Drawing helpers
// ---------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq)]
enum Stroke {
    Solid,
    Dashed,
}

/// One line of a panel.
struct Line {
    colour: RGBColor,
    width: u32,
    stroke: Stroke,
    pts: Vec<(f64, f64)>,
}

impl Line {
    fn new(colour: RGBColor, width: u32, stroke: Stroke, pts: Vec<(f64, f64)>) -> Self {
        Self {
            colour,
            width,
            stroke,
            pts,
        }
    }
}

/// A legend key.
#[derive(Clone)]
enum KeyMark {
    Line(u32, Stroke),
    Circle,
    Cross,
    Box,
}

#[derive(Clone)]
struct Key {
    label: String,
    colour: RGBColor,
    mark: KeyMark,
}

impl Key {
    fn line(label: impl Into<String>, colour: RGBColor, width: u32, stroke: Stroke) -> Self {
        Self {
            label: label.into(),
            colour,
            mark: KeyMark::Line(width, stroke),
        }
    }
}

fn vessel_keys(traj: &Trajectory) -> Vec<Key> {
    traj.vessels
        .keys()
        .map(|&id| Key::line(format!("vessel {id}"), vessel_colour(id), 3, Stroke::Solid))
        .collect()
}

/// Splits at non-finite points and reduces each piece to at most [`MAX_POINTS`].
fn finite_runs(pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    pts.split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|s| !s.is_empty())
        .map(|s| decimate(s, MAX_POINTS))
        .collect()
}

/// Drops points closer than `step` to the last kept one (non-finite points are kept, to
/// keep breaking the line).
fn thin(pts: &[(f64, f64)], step: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
    for (i, &p) in pts.iter().enumerate() {
        let keep = match out.last() {
            Some(&q)
                if q.0.is_finite() && q.1.is_finite() && p.0.is_finite() && p.1.is_finite() =>
            {
                (p.0 - q.0).hypot(p.1 - q.1) >= step || i + 1 == pts.len()
            }
            _ => true,
        };
        if keep {
            out.push(p);
        }
    }
    out
}

/// Keeps the min and max of each of max/2 index buckets, in order.
fn decimate(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if pts.len() <= max {
        return pts.to_vec();
    }
    let buckets = (max / 2).max(1);
    let n = pts.len();
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(pts[0]);
    for b in 0..buckets {
        let (lo, hi) = (
            b * n / buckets,
            ((b + 1) * n / buckets).max(b * n / buckets + 1),
        );
        let s = &pts[lo..hi.min(n)];
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in s.iter().enumerate() {
            if p.1 < s[imin].1 {
                imin = i;
            }
            if p.1 > s[imax].1 {
                imax = i;
            }
        }
        let (a, b) = (imin.min(imax), imin.max(imax));
        out.push(s[a]);
        if b != a {
            out.push(s[b]);
        }
    }
    out.push(pts[n - 1]);
    out
}

/// Finite [min, max] of the values, padded by 5 % (a flat series gets a unit-sized band).
fn padded_range(vals: impl Iterator<Item = f64>) -> Result<Option<(f64, f64)>> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return Ok(None);
    }
    let span = hi - lo;
    let (a, b) = if span <= f64::EPSILON * lo.abs().max(hi.abs()).max(1e-300) {
        let d = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        (lo - d, hi + d)
    } else {
        (lo - 0.05 * span, hi + 0.05 * span)
    };
    // Values near the ends of f64 (a diverged run) overflow the axis: an infinite span
    // would never finish its ticks. Such a plot is skipped, with this reason.
    if !(a.is_finite() && b.is_finite() && (b - a).is_finite()) {
        return Err(anyhow!(
            "the values span {lo:e} to {hi:e}, beyond what an axis can hold (the run diverged)"
        ));
    }
    Ok(Some((a, b)))
}

/// A tick label for `v` on a linear axis spanning `span`: as many decimals as the tick
/// spacing needs, 0 for rounding noise, scientific for very large or small scales.
fn tick(v: f64, span: f64) -> String {
    if !(span.is_finite() && span > 0.0) {
        return trim_num(v);
    }
    let step = span / 8.0;
    if v.abs() < step * 1e-6 {
        return "0".into();
    }
    if !(1e-3..1e6).contains(&span) {
        return format!("{v:.1e}");
    }
    let decimals = (-step.log10()).ceil().clamp(0.0, 6.0) as usize;
    trim_zeros(&format!("{v:.decimals$}"))
}

/// Short labels: no trailing zeros, scientific only for very large or small values.
fn trim_num(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{v:.1e}");
    }
    trim_zeros(&format!("{v:.4}"))
}

fn trim_zeros(s: &str) -> String {
    if !s.contains('.') {
        return if s == "-0" { "0".into() } else { s.to_string() };
    }
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Draws the title (and an optional subtitle) and the legend; returns the area below.
fn header<'a>(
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

const KEY_SAMPLE: i32 = 36;
const KEY_GAP: i32 = 28;
const KEY_ROW: i32 = 26;

fn key_widths(area: &Area, keys: &[Key]) -> Vec<i32> {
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
fn key_rows(area: &Area, keys: &[Key]) -> Vec<Vec<usize>> {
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

fn legend_height(area: &Area, keys: &[Key]) -> u32 {
    if keys.is_empty() {
        return 4;
    }
    (key_rows(area, keys).len() as i32 * KEY_ROW + 8) as u32
}

fn draw_legend(area: &Area, keys: &[Key]) -> Result<()> {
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

/// A time-series panel: y label with units, lines, and optionally the x label.
struct Panel {
    y_desc: String,
    lines: Vec<Line>,
}

fn draw_panel(area: &Area, p: &Panel, x: (f64, f64), x_desc: Option<&str>) -> Result<()> {
    let y = padded_range(p.lines.iter().flat_map(|l| l.pts.iter().map(|q| q.1)))?;
    let mut b = ChartBuilder::on(area);
    b.margin_left(10)
        .margin_right(24)
        .margin_top(8)
        .margin_bottom(4)
        .x_label_area_size(if x_desc.is_some() { 52 } else { 30 })
        .y_label_area_size(96);
    let Some((y0, y1)) = y else {
        let mut chart = b.build_cartesian_2d(x.0..x.1, -1.0..1.0)?;
        mesh(&mut chart, x_desc, &p.y_desc)?;
        let (w, h) = area.dim_in_pixel();
        area.draw_text(
            "no finite values",
            &font(20).pos(Pos::new(HPos::Center, VPos::Center)),
            (w as i32 / 2, h as i32 / 2),
        )?;
        return Ok(());
    };
    let mut chart = b.build_cartesian_2d(x.0..x.1, y0..y1)?;
    mesh(&mut chart, x_desc, &p.y_desc)?;
    for l in &p.lines {
        draw_line(&mut chart, l)?;
    }
    Ok(())
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn mesh(chart: &mut Chart, x_desc: Option<&str>, y_desc: &str) -> Result<()> {
    let (xr, yr) = (chart.x_range(), chart.y_range());
    let (xs, ys) = (xr.end - xr.start, yr.end - yr.start);
    let xf = move |v: &f64| tick(*v, xs);
    let yf = move |v: &f64| tick(*v, ys);
    let mut m = chart.configure_mesh();
    m.light_line_style(LIGHT_GRID)
        .bold_line_style(GRID)
        .label_style(font(15))
        .axis_desc_style(font(18))
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .y_desc(y_desc)
        .x_labels(12)
        .y_labels(6);
    if let Some(d) = x_desc {
        m.x_desc(d);
    }
    m.draw()?;
    Ok(())
}

fn draw_line(chart: &mut Chart, l: &Line) -> Result<()> {
    let style = l.colour.stroke_width(l.width);
    for run in finite_runs(&l.pts) {
        if run.len() == 1 {
            chart.draw_series(std::iter::once(Circle::new(run[0], 3, l.colour.filled())))?;
            continue;
        }
        match l.stroke {
            Stroke::Solid => {
                chart.draw_series(LineSeries::new(run, style))?;
            }
            Stroke::Dashed => {
                let (xr, yr) = (chart.x_range(), chart.y_range());
                let (pw, ph) = chart.plotting_area().dim_in_pixel();
                let scale = (
                    pw as f64 / (xr.end - xr.start),
                    ph as f64 / (yr.end - yr.start),
                );
                for dash in dashes(&run, scale, 10.0, 7.0) {
                    chart.draw_series(LineSeries::new(dash, style))?;
                }
            }
        }
    }
    Ok(())
}

/// Cuts a polyline into dashes `on` pixels long with `off`-pixel gaps, measuring length in
/// pixels through `scale` (pixels per data unit on each axis), so dense data still gives
/// clean dashes.
fn dashes(pts: &[(f64, f64)], scale: (f64, f64), on: f64, off: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let (mut drawing, mut left) = (true, on);
    if let Some(&p) = pts.first() {
        cur.push(p);
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b.0 - a.0) * scale.0).hypot((b.1 - a.1) * scale.1);
        if !len.is_finite() {
            continue;
        }
        let mut at = 0.0;
        while len - at > left {
            at += left;
            let f = at / len;
            let p = (a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f);
            if drawing {
                cur.push(p);
                out.push(std::mem::take(&mut cur));
            } else {
                cur.push(p);
            }
            drawing = !drawing;
            left = if drawing { on } else { off };
        }
        left -= len - at;
        if drawing {
            cur.push(b);
        } else {
            cur.clear();
        }
    }
    if drawing && cur.len() > 1 {
        out.push(cur);
    }
    out
}

/// A figure of time-series panels stacked vertically over a shared time axis.
fn stacked(
    path: &Path,
    title: &str,
    subtitle: Option<&str>,
    keys: &[Key],
    panels: &[Panel],
    t: (f64, f64),
) -> Result<()> {
    let h = 150 + 300 * panels.len() as u32;
    let root = BitMapBackend::new(path, (1400, h)).into_drawing_area();
    let body = header(&root, title, subtitle, keys)?;
    let areas = body.split_evenly((panels.len(), 1));
    for (i, (a, p)) in areas.iter().zip(panels).enumerate() {
        let xd = (i + 1 == panels.len()).then_some("time t [s]");
        draw_panel(a, p, t, xd)?;
    }
    root.present()?;
    Ok(())
}

fn any_finite(panels: &[Panel]) -> bool {
    panels
        .iter()
        .flat_map(|p| &p.lines)
        .flat_map(|l| &l.pts)
        .any(|(x, y)| x.is_finite() && y.is_finite())
}

/// One panel per column: each vessel's column over time.
fn vessel_panels(traj: &Trajectory, cols: &[(&str, &str)]) -> Result<Vec<Panel>> {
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

// ---------------------------------------------------------------------------------------
// The plots
// ---------------------------------------------------------------------------------------

fn plot_paths(path: &Path, traj: &Trajectory, leader: &Result<LeaderPath>) -> Result<()> {
    traj.nonempty()?;
    let ix = traj.require(&["x", "y", "x_d", "y_d"])?;
    let mut lines = Vec::new();
    let mut starts = Vec::new();
    let mut keys = vessel_keys(traj);
    for (&id, cols) in &traj.vessels {
        let c = vessel_colour(id);
        let act: Vec<(f64, f64)> = cols[ix[0]]
            .iter()
            .copied()
            .zip(cols[ix[1]].iter().copied())
            .collect();
        let des: Vec<(f64, f64)> = cols[ix[2]]
            .iter()
            .copied()
            .zip(cols[ix[3]].iter().copied())
            .collect();
        let first = |v: &[(f64, f64)]| {
            v.iter()
                .copied()
                .find(|(x, y)| x.is_finite() && y.is_finite())
        };
        starts.push((c, first(&act), first(&des)));
        lines.push(Line::new(c, 3, Stroke::Solid, act));
        lines.push(Line::new(darker(c), 2, Stroke::Dashed, des));
    }
    if !lines
        .iter()
        .flat_map(|l| &l.pts)
        .any(|(x, y)| x.is_finite() && y.is_finite())
    {
        bail!("no finite positions");
    }
    let mut extra = Vec::new();
    let subtitle = match leader {
        Ok(l) => {
            extra.push(Line::new(GREY, 1, Stroke::Solid, l.circle.clone()));
            extra.push(Line::new(BLACK, 2, Stroke::Solid, l.run.clone()));
            None
        }
        Err(e) => Some(format!("leader's circle not drawn: {e}")),
    };
    keys.push(Key::line("actual (x, y)", GREY, 3, Stroke::Solid));
    keys.push(Key::line(
        "desired (x_d, y_d)",
        RGBColor(60, 60, 60),
        2,
        Stroke::Dashed,
    ));
    keys.push(Key {
        label: "start (actual)".into(),
        colour: GREY,
        mark: KeyMark::Circle,
    });
    keys.push(Key {
        label: "start (desired)".into(),
        colour: RGBColor(60, 60, 60),
        mark: KeyMark::Cross,
    });
    if let Ok(l) = leader {
        keys.push(Key::line(
            format!("leader's circle, R = {} m", trim_num(l.radius)),
            GREY,
            1,
            Stroke::Solid,
        ));
        keys.push(Key::line(
            "leader η_0 during the run",
            BLACK,
            2,
            Stroke::Solid,
        ));
        keys.push(Key {
            label: "leader start".into(),
            colour: BLACK,
            mark: KeyMark::Circle,
        });
    }

    let root = BitMapBackend::new(path, (1200, 1200)).into_drawing_area();
    let body = header(
        &root,
        "Formation paths in the plane (paper Fig 3)",
        subtitle.as_deref(),
        &keys,
    )?;
    let all = lines.iter().chain(&extra).flat_map(|l| l.pts.iter());
    let xs = padded_range(all.clone().map(|p| p.0))?.unwrap_or((-1.0, 1.0));
    let ys = padded_range(all.map(|p| p.1))?.unwrap_or((-1.0, 1.0));
    let build = |xs: (f64, f64), ys: (f64, f64)| {
        ChartBuilder::on(&body)
            .margin(20)
            .x_label_area_size(56)
            .y_label_area_size(80)
            .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
    };
    // Equal scales on both axes: widen the narrower range to the plotting area's aspect.
    let (pw, ph) = build(xs, ys)?.plotting_area().dim_in_pixel();
    let (sx, sy) = (
        (xs.1 - xs.0) / pw.max(1) as f64,
        (ys.1 - ys.0) / ph.max(1) as f64,
    );
    let (xs, ys) = if sx > sy {
        let (c, half) = ((ys.0 + ys.1) / 2.0, sx * ph as f64 / 2.0);
        (xs, (c - half, c + half))
    } else {
        let (c, half) = ((xs.0 + xs.1) / 2.0, sy * pw as f64 / 2.0);
        ((c - half, c + half), ys)
    };
    let mut chart = build(xs, ys)?;
    let xf = |v: &f64| tick(*v, xs.1 - xs.0);
    let yf = |v: &f64| tick(*v, ys.1 - ys.0);
    chart
        .configure_mesh()
        .light_line_style(LIGHT_GRID)
        .bold_line_style(GRID)
        .label_style(font(15))
        .axis_desc_style(font(18))
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .x_desc("x (north) [m]")
        .y_desc("y (east) [m]")
        .draw()?;
    // Points closer than about a pixel add nothing but ragged dashes.
    let min_step = (xs.1 - xs.0) / 1500.0;
    for l in extra.iter().chain(&lines) {
        let pts = thin(&l.pts, min_step);
        draw_line(&mut chart, &Line { pts, ..*l })?;
    }
    for (c, a, d) in starts {
        if let Some(p) = d {
            chart.draw_series(std::iter::once(Cross::new(p, 7, c.stroke_width(3))))?;
        }
        if let Some(p) = a {
            chart.draw_series(std::iter::once(Circle::new(p, 7, c.filled())))?;
            chart.draw_series(std::iter::once(Circle::new(p, 7, BLACK.stroke_width(1))))?;
        }
    }
    if let Ok(l) = leader {
        if let Some(&p) = l.run.first() {
            chart.draw_series(std::iter::once(Circle::new(p, 7, BLACK.filled())))?;
        }
    }
    root.present()?;
    Ok(())
}

fn plot_control(path: &Path, traj: &Trajectory) -> Result<()> {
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

fn diff_panels(traj: &Trajectory, cols: &[(&str, &str, &str)]) -> Result<Vec<Panel>> {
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

fn plot_hgo(path: &Path, traj: &Trajectory) -> Result<()> {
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

fn plot_weights(path: &Path, traj: &Trajectory) -> Result<()> {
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

/// True disturbance and observer estimate (left) and the estimation error (right).
fn plot_disturbance(path: &Path, traj: &Trajectory) -> Result<()> {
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
    let root = BitMapBackend::new(path, (1800, 1080)).into_drawing_area();
    let body = header(&root, "Disturbance observer: true τ_d and estimate τ_d,hat (Figs 7, 12) · error τ_d,hat − τ_d (Figs 8, 13)", None, &keys)?;
    let (l, r) = body.split_horizontally(900);
    let la = l.split_evenly((3, 1));
    let ra = r.split_evenly((3, 1));
    for i in 0..3 {
        let xd = (i == 2).then_some("time t [s]");
        draw_panel(&la[i], &left[i], t, xd)?;
        draw_panel(&ra[i], &right[i], t, xd)?;
    }
    root.present()?;
    Ok(())
}

fn plot_tracking(path: &Path, traj: &Trajectory) -> Result<()> {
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

// ---------------------------------------------------------------------------------------
// Launch plots
// ---------------------------------------------------------------------------------------

/// The value at quantile `q` of a parsed histogram (the first row at or above `q`).
fn hgrm_at(h: &Hgrm, q: f64) -> Option<f64> {
    h.rows
        .iter()
        .find(|r| r.percentile >= q)
        .or(h.rows.last())
        .map(|r| r.value)
        .filter(|v| v.is_finite())
}

/// Log-axis range covering positive values, with a decade of headroom.
fn log_range(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    let lo = 10f64.powf(lo.log10().floor());
    let hi = (hi * 1.8).max(lo * 10.0);
    Some((lo, hi))
}

/// Tick labels of a log axis.
fn us_fmt(v: &f64) -> String {
    trim_num(*v)
}

/// Rounds a time range outwards to a tick step (1, 2 or 5 times a power of ten) when that
/// widens it by little, so the axis ends on a labelled tick.
fn nice_range((lo, hi): (f64, f64)) -> (f64, f64) {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return (lo, hi);
    }
    let raw = span / 10.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let (a, b) = ((lo / step).floor() * step, (hi / step).ceil() * step);
    if (b - a) <= span * 1.15 {
        (a, b)
    } else {
        (lo, hi)
    }
}

/// Grouped bars of release-jitter p50 / p99 / p99.9 / max per task, log scale.
fn plot_jitter(path: &Path, l: &LaunchData) -> Result<()> {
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
    let root = BitMapBackend::new(path, (1500, 820)).into_drawing_area();
    let body = header(
        &root,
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
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .light_line_style(LIGHT_GRID)
        .bold_line_style(GRID)
        .label_style(font(15))
        .axis_desc_style(font(18))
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
    root.present()?;
    Ok(())
}

/// Percentile curves of the sensor-to-actuator latency (and the plant's pick-up delay).
fn plot_latency(path: &Path, l: &LaunchData) -> Result<()> {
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
    let root = BitMapBackend::new(path, (1400, 820)).into_drawing_area();
    let body = header(
        &root,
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
    chart
        .configure_mesh()
        .light_line_style(LIGHT_GRID)
        .bold_line_style(GRID)
        .label_style(font(15))
        .axis_desc_style(font(18))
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
    root.present()?;
    Ok(())
}

/// Deadline misses per bucket summed over tasks, beside the worst DO estimation error.
fn plot_misses(path: &Path, l: &LaunchData, traj: &Trajectory) -> Result<()> {
    if l.tasks.is_empty() {
        let why = if l.task_errors.is_empty() {
            "no tasks/*.json".to_string()
        } else {
            l.task_errors.join("; ")
        };
        bail!("{why}");
    }
    let bucket = l.tasks[0].bucket_s;
    let nb = l.tasks.iter().map(|t| t.misses.len()).max().unwrap_or(0);
    // Misses stacked by role.
    let roles = ["plant", "sensor", "controller", "observer"];
    let role_of = |name: &str| {
        let r = name.split('.').next().unwrap_or(name);
        roles.iter().position(|x| *x == r).unwrap_or(roles.len())
    };
    let mut by_role = vec![vec![0u64; nb]; roles.len() + 1];
    for t in &l.tasks {
        let r = role_of(&t.name);
        for (b, &m) in t.misses.iter().enumerate() {
            // Tasks with another bucket width are re-binned by bucket start time.
            let bb = ((b as f64 * t.bucket_s / bucket).round() as usize).min(nb - 1);
            by_role[r][bb] += m as u64;
        }
    }
    let total: Vec<u64> = (0..nb)
        .map(|b| by_role.iter().map(|r| r[b]).sum())
        .collect();
    let role_colours = [PALETTE[0], PALETTE[1], PALETTE[2], PALETTE[4], PALETTE[7]];

    // Worst |estimate - truth| over vessels per bucket and axis.
    let axes = [
        ("taud_u", "taud_hat_u"),
        ("taud_v", "taud_hat_v"),
        ("taud_r", "taud_hat_r"),
    ];
    let it = traj.require(&["t"])?[0];
    let mut err = vec![vec![f64::NAN; nb]; 3];
    for (k, (a, b)) in axes.iter().enumerate() {
        let Ok(ix) = traj.require(&[a, b]) else {
            continue;
        };
        for c in traj.vessels.values() {
            for ((&t, &x), &y) in c[it].iter().zip(&c[ix[0]]).zip(&c[ix[1]]) {
                let e = (y - x).abs();
                if !(e.is_finite() && t >= 0.0) {
                    continue;
                }
                let bb = (t / bucket) as usize;
                if bb < nb {
                    let cur = &mut err[k][bb];
                    *cur = if cur.is_nan() { e } else { cur.max(e) };
                }
            }
        }
    }
    let t_end = nb as f64 * bucket;
    let t_end = match traj.t_range() {
        Ok((_, b)) => t_end.min((b / bucket).ceil() * bucket + bucket).max(bucket),
        Err(_) => t_end,
    };
    let shown = ((t_end / bucket).round() as usize).min(nb);

    let mut keys = Vec::new();
    for (i, r) in roles.iter().chain(["other"].iter()).enumerate() {
        if by_role[i].iter().any(|&m| m > 0)
            || i < 4 && l.tasks.iter().any(|t| role_of(&t.name) == i)
        {
            keys.push(Key {
                label: format!("misses: {r}"),
                colour: role_colours[i],
                mark: KeyMark::Box,
            });
        }
    }
    let err_cols = [
        RGBColor(0, 0, 0),
        RGBColor(214, 39, 40),
        RGBColor(23, 140, 160),
    ];
    let err_labels = [
        "DO error surge [N]",
        "DO error sway [N]",
        "DO error yaw [N·m]",
    ];
    for k in 0..3 {
        keys.push(Key::line(err_labels[k], err_cols[k], 2, Stroke::Solid));
    }
    let total_misses: u64 = total.iter().sum();
    let subtitle = format!(
        "{total_misses} deadline misses in all; buckets of {} s; bottom: max over vessels of |τ_d,hat − τ_d| per axis in the same buckets",
        trim_num(bucket)
    );
    let root = BitMapBackend::new(path, (1400, 900)).into_drawing_area();
    let body = header(
        &root,
        "Deadline misses over time vs disturbance-observer error",
        Some(&subtitle),
        &keys,
    )?;
    let (top, bottom) = body.split_vertically(body.dim_in_pixel().1 / 2);

    let tf = |v: &f64| tick(*v, t_end);
    let ymax = total[..shown].iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;
    let mut chart = ChartBuilder::on(&top)
        .margin_left(10)
        .margin_right(24)
        .margin_top(8)
        .x_label_area_size(30)
        .y_label_area_size(96)
        .build_cartesian_2d(0.0..t_end, 0.0..ymax)?;
    chart
        .configure_mesh()
        .light_line_style(LIGHT_GRID)
        .bold_line_style(GRID)
        .label_style(font(15))
        .axis_desc_style(font(18))
        .x_label_formatter(&tf)
        .y_label_formatter(&|v: &f64| tick(*v, ymax))
        .y_desc("deadline misses per bucket [count]")
        .draw()?;
    for b in 0..shown {
        let mut base = 0.0;
        let (x0, x1) = (b as f64 * bucket, (b as f64 + 0.9) * bucket);
        for (r, counts) in by_role.iter().enumerate() {
            let m = counts[b] as f64;
            if m > 0.0 {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x0, base), (x1, base + m)],
                    role_colours[r].filled(),
                )))?;
                base += m;
            }
        }
    }

    let vals = err.iter().flat_map(|e| e[..shown].iter().copied());
    match log_range(vals) {
        Some((y0, y1)) => {
            let mut chart = ChartBuilder::on(&bottom)
                .margin_left(10)
                .margin_right(24)
                .margin_top(8)
                .x_label_area_size(52)
                .y_label_area_size(96)
                .build_cartesian_2d(0.0..t_end, (y0..y1).log_scale())?;
            chart
                .configure_mesh()
                .light_line_style(LIGHT_GRID)
                .bold_line_style(GRID)
                .label_style(font(15))
                .axis_desc_style(font(18))
                .x_label_formatter(&tf)
                .y_label_formatter(&us_fmt)
                .x_desc("time t [s]")
                .y_desc("max |τ_d,hat − τ_d| [N, N·m] (log)")
                .draw()?;
            for (k, e) in err.iter().enumerate() {
                // A step line over each bucket; gaps where a bucket has no rows.
                let mut run: Vec<(f64, f64)> = Vec::new();
                let flush =
                    |run: &mut Vec<(f64, f64)>, chart: &mut ChartContext<_, _>| -> Result<()> {
                        if !run.is_empty() {
                            chart.draw_series(LineSeries::new(
                                run.drain(..),
                                err_cols[k].stroke_width(2),
                            ))?;
                        }
                        Ok(())
                    };
                for (b, &v) in e[..shown].iter().enumerate() {
                    if v.is_finite() && v > 0.0 {
                        run.push((b as f64 * bucket, v));
                        run.push(((b + 1) as f64 * bucket, v));
                    } else {
                        flush(&mut run, &mut chart)?;
                    }
                }
                flush(&mut run, &mut chart)?;
            }
        }
        None => {
            let (w, h) = bottom.dim_in_pixel();
            bottom.draw_text(
                "no finite disturbance-observer errors in trajectory.csv",
                &font(20).pos(Pos::new(HPos::Center, VPos::Center)),
                (w as i32 / 2, h as i32 / 2),
            )?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use flotilla_runtime::metrics::{LatencyRecorder, TaskMetrics};
    use std::sync::atomic::{AtomicU32, Ordering};

    const SIM_PLOTS: [&str; 6] = [
        "paths.png",
        "control.png",
        "hgo_errors.png",
        "disturbance.png",
        "tracking_errors.png",
        "weights.png",
    ];
    const LAUNCH_PLOTS: [&str; 3] = ["jitter.png", "latency.png", "misses.png"];

    fn temp_dir(tag: &str) -> PathBuf {
        static N: AtomicU32 = AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "flotilla-plots-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn assert_pngs(dir: &Path, names: &[&str], written: &[PathBuf]) {
        for name in names {
            let p = dir.join("plots").join(name);
            assert!(
                written.contains(&p),
                "{name} not reported as written: {written:?}"
            );
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(bytes.len() > 1000, "{name} is only {} bytes", bytes.len());
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is not a PNG");
        }
    }

    /// A one-second in-process run of the paper's setup.
    fn sim_run(tag: &str) -> PathBuf {
        let dir = temp_dir(tag);
        let mut cfg = Config::paper();
        cfg.duration = 1.0;
        crate::exec::inprocess::run(&cfg, Some(&dir)).unwrap();
        dir
    }

    #[test]
    fn a_sim_folder_gets_the_six_figures_with_the_leader_circle() {
        let dir = sim_run("sim");
        let out = plot_run(&dir).unwrap();
        assert!(out.skipped.is_empty(), "{:?}", out.skipped);
        assert_eq!(out.written.len(), SIM_PLOTS.len());
        assert_pngs(&dir, &SIM_PLOTS, &out.written);
        // The paper's configuration reproduces the recorded desired paths.
        let traj = Trajectory::parse(&std::fs::read_to_string(dir.join("trajectory.csv")).unwrap())
            .unwrap();
        let l = leader_circle(&dir, &traj).unwrap();
        assert_eq!(l.radius, 12.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A launch-shaped folder: the sim's trajectory plus fabricated task results and real
    /// histograms written by the runtime's metrics code.
    #[test]
    fn a_launch_folder_also_gets_jitter_latency_and_misses() {
        let dir = sim_run("launch");
        std::fs::write(dir.join("report.json"), "{}").unwrap();
        let (tasks, hist) = (dir.join("tasks"), dir.join("histograms"));
        std::fs::create_dir_all(&tasks).unwrap();
        std::fs::create_dir_all(&hist).unwrap();
        let names = [
            "plant",
            "sensor",
            "controller.0",
            "controller.1",
            "observer.0",
        ];
        for (i, name) in names.iter().enumerate() {
            let mut m = TaskMetrics::new();
            let mut misses = vec![0u32; 12];
            for k in 0..1000u64 {
                let jitter = 20_000 + (k * 7919 + i as u64 * 104_729) % 80_000;
                let missed = k % (97 + i as u64 * 13) == 0;
                m.record_cycle(jitter, 30_000, jitter + 30_000, missed);
                misses[(k / 100) as usize] += missed as u32;
            }
            m.write_hgrm(&hist, name).unwrap();
            let json = serde_json::json!({
                "name": name, "period_ns": 1_000_000u64,
                "timeline": {"bucket_s": 0.1, "misses": misses, "max_jitter_ns": vec![0u64; 12]},
            });
            std::fs::write(tasks.join(format!("{name}.json")), json.to_string()).unwrap();
        }
        let (mut lat, mut pick) = (LatencyRecorder::new(), LatencyRecorder::new());
        for k in 0..5000u64 {
            lat.record(400_000 + (k * 31) % 200_000);
            pick.record(5_000 + (k * 17) % 50_000);
        }
        lat.write_hgrm(&hist.join("latency.hgrm")).unwrap();
        pick.write_hgrm(&hist.join("pickup.hgrm")).unwrap();

        let out = plot_run(&dir).unwrap();
        assert!(out.skipped.is_empty(), "{:?}", out.skipped);
        assert_pngs(&dir, &SIM_PLOTS, &out.written);
        assert_pngs(&dir, &LAUNCH_PLOTS, &out.written);
        assert_eq!(write_plots(&dir).unwrap().len(), 9);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn write_csv(dir: &Path, body: &str) {
        std::fs::write(
            dir.join("trajectory.csv"),
            format!("{}\n{body}", crate::record::CSV_HEADER),
        )
        .unwrap();
    }

    fn row(t: f64, vessel: u32, fill: &str) -> String {
        let n = crate::record::CSV_HEADER.split(',').count() - 2;
        let vals: Vec<String> = (0..n)
            .map(|k| {
                if fill == "ramp" {
                    format!("{}", t * (k as f64 + 1.0))
                } else {
                    fill.to_string()
                }
            })
            .collect();
        format!("{t},{vessel},{}\n", vals.join(","))
    }

    #[test]
    fn odd_trajectories_skip_plots_with_reasons_instead_of_panicking() {
        // Header only.
        let dir = temp_dir("empty");
        write_csv(&dir, "");
        let out = plot_run(&dir).unwrap();
        assert!(out.written.is_empty());
        assert_eq!(out.skipped.len(), SIM_PLOTS.len());
        assert!(
            out.skipped
                .iter()
                .all(|s| s.reason.contains("no data rows")),
            "{:?}",
            out.skipped
        );

        // Completely empty file, and no file at all.
        std::fs::write(dir.join("trajectory.csv"), "").unwrap();
        assert!(plot_run(&dir).is_err());
        std::fs::remove_file(dir.join("trajectory.csv")).unwrap();
        assert!(write_plots(&dir).is_err());

        // Only NaN values: nothing finite to draw.
        write_csv(&dir, &(row(0.0, 0, "NaN") + &row(0.1, 0, "NaN")));
        let out = plot_run(&dir).unwrap();
        assert!(out.written.is_empty(), "{:?}", out.written);

        // One row, and a few rows with NaN, inf, garbage and a truncated line mixed in.
        write_csv(&dir, &row(0.0, 0, "1.5"));
        let out = plot_run(&dir).unwrap();
        assert_pngs(&dir, &SIM_PLOTS, &out.written);

        let mut body = String::new();
        for k in 0..40 {
            let t = k as f64 * 0.1;
            let fill = match k {
                5 => "NaN",
                6 => "inf",
                7 => "-inf",
                8 => "x",
                _ => "ramp",
            };
            body += &row(t, k % 2, fill);
        }
        body += "4.0,1,1,2\n"; // truncated
        write_csv(&dir, &body);
        let out = plot_run(&dir).unwrap();
        assert!(out.skipped.is_empty(), "{:?}", out.skipped);
        assert_pngs(&dir, &SIM_PLOTS, &out.written);

        // A launch folder whose inputs are broken: the launch plots are skipped, not fatal.
        std::fs::write(dir.join("report.json"), "{}").unwrap();
        std::fs::create_dir_all(dir.join("tasks")).unwrap();
        std::fs::create_dir_all(dir.join("histograms")).unwrap();
        std::fs::write(dir.join("tasks/plant.json"), "not json").unwrap();
        std::fs::write(dir.join("histograms/plant.jitter.hgrm"), "garbage").unwrap();
        let out = plot_run(&dir).unwrap();
        assert_pngs(&dir, &SIM_PLOTS, &out.written);
        let skipped: Vec<&str> = out.skipped.iter().map(|s| s.plot.as_str()).collect();
        assert_eq!(skipped, LAUNCH_PLOTS, "{:?}", out.skipped);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn decimation_keeps_extremes_and_order() {
        let pts: Vec<(f64, f64)> = (0..100_000)
            .map(|k| (k as f64, if k == 51_234 { 9.0 } else { (k % 7) as f64 }))
            .collect();
        let d = decimate(&pts, 1000);
        assert!(d.len() <= 1002);
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        assert!(d.contains(&(51_234.0, 9.0)));
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert_eq!(
            padded_range([f64::NAN, 2.0, 2.0].into_iter()).unwrap(),
            Some((1.8, 2.2))
        );
        assert_eq!(padded_range([f64::NAN].into_iter()).unwrap(), None);
        // A diverged run's span overflows: refused (the plot is skipped), never a hang.
        let e = padded_range([-1e308, 1e308].into_iter()).unwrap_err();
        assert!(e.to_string().contains("diverged"), "{e}");
        assert_eq!(trim_num(0.5000), "0.5");
        assert_eq!(trim_num(-0.0), "0");
    }

    /// Plots the run folder in $FLOTILLA_PLOT_DIR (for looking at real runs by hand).
    #[test]
    #[ignore]
    fn plot_a_given_folder() {
        let dir = PathBuf::from(std::env::var("FLOTILLA_PLOT_DIR").expect("FLOTILLA_PLOT_DIR"));
        let t = std::time::Instant::now();
        let out = plot_run(&dir).unwrap();
        eprintln!(
            "{:?} in {:?}; skipped {:?}",
            out.written,
            t.elapsed(),
            out.skipped
        );
    }
}
