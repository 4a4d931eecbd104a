//! The real-time loop: releases at `epoch + phase + k * period`, or at the arrival of an
//! event-chained task's trigger ([`crate::graph::Chain`], bounded by its deadline from the
//! chain source's release), the newest sample of every input, stale and lost counting,
//! fault injection, saved state and the timing log.

use std::sync::atomic::Ordering;

use crate::block::{Message, StateBlob, FLAG_NUMERIC_ERROR};
use crate::clock::{now_ns, sleep_until_ns};
use crate::cycle::{CycleTimer, Release};
use crate::exec::inject::Injector;
use crate::exec::timing_log::{self, col, NONE};
use crate::metrics::Pending;
use crate::rt;
use crate::task::{Clock, StepContext, Task};
use crate::transport::Publisher;

use super::cpu::CpuSampler;
use super::inputs::{first_sample_ns, Ports};
use super::output::{stamp_and_publish, Out, Status};
use super::{ProcessEnv, ProcessError};

pub(super) fn realtime<T: Task>(
    task: &mut T,
    env: &mut ProcessEnv<'_>,
    ports: &mut Ports,
    out: &mut Out<T::Output>,
    status: &mut Status,
    block: &mut T::Output,
) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let spec = &g.spec.tasks[me];
    let mut state_port: Option<Publisher<StateBlob>> = None;
    {
        let mut probe = Box::<StateBlob>::default();
        if task.save(&mut probe) {
            state_port = Some(env.transport.publisher(&format!("state/{}", spec.name))?);
        }
    }
    if let Some(s) = env.start.resume.take() {
        task.restore(&s).map_err(ProcessError::Restore)?;
        env.out.published = s.header.seq + 1;
    }
    if env.start.join || env.out.published > 0 {
        env.out.log.set_restarted();
    }
    let mut injector = env
        .inject
        .iter()
        .find(|m| m.is_active() && m.applies_to(&spec.name))
        .map(|m| Injector::new(m, me, true));
    let depth = injector.as_ref().map_or(0, |i| i.transport_delay());
    let mut in_flight: std::collections::VecDeque<T::Output> =
        std::collections::VecDeque::with_capacity(depth + 1);
    task.on_start();
    if !env.start.slow_start.is_zero() {
        std::thread::sleep(env.start.slow_start);
    }
    // Real-time treatment only now that the ports are open: the start-up ran under
    // SCHED_OTHER and cannot hold off a running graph's tasks.
    if env.out.rt.is_none() {
        env.out.rt = Some(rt::apply(&env.rt));
    }
    env.out.ready_ns = Some(now_ns());
    let mut cycle = spec.cycle();
    // Event-chained: the releases are the chain source's (its phase), the deadline this
    // task's own, counted from them; the trigger's producer notifies the listener.
    let chain = g.chain(me).map(|c| (c, g.spec.tasks[c.source].phase_ns));
    if let Some((_, phase)) = chain {
        cycle.phase_ns = phase;
    }
    let chained = match chain {
        Some((c, _)) => Some((
            env.transport
                .listener(&g.chain_word(&spec.inputs[c.trigger].topic))?,
            c.trigger,
        )),
        None => None,
    };
    for w in g.chain_words_of(me) {
        out.main.add_wake(env.transport.notifier(&w)?);
    }
    let deadline_ns = cycle.effective_deadline_ns();
    let mut timer = if env.start.join {
        CycleTimer::new_from_now(env.epoch_ns, cycle)
    } else {
        if let Some(root) = &env.start.gate_root {
            env.epoch_ns = crate::gate::announce_and_await(root, &spec.name)?;
        }
        CycleTimer::new(env.epoch_ns, cycle)
    };
    // Every task's ports exist once the gate opens: connect to the subscribers now, before
    // the first release, instead of inside the first publication (opening each
    // subscriber's shared memory cost the first cycles hundreds of us).
    out.main.update_connections()?;
    for r in &out.rings {
        r.update_connections()?;
    }
    if let Some(p) = &state_port {
        p.update_connections()?;
    }
    let end_ns = env.epoch_ns + env.ticks * g.spec.tick_ns;
    let period = g.period_ticks[me];
    let tick_s = g.tick_s();
    let period_s = spec.period_ns as f64 * 1e-9;
    let n_in = ports.subs.len();
    let mut last_seq = vec![u64::MAX; n_in];
    let mut rec = vec![NONE; timing_log::width(n_in)];
    let stop = env.stop;
    let mut cpu = CpuSampler::start(env.cpu_sample_every);
    // The pickup and overhead of each cycle, added to their histograms a batch at a time
    // (each record into a cold 221-KB histogram cost a cache and TLB miss per cycle).
    let (mut pickup, mut overhead) = (Pending::new(), Pending::new());
    let r = (|| -> Result<(), ProcessError> {
        loop {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            cpu.before_wait();
            let mut pre_fresh = false;
            let rel: Release = match &chained {
                None => timer.wait_next(),
                Some((listener, j)) => {
                    let mut rel = timer.take_next();
                    if rel.release_ns >= end_ns {
                        break;
                    }
                    let due = rel.release_ns + deadline_ns;
                    // Until the trigger holds the sample of this release (or a later
                    // one) or the deadline passes: then on the newest inputs, as a
                    // timer-released task would.
                    loop {
                        pre_fresh |= ports.subs[*j].latest()?;
                        let held = ports.subs[*j].held_header().map(|h| h.step);
                        if let Some(step) = held.filter(|&s| s >= rel.k * period) {
                            timer.jump_to(&mut rel, step / period);
                            break;
                        }
                        if stop.load(Ordering::Relaxed) || now_ns() >= due {
                            break;
                        }
                        listener.wait_until(due)?;
                    }
                    rel.wake_ns = now_ns().max(rel.release_ns);
                    rel
                }
            };
            if rel.release_ns >= end_ns || stop.load(Ordering::Relaxed) {
                break;
            }
            let tick = rel.k * period;
            rec.fill(NONE);
            rec[col::K] = rel.k;
            rec[col::RELEASE] = rel.release_ns;
            rec[col::WAKE] = rel.wake_ns;
            rec[col::TICK] = tick;
            let mut stale = false;
            let mut absent = false;
            for j in 0..n_in {
                let fresh = ports.subs[j].latest()?
                    || (pre_fresh && chained.as_ref().is_some_and(|c| c.1 == j));
                ports.fresh[j] = fresh;
                match ports.subs[j].held_header() {
                    Some(h) => {
                        rec[col::INPUTS + j] = h.seq;
                        if fresh {
                            if last_seq[j] != u64::MAX {
                                env.out.lost_inputs += h.seq.saturating_sub(last_seq[j] + 1);
                            }
                            last_seq[j] = h.seq;
                            pickup.push(
                                rel.wake_ns.saturating_sub(h.publish_ns),
                                &mut env.out.pickup,
                            );
                        } else {
                            // Nothing new: stale, unless the producer is slower and its
                            // sample is less than one of its periods behind.
                            let p = g.inputs[me][j].producer;
                            let pp = g.period_ticks[p];
                            stale |= pp <= period || h.step + pp < g.last_release(p, tick);
                        }
                    }
                    None => {
                        if g.inputs[me][j].delay {
                            stale |= rel.k > 0;
                        } else {
                            absent = true;
                        }
                    }
                }
            }
            let mut step_ns = 0u64;
            if absent {
                timer.metrics_mut().record_stale();
            } else {
                if stale {
                    timer.metrics_mut().record_stale();
                }
                let ctx = StepContext {
                    tick,
                    k: rel.k,
                    t: tick as f64 * tick_s,
                    period_s,
                    clock: Clock::Wall {
                        release_ns: rel.release_ns,
                        wake_ns: rel.wake_ns,
                        epoch_ns: env.epoch_ns,
                    },
                };
                let sample_ns = first_sample_ns(g, me, ports).unwrap_or(rel.release_ns);
                let s0 = now_ns();
                task.step(&ctx, &ports.inputs(), block);
                let s1 = now_ns();
                step_ns = s1 - s0;
                rec[col::STEP] = s1;
                if block.header().flags & FLAG_NUMERIC_ERROR != 0 && env.out.faults.len() < 100 {
                    env.out
                        .faults
                        .push((block.header().t, task.fault_note().to_string()));
                }
                match injector.as_mut() {
                    None => {
                        rec[col::OUTPUT] = stamp_and_publish(env, me, tick, sample_ns, block, out)?;
                    }
                    Some(inj) => {
                        let d = inj.decide();
                        env.out.injected = inj.hits;
                        let h = block.header_mut();
                        h.step = tick;
                        h.source = me as u32;
                        h.sample_ns = sample_ns;
                        in_flight.push_back(*block);
                        if d.freeze_cycles > 0 {
                            sleep_until_ns(now_ns() + d.freeze_cycles as u64 * spec.period_ns);
                        }
                        if d.delay_ns > 0 {
                            sleep_until_ns(now_ns() + d.delay_ns);
                        }
                        if in_flight.len() > depth {
                            let mut b = in_flight.pop_front().expect("non-empty");
                            if !d.dropped {
                                b.header_mut().seq = env.out.published;
                                b.digest(&mut env.out.digest);
                                let t = now_ns();
                                b.header_mut().publish_ns = t;
                                out.send(&b)?;
                                env.out.published += 1;
                                env.out.latency.record_between(b.header().sample_ns, t);
                                rec[col::OUTPUT] = t;
                            }
                        }
                    }
                }
                if let Some(p) = state_port.as_mut() {
                    // Saved straight into a loaned sample: no 16-KB copy per cycle.
                    let seq = env.out.published.saturating_sub(1);
                    p.publish_in_place(|s| {
                        if !task.save(s) {
                            return false;
                        }
                        s.header.seq = seq;
                        s.header.step = tick;
                        s.header.publish_ns = now_ns();
                        true
                    })?;
                }
            }
            rec[col::DONE] = now_ns();
            env.out.log.push(&rec);
            // One clock read for the log's end and the cycle's completion.
            let c = timer.complete_at(&rel, rec[col::DONE]);
            cpu.after_cycle(step_ns, &mut env.out);
            overhead.push(c.exec_ns.saturating_sub(step_ns), &mut env.out.overhead);
            let t = rel.release_ns.saturating_sub(env.epoch_ns) as f64 * 1e-9;
            env.out
                .timeline
                .record(t, rel.wake_ns - rel.release_ns, c.missed);
            status.maybe(rel.k, tick, timer.metrics(), task.gauge())?;
            if c.abort {
                return Err(ProcessError::Abort(rel.k));
            }
        }
        Ok(())
    })();
    pickup.flush(&mut env.out.pickup);
    overhead.flush(&mut env.out.overhead);
    cpu.finish(&mut env.out);
    env.out.metrics = timer.take_metrics();
    r
}
