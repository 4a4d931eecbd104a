//! Recording a run: `trajectory.csv` rows at full round-trip precision and the online
//! control metrics, fed the same blocks by every executor.

use std::path::Path;

use anyhow::Result;
use flotilla_ipc_types::{CommandBlock, DisturbanceBlock, PlantBlock, SensorBlock};
use flotilla_tasks::controller::BoundsAt;
use flotilla_tasks::metrics::{aggregate, Accumulator, ControlMetrics, Sample};
use flotilla_tasks::tsmdo::finite_time_bound;
use flotilla_tasks::vessel::VesselModel;
use flotilla_tasks::V3;

use crate::config::Config;

/// Column names of trajectory.csv, in order.
pub const CSV_HEADER: &str = "t,vessel,x,y,psi,u,v,r,x_d,y_d,psi_d,z_x,z_y,z_psi,lo_x,hi_x,lo_y,hi_y,lo_psi,hi_psi,tau_u,tau_v,tau_r,taud_u,taud_v,taud_r,taud_hat_u,taud_hat_v,taud_hat_r,u_hat,v_hat,r_hat,theta_u,theta_v,theta_r";

use crate::record_csv::{Columns, CsvSink, Row};

/// Recorded steps between two flushes of trajectory.csv to the file (1 s at the
/// paper's 1-ms step): what a run killed at any moment loses at most.
pub const FLUSH_EVERY_STEPS: u64 = 1000;

/// Accumulates metrics and streams rows to trajectory.csv. In the process graph it runs
/// in the recorder, a drain task off the real-time path, so its I/O delays no task.
pub struct Recorder {
    every: u64,
    /// trajectory.csv's writer thread (`crate::record_csv`).
    csv: Option<CsvSink>,
    /// Steps recorded since the last flush.
    unflushed: u64,
    accs: Vec<Accumulator>,
    t_ix: Vec<Option<f64>>,
    /// t_ix is computed from the first recorded step.
    t_ix_done: bool,
    cfg: Config,
    model: VesselModel,
    /// Time each vessel's commands spent at `tau_max`, per axis (s).
    saturated: Vec<V3>,
    /// Events and the true error (issue 15).
    ev: crate::record_events::Events,
    /// `record.mcap` and the live view (`[record]`), fed the same rows.
    mcap: Option<crate::record_mcap::PaperMcap>,
    /// The step's rows, one per vessel (reused).
    rows: Vec<crate::record_mcap::RowValues>,
    /// The step's publish times (reused).
    stamps: crate::record_mcap::Stamps,
}

/// Where the recorder's MCAP goes: the file (`dir/record.mcap` when `[record] mcap`),
/// and the live view's address.
#[derive(Debug, Clone, Default)]
pub struct McapOut {
    /// Write `record.mcap` into the run folder.
    pub file: bool,
    /// Serve the live view on this address.
    pub live: Option<String>,
}

fn v3(a: &[f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

impl Recorder {
    /// A streaming recorder; rows go to `dir/trajectory.csv` when `dir` is given.
    pub fn new(cfg: &Config, dir: Option<&Path>, every: u64) -> Result<Self> {
        Self::with_mcap(cfg, dir, every, &McapOut::default(), false)
    }

    /// [`Recorder::new`], also writing `record.mcap` into `dir` and serving the live view
    /// as `out` asks; `keep` keeps trajectory.csv's numbers in memory too, for
    /// [`Recorder::finish`] to return (the plots of an in-process run).
    pub fn with_mcap(
        cfg: &Config,
        dir: Option<&Path>,
        every: u64,
        out: &McapOut,
        keep: bool,
    ) -> Result<Self> {
        let n = cfg.vessels.len();
        let mut sinks = flotilla_runtime::mcap_sink::Sinks {
            file_every: cfg.mcap_every(),
            live_every: cfg.live_every(),
            ..Default::default()
        };
        if let (true, Some(d)) = (out.file, dir) {
            sinks.file = Some(flotilla_runtime::mcap_sink::McapSink::create(
                &d.join(flotilla_runtime::mcap_sink::FILE_NAME),
            )?);
        }
        if let Some(a) = &out.live {
            let l = flotilla_runtime::mcap_sink::LiveSink::start(a, "flotilla")?;
            println!(
                "flotilla: live view on ws://{}:{} (Foxglove: Open connection, Foxglove WebSocket)",
                a.rsplit_once(':').map_or("127.0.0.1", |h| h.0),
                l.port
            );
            sinks.live = Some(l);
        }
        let mcap = if sinks.file.is_some() || sinks.live.is_some() {
            Some(crate::record_mcap::PaperMcap::new(
                sinks,
                n,
                cfg.step,
                crate::record_mcap::unix_now_ns(),
            )?)
        } else {
            None
        };
        let csv = match dir {
            Some(d) => {
                let path = d.join("trajectory.csv");
                // A chunk holds the rows between two flushes.
                let rows = FLUSH_EVERY_STEPS as usize * n;
                Some(CsvSink::create(&path, CSV_HEADER, rows, keep)?)
            }
            None => None,
        };
        Ok(Self {
            every: every.max(1),
            csv,
            unflushed: 0,
            accs: (0..cfg.vessels.len())
                .map(|_| Accumulator::new(&crate::record_events::resolved_metrics(cfg)))
                .collect(),
            t_ix: vec![None; cfg.vessels.len()],
            t_ix_done: false,
            model: VesselModel::new(&cfg.vessel),
            saturated: vec![V3::zeros(); cfg.vessels.len()],
            ev: crate::record_events::Events::new(cfg),
            cfg: cfg.clone(),
            mcap,
            rows: vec![[0.0; 33]; n],
            stamps: crate::record_mcap::Stamps {
                plant: 0,
                sensor: 0,
                dist: vec![0; n],
                cmd: vec![0; n],
            },
        })
    }

    /// Records logical step `k`: the plant state at t_k, the sensor block and estimates
    /// computed from it, and the commands applied over [t_k, t_k + dt).
    pub fn record<'b>(
        &mut self,
        k: u64,
        dt: f64,
        plant: &PlantBlock,
        sensor: Measured<'_, 'b>,
        dist: impl Fn(usize) -> &'b DisturbanceBlock,
        cmds: impl Fn(usize) -> &'b CommandBlock,
    ) -> Result<()> {
        let t = plant.header.t;
        if !self.t_ix_done {
            for i in 0..self.accs.len() {
                if self.t_ix[i].is_none() {
                    // t_ix from the initial estimation error carried by the linear gain
                    // (docs): the estimate starts at 0 (Xi(0) = 0), so e_d(0) = -tau_d(0)
                    // in every executor, whatever time the first recorded step has.
                    let k1 = V3::from(self.cfg.observer.k1);
                    let td0 = flotilla_tasks::disturbance::Disturbance::new(&self.cfg.disturbance)
                        .at(0.0);
                    let xi0 = (-td0).component_div(&k1);
                    self.t_ix[i] = finite_time_bound(&self.cfg.observer, &self.model, &xi0);
                }
            }
        }
        self.ev.before_step(t, plant, &mut self.accs);
        // Whether this step's rows are written (once per step, not per vessel).
        let write = k.is_multiple_of(self.every) && self.csv.is_some();
        let to_mcap = self.mcap.as_ref().is_some_and(|m| m.wants(k));
        if to_mcap {
            self.stamps.plant = plant.header.publish_ns;
            self.stamps.sensor = sensor.publish_ns();
        }
        for i in 0..self.accs.len() {
            let p = &plant.vessels[i];
            let c = cmds(i);
            let s = sensor.vessel(i);
            let d = dist(i);
            let bounds = BoundsAt {
                lo: v3(&c.lo),
                hi: v3(&c.hi),
                dlo: V3::zeros(),
                dhi: V3::zeros(),
            };
            let (z, nu, nu_hat, td, tdh) = (
                v3(&c.z),
                v3(&p.nu),
                v3(&s.nu_hat),
                v3(&p.tau_d),
                v3(&d.tau_d_hat),
            );
            let sample = Sample {
                t,
                dt,
                z: &z,
                bounds: &bounds,
                nu: &nu,
                nu_hat: &nu_hat,
                tau_d: &td,
                tau_d_hat: &tdh,
            };
            for j in 0..3 {
                if c.tau[j].abs() >= self.cfg.controller.tau_max[j] {
                    self.saturated[i][j] += dt;
                }
            }
            if finite_sample(&z, &bounds)
                && flotilla_tasks::math::finite3(&nu)
                && p.eta.iter().all(|x| x.is_finite())
            {
                self.accs[i].push(&sample);
                self.ev.push_true(i, p, &mut self.accs[i]);
            } else {
                self.push_nonfinite(i, t, p, &sample);
            }
            if write || to_mcap {
                let row = &mut self.rows[i];
                let mut n = 0;
                let mut put = |a: &[f64; 3]| {
                    row[n..n + 3].copy_from_slice(a);
                    n += 3;
                };
                for a in [&p.eta, &p.nu, &c.eta_d, &c.z] {
                    put(a);
                }
                for j in 0..3 {
                    row[n] = c.lo[j];
                    row[n + 1] = c.hi[j];
                    n += 2;
                }
                let mut put = |a: &[f64; 3]| {
                    row[n..n + 3].copy_from_slice(a);
                    n += 3;
                };
                for a in [&c.tau, &p.tau_d, &d.tau_d_hat, &s.nu_hat, &c.theta_norm] {
                    put(a);
                }
                if to_mcap {
                    self.stamps.dist[i] = d.header.publish_ns;
                    self.stamps.cmd[i] = c.header.publish_ns;
                }
            }
            if write {
                let row = Row {
                    t,
                    vessel: i as u32,
                    v: self.rows[i],
                };
                if let Some(w) = self.csv.as_mut() {
                    w.push(row)?;
                }
            }
        }
        if let (true, Some(m)) = (to_mcap, self.mcap.as_mut()) {
            m.step(k, t, &self.stamps, &self.rows);
        }
        self.t_ix_done = true;
        self.unflushed += 1;
        if self.unflushed >= FLUSH_EVERY_STEPS {
            self.unflushed = 0;
            if let Some(w) = self.csv.as_mut() {
                w.flush()?;
            }
        }
        Ok(())
    }

    /// Real time: the plant's block of time `t` came `late_s` after its release (stalls,
    /// [`crate::record_events::Events::lateness`]).
    pub fn lateness(&mut self, t: f64, late_s: f64) {
        self.ev.lateness(t, late_s, &mut self.accs);
    }

    /// Flushes the CSV, closes `record.mcap` and returns per-vessel and fleet metrics,
    /// what the MCAP output wrote, and trajectory.csv's numbers when kept.
    pub fn finish(mut self) -> Result<Finished> {
        let columns = match self.csv.take() {
            Some(w) => w.finish()?,
            None => None,
        };
        let mcap = match self.mcap.take() {
            Some(m) => {
                let (messages, errors, error) = m.finish();
                McapWritten {
                    messages,
                    errors,
                    error,
                }
            }
            None => McapWritten::default(),
        };
        self.ev.close(&mut self.accs);
        let per: Vec<ControlMetrics> = self
            .accs
            .iter()
            .zip(&self.t_ix)
            .zip(&self.saturated)
            .map(|((a, t), s)| {
                let m = flotilla_tasks::metrics::ControlMetrics {
                    saturated_s: (*s).into(),
                    ..a.finish(*t)
                };
                self.ev.finish(m, &self.cfg, &self.model)
            })
            .collect();
        let fleet = aggregate(&per);
        Ok((per, fleet, mcap, columns))
    }
}

/// The measurements of a recorded step: the fleet's sensor block (the paper's graph), or
/// each vessel's own sensor block (the `vessels` shape, from the uplinks).
#[derive(Clone, Copy)]
pub enum Measured<'f, 'b> {
    /// One block for the fleet.
    Fleet(&'b SensorBlock),
    /// Vessel i's block is `f(i)`.
    Vessels(&'f dyn Fn(usize) -> &'b flotilla_ipc_types::VesselSensorBlock),
}

impl<'b> Measured<'_, 'b> {
    #[inline]
    fn vessel(&self, i: usize) -> &'b flotilla_ipc_types::SensorVessel {
        match self {
            Measured::Fleet(s) => &s.vessels[i],
            Measured::Vessels(f) => &f(i).state,
        }
    }

    /// The publication time of the fleet's block, or of vessel 0's.
    fn publish_ns(&self) -> u64 {
        match self {
            Measured::Fleet(s) => s.header.publish_ns,
            Measured::Vessels(f) => f(0).header.publish_ns,
        }
    }
}

/// A sample's error and bounds are finite (with the vessel's true state: the common case).
#[inline]
fn finite_sample(z: &V3, b: &BoundsAt) -> bool {
    flotilla_tasks::math::finite3(z)
        && flotilla_tasks::math::finite3(&b.lo)
        && flotilla_tasks::math::finite3(&b.hi)
}

impl Recorder {
    /// A sample whose reported error or bounds are not finite counts against the
    /// constraint, never for it: with the vessel's true state finite (a faulty
    /// controller's flagged block) the error is measured from the true state instead; a
    /// non-finite true state is a numeric fault and an infinite ratio.
    #[cold]
    fn push_nonfinite(
        &mut self,
        i: usize,
        t: f64,
        p: &flotilla_ipc_types::PlantVessel,
        s: &Sample,
    ) {
        let (eta, nu) = (v3(&p.eta), v3(&p.nu));
        if !(flotilla_tasks::math::finite3(&eta) && flotilla_tasks::math::finite3(&nu)) {
            self.accs[i].push_nonfinite_state();
            return;
        }
        let d = flotilla_tasks::reference::Leader::new(&self.cfg.reference)
            .desired(t, &self.cfg.vessels[i].offset);
        let mut z = eta - d.eta;
        z.z = flotilla_tasks::math::wrap_angle(z.z);
        let bounds = flotilla_tasks::controller::Bounds::new(&self.cfg.bounds).at(t);
        self.accs[i].push_substituted(&Sample {
            z: &z,
            bounds: &bounds,
            ..*s
        });
        self.accs[i].push_true(&z, &bounds);
    }
}

/// What [`Recorder::finish`] returns: per-vessel and fleet metrics, what the MCAP
/// output wrote, and trajectory.csv's numbers when kept.
pub type Finished = (
    Vec<ControlMetrics>,
    ControlMetrics,
    McapWritten,
    Option<Columns>,
);

/// max_j |z_j| / bound_j of one command block (the constraint ratio at that step).
pub fn block_ratio(c: &CommandBlock) -> f64 {
    let b = BoundsAt {
        lo: v3(&c.lo),
        hi: v3(&c.hi),
        dlo: V3::zeros(),
        dhi: V3::zeros(),
    };
    flotilla_tasks::controller::Bounds::ratio(&b, &v3(&c.z))
}

/// What the recorder reports at the end of a run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RecorderResult {
    /// Per-vessel metrics.
    pub vessels: Vec<ControlMetrics>,
    /// Fleet aggregate.
    pub fleet: ControlMetrics,
    /// Trajectory rows lost (always 0: rows stream to the file; samples the recorder's
    /// rings overwrote are the task's `lost_inputs`). Kept for the report format.
    pub dropped_rows: u64,
    /// The first error writing trajectory.csv, if any.
    pub error: Option<String>,
    /// What the recorder wrote to `record.mcap` (absent in reports from before it).
    #[serde(default)]
    pub mcap: McapWritten,
}

/// The recorder's MCAP output, as it reports it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct McapWritten {
    /// Messages written to `record.mcap` (0: off).
    pub messages: u64,
    /// Messages that could not be encoded or written.
    pub errors: u64,
    /// The first such error.
    pub error: Option<String>,
}

/// The recorder as a task of the graph: a drain task
/// ([`flotilla_runtime::graph::TaskSpec::drain`]), stepped after every tick with that
/// tick's plant, sensor, disturbance and command blocks, which feed [`Recorder`]. It
/// records each plant block once; in real time with the interval since the previous one.
/// It streams `trajectory.csv` in every executor (off the real-time path in the process
/// graph).
pub struct RecorderTask {
    rec: Option<Recorder>,
    /// What the recorder writes, opened at its `on_start`: every process of the graph
    /// builds every task (to check the graph), and only the recorder's own process may
    /// create (and so truncate) its files or bind the live view's port.
    files: Option<(Config, std::path::PathBuf, McapOut)>,
    n: usize,
    h: f64,
    /// The `vessels` shape: inputs `plant` and every `uplink/<i>`.
    shape: bool,
    /// The worst ratio for the status block (the process graph's progress line).
    gauge_on: bool,
    last_t: f64,
    worst: f64,
    error: Option<String>,
    result: Option<RecorderResult>,
    /// Keep trajectory.csv's numbers in memory (in-process: the plots are drawn from them).
    keep: bool,
    /// trajectory.csv's numbers, once stopped (when kept).
    columns: Option<Columns>,
}

impl RecorderTask {
    /// The recorder of `cfg`, writing into `env.out` when given (from its start on).
    pub fn new(cfg: &Config, env: &flotilla_runtime::app::BuildEnv) -> Result<Self> {
        let n = cfg.vessels.len();
        let out = McapOut {
            file: cfg.mcap_on(env.mode.is_some()) && env.out.is_some(),
            live: cfg.record.live.clone().filter(|_| env.mode.is_some()),
        };
        let files = match &env.out {
            Some(d) => Some((cfg.clone(), d.clone(), out)),
            None if out.live.is_some() => Some((cfg.clone(), std::path::PathBuf::new(), out)),
            None => None,
        };
        Ok(Self {
            rec: Some(Recorder::new(cfg, None, cfg.record_every)?),
            files,
            n,
            h: cfg.step,
            shape: cfg.vessel_shape(),
            gauge_on: env.mode.is_some(),
            last_t: 0.0,
            worst: 0.0,
            error: None,
            result: None,
            keep: env.mode.is_none(),
            columns: None,
        })
    }

    /// The result, once the task has stopped.
    pub fn result(&self) -> Option<&RecorderResult> {
        self.result.as_ref()
    }

    /// trajectory.csv's numbers, once the task has stopped, in an in-process run that
    /// wrote the file (else `None`); taken, so a second call returns `None`.
    pub fn take_columns(&mut self) -> Option<Columns> {
        self.columns.take()
    }
}

impl flotilla_runtime::task::Task for RecorderTask {
    type Output = flotilla_runtime::block::Tick;

    fn inputs(&self) -> Vec<flotilla_runtime::block::PortType> {
        use flotilla_runtime::block::PortType;
        if self.shape {
            let mut v = vec![PortType::of::<PlantBlock>()];
            v.extend((0..self.n).map(|_| PortType::of::<flotilla_ipc_types::UplinkBlock>()));
            return v;
        }
        let mut v = vec![PortType::of::<PlantBlock>(), PortType::of::<SensorBlock>()];
        v.extend((0..self.n).map(|_| PortType::of::<DisturbanceBlock>()));
        v.extend((0..self.n).map(|_| PortType::of::<CommandBlock>()));
        v
    }

    fn step(
        &mut self,
        ctx: &flotilla_runtime::task::StepContext,
        inputs: &flotilla_runtime::task::Inputs<'_>,
        out: &mut flotilla_runtime::block::Tick,
    ) {
        let plant = inputs
            .get::<PlantBlock>(0)
            .expect("a plain input is present");
        out.header.t = plant.header.t;
        if !inputs.fresh(0) {
            return; // the same plant block again: recorded already
        }
        if self.shape {
            let up = |i: usize| {
                inputs
                    .get::<flotilla_ipc_types::UplinkBlock>(1 + i)
                    .expect("a plain input is present")
            };
            let sensor = |i: usize| &up(i).sensor;
            self.record_step(
                ctx,
                inputs,
                Measured::Vessels(&sensor),
                |i| &up(i).dist,
                |i| &up(i).command,
            );
            return;
        }
        let n = self.n;
        let sensor = inputs
            .get::<SensorBlock>(1)
            .expect("a plain input is present");
        let dist = |i: usize| {
            inputs
                .get::<DisturbanceBlock>(2 + i)
                .expect("a plain input is present")
        };
        let cmd = |i: usize| {
            inputs
                .get::<CommandBlock>(2 + n + i)
                .expect("a plain input is present")
        };
        self.record_step(ctx, inputs, Measured::Fleet(sensor), dist, cmd);
    }

    fn on_start(&mut self) {
        if let Some((cfg, dir, out)) = self.files.take() {
            let dir = (!dir.as_os_str().is_empty()).then_some(dir.as_path());
            match Recorder::with_mcap(&cfg, dir, cfg.record_every, &out, self.keep) {
                Ok(r) => self.rec = Some(r),
                // The metrics go on without the files; the report says why.
                Err(e) => self.error = Some(format!("{e:#}")),
            }
        }
    }

    fn on_stop(&mut self) {
        if let Some(rec) = self.rec.take() {
            let dropped_rows = 0;
            match rec.finish() {
                Ok((vessels, fleet, mcap, columns)) => {
                    self.columns = columns;
                    self.result = Some(RecorderResult {
                        vessels,
                        fleet,
                        dropped_rows,
                        error: self.error.take(),
                        mcap,
                    })
                }
                Err(e) => self.error = Some(format!("{e:#}")),
            }
        }
    }

    fn gauge(&self) -> f64 {
        self.worst
    }

    fn report(&mut self) -> Option<serde_json::Value> {
        match &self.result {
            Some(r) => serde_json::to_value(r).ok(),
            None => Some(serde_json::json!({ "error": self.error })),
        }
    }
}

impl RecorderTask {
    /// Records the step of the fresh plant block (input 0) with the measurements,
    /// estimates and commands given.
    fn record_step<'b>(
        &mut self,
        ctx: &flotilla_runtime::task::StepContext,
        inputs: &flotilla_runtime::task::Inputs<'b>,
        sensor: Measured<'_, 'b>,
        dist: impl Fn(usize) -> &'b DisturbanceBlock,
        cmd: impl Fn(usize) -> &'b CommandBlock,
    ) {
        let plant = inputs
            .get::<PlantBlock>(0)
            .expect("a plain input is present");
        let realtime = matches!(ctx.clock, flotilla_runtime::task::Clock::Wall { .. });
        let n = self.n;
        let dt = if realtime {
            plant.header.t - self.last_t
        } else {
            self.h
        };
        self.last_t = plant.header.t;
        if self.gauge_on {
            self.worst = (0..n)
                .map(|i| block_ratio(cmd(i)))
                .fold(self.worst, f64::max);
        }
        if let (true, Some(rec)) = (realtime, self.rec.as_mut()) {
            if let Some(p) = ctx.since_epoch_s(plant.header.publish_ns) {
                rec.lateness(plant.header.t, p - plant.header.t);
            }
        }
        if let Some(rec) = self.rec.as_mut() {
            if let Err(e) = rec.record(plant.header.step, dt, plant, sensor, dist, cmd) {
                if self.error.is_none() {
                    self.error = Some(format!("{e:#}"));
                }
            }
        }
    }
}
