//! `flotilla sweep`: how much timing trouble the finite-time observers and the constrained
//! formation take. One factor at a time (dropped commands, a constant command delay,
//! controller stalls), each over several seeds, run in-process with the simulated timing
//! model of [`crate::exec::inprocess::TimingModel`]; the observer fed the applied command
//! beside one fed the computed command. A few points are spot-checked in real time: the
//! same factor injected into the real process graph (`[inject]`), beside the in-process
//! point.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use serde_json::json;

use crate::exec::inprocess::{self, ObserverInput, TimingModel};
use crate::harness::{LaunchChild, Streams};
use crate::sim::{write_json, Overrides};

/// Arguments of `flotilla sweep`.
#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    /// Configuration and output options (duration defaults to the configuration's).
    #[command(flatten)]
    pub o: Overrides,
    /// Seeds per point (random drops and stall times).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Probabilities of a dropped command.
    #[arg(long, value_delimiter = ',', default_value = "0,0.01,0.05,0.1,0.2,0.4")]
    pub drops: Vec<f64>,
    /// Constant command delays (steps).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,1,2,4,5,6,8,12,16,24,32"
    )]
    pub delays: Vec<usize>,
    /// Stall lengths (steps), one stall per controller per `stall_every` seconds on average.
    #[arg(long, value_delimiter = ',', default_value = "0,5,10,20,50,100,200")]
    pub stalls: Vec<u64>,
    /// Mean time between stalls of one controller (s).
    #[arg(long, default_value_t = 1.0)]
    pub stall_every: f64,
    /// Relative model errors: the true plant's mass and damping are (1 + error) x the
    /// nominal `[vessel]` the controllers and observers are given (`none`: no such axis).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "-0.5,-0.3,-0.1,0,0.1,0.3,0.5",
        value_parser = parse_uncertainty
    )]
    pub uncertainties: Vec<Option<f64>>,
    /// Standard deviations of the x and y position noise (m), the noise axis (issue 15;
    /// `hgo.noise_std`, heading noise as configured); `none`: no noise axis.
    #[arg(long, value_delimiter = ',', default_value = "0,0.0001,0.001,0.01")]
    pub noise: Vec<String>,
    /// Points checked in real time as `factor=value` (drop, delay, stall), or `none`:
    /// each launches the process graph with that timing injected into every controller.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "drop=0.4,delay=24,stall=200"
    )]
    pub spot_checks: Vec<String>,
    /// Also sweep the leader's link in the fleet's deployment shape (rate 5-50 Hz, delay
    /// 0-200 ms, loss 0-50 %, bursts; `sweep.json` `leader_link`, docs/multi-host.md).
    #[arg(long)]
    pub leader_link: bool,
    /// With `--leader-link`: points of it run in real time as `factor=value` (rate Hz,
    /// delay ms, loss, burst broadcasts), or `none`: each launches the deployment shape
    /// on its seven hosts (network namespaces as root, else processes over loopback),
    /// the fault applied by each vessel host's bridge to the leader's broadcast.
    #[arg(long, value_delimiter = ',', default_value = "loss=0.2,delay=100")]
    pub leader_spots: Vec<String>,
}

/// A relative model error of `--uncertainties` (`none`: no point), in (-1, 99].
fn parse_uncertainty(s: &str) -> Result<Option<f64>, String> {
    if s.trim() == "none" {
        return Ok(None);
    }
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number (a relative model error, e.g. 0.3)"))?;
    if x.is_finite() && x > -1.0 && x <= 99.0 {
        Ok(Some(x))
    } else {
        Err(format!(
            "`{s}`: a relative model error must lie in (-1, 99] (the true plant (1 + error) x nominal)"
        ))
    }
}

/// A point of the sweep run in real time beside its in-process value.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SpotCheck {
    /// `drop`, `delay` or `stall`.
    pub factor: &'static str,
    /// The factor's value.
    pub value: f64,
    /// The in-process point (observer fed the applied command, as in the graph).
    pub inprocess: Point,
    /// The real-time run's folder.
    pub run: String,
    /// Fleet max |z| / bound of the real-time run.
    pub constraint_ratio: f64,
    /// The same from the true state at the plant's own times.
    pub true_constraint_ratio: f64,
    /// Fleet DO convergence time of the real-time run (s; None: never).
    pub do_convergence_s: Option<f64>,
    /// Fleet HGO convergence time of the real-time run (s; None: never).
    pub hgo_convergence_s: Option<f64>,
    /// Mean IAE over the three components, real time.
    pub iae: f64,
    /// Deadline misses over all task cycles, real time.
    pub miss_share: f64,
    /// Vessel-cycles under the plant's fail-safe.
    pub failsafe_cycles: u64,
    /// Deadline misses of all tasks of the real-time run (for the progress bar; not in
    /// sweep.json, whose `miss_share` holds them as a share).
    #[serde(skip)]
    pub deadline_misses: u64,
}

/// Parses `factor=value` spot checks (`none`: no check).
pub fn parse_spots(v: &[String]) -> Result<Vec<(&'static str, f64)>> {
    let mut out = Vec::new();
    for s in v {
        let s = s.trim();
        if s == "none" || s.is_empty() {
            continue;
        }
        let (f, x) = s.split_once('=').with_context(|| {
            format!(
                "--spot-checks: {s:?} is not factor=value (drop=0.2, delay=12, stall=50, or none)"
            )
        })?;
        let factor = match f.trim() {
            "drop" => "drop",
            "delay" => "delay",
            "stall" => "stall",
            other => bail!(
                "--spot-checks: unknown factor {other:?} in {s:?}: must be drop, delay or stall"
            ),
        };
        let value: f64 = x
            .trim()
            .parse()
            .with_context(|| format!("--spot-checks: {x:?} in {s:?} is not a number"))?;
        let ok = match factor {
            "drop" => (0.0..=1.0).contains(&value),
            _ => value >= 0.0 && value.fract() == 0.0 && value <= 100_000.0,
        };
        if !ok {
            bail!("--spot-checks: {s:?}: a drop is a probability in 0..=1, a delay or stall a whole number of steps >= 0");
        }
        out.push((factor, value));
    }
    Ok(out)
}

/// The configuration of a real-time spot check: the factor injected into every controller.
pub fn spot_config(
    cfg: &crate::config::Config,
    factor: &str,
    value: f64,
    stall_every: f64,
) -> crate::config::Config {
    let mut c = cfg.clone();
    c.inject = crate::config::InjectConfig {
        tasks: vec!["controller".into()],
        seed: 1,
        ..Default::default()
    };
    match factor {
        "drop" => c.inject.drop_prob = value,
        "delay" => c.inject.transport_delay_cycles = value as u32,
        _ => {
            c.inject.stall_cycles = value as u32;
            c.inject.stall_prob = if value > 0.0 {
                (c.step / stall_every).min(1.0)
            } else {
                0.0
            };
        }
    }
    c
}

/// Writes `value` as TOML to `path`.
pub(crate) fn write_toml<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    std::fs::write(path, toml::to_string(value)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Runs this executable with `args`, its output appended to `log`, for at most `limit`
/// (`what` names the run in an error); returns how it ended.
pub(crate) fn run_flotilla(
    args: &[&std::ffi::OsStr],
    log: &Path,
    limit: Duration,
    what: &str,
) -> Result<std::process::ExitStatus> {
    let exe = std::env::current_exe().context("cannot find the flotilla executable")?;
    Ok(
        LaunchChild::start(&exe, args, Streams::File(log.to_path_buf()))?
            .wait(limit)
            .with_context(|| format!("{what} (log: {})", log.display()))?
            .status,
    )
}

/// Runs one spot check: `flotilla launch` on the injected configuration, in `dir`.
fn spot_check(
    cfg: &crate::config::Config,
    factor: &'static str,
    value: f64,
    a: &SweepArgs,
    dir: &Path,
) -> Result<SpotCheck> {
    let inprocess = point(
        cfg,
        factor,
        value,
        ObserverInput::Applied,
        a.seeds,
        a.stall_every,
    )?;
    let c = spot_config(cfg, factor, value, a.stall_every);
    c.validate("the spot check's configuration")?;
    let base = dir.join("spot").join(format!("{factor}-{value}"));
    std::fs::create_dir_all(&base).with_context(|| format!("cannot create {}", base.display()))?;
    let cfg_path = base.join("config.toml");
    write_toml(&cfg_path, &c)?;
    let run: PathBuf = base.join("run");
    let log = base.join("launch.log");
    let args = [
        "launch".as_ref(),
        "--config".as_ref(),
        cfg_path.as_os_str(),
        "--out".as_ref(),
        run.as_os_str(),
    ];
    let limit = Duration::from_secs_f64(c.duration + 60.0);
    let what = format!("the spot check {factor}={value}");
    let status = run_flotilla(&args, &log, limit, &what)?;
    if !status.success() {
        bail!(
            "the spot check {factor}={value} failed ({status}); see {}",
            log.display()
        );
    }
    let rep = crate::report::RunReport::read(&run).context("the spot check's report")?;
    let m = rep
        .metrics
        .as_ref()
        .context("the spot check's report has no metrics")?;
    let cycles = rep.cycles_total.max(1) as f64;
    Ok(SpotCheck {
        factor,
        value,
        inprocess,
        run: run.display().to_string(),
        constraint_ratio: m.constraint_ratio,
        true_constraint_ratio: rep.true_constraint_ratio.unwrap_or(f64::NAN),
        do_convergence_s: m.do_convergence_s,
        hgo_convergence_s: m.hgo_convergence_s,
        iae: (m.iae.x + m.iae.y + m.iae.psi) / 3.0,
        miss_share: rep.deadline_misses_total as f64 / cycles,
        failsafe_cycles: rep.failsafe_cycles.unwrap_or(0),
        deadline_misses: rep.deadline_misses_total,
    })
}

/// One point of the sweep, averaged over seeds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Point {
    /// `drop`, `delay`, `stall` or `uncertainty` (a relative model error, [`crate::uncertainty`]).
    pub factor: &'static str,
    /// The factor's value (probability, steps).
    pub value: f64,
    /// What the observers integrated.
    pub observer: ObserverInput,
    /// Share of controller steps that did not reach the plant on time.
    pub late_share: f64,
    /// Mean over seeds of max |z| / bound.
    pub constraint_ratio: f64,
    /// Worst seed's max |z| / bound.
    pub constraint_ratio_max: f64,
    /// Mean IAE over the three components.
    pub iae: f64,
    /// Mean DO convergence time over the seeds where it converged (s).
    pub do_convergence_s: Option<f64>,
    /// Seeds where the DO never converged.
    pub do_failed: u64,
    /// Mean HGO convergence time over the seeds where it converged (s).
    pub hgo_convergence_s: Option<f64>,
    /// Seeds run.
    pub seeds: u64,
}

fn mean(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        None
    } else {
        Some(v.iter().sum::<f64>() / v.len() as f64)
    }
}

/// Runs one point over `seeds` seeds.
pub fn point(
    cfg: &crate::config::Config,
    factor: &'static str,
    value: f64,
    observer: ObserverInput,
    seeds: u64,
    stall_every: f64,
) -> Result<Point> {
    let (mut ratios, mut iaes, mut dos, mut hgos, mut late) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut do_failed = 0;
    for seed in 1..=seeds {
        let mut tm = TimingModel {
            observer_input: observer,
            seed,
            stall_every_s: stall_every,
            ..TimingModel::ideal()
        };
        match factor {
            "drop" => tm.drop_prob = value,
            "delay" => tm.delay_steps = value as usize,
            _ => tm.stall_steps = value as u64,
        }
        let (r, l) = inprocess::run_with(cfg, None, &tm)?;
        let m = &r.fleet;
        ratios.push(m.constraint_ratio);
        iaes.push((m.iae.x + m.iae.y + m.iae.psi) / 3.0);
        match m.do_convergence_s {
            Some(t) => dos.push(t),
            None => do_failed += 1,
        }
        if let Some(t) = m.hgo_convergence_s {
            hgos.push(t);
        }
        late.push(l);
    }
    Ok(Point {
        factor,
        value,
        observer,
        late_share: mean(&late).unwrap_or(0.0),
        constraint_ratio: mean(&ratios).unwrap_or(f64::NAN),
        constraint_ratio_max: ratios.iter().copied().fold(0.0, f64::max),
        iae: mean(&iaes).unwrap_or(f64::NAN),
        do_convergence_s: mean(&dos),
        do_failed,
        hgo_convergence_s: mean(&hgos),
        seeds,
    })
}

/// `flotilla sweep`.
pub fn sweep(a: &SweepArgs) -> Result<()> {
    let cfg = a.o.resolve()?;
    let spots = parse_spots(&a.spot_checks)?;
    let leader_spots = if a.leader_link {
        crate::sweep_leader::parse_spots(&a.leader_spots)?
    } else {
        Vec::new()
    };
    let noise_levels = crate::sweep_noise::parse(&a.noise)?;
    let dir = a.o.out_dir("sweep")?;
    let ideal = inprocess::run(&cfg, None)?;
    let t_ix = ideal.fleet.t_ix_s;
    let mut points = Vec::new();
    let levels: Vec<f64> = a.uncertainties.iter().flatten().copied().collect();
    // Progress: one step per point and spot check, the uncertainty points as one; the
    // worst ratio is the worst seed's, the misses the spot checks' (the points run a
    // simulated timing model, which misses no deadline).
    let steps = a.drops.len() + 2 * a.delays.len() + a.stalls.len() + spots.len();
    let mut view = flotilla_runtime::progress::ProgressView::new(
        "sweep",
        (steps + usize::from(!levels.is_empty())) as u64,
        flotilla_runtime::progress::Unit::Steps,
        "ratio",
        true,
        true,
    );
    // Lines of the table, printed above the bar.
    macro_rules! outln {
        ($($a:tt)*) => { view.println(&format!($($a)*)) }
    }
    let mut misses = 0u64;
    let done = |view: &mut flotilla_runtime::progress::ProgressView, p: &Point| {
        let note = format!("{} {} {:?}", p.factor, p.value, p.observer);
        let k = view.position();
        view.update(k + 1, 0, p.constraint_ratio_max, &note);
    };
    for &d in &a.drops {
        let p = point(
            &cfg,
            "drop",
            d,
            ObserverInput::Applied,
            a.seeds,
            a.stall_every,
        )?;
        done(&mut view, &p);
        points.push(p);
    }
    for obs in [ObserverInput::Applied, ObserverInput::Computed] {
        for &d in &a.delays {
            // A constant delay has no randomness: one seed.
            let p = point(&cfg, "delay", d as f64, obs, 1, a.stall_every)?;
            done(&mut view, &p);
            points.push(p);
        }
    }
    for &s in &a.stalls {
        let p = point(
            &cfg,
            "stall",
            s as f64,
            ObserverInput::Applied,
            a.seeds,
            a.stall_every,
        )?;
        done(&mut view, &p);
        points.push(p);
    }
    if !levels.is_empty() {
        let u = crate::uncertainty::sweep_points(&cfg, &levels)?;
        let worst = u.iter().map(|p| p.constraint_ratio_max).fold(0.0, f64::max);
        let k = view.position();
        view.update(k + 1, 0, worst, "model uncertainty");
        points.extend(u);
    }
    let opt = |x: Option<f64>| {
        x.map(|v| format!("{v:.3}"))
            .unwrap_or_else(|| "never".into())
    };
    outln!("timing sweep, in-process with a simulated timing model: scenario {}, {} s at h = {} s, {} seeds (delays: 1)", cfg.scenario, cfg.duration, cfg.step, a.seeds);
    outln!(
        "ideal timing: ratio {:.4}, DO {} s, HGO {} s, t_ix {}",
        ideal.fleet.constraint_ratio,
        opt(ideal.fleet.do_convergence_s),
        opt(ideal.fleet.hgo_convergence_s),
        opt(t_ix)
    );
    outln!(
        "{:>6} {:>7} {:>9} {:>7} {:>9} {:>9} {:>9} {:>8} {:>9}",
        "factor",
        "value",
        "observer",
        "late %",
        "ratio",
        "ratio max",
        "IAE",
        "DO s",
        "DO fails"
    );
    for p in &points {
        outln!(
            "{:>6} {:>7} {:>9} {:>7.2} {:>9.4} {:>9.4} {:>9.5} {:>8} {:>6}/{}",
            p.factor,
            p.value,
            format!("{:?}", p.observer).to_lowercase(),
            p.late_share * 100.0,
            p.constraint_ratio,
            p.constraint_ratio_max,
            p.iae,
            opt(p.do_convergence_s),
            p.do_failed,
            p.seeds
        );
    }
    // Where things first break, per factor and observer.
    let mut firsts = Vec::new();
    for (factor, obs) in [
        ("drop", ObserverInput::Applied),
        ("delay", ObserverInput::Applied),
        ("delay", ObserverInput::Computed),
        ("stall", ObserverInput::Applied),
        ("uncertainty", ObserverInput::Applied),
    ] {
        let pts: Vec<&Point> = points
            .iter()
            .filter(|p| p.factor == factor && p.observer == obs)
            .collect();
        let barrier = pts
            .iter()
            .find(|p| p.constraint_ratio_max >= 1.0)
            .map(|p| p.value);
        let observer = pts
            .iter()
            .find(|p| p.do_failed * 2 > p.seeds)
            .map(|p| p.value);
        outln!("{factor:>6} ({:?} input): barrier first violated at {}, DO first fails (most seeds never converge) at {}", obs, barrier.map(|v| v.to_string()).unwrap_or("-".into()), observer.map(|v| v.to_string()).unwrap_or("-".into()));
        firsts.push(json!({"factor": factor, "observer": obs, "barrier_first_violated_at": barrier, "observer_first_fails_at": observer}));
    }
    let mut checks = Vec::new();
    if !spots.is_empty() {
        outln!(
            "spot checks in real time ({} s each, the factor injected into every controller's process; observer fed the applied command):",
            cfg.duration
        );
        outln!(
            "{:>6} {:>7} | {:>9} {:>8} {:>9} | {:>9} {:>9} {:>8} {:>9} {:>7} {:>9}",
            "factor",
            "value",
            "ratio",
            "DO s",
            "IAE",
            "ratio",
            "true rat.",
            "DO s",
            "IAE",
            "miss %",
            "failsafe"
        );
    }
    for &(factor, value) in &spots {
        let c = spot_check(&cfg, factor, value, a, &dir)?;
        misses += c.deadline_misses;
        let k = view.position();
        view.update(
            k + 1,
            misses,
            c.true_constraint_ratio,
            &format!("spot check {factor} {value} in real time"),
        );
        outln!(
            "{:>6} {:>7} | {:>9.4} {:>8} {:>9.5} | {:>9.4} {:>9.4} {:>8} {:>9.5} {:>7.3} {:>9}",
            factor,
            value,
            c.inprocess.constraint_ratio,
            opt(c.inprocess.do_convergence_s),
            c.inprocess.iae,
            c.constraint_ratio,
            c.true_constraint_ratio,
            opt(c.do_convergence_s),
            c.iae,
            c.miss_share * 100.0,
            c.failsafe_cycles
        );
        checks.push(c);
    }
    view.finish();
    if !spots.is_empty() {
        println!("(left: in-process with the simulated timing model; right: the real-time graph; run folders in {}/spot)", dir.display());
    }
    let noise = crate::sweep_noise::run(&cfg, &noise_levels, a.seeds, &dir)?;
    crate::sweep_noise::print(&noise);
    let mut doc = json!({"config_hash": cfg.hash(), "duration_s": cfg.duration, "t_ix_s": t_ix, "ideal": crate::sim::metrics_json(&ideal.fleet), "points": points, "first_failures": firsts, "spot_checks": checks, "noise": noise});
    if a.leader_link {
        let l = crate::sweep_leader::run(&cfg, a.seeds)?;
        crate::sweep_leader::print(&l);
        doc["leader_link"] = json!(l);
        let mut checks = Vec::new();
        for &(factor, value) in &leader_spots {
            checks.push(crate::sweep_leader::spot_check(
                &cfg, factor, value, a.seeds, &dir,
            )?);
        }
        crate::sweep_leader::print_spots(&checks);
        doc["leader_spots"] = json!(checks);
    }
    write_json(&dir.join("sweep.json"), &doc)?;
    if let Err(e) = plot(&dir.join("sweep.png"), &points, &checks, t_ix) {
        eprintln!("flotilla: warning: no sweep.png: {e:#}");
    }
    println!("wrote {}/sweep.json and sweep.png", dir.display());
    if !noise.is_empty() {
        println!("(sweep.json's `noise` holds the noise axis)");
    }
    Ok(())
}

fn plot(path: &Path, points: &[Point], spots: &[SpotCheck], t_ix: Option<f64>) -> Result<()> {
    anyhow::ensure!(crate::plots::font_ready(), "font not available");
    // The figures' own encoder (kept pixel buffer, fast Paeth-filtered PNG).
    crate::plots::kit::save_png(path, (1500, 1800), |root| {
        draw_sweep(root, points, spots, t_ix)
    })
}

/// Draws the sweep's panels into `root`.
fn draw_sweep(
    root: &crate::plots::kit::Area,
    points: &[Point],
    spots: &[SpotCheck],
    t_ix: Option<f64>,
) -> Result<()> {
    root.fill(&WHITE)?;
    let rows = root.split_evenly((4, 1));
    let panels = [
        ("drop", "dropped commands (probability)"),
        ("delay", "command delay (steps)"),
        ("stall", "stall length (steps)"),
    ];
    // One row per metric: what a point and a spot check give for it.
    let of_point = |metric: &str, p: &Point| match metric {
        "ratio" => Some(p.constraint_ratio_max),
        "do" => p.do_convergence_s,
        "hgo" => p.hgo_convergence_s,
        _ => Some(p.iae),
    };
    let of_spot = |metric: &str, c: &SpotCheck| match metric {
        "ratio" => Some(c.constraint_ratio),
        "do" => c.do_convergence_s,
        "hgo" => c.hgo_convergence_s,
        _ => Some(c.iae),
    };
    for (area, metric) in rows.iter().zip(["ratio", "do", "hgo", "iae"]) {
        let cols = area.split_evenly((1, 3));
        for ((factor, xlabel), a) in panels.iter().zip(cols.iter()) {
            let series: Vec<(ObserverInput, Vec<(f64, f64)>)> =
                [ObserverInput::Applied, ObserverInput::Computed]
                    .into_iter()
                    .map(|o| {
                        let v = points
                            .iter()
                            .filter(|p| p.factor == *factor && p.observer == o)
                            .filter_map(|p| of_point(metric, p).map(|y| (p.value, y)))
                            .filter(|p| p.1.is_finite())
                            .collect();
                        (o, v)
                    })
                    .filter(|(_, v): &(ObserverInput, Vec<(f64, f64)>)| !v.is_empty())
                    .collect();
            let rt: Vec<(f64, f64)> = spots
                .iter()
                .filter(|c| c.factor == *factor)
                .filter_map(|c| of_spot(metric, c).map(|y| (c.value, y)))
                .filter(|p| p.1.is_finite())
                .collect();
            let xmax = series
                .iter()
                .flat_map(|(_, v)| v.iter().map(|p| p.0))
                .chain(rt.iter().map(|p| p.0))
                .fold(1e-9, f64::max);
            let ymax = series
                .iter()
                .flat_map(|(_, v)| v.iter().map(|p| p.1))
                .chain(rt.iter().map(|p| p.1))
                .fold(
                    match metric {
                        "ratio" => 1.1,
                        "do" => t_ix.unwrap_or(1.0) * 1.2,
                        _ => 1e-9,
                    },
                    f64::max,
                );
            let (title, ydesc) = match metric {
                "ratio" => (format!("max |z|/bound vs {factor}"), "ratio"),
                "do" => (format!("DO convergence (s) vs {factor}"), "s"),
                "hgo" => (format!("HGO convergence (s) vs {factor}"), "s"),
                _ => (format!("IAE (mean of x, y, psi) vs {factor}"), "IAE"),
            };
            let mut chart = ChartBuilder::on(a)
                .caption(title, crate::plots::bold(20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..xmax * 1.05, 0.0..ymax * 1.05)?;
            chart
                .configure_mesh()
                .x_desc(*xlabel)
                .y_desc(ydesc)
                .label_style(crate::plots::font(14))
                .axis_desc_style(crate::plots::font(15))
                .draw()?;
            let limit = match metric {
                "ratio" => Some((1.0, "barrier (1.0)")),
                "do" => t_ix.map(|t| (t, "t_ix (DO bound, Lemma 3.3)")),
                _ => None,
            };
            if let Some((y, label)) = limit {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, y), (xmax * 1.05, y)],
                        BLACK.stroke_width(2),
                    ))?
                    .label(label)
                    .legend(|(x, y)| {
                        PathElement::new([(x, y), (x + 16, y)], BLACK.stroke_width(2))
                    });
            }
            for (o, v) in &series {
                let colour = if *o == ObserverInput::Applied {
                    BLUE
                } else {
                    RED
                };
                chart
                    .draw_series(LineSeries::new(v.clone(), colour.stroke_width(2)))?
                    .label(format!("observer fed the {:?} command", o).to_lowercase())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2))
                    });
                chart.draw_series(v.iter().map(|p| Circle::new(*p, 3, colour.filled())))?;
            }
            if !rt.is_empty() {
                let green = RGBColor(0, 140, 0);
                chart
                    .draw_series(rt.iter().map(|p| Cross::new(*p, 7, green.stroke_width(3))))?
                    .label("real-time spot check (applied command)")
                    .legend(move |(x, y)| Cross::new((x + 8, y), 5, green.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .label_font(crate::plots::font(13))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn spot_checks_parse_and_their_configuration_round_trips_through_toml() {
        let s = |v: &[&str]| parse_spots(&v.iter().map(|x| x.to_string()).collect::<Vec<_>>());
        assert_eq!(
            s(&["drop=0.4", "delay=24", "stall=200"]).unwrap(),
            vec![("drop", 0.4), ("delay", 24.0), ("stall", 200.0)]
        );
        assert!(s(&["none"]).unwrap().is_empty());
        for bad in ["drop", "wobble=1", "drop=2", "delay=1.5", "stall=x"] {
            let e = s(&[bad]).unwrap_err().to_string();
            assert!(e.contains("--spot-checks"), "{bad}: {e}");
        }
        let base = Config::paper();
        for (f, v) in [("drop", 0.3), ("delay", 12.0), ("stall", 50.0)] {
            let c = spot_config(&base, f, v, 1.0);
            let back = Config::parse(&toml::to_string(&c).unwrap(), "round trip").unwrap();
            assert_eq!(back, c, "{f}");
            assert!(c.inject.applies_to("controller.3"));
        }
        let c = spot_config(&base, "stall", 50.0, 0.5);
        assert_eq!(
            (c.inject.stall_cycles, c.inject.stall_prob),
            (50, base.step / 0.5)
        );
        assert_eq!(
            spot_config(&base, "delay", 12.0, 1.0)
                .inject
                .transport_delay_cycles,
            12
        );
    }
}
