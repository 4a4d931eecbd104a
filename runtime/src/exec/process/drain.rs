//! The loop of a drain task, in both modes: it pulls what its rings hold and steps once
//! per complete tick, oldest first (see [`drain`]).

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::block::Message;
use crate::clock::{now_ns, sleep_until_ns};
use crate::exec::ports::ErasedStage;
use crate::exec::timing_log::{self, col, NONE};
use crate::metrics::CycleBatch;
use crate::rt;
use crate::task::{Clock, Inputs, Slot, StepContext, Task};
use crate::transport::Publisher;

use super::output::Status;
use super::{Mode, ProcessEnv, ProcessError};

/// A drain task's inputs as the task sees them: each stage's current sample, refilled
/// into `slots` before each step.
fn staged<'a>(
    stages: &'a [Box<dyn ErasedStage>],
    fresh: &[bool],
    slots: &'a mut [Slot<'static>],
) -> Inputs<'a> {
    for ((slot, st), &f) in slots.iter_mut().zip(stages).zip(fresh) {
        // SAFETY: read only through the returned `Inputs`, which borrows the stages, so
        // no stage moves its current sample meanwhile; refilled before every step.
        *slot = unsafe { st.slot().detach() };
        slot.set_fresh(f);
    }
    Inputs::new(slots)
}

/// How long a real-time drain task waits past the run's end for its producers' last
/// samples before it takes what it has.
const DRAIN_GRACE_NS: u64 = 50_000_000;

/// The loop of a drain task ([`crate::graph::TaskSpec::drain`]), in both modes. Once per
/// period (real time: at `epoch + phase + k * period`, lockstep: every period of wall
/// time, at least 1 ms) it moves what arrived in its rings into its stages, then steps
/// the task once per tick, oldest first, on the samples of that tick, for every tick
/// that all of its inputs have passed (a producer of period `p` whose newest sample is
/// of tick `s` publishes nothing before `s + p`). That order does not depend on when
/// the drains happen, so every executor steps the task on the same inputs as the
/// in-process one. A stage three-quarters full, the run's end or a stop takes
/// everything regardless (real time: a stuck producer must not stall the recording).
/// After each drain it publishes its newest output, which tells lockstep producers how
/// far it has come.
pub(super) fn drain<T: Task>(
    task: &mut T,
    env: &mut ProcessEnv<'_>,
    out: &mut Publisher<T::Output>,
    status: &mut Status,
    block: &mut T::Output,
) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let spec = &g.spec.tasks[me];
    let types = task.inputs();
    let mut stages: Vec<Box<dyn ErasedStage>> = Vec::with_capacity(types.len());
    for (j, t) in types.iter().enumerate() {
        stages.push((t.open_stage)(
            env.transport,
            &g.ring_name(me, j),
            g.ring_depth(me, j),
        )?);
    }
    let n_in = stages.len();
    let producer_period: Vec<u64> = g.inputs[me]
        .iter()
        .map(|i| g.period_ticks[i.producer])
        .collect();
    // Lockstep: the last tick each input publishes.
    let last_tick: Vec<u64> = g.inputs[me]
        .iter()
        .map(|i| g.last_release(i.producer, env.ticks.saturating_sub(1)))
        .collect();
    // Here: the rings exist (lockstep producers wait for this before their first sample).
    out.publish(block)?;
    task.on_start();
    let realtime = env.mode == Mode::Realtime;
    if realtime {
        if env.out.rt.is_none() {
            env.out.rt = Some(rt::apply(&env.rt));
        }
        env.out.ready_ns = Some(now_ns());
        if let Some(root) = &env.start.gate_root {
            if !env.start.join {
                env.epoch_ns = crate::gate::announce_and_await(root, &spec.name)?;
            }
        }
    } else {
        if let Some(root) = &env.start.gate_root {
            env.epoch_ns = crate::gate::announce_and_await(root, &spec.name)?;
        }
        sleep_until_ns(env.epoch_ns);
    }
    let tick_s = g.tick_s();
    let period_s = spec.period_ns as f64 * 1e-9;
    let poll_ns = if realtime {
        spec.period_ns
    } else {
        spec.period_ns.clamp(1_000_000, 10_000_000)
    };
    let end_ns = env.epoch_ns + env.ticks * g.spec.tick_ns;
    let mut release = if realtime {
        env.epoch_ns + spec.phase_ns
    } else {
        now_ns()
    };
    if env.start.join {
        let now = now_ns();
        while release < now {
            release += poll_ns;
        }
    }
    let mut batch = CycleBatch::new();
    let mut fresh = vec![false; n_in];
    let mut slots = vec![Slot::absent(); n_in];
    let mut rec = vec![NONE; timing_log::width(n_in)];
    let mut k = 0u64;
    let mut drains = 0u64;
    let mut last_progress = Instant::now();
    let mut stepped_any = false;
    let stop = env.stop;
    let r = (|| -> Result<(), ProcessError> {
        loop {
            sleep_until_ns(release);
            let wake = now_ns();
            let stopping = stop.load(Ordering::Relaxed);
            let mut taken = 0;
            for st in stages.iter_mut() {
                taken += st.pull()?;
            }
            if taken > 0 {
                last_progress = Instant::now();
            }
            let finished = if realtime {
                wake >= end_ns + DRAIN_GRACE_NS
            } else {
                stages
                    .iter()
                    .zip(&last_tick)
                    .all(|(st, &l)| st.newest_step().is_some_and(|n| n >= l))
            };
            let force = stopping
                || finished
                || (realtime && stages.iter().any(|st| st.len() * 4 >= st.capacity() * 3));
            // Every tick below `passed` is complete on every input.
            let passed: Option<u64> = stages
                .iter()
                .zip(&producer_period)
                .map(|(st, &p)| st.newest_step().map(|n| n + p))
                .try_fold(u64::MAX, |m, x| x.map(|x| m.min(x)));
            let mut published_now = false;
            while let Some(t) = stages.iter().filter_map(|st| st.front_step()).min() {
                if !force && passed.is_none_or(|w| t >= w) {
                    break;
                }
                for (st, f) in stages.iter_mut().zip(fresh.iter_mut()) {
                    *f = st.front_step() == Some(t);
                    if *f {
                        st.advance();
                    }
                }
                rec.fill(NONE);
                rec[col::K] = k;
                rec[col::RELEASE] = release;
                rec[col::WAKE] = wake;
                rec[col::TICK] = t;
                for (j, st) in stages.iter().enumerate() {
                    if let Some(h) = st.current_header() {
                        rec[col::INPUTS + j] = h.seq;
                    }
                }
                // As everywhere: a step once each input has a sample.
                if stages.iter().all(|st| st.current().is_some()) {
                    let ctx = StepContext {
                        tick: t,
                        k,
                        t: t as f64 * tick_s,
                        period_s,
                        clock: if realtime {
                            Clock::Wall {
                                release_ns: release,
                                wake_ns: wake,
                                epoch_ns: env.epoch_ns,
                            }
                        } else {
                            Clock::Logical
                        },
                    };
                    task.step(&ctx, &staged(&stages, &fresh, &mut slots), block);
                    let now = now_ns();
                    rec[col::STEP] = now;
                    let sample_ns = stages[0].current_header().map_or(now, |h| h.sample_ns);
                    let h = block.header_mut();
                    h.seq = env.out.published;
                    h.step = t;
                    h.source = me as u32;
                    h.sample_ns = sample_ns;
                    block.digest(&mut env.out.digest);
                    env.out.published += 1;
                    rec[col::OUTPUT] = now;
                    published_now = true;
                    stepped_any = true;
                }
                rec[col::DONE] = now_ns();
                if realtime {
                    env.out.log.push(&rec);
                }
                k += 1;
            }
            if published_now || (!stepped_any && drains == 0) {
                let t = now_ns();
                block.header_mut().publish_ns = t;
                out.publish(block)?;
            } else {
                // A producer that subscribed to our output after our last publication
                // gets it (its history) only at a send or an update of our connections:
                // without this, a lockstep producer that opened its subscriber after our
                // first publications waited for us forever, and we for its samples.
                out.update_connections()?;
            }
            env.out.lost_inputs = stages.iter().map(|st| st.lost()).sum();
            let done = now_ns();
            batch.record(
                &mut env.out.metrics,
                wake.saturating_sub(release),
                done - wake,
                done.saturating_sub(release),
                false,
            );
            status.maybe(drains, k, &env.out.metrics, task.gauge())?;
            drains += 1;
            if stopping || finished {
                break;
            }
            if !realtime && last_progress.elapsed() > Duration::from_secs(10) {
                return Err(ProcessError::Starved {
                    what: "samples in the rings".into(),
                    tick: k,
                });
            }
            release += poll_ns;
            if !realtime {
                release = release.max(now_ns());
            }
        }
        Ok(())
    })();
    batch.flush(&mut env.out.metrics);
    r
}
