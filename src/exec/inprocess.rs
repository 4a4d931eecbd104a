//! The in-process executor: every role in one loop, in the graph's data-flow order, at
//! logical time. It is the oracle the lockstep run must equal bit for bit.
//!
//! Step k (t_k = k h): plant block P_k -> sensor S_k -> observers D_k,i (S_k, applied
//! command of step k-1) -> controllers C_k,i (S_k, D_k,i) -> plant advances to t_{k+1}
//! holding C_k,i.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use flotilla_ipc_types::{CommandBlock, DisturbanceBlock, PlantBlock, SensorBlock};
use flotilla_tasks::metrics::ControlMetrics;
use flotilla_tasks::roles::{ControllerTask, ObserverTask, PlantTask, SensorTask};

use crate::config::Config;
use crate::record::Recorder;

/// Every role of the graph and the blocks between them, as one process holds them.
struct Roles {
    plant: PlantTask,
    sensor: SensorTask,
    observers: Vec<ObserverTask>,
    controllers: Vec<ControllerTask>,
    pb: Box<PlantBlock>,
    sb: Box<SensorBlock>,
    db: Vec<DisturbanceBlock>,
    cb: Vec<CommandBlock>,
}

impl Roles {
    fn new(setup: &flotilla_tasks::roles::Setup) -> Self {
        let n = setup.n();
        Self {
            plant: PlantTask::new(setup),
            sensor: SensorTask::new(setup),
            observers: (0..n).map(|i| ObserverTask::new(setup, i)).collect(),
            controllers: (0..n).map(|i| ControllerTask::new(setup, i)).collect(),
            pb: Box::default(),
            sb: Box::default(),
            db: vec![DisturbanceBlock::default(); n],
            cb: vec![CommandBlock::default(); n],
        }
    }
}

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
}

/// Runs the configuration in-process; writes `trajectory.csv` into `out` when given.
pub fn run(cfg: &Config, out: Option<&Path>) -> Result<RunResult> {
    run_with(cfg, out, &TimingModel::ideal()).map(|(r, _)| r)
}

/// Runs under a timing model; also returns the share of controller steps that did not
/// reach the plant on time (dropped or stalled).
pub fn run_with(cfg: &Config, out: Option<&Path>, tm: &TimingModel) -> Result<(RunResult, f64)> {
    if !tm.is_ideal() {
        return run_timed(cfg, out, tm);
    }
    let setup = cfg.setup();
    let h = setup.step;
    let Roles {
        mut plant,
        mut sensor,
        mut observers,
        mut controllers,
        mut pb,
        mut sb,
        mut db,
        mut cb,
    } = Roles::new(&setup);
    let mut rec = Recorder::new(cfg, out, cfg.record_every)?;
    let steps = cfg.steps();
    let start = Instant::now();
    for k in 0..steps {
        plant.publish(k, &mut pb);
        sensor.step(&pb, h, &mut sb);
        for (o, d) in observers.iter_mut().zip(db.iter_mut()) {
            o.step(&sb, &pb, h, d);
        }
        for (i, (c, d)) in controllers.iter_mut().zip(&db).enumerate() {
            c.step(&sb, d, h, &mut cb[i]);
            plant.set_command(i, &cb[i].tau);
        }
        rec.record(k, h, &pb, &sb, &db, &cb)?;
        plant.advance_logical(k, h);
    }
    let wall_s = start.elapsed().as_secs_f64();
    let (vessels, fleet) = rec.finish()?;
    Ok((
        RunResult {
            vessels,
            fleet,
            wall_s,
            steps,
        },
        0.0,
    ))
}

/// The in-process loop with a timing model between controllers and plant.
fn run_timed(cfg: &Config, out: Option<&Path>, tm: &TimingModel) -> Result<(RunResult, f64)> {
    let setup = cfg.setup();
    let n = setup.n();
    let h = setup.step;
    let Roles {
        mut plant,
        mut sensor,
        mut observers,
        mut controllers,
        mut pb,
        mut sb,
        mut db,
        mut cb,
    } = Roles::new(&setup);
    let mut ob = Box::<PlantBlock>::default();
    let mut computed_prev = vec![[0.0f64; 3]; n];
    // Commands in flight: a queue of delay_steps + 1 per vessel.
    let mut queue = vec![std::collections::VecDeque::with_capacity(tm.delay_steps + 1); n];
    let mut stalled_until = vec![0u64; n];
    let mut rng = flotilla_tasks::math::SplitMix64(tm.seed);
    let p_stall = if tm.stall_steps > 0 {
        h / tm.stall_every_s
    } else {
        0.0
    };
    let (mut late, mut total) = (0u64, 0u64);
    let mut rec = Recorder::new(cfg, out, cfg.record_every)?;
    let steps = cfg.steps();
    let start = Instant::now();
    for k in 0..steps {
        plant.publish(k, &mut pb);
        sensor.step(&pb, h, &mut sb);
        if tm.observer_input == ObserverInput::Computed {
            *ob = *pb;
            for (v, c) in ob.vessels.iter_mut().zip(&computed_prev) {
                v.tau_applied = *c;
            }
        }
        let plant_for_obs: &PlantBlock = if tm.observer_input == ObserverInput::Computed {
            &ob
        } else {
            &pb
        };
        for (o, d) in observers.iter_mut().zip(db.iter_mut()) {
            o.step(&sb, plant_for_obs, h, d);
        }
        for (i, (c, d)) in controllers.iter_mut().zip(&db).enumerate() {
            total += 1;
            if k < stalled_until[i] {
                late += 1;
                continue; // frozen: its last output stays, nothing new reaches the plant
            }
            if p_stall > 0.0 && rng.unit() < p_stall {
                stalled_until[i] = k + tm.stall_steps;
                late += 1;
                continue;
            }
            c.step(&sb, d, h, &mut cb[i]);
            computed_prev[i] = cb[i].tau;
            queue[i].push_back(cb[i].tau);
            if queue[i].len() > tm.delay_steps {
                let tau = queue[i].pop_front().expect("non-empty");
                if tm.drop_prob > 0.0 && rng.unit() < tm.drop_prob {
                    late += 1;
                } else {
                    plant.set_command(i, &tau);
                }
            }
        }
        rec.record(k, h, &pb, &sb, &db, &cb)?;
        plant.advance_logical(k, h);
    }
    let wall_s = start.elapsed().as_secs_f64();
    let (vessels, fleet) = rec.finish()?;
    Ok((
        RunResult {
            vessels,
            fleet,
            wall_s,
            steps,
        },
        late as f64 / total.max(1) as f64,
    ))
}

/// Median execution time (ns) of one step of each role — plant, sensor, one observer, one
/// controller — over `steps` in-process steps of this configuration: what a cycle must at
/// least fit before a real-time launch is worth starting.
pub fn measure_step_ns(cfg: &Config, steps: u64) -> [u64; 4] {
    let setup = cfg.setup();
    let n = setup.n();
    let h = setup.step;
    let Roles {
        mut plant,
        mut sensor,
        mut observers,
        mut controllers,
        mut pb,
        mut sb,
        mut db,
        mut cb,
    } = Roles::new(&setup);
    let mut times: [Vec<u64>; 4] = Default::default();
    let now = || Instant::now();
    for k in 0..steps {
        let t0 = now();
        plant.publish(k, &mut pb);
        let t1 = now();
        sensor.step(&pb, h, &mut sb);
        let t2 = now();
        for (o, d) in observers.iter_mut().zip(db.iter_mut()) {
            o.step(&sb, &pb, h, d);
        }
        let t3 = now();
        for (i, (c, d)) in controllers.iter_mut().zip(&db).enumerate() {
            c.step(&sb, d, h, &mut cb[i]);
            plant.set_command(i, &cb[i].tau);
        }
        let t4 = now();
        plant.advance_logical(k, h);
        let t5 = now();
        times[0].push(((t1 - t0) + (t5 - t4)).as_nanos() as u64);
        times[1].push((t2 - t1).as_nanos() as u64);
        times[2].push((t3 - t2).as_nanos() as u64 / n as u64);
        times[3].push((t4 - t3).as_nanos() as u64 / n as u64);
    }
    times.map(|mut v| {
        v.sort_unstable();
        v.get(v.len() / 2).copied().unwrap_or(0)
    })
}
