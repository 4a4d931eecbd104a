//! The lockstep loop: each release as soon as its inputs hold the ticks the rate semantics
//! name and the consumers it must not overrun have progressed, sleeping on a wake-up
//! between checks ([`wait_for`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::clock::{now_ns, sleep_until_ns};
use crate::exec::ports::ErasedSubscriber;
use crate::metrics::CycleBatch;
use crate::task::{Clock, StepContext, Task};
use crate::transport::{Listener, TransportError};

use super::inputs::{at_least, at_tick, first_sample_ns, Ports};
use super::output::{stamp_and_publish, Out, Status};
use super::{ProcessEnv, ProcessError};

/// Waits (blocking on the wake-up, never spinning) until `ready` holds; `idle` runs
/// whenever a wait times out (a late subscriber gets the history sample only once the
/// publisher updates its connections).
fn wait_for(
    listener: &Listener,
    stop: &AtomicBool,
    what: &str,
    tick: u64,
    mut ready: impl FnMut() -> Result<bool, TransportError>,
    idle: &dyn Fn() -> Result<(), TransportError>,
) -> Result<(), ProcessError> {
    if ready()? {
        return Ok(());
    }
    // The clock is read only after a wait that timed out (50 ms without a notification)
    // or every 16th futile wake-up, not on every wake-up.
    let mut start: Option<Instant> = None;
    let mut last_idle = None;
    let mut futile = 0u32;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(ProcessError::Stopped {
                what: what.into(),
                tick,
            });
        }
        let woken = listener.wait(Duration::from_millis(50))?;
        if ready()? {
            return Ok(());
        }
        futile = futile.wrapping_add(woken as u32);
        if woken && !futile.is_multiple_of(16) {
            continue;
        }
        let now = Instant::now();
        let start = *start.get_or_insert(now);
        if !woken || now - *last_idle.get_or_insert(start) >= Duration::from_millis(50) {
            last_idle = Some(now);
            idle()?;
        }
        if now - start > Duration::from_secs(10) {
            return Err(ProcessError::Starved {
                what: what.into(),
                tick,
            });
        }
    }
}

pub(super) fn lockstep<T: Task>(
    task: &mut T,
    env: &mut ProcessEnv<'_>,
    ports: &mut Ports,
    out: &mut Out<T::Output>,
    drains: &mut [(usize, Box<dyn ErasedSubscriber>)],
    status: &mut Status,
    block: &mut T::Output,
) -> Result<(), ProcessError> {
    let g = env.graph;
    let me = env.me;
    let tr = env.transport;
    let spec = &g.spec.tasks[me];
    // Wake-ups, derived from the edges: listen on our word; notify the words of the
    // tasks our publication may make ready.
    let listener = tr.listener(&format!("wake/{}", g.wake_name(me, env.shared_wake)))?;
    let mut woken: Vec<String> = Vec::new();
    for c in 0..g.len() {
        if c != me && g.wakers(c).contains(&me) {
            let w = g.wake_name(c, env.shared_wake);
            if !woken.contains(&w) {
                woken.push(w);
            }
        }
    }
    for w in &woken {
        out.main.add_wake(tr.notifier(&format!("wake/{w}"))?);
    }
    // Across hosts the bridge is woken by the bridge ring's publisher (see `process`).
    // Acks: the consumers we must not overrun, by their outputs' headers.
    let mut acks: Vec<(usize, Box<dyn ErasedSubscriber>)> = Vec::new();
    for &c in &g.acks()[me] {
        let t = env.output_types[c];
        acks.push((c, (t.open)(tr, &g.spec.tasks[c].output)?));
    }
    let what = format!(
        "inputs ({})",
        spec.inputs
            .iter()
            .map(|e| e.topic.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    task.on_start();
    // Ports open: the start gate (a launch on one host) gives the epoch once every task
    // is this far; otherwise the launcher fixed it ahead.
    if let Some(root) = &env.start.gate_root {
        env.epoch_ns = crate::gate::announce_and_await(root, &spec.name)?;
    }
    sleep_until_ns(env.epoch_ns);
    let mut batch = CycleBatch::new();
    let period = g.period_ticks[me];
    let tick_s = g.tick_s();
    let period_s = spec.period_ns as f64 * 1e-9;
    let mut t0 = now_ns();
    let mut tick = 0u64;
    let mut k = 0u64;
    let mut prev_want: Vec<Option<u64>> = vec![None; ports.subs.len()];
    // Per drain task: how far behind us it may be (half its ring), fixed for the run.
    let lags: Vec<u64> = drains.iter().map(|(c, _)| g.drain_lag(me, *c)).collect();
    let r = (|| -> Result<(), ProcessError> {
        while tick < env.ticks {
            for j in 0..ports.subs.len() {
                ports.want[j] = g.wanted(me, j, tick);
            }
            wait_for(
                &listener,
                env.stop,
                &what,
                tick,
                || {
                    for j in 0..ports.subs.len() {
                        if let Some(w) = ports.want[j] {
                            if !at_tick(&mut *ports.subs[j], w)? {
                                return Ok(false);
                            }
                        }
                    }
                    for (c, s) in acks.iter_mut() {
                        if let Some(w) = g.ack_wanted(me, *c, tick) {
                            if !at_least(&mut **s, w)? {
                                return Ok(false);
                            }
                        }
                    }
                    // A drain task must have taken all but half a ring of our samples
                    // (and be there at all: its rings exist once it has published).
                    for ((_, s), lag) in drains.iter_mut().zip(&lags) {
                        let w = tick.saturating_sub(*lag);
                        if !at_least(&mut **s, w)? {
                            return Ok(false);
                        }
                    }
                    Ok(true)
                },
                &|| out.main.update_connections(),
            )?;
            let t1 = now_ns();
            for ((fresh, want), prev) in ports.fresh.iter_mut().zip(&ports.want).zip(&mut prev_want)
            {
                // New since the previous release, as in-process: the wanted tick moved.
                *fresh = want.is_some() && want != prev;
                *prev = *want;
            }
            let ctx = StepContext {
                tick,
                k,
                t: tick as f64 * tick_s,
                period_s,
                clock: Clock::Logical,
            };
            task.step(&ctx, &ports.inputs(), block);
            let sample_ns = first_sample_ns(g, me, ports).unwrap_or(t1);
            let t2 = stamp_and_publish(env, me, tick, sample_ns, block, out)?;
            batch.record(&mut env.out.metrics, t1 - t0, t2 - t1, t2 - t0, false);
            env.out
                .timeline
                .record(tick as f64 * tick_s, t1 - t0, false);
            status.maybe(k, tick, &env.out.metrics, task.gauge())?;
            t0 = t2;
            tick += period;
            k += 1;
        }
        Ok(())
    })();
    batch.flush(&mut env.out.metrics);
    r
}
