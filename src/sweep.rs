//! `flotilla sweep`: how much timing trouble the finite-time observers and the constrained
//! formation take. One factor at a time (dropped commands, a constant command delay,
//! controller stalls), each over several seeds, run in-process with the simulated timing
//! model of [`crate::exec::inprocess::TimingModel`]; the observer fed the applied command
//! beside one fed the computed command.

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;
use serde_json::json;

use crate::exec::inprocess::{self, ObserverInput, TimingModel};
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
}

/// One point of the sweep, averaged over seeds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Point {
    /// `drop`, `delay` or `stall`.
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
    let dir = a.o.out_dir("sweep")?;
    let ideal = inprocess::run(&cfg, None)?;
    let t_ix = ideal.fleet.t_ix_s;
    let mut points = Vec::new();
    for &d in &a.drops {
        points.push(point(
            &cfg,
            "drop",
            d,
            ObserverInput::Applied,
            a.seeds,
            a.stall_every,
        )?);
    }
    for obs in [ObserverInput::Applied, ObserverInput::Computed] {
        for &d in &a.delays {
            // A constant delay has no randomness: one seed.
            points.push(point(&cfg, "delay", d as f64, obs, 1, a.stall_every)?);
        }
    }
    for &s in &a.stalls {
        points.push(point(
            &cfg,
            "stall",
            s as f64,
            ObserverInput::Applied,
            a.seeds,
            a.stall_every,
        )?);
    }
    let opt = |x: Option<f64>| {
        x.map(|v| format!("{v:.3}"))
            .unwrap_or_else(|| "never".into())
    };
    println!("timing sweep, in-process with a simulated timing model: scenario {}, {} s at h = {} s, {} seeds (delays: 1)", cfg.scenario, cfg.duration, cfg.step, a.seeds);
    println!(
        "ideal timing: ratio {:.4}, DO {} s, HGO {} s, t_ix {}",
        ideal.fleet.constraint_ratio,
        opt(ideal.fleet.do_convergence_s),
        opt(ideal.fleet.hgo_convergence_s),
        opt(t_ix)
    );
    println!(
        "{:>6} {:>7} {:>9} {:>7} {:>9} {:>9} {:>9} {:>8} {:>9}",
        "factor", "value", "observer", "late %", "ratio", "ratio max", "IAE", "DO s", "DO fails"
    );
    for p in &points {
        println!(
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
        println!("{factor:>6} ({:?} input): barrier first violated at {}, DO first fails (most seeds never converge) at {}", obs, barrier.map(|v| v.to_string()).unwrap_or("-".into()), observer.map(|v| v.to_string()).unwrap_or("-".into()));
        firsts.push(json!({"factor": factor, "observer": obs, "barrier_first_violated_at": barrier, "observer_first_fails_at": observer}));
    }
    write_json(
        &dir.join("sweep.json"),
        &json!({"config_hash": cfg.hash(), "duration_s": cfg.duration, "t_ix_s": t_ix, "ideal": crate::sim::metrics_json(&ideal.fleet), "points": points, "first_failures": firsts}),
    )?;
    if let Err(e) = plot(&dir.join("sweep.png"), &points, t_ix) {
        eprintln!("flotilla: warning: no sweep.png: {e:#}");
    }
    println!("wrote {}/sweep.json and sweep.png", dir.display());
    Ok(())
}

fn plot(path: &Path, points: &[Point], t_ix: Option<f64>) -> Result<()> {
    anyhow::ensure!(crate::plots::font_ready(), "font not available");
    let root = BitMapBackend::new(path, (1500, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(450);
    let panels = [
        ("drop", "dropped commands (probability)"),
        ("delay", "command delay (steps)"),
        ("stall", "stall length (steps)"),
    ];
    for (area, metric) in [(top, "ratio"), (bottom, "do")] {
        let cols = area.split_evenly((1, 3));
        for ((factor, xlabel), a) in panels.iter().zip(cols.iter()) {
            let series: Vec<(ObserverInput, Vec<(f64, f64)>)> =
                [ObserverInput::Applied, ObserverInput::Computed]
                    .into_iter()
                    .map(|o| {
                        let v = points
                            .iter()
                            .filter(|p| p.factor == *factor && p.observer == o)
                            .filter_map(|p| {
                                if metric == "ratio" {
                                    Some((p.value, p.constraint_ratio_max))
                                } else {
                                    p.do_convergence_s.map(|t| (p.value, t))
                                }
                            })
                            .collect();
                        (o, v)
                    })
                    .filter(|(_, v): &(ObserverInput, Vec<(f64, f64)>)| !v.is_empty())
                    .collect();
            let xmax = series
                .iter()
                .flat_map(|(_, v)| v.iter().map(|p| p.0))
                .fold(1e-9, f64::max);
            let ymax = series.iter().flat_map(|(_, v)| v.iter().map(|p| p.1)).fold(
                if metric == "ratio" {
                    1.1
                } else {
                    t_ix.unwrap_or(1.0) * 1.2
                },
                f64::max,
            );
            let title = if metric == "ratio" {
                format!("max |z|/bound vs {factor}")
            } else {
                format!("DO convergence (s) vs {factor}")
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
                .y_desc(if metric == "ratio" { "ratio" } else { "s" })
                .label_style(crate::plots::font(14))
                .axis_desc_style(crate::plots::font(15))
                .draw()?;
            let limit = if metric == "ratio" {
                Some((1.0, "barrier (1.0)"))
            } else {
                t_ix.map(|t| (t, "t_ix"))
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
            chart
                .configure_series_labels()
                .label_font(crate::plots::font(13))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
    }
    root.present()?;
    Ok(())
}
