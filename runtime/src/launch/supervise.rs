//! The supervise loop of a launch: reaping the children, restarting restartable tasks
//! from their latest saved state, the watchdog on the status blocks (outages noticed,
//! restarted and recovered), the resource checks and the progress line.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::block::{StateBlob, StatusBlock};
use crate::clock::now_ns;
use crate::exec::process::Mode;
use crate::run::RunId;
use crate::supervisor::{ChildEvent, ChildSpec, SpawnOptions, Supervisor};
use crate::transport::{Subscriber, Transport};

use super::resources::{ResourceCheck, Schedule};
use super::{Ending, LaunchOptions};

/// One outage of a task: it died or went silent, and (perhaps) came back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    /// Task name.
    pub task: String,
    /// What happened.
    pub cause: String,
    /// When the launcher noticed (s since the epoch).
    pub noticed_s: f64,
    /// The process died (else it went silent).
    pub died: bool,
    /// When a replacement was started (s), for a death.
    pub restarted_s: Option<f64>,
    /// When the task published again (s).
    pub recovered_s: Option<f64>,
}

/// What supervision records beside the ending.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Supervision {
    /// Resource checks, in time order (only with [`LaunchOptions::resource_checks`]).
    pub checks: Vec<ResourceCheck>,
    /// Outages, in the order they were noticed.
    pub outages: Vec<Outage>,
    /// Restarts per task (tasks never restarted are absent).
    pub restarts: BTreeMap<String, u32>,
    /// The latest pid of every task, in graph order.
    pub pids: Vec<(String, u32)>,
    /// Real time: from spawning the tasks until the last was ready (the start gate).
    pub startup_s: Option<f64>,
}

/// What the supervise loop works on.
pub(super) struct Plan<'a> {
    pub names: &'a [String],
    /// Per task: it may be restarted (real time only).
    pub restartable: Vec<bool>,
    /// Per task: a drain task (off the real-time path: a silence is an outage to report,
    /// its cost lost samples it counts, not a failure of the run).
    pub drain: Vec<bool>,
    pub mode: Mode,
    pub epoch_ns: u64,
    pub duration_s: f64,
    pub tick_s: f64,
    /// The watchdog's limit (before the 500 ms of slack).
    pub watchdog: Duration,
    /// Real time, per task: a silence longer than this is an outage of the report (a
    /// frozen or stalled task, noticed long before the watchdog); `None`: off.
    pub outage_after: Vec<Option<Duration>>,
    /// Command lines of the first start (with the gate's epoch), for restarts.
    pub specs: &'a [ChildSpec],
    pub out: &'a Path,
    pub opts: &'a LaunchOptions,
    /// How a replacement is started (the run's environment, no stdin pipe).
    pub spawn: SpawnOptions,
    /// The miss recorder, told of the miss count and the pids at every poll.
    pub miss: Option<&'a crate::miss::Recorder>,
}

impl Plan<'_> {
    /// Restart delay before attempt `n` (0-based): the backoff doubled each time, at most
    /// [`super::Restart::max_backoff`].
    fn backoff(&self, n: u32) -> Duration {
        let r = &self.opts.restart;
        let ms = (r.backoff.as_millis() as u64) << n.min(10);
        Duration::from_millis(ms.min(r.max_backoff.as_millis() as u64))
    }
}

/// Status of one task as the watchdog follows it.
struct Watched {
    name: String,
    sub: Option<Subscriber<StatusBlock>>,
    last_seq: u64,
    last_change: Instant,
    /// Since when a freeze is judged: the last change, or the last time the launcher
    /// itself was held up (then it cannot tell).
    freeze_from: Instant,
}

/// Waits for every child, restarting the restartable ones that die before the end: the
/// first other failure ends the run, as do a stop request, a silent task that cannot be
/// restarted, and a run that overstays its end (real time by 10 s, lockstep by an hour).
pub(super) fn supervise(
    sup: &mut Supervisor,
    run: &RunId,
    p: &Plan<'_>,
    stop: &AtomicBool,
    sv: &mut Supervision,
    mut early: Vec<ChildEvent>,
) -> Ending {
    let who = &p.opts.name;
    let tr = Transport::open(run, "launcher");
    let mut schedule = Schedule::new(p.opts.resource_checks, p.duration_s);
    let mut status: Vec<Watched> = p
        .names
        .iter()
        .map(|n| Watched {
            name: n.clone(),
            sub: tr
                .as_ref()
                .ok()
                .and_then(|tr| tr.subscriber(&format!("status/{n}")).ok()),
            last_seq: u64::MAX,
            last_change: Instant::now(),
            freeze_from: Instant::now(),
        })
        .collect();
    let restartable = |name: &str| {
        p.names
            .iter()
            .position(|n| n == name)
            .is_some_and(|i| p.restartable[i])
    };
    let drain = |name: &str| {
        p.names
            .iter()
            .position(|n| n == name)
            .is_some_and(|i| p.drain[i])
    };
    // The latest state of every restartable task, kept to resume a replacement from.
    let mut saved_state: Vec<(String, Subscriber<StateBlob>)> = Vec::new();
    if let Ok(tr) = &tr {
        for n in p.names.iter().filter(|n| restartable(n)) {
            if let Ok(s) = tr.subscriber(&format!("state/{n}")) {
                saved_state.push((n.clone(), s));
            }
        }
    }
    let mut pending: Vec<(String, Instant)> = Vec::new();
    let duration = Duration::from_secs_f64(p.duration_s);
    let start_wait = Duration::from_nanos(p.epoch_ns.saturating_sub(now_ns()));
    let t0 = Instant::now();
    let since_epoch = |t0: Instant| t0.elapsed().as_secs_f64() - start_wait.as_secs_f64();
    let hard_end = start_wait
        + duration
        + Duration::from_secs(if p.mode == Mode::Lockstep { 3600 } else { 10 });
    let watchdog = p.watchdog;
    // A bar for a soak and for runs longer than 5 s (on a terminal), the redrawn line
    // for shorter ones, a plain line every 10 s in a log.
    let mut view = crate::progress::ProgressView::new(
        "",
        (p.duration_s * 1e3) as u64,
        crate::progress::Unit::RunMillis,
        &p.opts.progress.gauge,
        p.opts.verbose,
        p.duration_s > 5.0 || p.opts.resource_checks.is_some(),
    );
    // A line above the progress bar.
    macro_rules! say {
        ($($a:tt)*) => { view.say(&format!($($a)*)) }
    }
    let mut exited = 0usize;
    let mut last_poll = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(20));
        // The launcher itself was held up (it runs at SCHED_OTHER): the silences it sees
        // now are its own, so every task's quiet time starts again from here.
        let held_up = last_poll.elapsed() > Duration::from_millis(40);
        last_poll = Instant::now();
        if stop.load(Ordering::Relaxed) {
            return Ending::Interrupted;
        }
        for (_, s) in saved_state.iter_mut() {
            let _ = s.latest();
        }
        let elapsed = t0.elapsed();
        let in_run = elapsed < start_wait + duration;
        let mut events = std::mem::take(&mut early);
        events.extend(sup.poll());
        for ev in events {
            if ev.success() {
                exited += 1;
                continue;
            }
            let what = match &ev {
                ChildEvent::Exited { name, code } => format!("task {name} exited with code {code}"),
                ChildEvent::Signaled { name, signal } => {
                    format!("task {name} was killed by signal {signal}")
                }
            };
            let name = ev.name().to_string();
            let n = sv.restarts.get(&name).copied().unwrap_or(0);
            if restartable(&name) && in_run && n < p.opts.restart.max_restarts {
                say!(
                    "{who}: {what}; restarting it in {} ms (restart {} of at most {})",
                    p.backoff(n).as_millis(),
                    n + 1,
                    p.opts.restart.max_restarts
                );
                sv.outages.push(Outage {
                    task: name.clone(),
                    cause: what,
                    died: true,
                    noticed_s: since_epoch(t0),
                    restarted_s: None,
                    recovered_s: None,
                });
                pending.push((name, Instant::now() + p.backoff(n)));
                continue;
            }
            return Ending::Failed(what);
        }
        // Restarts that are due: resume from the last published state.
        let mut i = 0;
        while i < pending.len() {
            if Instant::now() < pending[i].1 {
                i += 1;
                continue;
            }
            let (name, _) = pending.remove(i);
            let n = sv.restarts.entry(name.clone()).or_insert(0);
            *n += 1;
            let saved = saved_state
                .iter()
                .find(|(t, _)| *t == name)
                .and_then(|(_, s)| s.held().map(|b| b.to_file_bytes()));
            let mut spec = p
                .specs
                .iter()
                .find(|s| s.name == name)
                .expect("known task")
                .clone();
            spec.args.push("--join".into());
            if let Some(bytes) = saved {
                let path = p.out.join("resume").join(format!("{name}-{n}.state"));
                if std::fs::create_dir_all(path.parent().expect("has parent"))
                    .and_then(|_| std::fs::write(&path, bytes))
                    .is_ok()
                {
                    spec.args.push("--resume".into());
                    spec.args.push(path.display().to_string());
                }
            }
            match sup.add(spec, &p.spawn) {
                Ok(pid) => {
                    if let Some(p) = sv.pids.iter_mut().find(|(t, _)| *t == name) {
                        p.1 = pid;
                    }
                    if let Some(o) = sv.outages.iter_mut().rev().find(|o| o.task == name) {
                        o.restarted_s = Some(since_epoch(t0));
                    }
                }
                Err(e) => return Ending::Failed(format!("cannot restart {name}: {e}")),
            }
        }
        if exited == p.names.len() {
            return Ending::Completed;
        }
        if elapsed > hard_end {
            return Ending::Failed(format!(
                "the run did not end within {:.0} s of its planned end",
                (hard_end - start_wait - duration).as_secs_f64()
            ));
        }
        let run_s = since_epoch(t0);
        if schedule.due(run_s) {
            let c = ResourceCheck::now(run_s, &sv.pids);
            let alive = c.tasks.iter().filter(|t| t.1.is_some()).count();
            let rss: u64 = c.tasks.iter().filter_map(|t| t.1.map(|r| r.0)).sum();
            let fds: u64 = c.tasks.iter().filter_map(|t| t.1.map(|r| r.1)).sum();
            say!("soak check at {run_s:.0} s: {alive}/{} processes alive, resident {:.1} MiB, {fds} open descriptors", c.tasks.len(), rss as f64 / 1024.0);
            sv.checks.push(c);
        }
        // Watchdog, recoveries and progress from the status blocks.
        let (mut misses, mut worst, mut step) = (0u64, 0.0f64, 0u64);
        for w in status.iter_mut() {
            let name = &w.name;
            let Some(sub) = &mut w.sub else { continue };
            if let Ok(Some(s)) = sub.latest() {
                if s.header.seq != w.last_seq {
                    w.last_seq = s.header.seq;
                    w.last_change = Instant::now();
                    w.freeze_from = w.last_change;
                    if let Some(o) = sv
                        .outages
                        .iter_mut()
                        .rev()
                        .find(|o| o.task == *name && o.recovered_s.is_none())
                    {
                        // A replaced task is back once its replacement publishes; a
                        // silent one once it publishes again.
                        let back = !o.died || o.restarted_s.is_some();
                        if back {
                            o.recovered_s = Some(since_epoch(t0));
                            say!("{who}: task {name} publishes again ({:.3} s after the outage was noticed)", since_epoch(t0) - o.noticed_s);
                        }
                    }
                }
                misses += s.deadline_misses;
                worst = worst.max(s.gauge);
                step = match &p.opts.progress.clock {
                    Some(c) if c == name => s.header.step,
                    Some(_) => step,
                    None => step.max(s.header.step),
                };
            }
            let running = elapsed > start_wait + Duration::from_millis(500)
                && (p.mode == Mode::Lockstep || in_run);
            if held_up {
                w.freeze_from = Instant::now();
            }
            let quiet = w.last_change.elapsed();
            let silent = quiet > watchdog + Duration::from_millis(500);
            let frozen_after = p
                .names
                .iter()
                .position(|n| n == name)
                .and_then(|i| p.outage_after[i]);
            let frozen_for = w.freeze_from.elapsed().min(quiet);
            // Judged inside the run only: its last cycles (and the tasks' writing of
            // their results) end every status, and are no freeze.
            let inside =
                |l: &Duration| elapsed + *l + Duration::from_millis(200) < start_wait + duration;
            if let Some(limit) =
                frozen_after.filter(|l| running && inside(l) && !silent && frozen_for > *l)
            {
                let restarting = pending.iter().any(|(q, _)| q == name);
                let open = sv
                    .outages
                    .iter()
                    .any(|o| o.task == *name && o.recovered_s.is_none());
                if !open && !restarting {
                    say!(
                        "{who}: task {name} silent for more than {} ms (frozen or stalled)",
                        limit.as_millis()
                    );
                    sv.outages.push(Outage {
                        task: name.clone(),
                        cause: format!(
                            "silent for more than {} ms (frozen or stalled)",
                            limit.as_millis()
                        ),
                        died: false,
                        noticed_s: since_epoch(t0),
                        restarted_s: None,
                        recovered_s: None,
                    });
                }
            }
            if running && silent {
                let restarting = pending.iter().any(|(q, _)| q == name);
                if restartable(name) || drain(name) {
                    let open = sv
                        .outages
                        .iter()
                        .rposition(|o| o.task == *name && o.recovered_s.is_none());
                    // An outage opened as a freeze becomes a stop once the watchdog trips.
                    let escalate = open.filter(|&k| {
                        !sv.outages[k].died && sv.outages[k].cause.starts_with("silent for")
                    });
                    if let Some(k) = escalate {
                        sv.outages[k].cause = format!(
                            "stopped publishing for more than {} ms",
                            watchdog.as_millis()
                        );
                    }
                    if (open.is_none() && !restarting) || escalate.is_some() {
                        say!(
                            "{who}: task {name} stopped publishing (silent for more than {} ms){}",
                            watchdog.as_millis(),
                            if drain(name) {
                                "; a drain task: its producers never wait for it, what it does not take in time is lost and counted"
                            } else {
                                p.opts.silent_note.as_str()
                            }
                        );
                    }
                    if open.is_none() && !restarting {
                        sv.outages.push(Outage {
                            task: name.clone(),
                            cause: format!(
                                "stopped publishing for more than {} ms",
                                watchdog.as_millis()
                            ),
                            died: false,
                            noticed_s: since_epoch(t0),
                            restarted_s: None,
                            recovered_s: None,
                        });
                    }
                } else {
                    return Ending::Failed(format!(
                        "task {name} stopped publishing (silent for more than {} ms)",
                        watchdog.as_millis()
                    ));
                }
            }
        }
        if let Some(r) = p.miss {
            r.observe(misses, &sv.pids);
        }
        view.update((step as f64 * p.tick_s * 1e3) as u64, misses, worst, "");
    }
}
