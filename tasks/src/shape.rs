//! The fleet's deployment shape (issue 18): the paper's roles split the way a fleet of
//! separate computers would run them.
//!
//! - the **leader** ([`LeaderTask`]) broadcasts its state eta_0 with its derivatives
//!   ([`LeaderBlock`]) at its own rate (10-50 Hz), instead of every controller computing
//!   eta_0(t) from time;
//! - the **sea** keeps the plant (the fleet's dynamics, as the simulator of a
//!   hardware-in-the-loop rig) and one **port** per vessel ([`PortTask`]) that takes that
//!   vessel's state out of the fleet block into a block of its own ([`VesselStateBlock`]),
//!   so that only one vessel's 152 bytes travel to its host, never the 12-KB fleet block;
//! - each **vessel** has its own sensor/HGO ([`VesselSensorTask`], eq 24), disturbance
//!   observer ([`VesselObserverTask`], eqs 57-61) and controller ([`VesselControllerTask`],
//!   eqs 20-46), which holds or extrapolates the leader's last broadcast between updates
//!   and counts its staleness ([`LeaderStaleness`]);
//! - one **uplink** per vessel on the sea ([`UplinkTask`]) collects what the vessel sent
//!   back (measurement, estimate, command) into one local block, which the recorder drains:
//!   a drain task reads every sample through a ring of its own host, so it cannot read a
//!   topic produced on another host, but it can read a sea task that does.
//!
//! The roles' arithmetic is the paper graph's ([`crate::roles`]), on per-vessel values.

use flotilla_ipc_types::{
    CommandBlock, DisturbanceBlock, LeaderBlock, PlantBlock, UplinkBlock, VesselSensorBlock,
    VesselStateBlock, FLAG_VALID,
};
use flotilla_runtime::block::{PortType, StateBlob};
use flotilla_runtime::task::{Clock, Inputs, StepContext, Task};

use crate::hgo::Hgo;
use crate::reference::{Leader, PoseRef};
use crate::roles::{arr, v3, ControllerTask, ObserverTask, Setup};
use crate::V3;

/// Task identifier of the leader in block headers.
pub const LEADER_SOURCE: u32 = 3;
/// A vessel's port is `PORT_BASE + i`.
pub const PORT_BASE: u32 = 3000;
/// A vessel's own sensor is `VESSEL_SENSOR_BASE + i`.
pub const VESSEL_SENSOR_BASE: u32 = 4000;
/// A vessel's uplink is `UPLINK_BASE + i`.
pub const UPLINK_BASE: u32 = 5000;

/// How a follower fills in the leader's state between two broadcasts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Between {
    /// Second-order Taylor from the last broadcast: eta_0 + eta_0' a + eta_0'' a^2 / 2,
    /// eta_0' + eta_0'' a, eta_0'' (a: the broadcast's age).
    #[default]
    Extrapolate,
    /// The last broadcast as it is (the desired pose lags by up to one broadcast period).
    Hold,
}

impl Between {
    /// The leader's state `age` seconds after the broadcast `l`.
    #[inline]
    pub fn at(self, l: &LeaderBlock, age: f64) -> PoseRef {
        let (eta, deta, ddeta) = (v3(&l.eta), v3(&l.deta), v3(&l.ddeta));
        match self {
            Between::Hold => PoseRef { eta, deta, ddeta },
            Between::Extrapolate => PoseRef {
                eta: eta + deta * age + ddeta * (0.5 * age * age),
                deta: deta + ddeta * age,
                ddeta,
            },
        }
    }
}

/// The leader: publishes eta_0 and its derivatives at its release time (its period is
/// the broadcast's: `deployment.leader_rate_hz`).
#[derive(Debug, Clone)]
pub struct LeaderTask {
    leader: Leader,
}

impl LeaderTask {
    /// The leader of a setup's reference trajectory.
    pub fn new(s: &Setup) -> Self {
        Self {
            leader: Leader::new(&s.reference),
        }
    }
}

impl Task for LeaderTask {
    type Output = LeaderBlock;

    fn inputs(&self) -> Vec<PortType> {
        Vec::new()
    }

    fn step(&mut self, ctx: &StepContext, _: &Inputs<'_>, out: &mut LeaderBlock) {
        // Real time: the state at the release (the leader's own clock); else logical time.
        let t = ctx.elapsed_s().unwrap_or(ctx.t);
        let p = self.leader.at(t);
        out.header.step = ctx.tick;
        out.header.t = t;
        out.header.source = LEADER_SOURCE;
        out.header.flags = FLAG_VALID;
        out.eta = arr(&p.eta);
        out.deta = arr(&p.deta);
        out.ddeta = arr(&p.ddeta);
    }
}

/// Vessel i's port on the sea host: its state out of the plant's fleet block.
#[derive(Debug, Clone)]
pub struct PortTask {
    i: usize,
}

impl PortTask {
    /// The port of vessel `i`.
    pub fn new(i: usize) -> Self {
        Self { i }
    }
}

impl Task for PortTask {
    type Output = VesselStateBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<PlantBlock>()]
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut VesselStateBlock) {
        let Some(p) = inputs.get::<PlantBlock>(0) else {
            return;
        };
        out.header.step = p.header.step;
        out.header.t = p.header.t;
        out.header.source = PORT_BASE + self.i as u32;
        out.header.flags = p.header.flags;
        out.vessel = self.i as u32;
        out.vessel_flags = p.vessel_flags[self.i];
        out.state = p.vessels[self.i];
    }
}

/// Vessel i's own sensor/HGO (eq 24): samples its pose (noisy with `hgo.noise_std`,
/// seeded `hgo.seed + i`) and estimates its velocity, as [`crate::roles::SensorTask`]
/// does for the whole fleet.
#[derive(Debug, Clone)]
pub struct VesselSensorTask {
    i: usize,
    h: f64,
    hgo: Hgo,
    last_t: Option<f64>,
    noise_std: V3,
    noise: crate::math::SplitMix64,
}

impl VesselSensorTask {
    /// The sensor of vessel `i`.
    pub fn new(s: &Setup, i: usize) -> Self {
        Self {
            i,
            h: s.step,
            hgo: Hgo::new(&s.hgo),
            last_t: None,
            noise_std: v3(&s.hgo.noise_std),
            noise: crate::math::SplitMix64(s.hgo.seed.wrapping_add(i as u64)),
        }
    }
}

impl Task for VesselSensorTask {
    type Output = VesselSensorBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<VesselStateBlock>()]
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut VesselSensorBlock) {
        let Some(p) = inputs.get::<VesselStateBlock>(0) else {
            return;
        };
        let h = self.h;
        let dt = self.last_t.map(|t| p.header.t - t).unwrap_or(h);
        self.last_t = Some(p.header.t);
        let mut eta = v3(&p.state.eta);
        if self.noise_std != V3::zeros() {
            for j in 0..3 {
                eta[j] += self.noise_std[j] * self.noise.gaussian();
            }
        }
        let (n, hs) = crate::math::substeps(dt, h);
        let deta = self.hgo.step_substeps(&eta, n, hs);
        out.header.step = p.header.step;
        out.header.t = p.header.t;
        out.header.source = VESSEL_SENSOR_BASE + self.i as u32;
        out.header.flags = FLAG_VALID;
        out.vessel = self.i as u32;
        out.state.eta = arr(&eta);
        out.state.nu_hat = arr(&Hgo::body_velocity(&deta, eta.z));
    }
}

/// Vessel i's disturbance observer on its own measurement and the command its port says
/// the plant applied (eqs 57-61, [`ObserverTask`]).
#[derive(Debug, Clone)]
pub struct VesselObserverTask {
    inner: ObserverTask,
    h: f64,
}

impl VesselObserverTask {
    /// The observer of vessel `i`.
    pub fn new(s: &Setup, i: usize) -> Self {
        Self {
            inner: ObserverTask::new(s, i),
            h: s.step,
        }
    }
}

impl Task for VesselObserverTask {
    type Output = DisturbanceBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![
            PortType::of::<VesselSensorBlock>(),
            PortType::of::<VesselStateBlock>(),
        ]
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut DisturbanceBlock) {
        let (Some(s), Some(p)) = (
            inputs.get::<VesselSensorBlock>(0),
            inputs.get::<VesselStateBlock>(1),
        ) else {
            return;
        };
        let (step, t) = (s.header.step, s.header.t);
        let (nu_hat, applied) = (&s.state.nu_hat, &p.state.tau_applied);
        self.inner.step_on(step, t, nu_hat, applied, self.h, out);
    }

    fn save(&self, state: &mut StateBlob) -> bool {
        Task::save(&self.inner, state)
    }

    fn restore(&mut self, state: &StateBlob) -> Result<(), String> {
        Task::restore(&mut self.inner, state)
    }

    fn fault_note(&self) -> &'static str {
        Task::fault_note(&self.inner)
    }
}

/// How stale the leader's state was at a vessel's controller over a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LeaderStaleness {
    /// What the controller did between broadcasts (`extrapolate` or `hold`).
    pub between: Between,
    /// Controller steps on a leader block that was new since its previous step.
    pub updates: u64,
    /// Controller steps on a leader block it had used already (held or extrapolated).
    pub stale_cycles: u64,
    /// The longest run of such steps in a row.
    pub longest_stale_cycles: u64,
    /// Broadcasts that never arrived: gaps in the leader's sequence numbers.
    pub lost: u64,
    /// Controller steps before any broadcast had arrived (zero thrust).
    pub no_leader_cycles: u64,
    /// The largest age of the leader's state a step used (s): the step's time minus the
    /// broadcast's.
    pub age_max_s: f64,
    /// The mean of that age over the steps (s).
    pub age_mean_s: f64,
}

/// Vessel i's controller (eqs 20-46, [`ControllerTask`]) towards the formation pose of
/// the leader's broadcast, held or extrapolated to the controller's time.
#[derive(Debug, Clone)]
pub struct VesselControllerTask {
    inner: ControllerTask,
    leader: Leader,
    offset: [f64; 2],
    h: f64,
    between: Between,
    nan_at: Option<f64>,
    stale: LeaderStaleness,
    run: u64,
    last_seq: Option<u64>,
    age_sum: f64,
}

impl VesselControllerTask {
    /// The controller of vessel `i`, filling in the leader's state `between` broadcasts.
    pub fn new(s: &Setup, i: usize, between: Between) -> Self {
        Self {
            inner: ControllerTask::new(s, i),
            leader: Leader::new(&s.reference),
            offset: s.vessels[i].offset,
            h: s.step,
            between,
            nan_at: None,
            stale: LeaderStaleness {
                between,
                ..LeaderStaleness::default()
            },
            run: 0,
            last_seq: None,
            age_sum: 0.0,
        }
    }

    /// Fault injection: a non-finite measurement once the sensor's time reaches `t` (s).
    pub fn with_nan_at(mut self, t: Option<f64>) -> Self {
        self.nan_at = t;
        self
    }

    /// The staleness counted so far.
    pub fn staleness(&self) -> &LeaderStaleness {
        &self.stale
    }

    /// Counts one step on leader block `l` (new since the last step when `fresh`) of age
    /// `age` (s).
    pub fn count(&mut self, l: &LeaderBlock, fresh: bool, age: f64) {
        let s = &mut self.stale;
        if fresh {
            s.updates += 1;
            self.run = 0;
            let seq = l.header.seq;
            if let Some(last) = self.last_seq.filter(|&last| seq > last + 1) {
                s.lost += seq - last - 1;
            }
            self.last_seq = Some(seq);
        } else {
            s.stale_cycles += 1;
            self.run += 1;
            s.longest_stale_cycles = s.longest_stale_cycles.max(self.run);
        }
        s.age_max_s = s.age_max_s.max(age);
        self.age_sum += age;
        let steps = s.updates + s.stale_cycles;
        s.age_mean_s = self.age_sum / steps as f64;
    }
}

impl Task for VesselControllerTask {
    type Output = CommandBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![
            PortType::of::<VesselSensorBlock>(),
            PortType::of::<DisturbanceBlock>(),
            PortType::of::<LeaderBlock>(),
        ]
    }

    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut CommandBlock) {
        let (Some(s), Some(d)) = (
            inputs.get::<VesselSensorBlock>(0),
            inputs.get::<DisturbanceBlock>(1),
        ) else {
            self.inner.safe_output(out);
            return;
        };
        let t = s.header.t;
        let leader = inputs
            .get::<LeaderBlock>(2)
            .filter(|l| l.header.flags & FLAG_VALID != 0);
        let Some(l) = leader else {
            // No broadcast yet (the first step, over the delay edge; in real time until
            // the first one crossed): no reference to steer to, so zero thrust, as the
            // plant's fail-safe would apply.
            self.stale.no_leader_cycles += 1;
            self.inner.safe_output(out);
            out.header.t = t;
            out.header.step = s.header.step;
            return;
        };
        let age = t - l.header.t;
        self.count(l, inputs.fresh(2), age);
        let r = self
            .leader
            .desired_of(&self.between.at(l, age), &self.offset);
        let mut m = s.state;
        if self.nan_at.is_some_and(|at| t >= at) {
            // Fault injection (configured): a non-finite measurement, once.
            self.nan_at = None;
            m.eta[0] = f64::NAN;
        }
        self.inner.step_on(s.header.step, t, &m, d, &r, self.h, out);
    }

    fn safe_output(&self, out: &mut CommandBlock) {
        Task::safe_output(&self.inner, out)
    }

    fn save(&self, state: &mut StateBlob) -> bool {
        Task::save(&self.inner, state)
    }

    fn restore(&mut self, state: &StateBlob) -> Result<(), String> {
        Task::restore(&mut self.inner, state)
    }

    fn fault_note(&self) -> &'static str {
        Task::fault_note(&self.inner)
    }

    fn report(&mut self) -> Option<serde_json::Value> {
        serde_json::to_value(&self.stale).ok()
    }
}

/// Vessel i's uplink on the sea host: what its host sent back, in one local block for
/// the recorder.
#[derive(Debug, Clone)]
pub struct UplinkTask {
    i: usize,
}

impl UplinkTask {
    /// The uplink of vessel `i`.
    pub fn new(i: usize) -> Self {
        Self { i }
    }
}

impl Task for UplinkTask {
    type Output = UplinkBlock;

    fn inputs(&self) -> Vec<PortType> {
        vec![
            PortType::of::<VesselSensorBlock>(),
            PortType::of::<DisturbanceBlock>(),
            PortType::of::<CommandBlock>(),
        ]
    }

    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut UplinkBlock) {
        if let Some(s) = inputs.get::<VesselSensorBlock>(0) {
            out.sensor = *s;
        }
        if let Some(d) = inputs.get::<DisturbanceBlock>(1) {
            out.dist = *d;
        }
        if let Some(c) = inputs.get::<CommandBlock>(2) {
            out.command = *c;
        }
        out.header.step = out.command.header.step;
        out.header.t = match ctx.clock {
            Clock::Logical => out.command.header.t,
            Clock::Wall { .. } => ctx.elapsed_s().unwrap_or(ctx.t),
        };
        out.header.source = UPLINK_BASE + self.i as u32;
        out.header.flags = out.command.header.flags & FLAG_VALID;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrapolation_follows_the_circle_closer_than_holding() {
        let p = crate::params::ReferenceParams::default();
        let leader = Leader::new(&p);
        let (t0, age) = (3.0, 0.05);
        let at = leader.at(t0);
        let l = LeaderBlock {
            eta: arr(&at.eta),
            deta: arr(&at.deta),
            ddeta: arr(&at.ddeta),
            ..Default::default()
        };
        let truth = leader.at(t0 + age).eta;
        let held = (Between::Hold.at(&l, age).eta - truth).norm();
        let extra = (Between::Extrapolate.at(&l, age).eta - truth).norm();
        assert!(
            held > 0.0 && extra < held / 10.0,
            "held {held}, extrapolated {extra}"
        );
        assert_eq!(Between::Extrapolate.at(&l, 0.0), at);
    }
}
