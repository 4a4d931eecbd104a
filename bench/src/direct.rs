//! A floor for the in-process executor: the paper's own tasks, stepped by a loop written
//! by hand for the paper's graph (typed blocks, each task's `Task::step` called directly:
//! no type erasure, no slots refreshed from publication counts), with or without the
//! determinism digest that every executor computes (fed by hand, typed and inlined).
//! `flotilla-bench inprocess` alternates it with the generic executor in one run, so that
//! the generic loop's cost is a ratio on the same task code, whatever the tasks have
//! gained since: against the loop without the digest (the loop and the digest feature
//! together) and with it (the loop alone, doing the same work). It is a benchmark's reference, not an executor: it knows the paper's
//! graph (plant, sensor, N observers, N controllers, recorder, period 1 tick, the plant's
//! commands on delay edges) and refuses any other.

use std::time::Instant;

use anyhow::{bail, Context, Result};
use flotilla::config::Config;
use flotilla::paper::Paper;
use flotilla::record::RecorderTask;
use flotilla_ipc_types::{CommandBlock, DisturbanceBlock, PlantBlock, SensorBlock};
use flotilla_runtime::app::{build, BuildEnv};
use flotilla_runtime::block::{combine, Digest, Message, Tick};
use flotilla_runtime::task::{AnyTask, Clock, Inputs, Slot, StepContext, Task};
use flotilla_tasks::metrics::ControlMetrics;
use flotilla_tasks::roles::{ControllerTask, ObserverTask, PlantProcess, SensorTask};

/// What a direct run gives: the loop's wall time and the recorder's fleet metrics (to
/// check that it computed what the generic executor computes).
pub struct DirectRun {
    /// Wall-clock time of the loop alone (s), as `Outcome::wall_s`.
    pub wall_s: f64,
    /// The recorder's fleet metrics.
    pub fleet: ControlMetrics,
    /// The run's `output_digest`, when the loop computed it.
    pub output_digest: Option<String>,
}

/// Task `t` as its concrete type.
fn concrete<'a, T: 'static>(t: Option<&'a mut Box<dyn AnyTask>>, what: &str) -> Result<&'a mut T> {
    t.and_then(|t| t.as_any_mut().downcast_mut::<T>())
        .with_context(|| {
            format!("the paper's graph has no {what} where the direct loop expects one")
        })
}

/// Stamps a published block as the executors do (sequence, tick, source; no clock), and
/// feeds it into its task's digest when the run keeps digests.
#[inline(always)]
fn stamp<M: Message>(b: &mut M, seq: u64, tick: u64, source: u32, d: Option<&mut Digest>) {
    let h = b.header_mut();
    h.seq = seq;
    h.step = tick;
    h.source = source;
    h.publish_ns = 0;
    h.sample_ns = 0;
    if let Some(d) = d {
        b.digest(d);
    }
}

/// The slot vector emptied, its allocation kept, for slots of another lifetime (no
/// allocation in the loop).
fn recycle<'b>(mut v: Vec<Slot<'_>>) -> Vec<Slot<'b>> {
    v.clear();
    v.into_iter()
        .map(|_| -> Slot<'b> { unreachable!() })
        .collect()
}

/// Runs `cfg` (the paper's graph, without study options) with the hand-written loop;
/// `digest`: with the determinism digest of every published block, as the executors.
pub fn run(cfg: &Config, digest: bool) -> Result<DirectRun> {
    if cfg.study.links || cfg.study.observer_computed {
        bail!("the direct loop runs the paper's plain graph only (no [study] links or computed-command observers)");
    }
    let (graph, mut tasks) = build::<Paper>(
        cfg,
        &BuildEnv {
            out: None,
            mode: None,
        },
    )?;
    let n = cfg.vessels.len();
    let one_tick =
        (0..graph.len()).all(|i| graph.spec.tasks[i].drain || graph.period_ticks[i] == 1);
    if tasks.len() != 2 * n + 3 || !one_tick {
        bail!("the direct loop expects 2N + 3 tasks, every one but the recorder (a drain task: it steps at every tick with new samples) at one tick");
    }
    for t in tasks.iter_mut() {
        t.on_start();
    }
    // The tasks in the order of `Paper::graph`: plant, sensor, observers, controllers,
    // recorder, each borrowed once from the list.
    let mut it = tasks.iter_mut();
    let plant = concrete::<PlantProcess>(it.next(), "plant")?;
    let sensor = concrete::<SensorTask>(it.next(), "sensor")?;
    let mut obs = Vec::with_capacity(n);
    for _ in 0..n {
        obs.push(concrete::<ObserverTask>(it.next(), "observer")?);
    }
    let mut ctl = Vec::with_capacity(n);
    for _ in 0..n {
        ctl.push(concrete::<ControllerTask>(it.next(), "controller")?);
    }
    let rec = concrete::<RecorderTask>(it.next(), "recorder")?;
    let mut plant_b = PlantBlock::default();
    let mut sensor_b = SensorBlock::default();
    let mut dist_b = vec![DisturbanceBlock::default(); n];
    let mut cmd_b = vec![CommandBlock::default(); n];
    let mut tick_b = Tick::default();
    let mut store: Vec<Slot<'static>> = Vec::with_capacity(2 * n + 2);
    let tick_s = graph.tick_s();
    let ticks = graph.ticks(cfg.duration);
    // One digest per task, in graph order (plant, sensor, observers, controllers,
    // recorder), as the executors keep them.
    let mut digests: Vec<Digest> = (0..2 * n + 3).map(|_| Digest::new()).collect();
    let (d_plant, rest) = digests.split_first_mut().expect("2N + 3 digests");
    let (d_sensor, rest) = rest.split_first_mut().expect("2N + 3 digests");
    let (d_obs, rest) = rest.split_at_mut(n);
    let (d_ctl, d_rec) = rest.split_at_mut(n);
    let d_rec = &mut d_rec[0];
    let start = Instant::now();
    for tick in 0..ticks {
        let ctx = StepContext {
            tick,
            k: tick,
            t: tick as f64 * tick_s,
            period_s: tick_s,
            clock: Clock::Logical,
        };
        // The plant reads every command of the previous tick (delay edges: absent at 0).
        let mut cmds = recycle(std::mem::take(&mut store));
        cmds.extend(
            cmd_b
                .iter()
                .map(|c| Slot::new((tick > 0).then_some(c), tick > 0)),
        );
        Task::step(plant, &ctx, &Inputs::new(&cmds), &mut plant_b);
        store = recycle(cmds);
        stamp(&mut plant_b, tick, tick, 0, digest.then_some(&mut *d_plant));
        Task::step(
            sensor,
            &ctx,
            &Inputs::new(&[Slot::new(Some(&plant_b), true)]),
            &mut sensor_b,
        );
        stamp(
            &mut sensor_b,
            tick,
            tick,
            1,
            digest.then_some(&mut *d_sensor),
        );
        for i in 0..n {
            let ins = [
                Slot::new(Some(&sensor_b), true),
                Slot::new(Some(&plant_b), true),
            ];
            Task::step(&mut *obs[i], &ctx, &Inputs::new(&ins), &mut dist_b[i]);
            let d = digest.then_some(&mut d_obs[i]);
            stamp(&mut dist_b[i], tick, tick, (2 + i) as u32, d);
        }
        for i in 0..n {
            let ins = [
                Slot::new(Some(&sensor_b), true),
                Slot::new(Some(&dist_b[i]), true),
            ];
            Task::step(&mut *ctl[i], &ctx, &Inputs::new(&ins), &mut cmd_b[i]);
            let d = digest.then_some(&mut d_ctl[i]);
            stamp(&mut cmd_b[i], tick, tick, (2 + n + i) as u32, d);
        }
        let mut r = recycle(std::mem::take(&mut store));
        r.push(Slot::new(Some(&plant_b), true));
        r.push(Slot::new(Some(&sensor_b), true));
        r.extend(dist_b.iter().map(|d| Slot::new(Some(d), true)));
        r.extend(cmd_b.iter().map(|c| Slot::new(Some(c), true)));
        Task::step(rec, &ctx, &Inputs::new(&r), &mut tick_b);
        stamp(
            &mut tick_b,
            tick,
            tick,
            (2 * n + 2) as u32,
            digest.then_some(&mut *d_rec),
        );
        store = recycle(r);
    }
    let wall_s = start.elapsed().as_secs_f64();
    for t in tasks.iter_mut() {
        t.on_stop();
    }
    let rec = tasks[2 * n + 2]
        .as_any()
        .downcast_ref::<RecorderTask>()
        .and_then(|r| r.result())
        .context("the recorder reported nothing")?;
    let output_digest = digest.then(|| {
        let per_task: Vec<u64> = digests.iter().map(|d| d.finish()).collect();
        combine(&per_task)
    });
    Ok(DirectRun {
        wall_s,
        fleet: rec.fleet.clone(),
        output_digest,
    })
}
