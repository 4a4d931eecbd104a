//! The paper on the runtime's in-process executor (the oracle), and the timing model of
//! `flotilla sweep`, which is a variant of the graph: a link task between each controller
//! and the plant carries the drops and delays, and stalls freeze the controllers.

use std::path::Path;

use anyhow::{Context, Result};
use flotilla_runtime::app::run_inprocess;
use flotilla_runtime::exec::inject::Injection;
use flotilla_tasks::metrics::ControlMetrics;

use crate::config::{Config, Study};
use crate::paper::{env, Paper};
use crate::record::RecorderTask;

/// Result of a run.
pub struct RunResult {
    /// Per-vessel metrics.
    pub vessels: Vec<ControlMetrics>,
    /// Fleet aggregate.
    pub fleet: ControlMetrics,
    /// Wall-clock time of the loop (s).
    pub wall_s: f64,
    /// Steps run.
    pub steps: u64,
    /// The run's determinism fingerprint.
    pub output_digest: String,
    /// The `vessels` shape: each controller's staleness of the leader's broadcast.
    pub leader: Option<Vec<flotilla_tasks::shape::LeaderStaleness>>,
    /// trajectory.csv's numbers as written, when the run wrote the file: what the plots
    /// draw from without parsing it again ([`crate::plots::write_plots_with`]).
    pub trajectory: Option<crate::record_csv::Columns>,
}

/// What the disturbance observer integrates under a timing model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ObserverInput {
    /// The command the plant actually applied (the graph's design).
    Applied,
    /// The command its controller computed (what a naive design would feed it).
    Computed,
}

/// A simulated timing model between the controllers and the plant, for studies that
/// need many runs (`flotilla sweep`): independent dropped commands, a constant transport
/// delay, and stalls where a controller freezes for a burst of cycles.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TimingModel {
    /// Probability that a step's command never reaches the plant (it holds the previous).
    pub drop_prob: f64,
    /// Constant delay (steps) between a command's computation and its application.
    pub delay_steps: usize,
    /// Length of a stall (steps): the controller does not run, its output stays.
    pub stall_steps: u64,
    /// Mean time between stalls of one controller (s); stalls start at random steps.
    pub stall_every_s: f64,
    /// What the observers integrate.
    pub observer_input: ObserverInput,
    /// Seed of the random choices.
    pub seed: u64,
}

impl TimingModel {
    /// Ideal timing (what [`run`] uses).
    pub fn ideal() -> Self {
        Self {
            drop_prob: 0.0,
            delay_steps: 0,
            stall_steps: 0,
            stall_every_s: 1.0,
            observer_input: ObserverInput::Applied,
            seed: 1,
        }
    }

    fn is_ideal(&self) -> bool {
        self.drop_prob == 0.0
            && self.delay_steps == 0
            && self.stall_steps == 0
            && self.observer_input == ObserverInput::Applied
    }

    /// The graph variant and faults of this model.
    fn study(&self, h: f64) -> Study {
        let links = Injection {
            tasks: vec!["link.*".into()],
            drop_prob: self.drop_prob,
            transport_delay_cycles: self.delay_steps as u32,
            seed: self.seed,
            ..Injection::default()
        };
        let stalls = Injection {
            tasks: vec!["controller.*".into()],
            stall_prob: if self.stall_steps > 0 {
                h / self.stall_every_s
            } else {
                0.0
            },
            stall_cycles: self.stall_steps as u32,
            seed: self.seed ^ 0xA5A5,
            ..Injection::default()
        };
        Study {
            links: true,
            observer_computed: self.observer_input == ObserverInput::Computed,
            inject: vec![links, stalls],
            failsafe: false,
        }
    }
}

/// Runs the configuration in-process; writes `trajectory.csv` into `out` when given.
pub fn run(cfg: &Config, out: Option<&Path>) -> Result<RunResult> {
    run_with(cfg, out, &TimingModel::ideal()).map(|(r, _)| r)
}

/// Runs under a timing model; also returns the share of controller steps that did not
/// reach the plant on time (dropped or stalled).
pub fn run_with(cfg: &Config, out: Option<&Path>, tm: &TimingModel) -> Result<(RunResult, f64)> {
    let mut cfg = cfg.clone();
    // `[inject]` is the real-time executor's; in-process timing faults are a study's.
    cfg.inject.tasks.clear();
    if !tm.is_ideal() {
        cfg.study = tm.study(cfg.step);
    }
    let mut run = run_inprocess::<Paper>(&cfg, &env(out, None)).map_err(anyhow::Error::from)?;
    let trajectory = run
        .tasks
        .last_mut()
        .and_then(|t| t.as_any_mut().downcast_mut::<RecorderTask>())
        .and_then(RecorderTask::take_columns);
    let rec = run
        .tasks
        .last()
        .and_then(|t| t.as_any().downcast_ref::<RecorderTask>())
        .and_then(|r| r.result())
        .context("the recorder reported nothing")?;
    if let Some(e) = &rec.error {
        anyhow::bail!("{e}");
    }
    let g = &run.graph;
    let (mut late, mut total) = (0u64, 0u64);
    for (i, t) in g.spec.tasks.iter().enumerate() {
        if t.kind == "controller" {
            total += g.ticks(cfg.duration).div_ceil(g.period_ticks[i]);
        }
        if t.kind == "controller" || t.kind == "link" {
            late += run.outcome.injected[i];
        }
    }
    Ok((
        RunResult {
            vessels: rec.vessels.clone(),
            fleet: rec.fleet.clone(),
            wall_s: run.outcome.wall_s,
            steps: run.outcome.ticks,
            output_digest: run.outcome.output_digest.clone(),
            leader: leader_staleness(&run.tasks),
            trajectory,
        },
        late as f64 / total.max(1) as f64,
    ))
}

/// The controllers' staleness of the leader's broadcast, in graph order (`None`: the
/// paper's graph, whose controllers compute the leader's state from time).
fn leader_staleness(
    tasks: &[Box<dyn flotilla_runtime::task::AnyTask>],
) -> Option<Vec<flotilla_tasks::shape::LeaderStaleness>> {
    use flotilla_tasks::shape::VesselControllerTask;
    let v: Vec<_> = tasks
        .iter()
        .filter_map(|t| t.as_any().downcast_ref::<VesselControllerTask>())
        .map(|c| c.staleness().clone())
        .collect();
    (!v.is_empty()).then_some(v)
}

/// Median execution time (ns) of one step of each kind — plant, sensor, one observer, one
/// controller — over `steps` in-process steps of this configuration: what a cycle must at
/// least fit before a real-time launch is worth starting.
pub fn measure_step_ns(cfg: &Config, steps: u64) -> Result<[u64; 4]> {
    let (graph, mut tasks) = flotilla_runtime::app::build::<Paper>(cfg, &env(None, None))
        .map_err(anyhow::Error::from)?;
    let med = flotilla_runtime::exec::inprocess::measure_step_ns(&graph, &mut tasks, steps);
    let of = |kind: &str| {
        graph
            .spec
            .tasks
            .iter()
            .zip(&med)
            .find(|(t, _)| t.kind == kind)
            .map_or(0, |(_, m)| *m)
    };
    Ok([of("plant"), of("sensor"), of("observer"), of("controller")])
}
