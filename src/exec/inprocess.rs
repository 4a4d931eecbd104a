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

/// Runs the configuration in-process; writes `trajectory.csv` into `out` when given.
pub fn run(cfg: &Config, out: Option<&Path>) -> Result<RunResult> {
    let setup = cfg.setup();
    let n = setup.n();
    let h = setup.step;
    let mut plant = PlantTask::new(&setup);
    let mut sensor = SensorTask::new(&setup);
    let mut observers: Vec<ObserverTask> = (0..n).map(|i| ObserverTask::new(&setup, i)).collect();
    let mut controllers: Vec<ControllerTask> =
        (0..n).map(|i| ControllerTask::new(&setup, i)).collect();
    let mut pb = Box::<PlantBlock>::default();
    let mut sb = Box::<SensorBlock>::default();
    let mut db = vec![DisturbanceBlock::default(); n];
    let mut cb = vec![CommandBlock::default(); n];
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
    Ok(RunResult {
        vessels,
        fleet,
        wall_s,
        steps,
    })
}
