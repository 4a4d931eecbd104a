//! The four roles of the process graph as deterministic state machines over the state
//! blocks of `ipc-types`: plant, sensor/HGO, controller_i and disturbance observer_i.
//!
//! Every executor (in-process, lockstep, real-time) calls exactly these functions with
//! exactly these blocks, so any difference between their results comes from timing alone.
//! Roles fill a block's `seq`, `step`, `t`, `source` and `flags`; the executor stamps the
//! clock fields (`publish_ns`, `sample_ns`).

use flotilla_ipc_types::{
    CommandBlock, ControllerStateBlock, DisturbanceBlock, ObserverStateBlock, PlantBlock,
    SensorBlock, FLAG_NUMERIC_ERROR, FLAG_VALID, MAX_RBF_NODES,
};

use crate::controller::{Controller, Features};
use crate::disturbance::{Disturbance, DisturbanceParams};
use crate::hgo::Hgo;
use crate::params::{
    BoundParams, ControllerParams, HgoParams, ObserverParams, ReferenceParams, VesselParams,
    VesselSetup,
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
}

impl Setup {
    /// Number of vessels.
    pub fn n(&self) -> usize {
        self.vessels.len()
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

#[inline]
fn v3(a: &[f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

#[inline]
fn arr(v: &V3) -> [f64; 3] {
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
        let plant = Plant::new(
            VesselModel::new(&s.vessel),
            Disturbance::new(&s.disturbance),
            &initial,
        );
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
    i: usize,
    last_t: Option<f64>,
    model: VesselModel,
    obs: Tsmdo,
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

    /// Resumes from a saved state of the same vessel; false if it is another vessel's.
    pub fn restore(&mut self, b: &ObserverStateBlock) -> bool {
        if b.vessel as usize != self.i {
            return false;
        }
        self.obs
            .restore(v3(&b.phi), v3(&b.prev_nu), v3(&b.prev_est), b.started != 0);
        self.last_t = if b.last_t.is_nan() {
            None
        } else {
            Some(b.last_t)
        };
        self.seq = b.header.seq;
        true
    }

    /// The observer of vessel `i`.
    pub fn new(s: &Setup, i: usize) -> Self {
        Self {
            i,
            last_t: None,
            model: VesselModel::new(&s.vessel),
            obs: Tsmdo::new(&s.observer),
            seq: 0,
        }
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
        let i = self.i;
        let dt = self.last_t.map(|t| sensor.header.t - t).unwrap_or(h);
        self.last_t = Some(sensor.header.t);
        let nu_hat = v3(&sensor.vessels[i].nu_hat);
        let applied = v3(&plant.vessels[i].tau_applied);
        let (n, hs) = crate::math::substeps(dt, h);
        let est = self
            .obs
            .step_substeps(&self.model, &nu_hat, &applied, n, hs);
        out.header.seq = self.seq;
        out.header.step = sensor.header.step;
        out.header.t = sensor.header.t;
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
    i: usize,
    last_t: Option<f64>,
    leader: Leader,
    offset: [f64; 2],
    ctrl: Controller,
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

    /// Resumes from a saved state of the same vessel; false if it is another vessel's.
    pub fn restore(&mut self, b: &ControllerStateBlock) -> bool {
        if b.vessel as usize != self.i {
            return false;
        }
        let n = (b.nodes as usize).min(MAX_RBF_NODES);
        self.ctrl
            .restore(v3(&b.pf), b.started != 0, v3(&b.last_tau), &b.weights[..n]);
        self.last_t = if b.last_t.is_nan() {
            None
        } else {
            Some(b.last_t)
        };
        self.seq = b.header.seq;
        true
    }

    /// The controller of vessel `i`.
    pub fn new(s: &Setup, i: usize) -> Self {
        Self {
            i,
            last_t: None,
            leader: Leader::new(&s.reference),
            offset: s.vessels[i].offset,
            ctrl: Controller::new(
                &s.controller,
                s.features,
                &s.bounds,
                VesselModel::new(&s.vessel),
            ),
            seq: 0,
        }
    }

    /// One step at the sensor block's time with the observer's estimate.
    pub fn step(
        &mut self,
        sensor: &SensorBlock,
        dist: &DisturbanceBlock,
        h: f64,
        out: &mut CommandBlock,
    ) {
        let i = self.i;
        let t = sensor.header.t;
        let dt = self.last_t.map(|t0| t - t0).unwrap_or(h);
        self.last_t = Some(t);
        let r = self.leader.desired(t, &self.offset);
        let eta = v3(&sensor.vessels[i].eta);
        let nu_hat = v3(&sensor.vessels[i].nu_hat);
        let o = self
            .ctrl
            .step(t, &eta, &nu_hat, &v3(&dist.tau_d_hat), &r, dt);
        out.header.seq = self.seq;
        out.header.step = sensor.header.step;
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
