//! PNG plots of a run folder, after the paper's Figs 3-14, and of the real-time timing of a
//! `flotilla launch` run.
//!
//! [`write_plots`] reads what is in the folder (`trajectory.csv` always; `report.json`,
//! `tasks/*.json` and `histograms/*.hgrm` when present, i.e. after a launch) and writes
//! `plots/*.png`. Text is drawn with DejaVu Sans embedded from the `dejavu` crate through
//! plotters' `ab_glyph` backend, so no system font is needed. A plot whose data are missing
//! or unusable is skipped with a reason ([`plot_run`] returns them) rather than failing the
//! others; non-finite values break a line instead of poisoning its axis range.
//!
//! This file holds the entry points; the data readers are in `read`, the drawing kit in
//! [`kit`], and each figure (or family of figures) in its own file.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};

pub mod kit;
mod misses;
mod observers;
mod paths;
mod read;
mod series;
mod timing;
mod tracking;

pub use kit::vessel_colour;
pub(crate) use kit::{bold, font, font_ready};

use misses::plot_misses;
use observers::{plot_disturbance, plot_hgo};
use paths::plot_paths;
use read::{leader_circle, LaunchData, Trajectory};
use series::{plot_control, plot_weights};
use timing::{plot_jitter, plot_latency};
use tracking::plot_tracking;

/// Draws one plot into the given file (on any of the drawing threads).
type Job<'a> = Box<dyn Fn(&Path) -> Result<()> + Send + Sync + 'a>;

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
    write_plots_with(dir, None)
}

/// [`write_plots`], drawing from `trajectory` (the numbers the in-process recorder wrote
/// to `trajectory.csv`, [`crate::exec::inprocess::RunResult::trajectory`]) when given
/// instead of parsing the file again; the figures are the same.
pub fn write_plots_with(
    dir: &Path,
    trajectory: Option<crate::record_csv::Columns>,
) -> Result<Vec<PathBuf>> {
    let out = plot_run_with(dir, trajectory)?;
    for s in &out.skipped {
        eprintln!("plot {} skipped: {}", s.plot, s.reason);
    }
    Ok(out.written)
}

/// [`write_plots`], returning the skipped plots with their reasons instead of printing them.
pub fn plot_run(dir: &Path) -> Result<PlotOutcome> {
    plot_run_with(dir, None)
}

/// [`plot_run`], from `trajectory` when given ([`write_plots_with`]). The figures are
/// drawn on as many threads as there are cpus (at most one per figure).
pub fn plot_run_with(
    dir: &Path,
    trajectory: Option<crate::record_csv::Columns>,
) -> Result<PlotOutcome> {
    let csv = dir.join("trajectory.csv");
    let traj = match trajectory {
        Some(c) => Trajectory::from_columns(c),
        None => {
            let text = std::fs::read_to_string(&csv)
                .with_context(|| format!("cannot read {}", csv.display()))?;
            Trajectory::parse(&text).with_context(|| format!("in {}", csv.display()))?
        }
    };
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
    let results = draw_all(&jobs, &out_dir);
    for ((name, _), r) in jobs.iter().zip(results) {
        let path = out_dir.join(name);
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

/// The figures that take longest to draw, longest first: drawn first, so that the shorter
/// ones fill in on the other threads and no thread is left with a long one at the end.
const LONGEST_FIRST: [&str; 5] = [
    "disturbance.png",
    "control.png",
    "tracking_errors.png",
    "paths.png",
    "hgo_errors.png",
];

/// Draws every job into `out_dir` ([`crate::par::map`]: on up to as many threads as there
/// are cpus, the longest first, [`LONGEST_FIRST`]); the results in the jobs' order.
fn draw_all(jobs: &[(&str, Job)], out_dir: &Path) -> Vec<Result<()>> {
    let rank = |name: &str| {
        LONGEST_FIRST
            .iter()
            .position(|n| *n == name)
            .unwrap_or(LONGEST_FIRST.len())
    };
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by_key(|&i| rank(jobs[i].0)); // stable: the others keep their order
    let mut drawn: Vec<Option<Result<()>>> = (0..jobs.len()).map(|_| None).collect();
    for (i, r) in order
        .iter()
        .zip(crate::par::map(&order, |&i| draw(&jobs[i], out_dir)))
    {
        drawn[*i] = Some(r);
    }
    drawn
        .into_iter()
        .map(|r| r.expect("every job drawn"))
        .collect()
}

/// Draws one job into `out_dir`.
fn draw((name, job): &(&str, Job), out_dir: &Path) -> Result<()> {
    let path = out_dir.join(name);
    // A plotting library panic (odd data we did not foresee) skips that plot only.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(&path))).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        Err(anyhow!("plotting panicked: {msg}"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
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

    #[test]
    fn the_numbers_kept_in_memory_read_as_the_file_parsed() {
        let dir = temp_dir("mem");
        let mut cfg = Config::paper();
        cfg.duration = 0.5;
        cfg.record_every = 3;
        let r = crate::exec::inprocess::run(&cfg, Some(&dir)).unwrap();
        let mem = Trajectory::from_columns(r.trajectory.expect("an in-process run keeps them"));
        let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
        let file = Trajectory::parse(&text).unwrap();
        assert_eq!(mem.header, file.header);
        assert_eq!(mem.t_range, file.t_range);
        assert_eq!(
            mem.vessels.keys().collect::<Vec<_>>(),
            file.vessels.keys().collect::<Vec<_>>()
        );
        assert_eq!(mem.vessels.len(), cfg.vessels.len());
        for (v, cols) in &mem.vessels {
            assert_eq!(cols.len(), file.vessels[v].len());
            for (a, b) in cols.iter().zip(&file.vessels[v]) {
                assert_eq!(a.len(), b.len());
                for (x, y) in a.iter().zip(b) {
                    assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()));
                }
            }
        }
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
