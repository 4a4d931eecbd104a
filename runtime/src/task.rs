//! The [`Task`] trait: what a user writes to run a loop under Flotilla, and its
//! type-erased form [`AnyTask`] that executors hold.
//!
//! A task is a deterministic state machine: at each of its releases it gets the logical
//! time, its latest inputs and its output block to fill. It does no I/O, reads no clock and
//! allocates nothing per step; the executor (in-process, lockstep, real time, replay)
//! decides when it runs and what it reads. The same task value runs unchanged under every
//! executor, which is why their results can be compared bit for bit.
//!
//! A task, stepped by hand with the inputs an executor would give it:
//!
//! ```
//! use flotilla_runtime::block::{PortType, StatusBlock, Tick};
//! use flotilla_runtime::task::{Clock, Inputs, Slot, StepContext, Task};
//!
//! /// Counts how many new status blocks it saw.
//! #[derive(Default)]
//! struct Watch(u64);
//! impl Task for Watch {
//!     type Output = Tick;
//!     fn inputs(&self) -> Vec<PortType> { vec![PortType::of::<StatusBlock>()] }
//!     fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut Tick) {
//!         if inputs.fresh(0) && inputs.get::<StatusBlock>(0).is_some() {
//!             self.0 += 1;
//!         }
//!         out.header.t = ctx.t;
//!     }
//! }
//!
//! let status = StatusBlock::default();
//! let mut w = Watch::default();
//! let mut out = Tick::default();
//! for (k, fresh) in [true, false, true].into_iter().enumerate() {
//!     let ctx = StepContext { tick: k as u64, k: k as u64, t: k as f64 * 1e-3,
//!                             period_s: 1e-3, clock: Clock::Logical };
//!     let slots = [Slot::new(Some(&status), fresh)];
//!     w.step(&ctx, &Inputs::new(&slots), &mut out);
//! }
//! assert_eq!(w.0, 2);
//! assert_eq!(out.header.t, 2e-3);
//! ```

use core::any::{Any, TypeId};
use core::marker::PhantomData;

use crate::block::{Digest, Header, Message, PortType, StateBlob};

/// How time passes for the executor that runs a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// Logical time (in-process, lockstep): the step covers exactly one period.
    Logical,
    /// Real time: the release, its wake-up and the run's epoch (CLOCK_MONOTONIC ns).
    Wall {
        /// Planned release of this cycle.
        release_ns: u64,
        /// When the task actually woke.
        wake_ns: u64,
        /// The run's common epoch T0.
        epoch_ns: u64,
    },
}

/// What a task is told at each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepContext {
    /// The base tick of this release (logical time `tick * tick_s`).
    pub tick: u64,
    /// This task's release index (0, 1, 2, ...).
    pub k: u64,
    /// The logical time of the release (s).
    pub t: f64,
    /// The task's own period (s).
    pub period_s: f64,
    /// The executor's clock.
    pub clock: Clock,
}

impl StepContext {
    /// Real time: seconds from the epoch to this release; `None` at logical time.
    pub fn elapsed_s(&self) -> Option<f64> {
        match self.clock {
            Clock::Logical => None,
            Clock::Wall {
                release_ns,
                epoch_ns,
                ..
            } => Some(release_ns.saturating_sub(epoch_ns) as f64 * 1e-9),
        }
    }

    /// Real time: seconds from the epoch to a CLOCK_MONOTONIC instant (e.g. an input's
    /// `publish_ns`); `None` at logical time.
    pub fn since_epoch_s(&self, ns: u64) -> Option<f64> {
        match self.clock {
            Clock::Logical => None,
            Clock::Wall { epoch_ns, .. } => Some(ns.saturating_sub(epoch_ns) as f64 * 1e-9),
        }
    }
}

/// One input of a step as an executor hands it to a task: the executor's block (a
/// shared-memory sample in the process graph), its type, and whether it is new since the
/// task's previous step. Reading it is one comparison of type ids and a cast: no virtual
/// call, no copy.
#[derive(Clone, Copy)]
pub struct Slot<'a> {
    ptr: *const (),
    id: TypeId,
    fresh: bool,
    _block: PhantomData<&'a ()>,
}

impl<'a> Slot<'a> {
    /// An input with no sample yet.
    pub fn absent() -> Slot<'a> {
        Slot {
            ptr: core::ptr::null(),
            id: TypeId::of::<()>(),
            fresh: false,
            _block: PhantomData,
        }
    }

    /// Input `block` of type `T` (absent when `None`).
    pub fn new<T: Message>(block: Option<&'a T>, fresh: bool) -> Slot<'a> {
        Slot {
            ptr: block.map_or(core::ptr::null(), |b| b as *const T as *const ()),
            id: TypeId::of::<T>(),
            fresh,
            _block: PhantomData,
        }
    }

    /// Input `block` whose type is known only at run time (absent when `None`).
    pub fn erased(block: Option<&'a dyn Any>, fresh: bool) -> Slot<'a> {
        match block {
            None => Slot {
                fresh,
                ..Slot::absent()
            },
            Some(b) => Slot {
                ptr: b as *const dyn Any as *const (),
                id: b.type_id(),
                fresh,
                _block: PhantomData,
            },
        }
    }

    /// The slot with its borrow erased, for an executor that keeps its slots between
    /// steps and refills them before each one.
    ///
    /// # Safety
    ///
    /// The slot must be read (through [`Inputs`]) only while the block it points to is
    /// alive and not written: executors refill every slot before each step and let no
    /// one write an input block during a step.
    pub(crate) unsafe fn detach(self) -> Slot<'static> {
        Slot {
            ptr: self.ptr,
            id: self.id,
            fresh: self.fresh,
            _block: PhantomData,
        }
    }

    /// Marks the slot absent (its block not yet published), keeping its type.
    #[inline]
    pub(crate) fn clear(&mut self) {
        self.ptr = core::ptr::null();
    }

    /// Sets whether the input is new since the task's previous step.
    #[inline]
    pub(crate) fn set_fresh(&mut self, fresh: bool) {
        self.fresh = fresh;
    }
}

/// A step's inputs, in the order of the task's [`Task::inputs`] (and of its `inputs` in
/// the graph description). Reading is zero-copy: a block is the executor's own (a
/// shared-memory sample in the process graph).
#[derive(Clone, Copy)]
pub struct Inputs<'a> {
    slots: &'a [Slot<'a>],
}

impl<'a> Inputs<'a> {
    /// Inputs over an executor's slots (one per input, in order).
    pub fn new(slots: &'a [Slot<'a>]) -> Inputs<'a> {
        Inputs { slots }
    }

    /// Input `i` as a `T`; `None` before its first sample (or if `i` is not a `T`: the
    /// graph is type-checked before it starts, so this does not happen in a running one).
    #[inline]
    pub fn get<T: Message>(&self, i: usize) -> Option<&'a T> {
        let s = self.slots.get(i)?;
        if s.ptr.is_null() || s.id != TypeId::of::<T>() {
            return None;
        }
        // SAFETY: the slot was made from a live `&T` (its id is `T`'s), and its block is
        // not written while the step that holds these inputs runs (`Slot::detach`).
        Some(unsafe { &*(s.ptr as *const T) })
    }

    /// Input `i`'s header.
    #[inline]
    pub fn header<T: Message>(&self, i: usize) -> Option<&'a Header> {
        self.get::<T>(i).map(|b| b.header())
    }

    /// Whether input `i` is new since this task's previous step.
    #[inline]
    pub fn fresh(&self, i: usize) -> bool {
        self.slots.get(i).is_some_and(|s| s.fresh)
    }

    /// Number of inputs.
    #[inline]
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether there are no inputs.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
}

/// A loop that Flotilla runs: typed input blocks in, one typed output block out, at the
/// task's own period.
///
/// Lifecycle: [`Task::restore`] (restarts only), [`Task::on_start`], then
/// [`Task::step`] at every release, then [`Task::on_stop`]. When the task stops or is told
/// to stop (SIGTERM), the executor publishes [`Task::safe_output`] so that downstream
/// tasks see a defined value and not the last one computed.
///
/// Every executor steps a task at a release only once each of its plain inputs has a
/// sample (a release before that counts as stale and publishes nothing); a delay input is
/// absent at tick 0. So a plain input's `Inputs::get` is never `None` inside `step`.
///
/// A task never reads a clock, sleeps, allocates or does I/O in `step`: device I/O
/// belongs in a thread of the application that hands samples to the task without locks
/// (see `examples/servo`).
pub trait Task: Send + 'static {
    /// The block this task publishes.
    type Output: Message;

    /// The block types of the task's inputs, in order. The graph's edges give each one a
    /// topic; the launcher checks each against its producer's output type before starting.
    fn inputs(&self) -> Vec<PortType>;

    /// One release: read `inputs`, fill `out`. `out` holds this task's previous output
    /// (its default before the first step) in-process; in shared memory it holds whatever
    /// the sample held: fill every field you publish.
    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut Self::Output);

    /// Called once before the first step.
    fn on_start(&mut self) {}

    /// Called once after the last step (or on a stop request).
    fn on_stop(&mut self) {}

    /// The output published when the task stops: by default the block's `Default`
    /// (zeros). A controller would publish zero thrust, a setpoint generator hold.
    fn safe_output(&self, out: &mut Self::Output) {
        *out = Self::Output::default();
    }

    /// Saves the task's state for a restart or a replay; false (the default) for a task
    /// without state.
    fn save(&self, _state: &mut StateBlob) -> bool {
        false
    }

    /// Resumes from a state [`Task::save`] wrote. The default accepts only an empty one.
    fn restore(&mut self, state: &StateBlob) -> Result<(), String> {
        if state.is_empty() {
            Ok(())
        } else {
            Err("this task keeps no state".into())
        }
    }

    /// A figure the task publishes in its status block (the worst so far is kept), e.g.
    /// a constraint ratio; 0 by default.
    fn gauge(&self) -> f64 {
        0.0
    }

    /// What a flagged output ([`crate::block::FLAG_NUMERIC_ERROR`]) means for this task,
    /// for the report's list of faults.
    fn fault_note(&self) -> &'static str {
        "the task flagged a numeric fault in its output and held its safe value"
    }

    /// What the task adds to its row of the report, once it has stopped (JSON).
    fn report(&mut self) -> Option<serde_json::Value> {
        None
    }
}

/// A [`Task`] behind a type-erased, object-safe interface, as executors hold it. Made with
/// [`boxed`].
pub trait AnyTask: Send {
    /// Input port types, in order.
    fn input_types(&self) -> Vec<PortType>;
    /// Output port type.
    fn output_type(&self) -> PortType;
    /// A fresh output block (its `Default`), boxed.
    fn new_output(&self) -> Box<dyn Any + Send>;
    /// One step writing into `out` (a block made by [`AnyTask::new_output`]).
    fn step_any(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut dyn Any);
    /// The safe output written into `out`.
    fn safe_any(&self, out: &mut dyn Any);
    /// Feeds `out` into `d`.
    fn digest_any(&self, out: &dyn Any, d: &mut Digest);
    /// Stamps `out`'s header (`seq`, `step`, `source`, no clock stamps) and feeds it into
    /// `d`: the in-process executor's publication, in one call.
    fn stamp_digest_any(&self, out: &mut dyn Any, seq: u64, step: u64, source: u32, d: &mut Digest);
    /// [`AnyTask::step_any`] then [`AnyTask::stamp_digest_any`] with the step's tick, in
    /// one call: the in-process executor's plain release (one virtual call and one type
    /// check instead of two).
    fn step_publish_any(
        &mut self,
        ctx: &StepContext,
        inputs: &Inputs<'_>,
        out: &mut dyn Any,
        seq: u64,
        source: u32,
        d: &mut Digest,
    );
    /// Copies one output block into another (both of the task's output type).
    fn copy_any(&self, from: &dyn Any, to: &mut dyn Any);
    /// The header of `out`.
    fn header_mut_any<'a>(&self, out: &'a mut dyn Any) -> &'a mut Header;
    /// [`Task::on_start`].
    fn on_start(&mut self);
    /// [`Task::on_stop`].
    fn on_stop(&mut self);
    /// [`Task::save`].
    fn save(&self, state: &mut StateBlob) -> bool;
    /// [`Task::restore`].
    fn restore(&mut self, state: &StateBlob) -> Result<(), String>;
    /// [`Task::gauge`].
    fn gauge(&self) -> f64;
    /// [`Task::report`].
    fn report(&mut self) -> Option<serde_json::Value>;
    /// The task itself, for an application that wants its concrete type back
    /// (`downcast_ref`).
    fn as_any(&self) -> &dyn Any;
    /// The task itself, mutably.
    fn as_any_mut(&mut self) -> &mut dyn Any;
    /// Runs this task as one process of the graph (lockstep or real time): the generic
    /// loop of [`crate::exec::process`], monomorphised for the task's output type.
    fn run_process(
        &mut self,
        env: &mut crate::exec::process::ProcessEnv<'_>,
    ) -> Result<(), crate::exec::process::ProcessError>;
}

/// Boxes a task for an executor.
pub fn boxed<T: Task>(t: T) -> Box<dyn AnyTask> {
    Box::new(Erased(t))
}

struct Erased<T>(T);

/// The in-process publication of `o`: its header stamped (`seq`, `step`, `source`, no
/// clock stamps) and the block fed into `d`.
#[inline(always)]
fn stamp_digest<O: Message>(o: &mut O, seq: u64, step: u64, source: u32, d: &mut Digest) {
    let h = o.header_mut();
    h.seq = seq;
    h.step = step;
    h.source = source;
    h.publish_ns = 0;
    h.sample_ns = 0;
    o.digest(d);
}

impl<T: Task> AnyTask for Erased<T> {
    fn input_types(&self) -> Vec<PortType> {
        self.0.inputs()
    }
    fn output_type(&self) -> PortType {
        PortType::of::<T::Output>()
    }
    fn new_output(&self) -> Box<dyn Any + Send> {
        Box::new(T::Output::default())
    }
    #[inline]
    fn step_any(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut dyn Any) {
        let out = out
            .downcast_mut::<T::Output>()
            .expect("the executor passes the task's own output type");
        self.0.step(ctx, inputs, out);
    }
    fn safe_any(&self, out: &mut dyn Any) {
        if let Some(o) = out.downcast_mut::<T::Output>() {
            self.0.safe_output(o);
        }
    }
    #[inline]
    fn digest_any(&self, out: &dyn Any, d: &mut Digest) {
        if let Some(o) = out.downcast_ref::<T::Output>() {
            o.digest(d);
        }
    }
    #[inline]
    fn stamp_digest_any(
        &self,
        out: &mut dyn Any,
        seq: u64,
        step: u64,
        source: u32,
        d: &mut Digest,
    ) {
        if let Some(o) = out.downcast_mut::<T::Output>() {
            stamp_digest(o, seq, step, source, d);
        }
    }
    #[inline]
    fn step_publish_any(
        &mut self,
        ctx: &StepContext,
        inputs: &Inputs<'_>,
        out: &mut dyn Any,
        seq: u64,
        source: u32,
        d: &mut Digest,
    ) {
        let o = out
            .downcast_mut::<T::Output>()
            .expect("the executor passes the task's own output type");
        self.0.step(ctx, inputs, o);
        stamp_digest(o, seq, ctx.tick, source, d);
    }
    #[inline]
    fn copy_any(&self, from: &dyn Any, to: &mut dyn Any) {
        if let (Some(f), Some(t)) = (
            from.downcast_ref::<T::Output>(),
            to.downcast_mut::<T::Output>(),
        ) {
            *t = *f;
        }
    }
    #[inline]
    fn header_mut_any<'a>(&self, out: &'a mut dyn Any) -> &'a mut Header {
        out.downcast_mut::<T::Output>()
            .expect("the executor passes the task's own output type")
            .header_mut()
    }
    fn on_start(&mut self) {
        self.0.on_start()
    }
    fn on_stop(&mut self) {
        self.0.on_stop()
    }
    fn save(&self, state: &mut StateBlob) -> bool {
        self.0.save(state)
    }
    fn restore(&mut self, state: &StateBlob) -> Result<(), String> {
        self.0.restore(state)
    }
    fn gauge(&self) -> f64 {
        self.0.gauge()
    }
    fn report(&mut self) -> Option<serde_json::Value> {
        self.0.report()
    }
    fn as_any(&self) -> &dyn Any {
        &self.0
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        &mut self.0
    }
    fn run_process(
        &mut self,
        env: &mut crate::exec::process::ProcessEnv<'_>,
    ) -> Result<(), crate::exec::process::ProcessError> {
        crate::exec::process::run::<T>(&mut self.0, env)
    }
}

/// A task that republishes its one input: a link in a graph, e.g. the transport between a
/// controller and its plant, where timing faults can be injected without touching
/// either end.
pub struct Relay<T: Message>(core::marker::PhantomData<fn() -> T>);

impl<T: Message> Default for Relay<T> {
    fn default() -> Self {
        Relay(core::marker::PhantomData)
    }
}

impl<T: Message> Task for Relay<T> {
    type Output = T;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<T>()]
    }
    fn step(&mut self, _: &StepContext, inputs: &Inputs<'_>, out: &mut T) {
        if let Some(b) = inputs.get::<T>(0) {
            *out = *b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::{StatusBlock, Tick};

    #[test]
    fn inputs_give_a_block_only_to_its_own_type_and_say_what_is_fresh() {
        let s = StatusBlock {
            cycles: 7,
            ..Default::default()
        };
        let t = Tick::default();
        let erased: &dyn Any = &t;
        let slots = [
            Slot::new(Some(&s), true),
            Slot::erased(Some(erased), false),
            Slot::new::<Tick>(None, true),
            Slot::absent(),
        ];
        let inputs = Inputs::new(&slots);
        assert_eq!(inputs.len(), 4);
        assert_eq!(inputs.get::<StatusBlock>(0).map(|b| b.cycles), Some(7));
        // The wrong type, an absent sample and an index past the end read as None.
        assert!(inputs.get::<Tick>(0).is_none());
        assert!(inputs.get::<Tick>(1).is_some());
        assert!(inputs.get::<StatusBlock>(1).is_none());
        assert!(inputs.get::<Tick>(2).is_none());
        assert!(inputs.get::<Tick>(3).is_none());
        assert!(inputs.get::<Tick>(4).is_none());
        assert_eq!(
            (0..5).map(|i| inputs.fresh(i)).collect::<Vec<_>>(),
            [true, false, true, false, false]
        );
    }
}
