//! The four roles of the process graph as deterministic state machines over the state
//! blocks of `ipc-types`: plant, sensor/HGO, controller_i and disturbance observer_i.
//!
//! Each implements the runtime's [`Task`] trait, so every executor (in-process, lockstep,
//! real time, replay) runs exactly this code on exactly these blocks, and any difference
//! between their results comes from timing alone. A role fills a block's `t` and `flags`
//! (and its own `seq`, which the executor then overwrites); the executor stamps `seq`,
//! `step`, `source` and the clock fields.

use flotilla_ipc_types::{
    CommandBlock, ControllerStateBlock, DisturbanceBlock, ObserverStateBlock, PlantBlock,
    SensorBlock, FLAG_NUMERIC_ERROR, FLAG_VALID, MAX_RBF_NODES,
};
use flotilla_runtime::block::{PortType, StateBlob};
use flotilla_runtime::task::{Clock, Inputs, StepContext, Task};

use crate::controller::{Controller, Features};
use crate::disturbance::{Disturbance, DisturbanceParams};
use crate::hgo::Hgo;
use crate::params::{
    BoundParams, ControllerParams, HgoParams, ObserverParams, RecoveryParams, ReferenceParams,
    VesselParams, VesselSetup,
};
use crate::plant::Plant;
use crate::reference::Leader;
use crate::tsmdo::Tsmdo;
use crate::vessel::VesselModel;
use crate::V3;

/// Everything the roles need, resolved from the configuration.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Control step h (s): the period of every task.
    pub step: f64,
    /// Scenario features.
    pub features: Features,
    /// Vessel model.
    pub vessel: VesselParams,
    /// Fleet: initial poses and formation offsets.
    pub vessels: Vec<VesselSetup>,
    /// Leader trajectory.
    pub reference: ReferenceParams,
    /// Disturbance acting on every vessel.
    pub disturbance: DisturbanceParams,
    /// Error bounds.
    pub bounds: BoundParams,
    /// Controller gains.
    pub controller: ControllerParams,
    /// High-gain observer.
    pub hgo: HgoParams,
    /// Disturbance observer.
    pub observer: ObserverParams,
    /// Real time: cycles without a fresh command before the plant's fail-safe.
    pub stale_after: u64,
    /// Real time: the fail-safe holds zero thrust (else the last command).
    pub failsafe_zero: bool,
    /// The true vessels the plant integrates (`vessel` is the nominal model).
    pub plant: crate::truth::PlantParams,
    /// Parts of the control law switched off for a study.
    pub ablation: crate::truth::Ablation,
    /// Logical time too: the plant's fail-safe after `stale_after` steps without a fresh
    /// command (a study of stalls; real time always has it).
    pub logical_failsafe: bool,
    /// Recovery after a gap in a task's inputs.
    pub recovery: RecoveryParams,
}

impl Setup {
    /// Number of vessels.
    pub fn n(&self) -> usize {
        self.vessels.len()
    }
}

/// A saved state's vector `name` must be finite.
fn finite_state(name: &str, v: &[f64; 3]) -> Result<(), String> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(format!("{name} = {v:?} is not finite"))
    }
}

/// A saved state's `last_t`: NaN (never stepped) or a finite time >= 0.
fn last_t_ok(t: f64) -> Result<(), String> {
    if t.is_nan() || (t.is_finite() && t >= 0.0) {
        Ok(())
    } else {
        Err(format!(
            "last_t = {t} is neither NaN nor a finite time >= 0"
        ))
    }
}

/// Task identifiers written into block headers.
pub mod source {
    /// The plant.
    pub const PLANT: u32 = 0;
    /// The sensor/HGO.
    pub const SENSOR: u32 = 1;
    /// Controller of vessel i is `CONTROLLER_BASE + i`.
    pub const CONTROLLER_BASE: u32 = 1000;
    /// Observer of vessel i is `OBSERVER_BASE + i`.
    pub const OBSERVER_BASE: u32 = 2000;
}

/// A block's `[f64; 3]` as a vector.
#[inline]
pub(crate) fn v3(a: &[f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// A vector as a block's `[f64; 3]`.
#[inline]
pub(crate) fn arr(v: &V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The plant role: integrates the fleet and publishes its true state.
#[derive(Debug, Clone)]
pub struct PlantTask {
    /// The vessels.
    pub plant: Plant,
    taus: Vec<V3>,
    applied: Vec<V3>,
    seq: u64,
}

impl PlantTask {
    /// The plant at t = 0.
    pub fn new(s: &Setup) -> Self {
        let initial: Vec<[f64; 3]> = s.vessels.iter().map(|v| v.initial).collect();
        // The true vessels (`[plant]`), not the nominal model the others are given.
        let models = (0..initial.len())
            .map(|i| VesselModel::new(&s.plant.true_vessel(&s.vessel, i)))
            .collect();
        let plant = Plant::with_models(models, Disturbance::new(&s.disturbance), &initial);
        Self {
            taus: vec![V3::zeros(); initial.len()],
            applied: vec![V3::zeros(); initial.len()],
            plant,
            seq: 0,
        }
    }

    /// Writes the state at the plant's current time into `out`, as logical step `k`.
    pub fn publish(&mut self, k: u64, out: &mut PlantBlock) {
        out.header.seq = self.seq;
        out.header.step = k;
        out.header.t = self.plant.t;
        out.header.source = source::PLANT;
        out.header.flags = FLAG_VALID;
        out.n = self.plant.states.len() as u32;
        let d = self.plant.disturbance_at(self.plant.t);
        for (i, s) in self.plant.states.iter().enumerate() {
            let v = &mut out.vessels[i];
            v.eta = arr(&s.eta);
            v.nu = arr(&s.nu);
            v.tau_applied = arr(&self.applied[i]);
            v.tau_d = arr(&d);
        }
        self.seq += 1;
    }

    /// Sets the command held for vessel `i` from now on.
    pub fn set_command(&mut self, i: usize, tau: &[f64; 3]) {
        self.taus[i] = v3(tau);
    }

    /// The command currently held for vessel `i`.
    pub fn command(&self, i: usize) -> [f64; 3] {
        arr(&self.taus[i])
    }

    /// Advances exactly one logical step k -> k + 1 of length h with the held commands.
    pub fn advance_logical(&mut self, k: u64, h: f64) {
        self.plant.step_logical(&self.taus, k, h);
        self.applied.copy_from_slice(&self.taus);
    }

    /// Real-time plant: advances vessel `i` from `t0` to `t1` (s since the epoch) holding its
    /// current command; the executor calls it up to a command's arrival, sets the new
    /// command, and calls it again up to the present.
    pub fn advance_vessel(&mut self, i: usize, t0: f64, t1: f64, max_step: f64) {
        let tau = self.taus[i];
        self.plant.advance_one(i, &tau, t0, t1 - t0, max_step);
    }

    /// Real-time plant: declares the fleet's state to be at time `t` (after every vessel
    /// was advanced to it) and records the commands held now as the applied ones.
    pub fn set_time(&mut self, t: f64) {
        self.plant.t = t;
        self.applied.copy_from_slice(&self.taus);
    }
}

/// The sensor role: samples every pose (optionally noisy) and runs one HGO per vessel.
#[derive(Debug, Clone)]
pub struct SensorTask {
    h: f64,
    hgos: Vec<Hgo>,
    last_t: Option<f64>,
    noise_std: V3,
    noise: crate::math::SplitMix64,
    seq: u64,
}

impl SensorTask {
    /// One HGO per vessel.
    pub fn new(s: &Setup) -> Self {
        Self {
            h: s.step,
            hgos: vec![Hgo::new(&s.hgo); s.n()],
            last_t: None,
            noise_std: v3(&s.hgo.noise_std),
            noise: crate::math::SplitMix64(s.hgo.seed),
            seq: 0,
        }
    }

    /// Measures `plant` and writes poses and velocity estimates into `out`. The observers
    /// integrate over the time since the previous plant block (h for the first), in
    /// sub-steps no longer than the nominal step `h`.
    pub fn step(&mut self, plant: &PlantBlock, h: f64, out: &mut SensorBlock) {
        let dt = self.last_t.map(|t| plant.header.t - t).unwrap_or(h);
        self.last_t = Some(plant.header.t);
        out.header.seq = self.seq;
        out.header.step = plant.header.step;
        out.header.t = plant.header.t;
        out.header.source = source::SENSOR;
        out.header.flags = FLAG_VALID;
        out.n = plant.n;
        let noisy = self.noise_std != V3::zeros();
        let (n, hs) = crate::math::substeps(dt, h);
        for (i, hgo) in self.hgos.iter_mut().enumerate() {
            let mut eta = v3(&plant.vessels[i].eta);
            if noisy {
                for j in 0..3 {
                    eta[j] += self.noise_std[j] * self.noise.gaussian();
                }
            }
            let deta = hgo.step_substeps(&eta, n, hs);
            let nu_hat = Hgo::body_velocity(&deta, eta.z);
            out.vessels[i].eta = arr(&eta);
            out.vessels[i].nu_hat = arr(&nu_hat);
        }
        self.seq += 1;
    }
}

/// The disturbance observer role of vessel i.
#[derive(Debug, Clone)]
pub struct ObserverTask {
    h: f64,
    computed: bool,
    i: usize,
    last_t: Option<f64>,
    model: VesselModel,
    obs: Tsmdo,
    gap: crate::recovery::GapPolicy,
    seq: u64,
}

impl ObserverTask {
    /// Writes the observer's state (for a restarted observer to resume from).
    pub fn save(&self, out: &mut ObserverStateBlock) {
        let (phi, prev_nu, prev_est, started) = self.obs.state();
        out.header.seq = self.seq;
        out.header.t = self.last_t.unwrap_or(f64::NAN);
        out.header.flags = FLAG_VALID;
        out.vessel = self.i as u32;
        out.started = started as u32;
        out.phi = arr(&phi);
        out.prev_nu = arr(&prev_nu);
        out.prev_est = arr(&prev_est);
        out.last_t = self.last_t.unwrap_or(f64::NAN);
    }

    /// Resumes from a saved state of the same vessel. A state of another vessel, or one
    /// holding a non-finite value (a forged or corrupted `--resume` file), is refused
    /// with the reason, and nothing is changed.
    pub fn restore(&mut self, b: &ObserverStateBlock) -> Result<(), String> {
        if b.vessel as usize != self.i {
            return Err(format!(
                "the state is of vessel {}, not {}",
                b.vessel, self.i
            ));
        }
        for (name, v) in [
            ("phi", &b.phi),
            ("prev_nu", &b.prev_nu),
            ("prev_est", &b.prev_est),
        ] {
            finite_state(name, v)?;
        }
        last_t_ok(b.last_t)?;
        self.obs
            .restore(v3(&b.phi), v3(&b.prev_nu), v3(&b.prev_est), b.started != 0);
        self.last_t = if b.last_t.is_nan() {
            None
        } else {
            Some(b.last_t)
        };
        self.seq = b.header.seq;
        Ok(())
    }

    /// The observer of vessel `i`.
    pub fn new(s: &Setup, i: usize) -> Self {
        Self {
            h: s.step,
            computed: false,
            i,
            last_t: None,
            model: VesselModel::new(&s.vessel),
            obs: Tsmdo::new(&s.observer),
            gap: crate::recovery::GapPolicy::new(&s.recovery, s.step),
            seq: 0,
        }
    }

    /// A study variant: integrate the controller's computed command (a third input, its
    /// command block over a delay edge) instead of the one the plant applied.
    pub fn with_computed(mut self, computed: bool) -> Self {
        self.computed = computed;
        self
    }

    /// One step on the sensor block of this step and the plant's applied command, over the
    /// time since the previous sensor block (h for the first) in sub-steps no longer than
    /// the nominal step `h` ([`Tsmdo::step_substeps`]).
    pub fn step(
        &mut self,
        sensor: &SensorBlock,
        plant: &PlantBlock,
        h: f64,
        out: &mut DisturbanceBlock,
    ) {
        let (s, p) = (&sensor.vessels[self.i], &plant.vessels[self.i]);
        let (step, t) = (sensor.header.step, sensor.header.t);
        self.step_on(step, t, &s.nu_hat, &p.tau_applied, h, out);
    }

    /// [`ObserverTask::step`] on this vessel's values alone: the sensor block's step and
    /// time, its velocity estimate and the command the plant applied.
    pub fn step_on(
        &mut self,
        step: u64,
        t: f64,
        nu_hat: &[f64; 3],
        applied: &[f64; 3],
        h: f64,
        out: &mut DisturbanceBlock,
    ) {
        let i = self.i;
        let dt = self.last_t.map(|t0| t - t0).unwrap_or(h);
        self.last_t = Some(t);
        let (nu_hat, applied) = (v3(nu_hat), v3(applied));
        let est = self
            .gap
            .observer_step(t, &mut self.obs, &self.model, &nu_hat, &applied, dt, h);
        out.header.seq = self.seq;
        out.header.step = step;
        out.header.t = t;
        out.header.source = source::OBSERVER_BASE + i as u32;
        out.header.flags = if self.obs.faulted() {
            FLAG_VALID | FLAG_NUMERIC_ERROR
        } else {
            FLAG_VALID
        };
        out.vessel = i as u32;
        out.tau_d_hat = arr(&est);
        self.seq += 1;
    }
}

/// The controller role of vessel i.
#[derive(Debug, Clone)]
pub struct ControllerTask {
    h: f64,
    nan_at: Option<f64>,
    i: usize,
    last_t: Option<f64>,
    leader: Leader,
    offset: [f64; 2],
    ctrl: Controller,
    /// Eq 46 uses the observer's estimate (`[ablation]`; else 0).
    use_do: bool,
    gap: crate::recovery::GapPolicy,
    seq: u64,
}

impl ControllerTask {
    /// Writes the controller's state (for a restarted controller to resume from).
    pub fn save(&self, out: &mut ControllerStateBlock) {
        let (pf, started, last_tau, weights) = self.ctrl.state();
        out.header.seq = self.seq;
        out.header.t = self.last_t.unwrap_or(f64::NAN);
        out.header.flags = FLAG_VALID;
        out.vessel = self.i as u32;
        out.started = started as u32;
        out.pf = arr(&pf);
        out.last_tau = arr(&last_tau);
        out.last_t = self.last_t.unwrap_or(f64::NAN);
        let n = weights.len().min(MAX_RBF_NODES);
        out.nodes = n as u32;
        for (o, w) in out.weights.iter_mut().zip(&weights[..n]) {
            *o = arr(w);
        }
    }

    /// Resumes from a saved state of the same vessel. A state of another vessel, one
    /// holding a non-finite value, a last command beyond `tau_max`, or a network of
    /// another size is refused with the reason, and nothing is changed.
    pub fn restore(&mut self, b: &ControllerStateBlock) -> Result<(), String> {
        if b.vessel as usize != self.i {
            return Err(format!(
                "the state is of vessel {}, not {}",
                b.vessel, self.i
            ));
        }
        let n = (b.nodes as usize).min(MAX_RBF_NODES);
        let want = self.ctrl.state().3.len().min(MAX_RBF_NODES);
        if b.nodes as usize != want {
            return Err(format!(
                "the state holds {} RBF nodes, this controller has {want}",
                b.nodes
            ));
        }
        finite_state("pf", &b.pf)?;
        finite_state("last_tau", &b.last_tau)?;
        for (j, w) in b.weights[..n].iter().enumerate() {
            finite_state(&format!("weights[{j}]"), w)?;
        }
        let max = self.ctrl.tau_max();
        if b.last_tau
            .iter()
            .zip(max.iter())
            .any(|(t, m)| t.abs() > m * (1.0 + 1e-9))
        {
            return Err(format!(
                "last_tau = {:?} lies beyond tau_max = {:?}",
                b.last_tau,
                [max.x, max.y, max.z]
            ));
        }
        last_t_ok(b.last_t)?;
        self.ctrl
            .restore(v3(&b.pf), b.started != 0, v3(&b.last_tau), &b.weights[..n]);
        self.last_t = if b.last_t.is_nan() {
            None
        } else {
            Some(b.last_t)
        };
        self.seq = b.header.seq;
        Ok(())
    }

    /// The controller of vessel `i`.
    pub fn new(s: &Setup, i: usize) -> Self {
        Self {
            h: s.step,
            nan_at: None,
            i,
            last_t: None,
            leader: Leader::new(&s.reference),
            offset: s.vessels[i].offset,
            ctrl: Controller::new(
                &s.ablation.controller(&s.controller),
                s.features,
                &s.bounds,
                VesselModel::new(&s.vessel),
            ),
            use_do: s.ablation.disturbance_observer,
            gap: crate::recovery::GapPolicy::new(&s.recovery, s.step),
            seq: 0,
        }
    }

    /// Fault injection: a non-finite measurement once the sensor's time reaches `t` (s).
    pub fn with_nan_at(mut self, t: Option<f64>) -> Self {
        self.nan_at = t;
        self
    }

    /// One step at the sensor block's time with the observer's estimate.
    pub fn step(
        &mut self,
        sensor: &SensorBlock,
        dist: &DisturbanceBlock,
        h: f64,
        out: &mut CommandBlock,
    ) {
        let t = sensor.header.t;
        let r = self.leader.desired(t, &self.offset);
        let s = &sensor.vessels[self.i];
        self.step_on(sensor.header.step, t, s, dist, &r, h, out);
    }

    /// [`ControllerTask::step`] on this vessel's measurement `s` of step `step` at time
    /// `t`, towards the desired pose `r` (eta_d and its derivatives, eqs 20-25) given from
    /// outside: the leader's broadcast in the deployment shape.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn step_on(
        &mut self,
        step: u64,
        t: f64,
        s: &flotilla_ipc_types::SensorVessel,
        dist: &DisturbanceBlock,
        r: &crate::reference::PoseRef,
        h: f64,
        out: &mut CommandBlock,
    ) {
        let i = self.i;
        let dt = self.last_t.map(|t0| t - t0).unwrap_or(h);
        self.last_t = Some(t);
        if self.gap.gap(dt) {
            self.gap.controller(&mut self.ctrl, h);
        }
        let eta = v3(&s.eta);
        let nu_hat = v3(&s.nu_hat);
        let tau_d_hat = if self.use_do {
            v3(&dist.tau_d_hat)
        } else {
            V3::zeros()
        };
        let o = self.ctrl.step(t, &eta, &nu_hat, &tau_d_hat, r, dt);
        out.header.seq = self.seq;
        out.header.step = step;
        out.header.t = t;
        out.header.source = source::CONTROLLER_BASE + i as u32;
        out.header.flags = if o.numeric_error {
            FLAG_VALID | FLAG_NUMERIC_ERROR
        } else {
            FLAG_VALID
        };
        out.vessel = i as u32;
        out.tau = arr(&o.tau);
        out.eta_d = arr(&o.eta_d);
        out.z = arr(&o.z);
        out.lo = arr(&o.bounds.lo);
        out.hi = arr(&o.bounds.hi);
        out.theta_norm = arr(&o.theta_norm);
        self.seq += 1;
    }
}

/// The plant's counters and figures over a run, for the report.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct PlantReport {
    /// Times a vessel's commands went stale and the fail-safe was engaged.
    pub failsafe_engagements: u64,
    /// Vessel-cycles spent under the fail-safe.
    pub failsafe_cycles: u64,
    /// Real time: max |z| / bound from the true state at the plant's own times.
    pub true_constraint_ratio: f64,
    /// The same over the cycles a vessel spent under the fail-safe (0 if none).
    pub failsafe_constraint_ratio: f64,
    /// Real time: commands applied before their publication time (expected 0).
    pub commands_applied_early: u64,
    /// Real time: new commands computed from data older than `graph.stale_after` cycles
    /// (a frozen sensor or observer upstream), which did not count as fresh.
    #[serde(default)]
    pub commands_from_stale_data: u64,
    /// Commands refused: addressed to another vessel, non-finite, or beyond `tau_max`.
    #[serde(default)]
    pub commands_refused: u64,
    /// The longest run of plant cycles in which a vessel got no fresh command, after its
    /// first (the worst stall the vessels saw; 0: a fresh command every cycle).
    #[serde(default)]
    pub longest_stale_cycles: u64,
}

/// The plant as a task: one delay-edge input per vessel (its command). At logical time
/// each release advances one step with the commands of the previous tick and publishes the
/// state; under a wall clock it is the sea ([`crate::sea::Sea`]).
#[derive(Debug, Clone)]
pub struct PlantProcess {
    task: PlantTask,
    setup: Setup,
    sea: crate::sea::Sea,
    leader: Leader,
    bounds: crate::controller::Bounds,
    report: PlantReport,
    /// Per vessel: cycles since its last fresh command (`u64::MAX` before its first).
    stale_run: Vec<u64>,
}

impl PlantProcess {
    /// The plant of a setup.
    pub fn new(s: &Setup) -> Self {
        Self {
            task: PlantTask::new(s),
            sea: crate::sea::Sea::new(s.n(), s.step, s.stale_after, s.failsafe_zero),
            leader: Leader::new(&s.reference),
            bounds: crate::controller::Bounds::new(&s.bounds),
            setup: s.clone(),
            report: PlantReport::default(),
            stale_run: vec![u64::MAX; s.n()],
        }
    }

    /// The plant inside.
    pub fn plant(&self) -> &PlantTask {
        &self.task
    }
}

impl PlantProcess {
    /// Whether vessel `i` may be given command `c`: addressed to it, finite, and within
    /// the controller's saturation `tau_max` (which every controller applies, eq 46).
    /// Another is refused and counted (`commands_refused`), never applied.
    fn acceptable(&mut self, i: usize, c: &CommandBlock) -> bool {
        let max = &self.setup.controller.tau_max;
        let ok = c.vessel as usize == i
            && c.tau
                .iter()
                .zip(max)
                .all(|(t, m)| t.is_finite() && t.abs() <= m * (1.0 + 1e-9));
        if !ok {
            self.report.commands_refused += 1;
        }
        ok
    }

    /// Counts vessel `i`'s cycles without a fresh command; in logical time with
    /// `logical_failsafe`, applies the fail-safe of `graph.failsafe` once they exceed
    /// `stale_after` (zero thrust, or the last command held).
    fn stale(&mut self, i: usize, fresh: bool, logical: bool) {
        let run = &mut self.stale_run[i];
        if fresh {
            *run = 0;
        } else if *run != u64::MAX {
            *run += 1;
            self.report.longest_stale_cycles = self.report.longest_stale_cycles.max(*run);
            if logical && self.setup.logical_failsafe && *run > self.setup.stale_after {
                self.report.failsafe_engagements += (*run == self.setup.stale_after + 1) as u64;
                self.report.failsafe_cycles += 1;
                if self.setup.failsafe_zero {
                    self.task.set_command(i, &[0.0; 3]);
                }
            }
        }
    }
}

impl Task for PlantProcess {
    type Output = PlantBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<CommandBlock>(); self.setup.n()]
    }

    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut PlantBlock) {
        let n = self.setup.n();
        let h = self.setup.step;
        match ctx.clock {
            Clock::Logical => {
                if ctx.k > 0 {
                    for i in 0..n {
                        if let Some(c) = inputs.get::<CommandBlock>(i) {
                            if self.acceptable(i, c) {
                                self.task.set_command(i, &c.tau);
                            }
                        }
                        self.stale(i, inputs.fresh(i), true);
                    }
                    self.task.advance_logical(ctx.k - 1, h);
                }
                self.task.publish(ctx.k, out);
            }
            Clock::Wall { .. } => {
                let t_now = self.sea.begin(ctx.elapsed_s().unwrap_or(0.0));
                for i in 0..n {
                    // A command the plant cannot apply counts as none (stale): the
                    // fail-safe engages after `stale_after` cycles of them.
                    let c = inputs
                        .get::<CommandBlock>(i)
                        .filter(|_| inputs.fresh(i))
                        .filter(|c| self.acceptable(i, c));
                    let tc = c.map_or(0.0, |c| {
                        ctx.since_epoch_s(c.header.publish_ns).unwrap_or(0.0)
                    });
                    let ts = c.map_or(0.0, |c| {
                        ctx.since_epoch_s(c.header.sample_ns).unwrap_or(0.0)
                    });
                    let a = self.sea.vessel(&mut self.task, i, ctx.k, c, tc, ts);
                    if let crate::sea::Arrival::Stale { engaged } = a {
                        self.report.failsafe_engagements += engaged as u64;
                    }
                    self.stale(i, matches!(a, crate::sea::Arrival::Fresh { .. }), false);
                }
                self.sea.end(&mut self.task, ctx.k, out);
                // The constraint as the sea sees it: true pose against the desired one.
                let b = self.bounds.at(t_now);
                for (i, st) in self.task.plant.states.iter().enumerate() {
                    let d = self.leader.desired(t_now, &self.setup.vessels[i].offset);
                    let mut z = st.eta - d.eta;
                    z.z = crate::math::wrap_angle(z.z);
                    let r = crate::controller::Bounds::ratio(&b, &z);
                    self.report.true_constraint_ratio = self.report.true_constraint_ratio.max(r);
                    if self.sea.failsafe[i] {
                        self.report.failsafe_constraint_ratio =
                            self.report.failsafe_constraint_ratio.max(r);
                        self.report.failsafe_cycles += 1;
                    }
                }
                self.report.commands_applied_early = self.sea.early;
                self.report.commands_from_stale_data = self.sea.from_stale_data;
            }
        }
    }

    fn gauge(&self) -> f64 {
        self.report.true_constraint_ratio
    }

    fn report(&mut self) -> Option<serde_json::Value> {
        serde_json::to_value(&self.report).ok()
    }
}

impl Task for SensorTask {
    type Output = SensorBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<PlantBlock>()]
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut SensorBlock) {
        let plant = inputs
            .get::<PlantBlock>(0)
            .expect("a plain input is present");
        let h = self.h;
        SensorTask::step(self, plant, h, out);
    }
}

impl Task for ObserverTask {
    type Output = DisturbanceBlock;

    fn inputs(&self) -> Vec<PortType> {
        let mut v = vec![PortType::of::<SensorBlock>(), PortType::of::<PlantBlock>()];
        if self.computed {
            v.push(PortType::of::<CommandBlock>());
        }
        v
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut DisturbanceBlock) {
        let s = inputs
            .get::<SensorBlock>(0)
            .expect("a plain input is present");
        let p = inputs
            .get::<PlantBlock>(1)
            .expect("a plain input is present");
        let h = self.h;
        if self.computed {
            let mut fed = Box::new(*p);
            fed.vessels[self.i].tau_applied =
                inputs.get::<CommandBlock>(2).map_or([0.0; 3], |c| c.tau);
            ObserverTask::step(self, s, &fed, h, out);
        } else {
            ObserverTask::step(self, s, p, h, out);
        }
    }

    fn save(&self, state: &mut StateBlob) -> bool {
        state.put_with(|b: &mut ObserverStateBlock| ObserverTask::save(self, b))
    }

    fn restore(&mut self, state: &StateBlob) -> Result<(), String> {
        let b = state
            .get::<ObserverStateBlock>()
            .ok_or("not an observer's state")?;
        ObserverTask::restore(self, &b)
    }

    fn fault_note(&self) -> &'static str {
        "non-finite disturbance estimate; held the last finite one and flagged the block"
    }
}

impl Task for ControllerTask {
    type Output = CommandBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![
            PortType::of::<SensorBlock>(),
            PortType::of::<DisturbanceBlock>(),
        ]
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut CommandBlock) {
        let s = inputs
            .get::<SensorBlock>(0)
            .expect("a plain input is present");
        let d = inputs
            .get::<DisturbanceBlock>(1)
            .expect("a plain input is present");
        let h = self.h;
        if self.nan_at.is_some_and(|t| s.header.t >= t) {
            // Fault injection (configured): a non-finite measurement for this vessel, once.
            self.nan_at = None;
            let mut faulty = Box::new(*s);
            faulty.vessels[self.i].eta[0] = f64::NAN;
            ControllerTask::step(self, &faulty, d, h, out);
        } else {
            ControllerTask::step(self, s, d, h, out);
        }
    }

    fn safe_output(&self, out: &mut CommandBlock) {
        *out = CommandBlock {
            vessel: self.i as u32,
            ..Default::default()
        };
        out.header.t = self.last_t.unwrap_or(0.0);
    }

    fn save(&self, state: &mut StateBlob) -> bool {
        // In place: no 12-KB box per cycle (issue 17).
        state.put_with(|b: &mut ControllerStateBlock| ControllerTask::save(self, b))
    }

    fn restore(&mut self, state: &StateBlob) -> Result<(), String> {
        let b = state
            .get::<ControllerStateBlock>()
            .ok_or("not a controller's state")?;
        ControllerTask::restore(self, &b)
    }

    fn fault_note(&self) -> &'static str {
        "non-finite command (NaN or infinity from its inputs); held the last safe command and flagged the block"
    }
}
