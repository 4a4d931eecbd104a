//! A process's inputs ([`Ports`]): opening them, the samples a step sees, and the checks
//! of which tick an input holds.

use crate::exec::ports::ErasedSubscriber;
use crate::graph::Graph;
use crate::task::{Inputs, Slot};
use crate::transport::TransportError;

use super::{Mode, ProcessEnv};

/// The inputs of a process: one erased subscriber per edge.
pub(super) struct Ports {
    pub(super) subs: Vec<Box<dyn ErasedSubscriber>>,
    pub(super) fresh: Vec<bool>,
    /// The step's inputs, refilled before each step ([`Ports::inputs`]).
    pub(super) slots: Vec<Slot<'static>>,
    /// Lockstep: the tick each input must hold at this release (`None`: absent).
    pub(super) want: Vec<Option<u64>>,
    pub(super) lockstep: bool,
}

impl Ports {
    /// The step's inputs: each subscriber's held sample (lockstep: only the wanted ones),
    /// with its freshness.
    #[inline]
    pub(super) fn inputs(&mut self) -> Inputs<'_> {
        for (j, sub) in self.subs.iter().enumerate() {
            let slot = if self.lockstep && self.want[j].is_none() {
                Slot::absent()
            } else {
                sub.slot()
            };
            // SAFETY: the slots are read only through the returned `Inputs`, which
            // borrows the ports, so no subscriber moves or drops its sample meanwhile;
            // they are refilled here before every step.
            let mut slot = unsafe { slot.detach() };
            slot.set_fresh(self.fresh[j]);
            self.slots[j] = slot;
        }
        Inputs::new(&self.slots)
    }
}

/// Whether `s` holds a sample of tick `w` (receiving at most once, and not at all when
/// it already holds it).
#[inline]
pub(super) fn at_tick(s: &mut dyn ErasedSubscriber, w: u64) -> Result<bool, TransportError> {
    if s.held_header().is_some_and(|h| h.step == w) {
        return Ok(true);
    }
    s.latest_once()?;
    Ok(s.held_header().is_some_and(|h| h.step == w))
}

/// Whether `s` holds a sample of tick `w` or later.
#[inline]
pub(super) fn at_least(s: &mut dyn ErasedSubscriber, w: u64) -> Result<bool, TransportError> {
    if s.held_header().is_some_and(|h| h.step >= w) {
        return Ok(true);
    }
    s.latest_once()?;
    Ok(s.held_header().is_some_and(|h| h.step >= w))
}

pub(super) fn open_inputs(
    env: &ProcessEnv<'_>,
    types: &[crate::block::PortType],
) -> Result<Ports, TransportError> {
    let spec = &env.graph.spec.tasks[env.me];
    let mut subs = Vec::with_capacity(types.len());
    for (e, t) in spec.inputs.iter().zip(types) {
        subs.push((t.open)(env.transport, &e.topic)?);
    }
    Ok(Ports {
        fresh: vec![false; subs.len()],
        slots: vec![Slot::absent(); subs.len()],
        want: vec![None; subs.len()],
        subs,
        lockstep: env.mode == Mode::Lockstep,
    })
}

/// The oldest sample time of the plain inputs (the chain's sample), if any.
#[inline]
pub(super) fn first_sample_ns(g: &Graph, me: usize, ports: &Ports) -> Option<u64> {
    // The oldest data behind this output: the earliest `sample_ns` of the plain inputs
    // (normally all the same instant; one frozen upstream task makes it old, and a
    // consumer that checks the age of its data sees it).
    g.inputs[me]
        .iter()
        .zip(&ports.subs)
        .filter(|(i, _)| !i.delay)
        .filter_map(|(_, s)| s.held_header().map(|h| h.sample_ns))
        .min()
}
