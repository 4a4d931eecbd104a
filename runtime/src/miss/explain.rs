//! After the run: every deadline miss of the timing logs (response time, completion
//! minus release, above the task's deadline) matched with what the cuts saved
//! ([`super::Saved`]): its cpu's steal and interrupt time and counts over the `/proc`
//! samples that bracket its response time, and what ran on that cpu during it (from the
//! `sched_switch` trace); then one cause per miss and a count per cause.
//!
//! The cause is the largest interference during the miss's response time, if it is at
//! least half the lateness: steal and irq/softirq time (`/proc/stat`, pro-rated from
//! the bracketing samples to the response time), the time other threads ran on the cpu
//! (another Flotilla task, a foreign process, a kernel thread), or the cpu sitting idle
//! (the wake-up itself came late: timer, idle exit, or a hypervisor that does not
//! account steal). Otherwise, or without context, the cause is unknown.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use super::proc::IrqLayout;
use super::{PidInfo, Saved};
use crate::exec::timing_log::{col, LoadedLog, NONE};

/// Misses itemised in full: the first this many, then one in [`super::SAMPLE_EVERY`].
pub const FULL_ITEMS: usize = 32;
/// Most misses itemised.
pub const MAX_ITEMS: usize = 128;
/// Entries of `ran_instead` and `irqs` per miss.
pub const TOP: usize = 5;

/// What a miss is put down to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// The hypervisor ran another guest (steal time).
    Steal,
    /// Hardware interrupts and softirqs on the cpu.
    Interrupts,
    /// Another task of the launch ran on the cpu.
    FlotillaTask,
    /// A process that is not part of the launch ran on the cpu.
    ForeignProcess,
    /// A kernel thread ran on the cpu.
    KernelThread,
    /// The cpu was idle while the task waited: its wake-up came late.
    IdleWakeup,
    /// Nothing recorded accounts for at least half the lateness, or nothing was recorded.
    Unknown,
}

/// Misses per cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CauseCounts {
    /// [`Cause::Steal`].
    pub steal: u64,
    /// [`Cause::Interrupts`].
    pub interrupts: u64,
    /// [`Cause::FlotillaTask`].
    pub flotilla_task: u64,
    /// [`Cause::ForeignProcess`].
    pub foreign_process: u64,
    /// [`Cause::KernelThread`].
    pub kernel_thread: u64,
    /// [`Cause::IdleWakeup`].
    pub idle_wakeup: u64,
    /// [`Cause::Unknown`].
    pub unknown: u64,
    /// Of the unknown: misses outside every saved window (no context at all).
    pub without_context: u64,
}

impl CauseCounts {
    fn add(&mut self, c: Cause) {
        *match c {
            Cause::Steal => &mut self.steal,
            Cause::Interrupts => &mut self.interrupts,
            Cause::FlotillaTask => &mut self.flotilla_task,
            Cause::ForeignProcess => &mut self.foreign_process,
            Cause::KernelThread => &mut self.kernel_thread,
            Cause::IdleWakeup => &mut self.idle_wakeup,
            Cause::Unknown => &mut self.unknown,
        } += 1;
    }

    /// Every miss counted.
    pub fn total(&self) -> u64 {
        self.steal
            + self.interrupts
            + self.flotilla_task
            + self.foreign_process
            + self.kernel_thread
            + self.idle_wakeup
            + self.unknown
    }

    /// The causes with their counts, largest first, zeros left out.
    pub fn ranked(&self) -> Vec<(&'static str, u64)> {
        let mut v = vec![
            ("steal", self.steal),
            ("interrupts", self.interrupts),
            ("another Flotilla task", self.flotilla_task),
            ("a foreign process", self.foreign_process),
            ("a kernel thread", self.kernel_thread),
            ("a late wake-up of an idle cpu", self.idle_wakeup),
            ("unknown", self.unknown),
        ];
        v.retain(|x| x.1 > 0);
        v.sort_by_key(|x| std::cmp::Reverse(x.1));
        v
    }
}

/// A thread that ran on the miss's cpu during its response time.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RanInstead {
    /// Its command name (from the trace).
    pub comm: String,
    /// Its thread id (0: idle).
    pub pid: i32,
    /// `flotilla` (a task of the launch, or the launcher), `process`, `kernel` or `idle`.
    pub kind: String,
    /// The Flotilla task it belongs to (`launcher` for the launcher's own threads).
    pub task: Option<String>,
    /// How long it ran (ns).
    pub ns: u64,
}

/// Interrupts of one source on the miss's cpu between the bracketing samples.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct IrqCount {
    /// The source (`/proc/interrupts`' first column and its description).
    pub source: String,
    /// How many.
    pub count: u64,
}

/// One deadline miss with its context.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissContext {
    /// The task.
    pub task: String,
    /// Its cycle index k.
    pub k: u64,
    /// Its release, from T0 (s).
    pub release_s: f64,
    /// Wake-up minus release (ns).
    pub wake_ns: u64,
    /// Completion minus release (ns).
    pub response_ns: u64,
    /// Response time minus the deadline (ns).
    pub lateness_ns: u64,
    /// The cpu it ran on (from the trace, else the task's pinned cpu).
    pub cpu: Option<usize>,
    /// Steal time of that cpu between the samples bracketing the response time (ns).
    pub steal_ns: Option<u64>,
    /// Irq and softirq time of that cpu between those samples (ns).
    pub irq_ns: Option<u64>,
    /// The span of those samples (ns).
    pub sample_span_ns: Option<u64>,
    /// Softirqs on that cpu between those samples (`/proc/softirqs`), by kind, most first.
    #[serde(default)]
    pub softirqs: Vec<IrqCount>,
    /// Interrupts on that cpu between the `/proc/interrupts` reads around the response
    /// time (read more rarely: `irq_span_ns` apart), by source, most first.
    pub irqs: Vec<IrqCount>,
    /// The span of the `/proc/interrupts` reads of `irqs` (ns).
    #[serde(default)]
    pub irq_span_ns: Option<u64>,
    /// What else ran on that cpu from release to completion, longest first (empty
    /// without the trace).
    pub ran_instead: Vec<RanInstead>,
    /// What the miss is put down to.
    pub cause: Cause,
}

/// The `misses` section of a report: the context of the real-time run's deadline misses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissReport {
    /// Period of the `/proc/stat` and `/proc/softirqs` samples (ms).
    pub sample_ms: f64,
    /// Period of the `/proc/interrupts` reads (ms), besides one at the end of each cut
    /// window.
    #[serde(default)]
    pub irq_ms: f64,
    /// The cpus the recorder's threads were pinned to, off the real-time tasks' cpus
    /// (empty: not pinned, every cpu the launcher may use has real-time tasks).
    #[serde(default)]
    pub recorder_cpus: Vec<usize>,
    /// The scheduler trace: its source, or why it is unavailable or off.
    pub trace: String,
    /// The trace ran.
    pub trace_available: bool,
    /// Trace events the kernel dropped (its buffer overran before it was read).
    pub lost_events: u64,
    /// Rises of the tasks' summed miss count seen by the launcher during the run.
    pub rises: u64,
    /// Windows cut from the rings.
    pub windows: u64,
    /// The saved record filled up: later windows are incomplete.
    pub saved_full: bool,
    /// Deadline misses the tasks counted.
    pub counted: u64,
    /// Deadline misses in the timing logs (each itemised or counted below).
    pub logged: u64,
    /// Misses per cause (of the logged ones).
    pub causes: CauseCounts,
    /// The first misses in time order, then a sample of the rest.
    pub misses: Vec<MissContext>,
    /// What limits the record (a task without timing log, a truncated log).
    pub notes: Vec<String>,
}

/// One task's side of the matching.
#[derive(Debug, Clone)]
pub struct TaskLog {
    /// The task.
    pub name: String,
    /// Its last process.
    pub pid: Option<u32>,
    /// The cpu it is pinned to.
    pub cpu: Option<usize>,
    /// Its deadline (ns).
    pub deadline_ns: u64,
    /// Deadline misses it counted.
    pub counted: u64,
    /// Its timing log, or why there is none.
    pub log: Result<LoadedLog, String>,
}

struct Miss {
    task: usize,
    k: u64,
    release: u64,
    wake: u64,
    done: u64,
    lateness: u64,
}

/// Matches the misses of `logs` with `saved` (see the module's text).
pub fn explain(
    logs: &[TaskLog],
    saved: &Saved,
    tasks: &[(String, u32)],
    epoch_ns: u64,
    tracing: bool,
) -> MissReport {
    let mut notes = Vec::new();
    let mut all = Vec::new();
    for (i, t) in logs.iter().enumerate() {
        let log = match &t.log {
            Ok(l) => l,
            Err(why) => {
                if t.counted > 0 {
                    notes.push(format!(
                        "task {}: {} misses not itemised: {why}",
                        t.name, t.counted
                    ));
                }
                continue;
            }
        };
        let mut n = 0u64;
        for r in 0..log.len() {
            let rec = log.record(r);
            let (rel, wake, done) = (rec[col::RELEASE], rec[col::WAKE], rec[col::DONE]);
            if rel == NONE || done == NONE {
                continue;
            }
            let resp = done.max(wake).saturating_sub(rel);
            if resp > t.deadline_ns {
                n += 1;
                all.push(Miss {
                    task: i,
                    k: rec[col::K],
                    release: rel,
                    wake,
                    done: done.max(wake),
                    lateness: resp - t.deadline_ns,
                });
            }
        }
        if log.flags & crate::exec::timing_log::FLAG_TRUNCATED != 0 && t.counted > n {
            notes.push(format!(
                "task {}: its timing log covers the start of the run only ({n} of its {} misses)",
                t.name, t.counted
            ));
        }
    }
    all.sort_by_key(|m| m.release);
    if !tracing {
        notes.push("no scheduler trace: what ran instead is not known".into());
    }
    let idx = CpuIndex::new(saved);
    let mut causes = CauseCounts::default();
    let mut items = Vec::new();
    for (n, m) in all.iter().enumerate() {
        let t = &logs[m.task];
        let inside = saved
            .windows
            .iter()
            .any(|&(a, b)| a <= m.release && m.done <= b);
        let c = context(m, t, saved, &idx, tasks, epoch_ns, inside);
        causes.add(c.cause);
        if !inside {
            causes.without_context += 1;
        }
        if items.len() < MAX_ITEMS
            && (n < FULL_ITEMS || n.is_multiple_of(super::SAMPLE_EVERY as usize))
        {
            items.push(c);
        }
    }
    MissReport {
        sample_ms: 0.0,
        irq_ms: 0.0,
        recorder_cpus: Vec::new(),
        trace: String::new(),
        trace_available: tracing,
        lost_events: 0,
        rises: 0,
        windows: saved.windows.len() as u64,
        saved_full: saved.full,
        counted: logs.iter().map(|t| t.counted).sum(),
        logged: all.len() as u64,
        causes,
        misses: items,
        notes,
    }
}

/// The saved switches of each cpu, in time order.
struct CpuIndex(HashMap<u16, Vec<usize>>);

impl CpuIndex {
    fn new(s: &Saved) -> CpuIndex {
        let mut m: HashMap<u16, Vec<usize>> = HashMap::new();
        for (i, x) in s.switches.iter().enumerate() {
            m.entry(x.cpu).or_default().push(i);
        }
        for v in m.values_mut() {
            v.sort_by_key(|&i| s.switches[i].ts_ns);
        }
        CpuIndex(m)
    }
}

fn context(
    m: &Miss,
    t: &TaskLog,
    s: &Saved,
    idx: &CpuIndex,
    tasks: &[(String, u32)],
    epoch_ns: u64,
    inside: bool,
) -> MissContext {
    let mut c = MissContext {
        task: t.name.clone(),
        k: m.k,
        release_s: (m.release as f64 - epoch_ns as f64) * 1e-9,
        wake_ns: m.wake.saturating_sub(m.release),
        response_ns: m.done - m.release,
        lateness_ns: m.lateness,
        cpu: t.cpu,
        steal_ns: None,
        irq_ns: None,
        sample_span_ns: None,
        softirqs: Vec::new(),
        irqs: Vec::new(),
        irq_span_ns: None,
        ran_instead: Vec::new(),
        cause: Cause::Unknown,
    };
    if !inside {
        return c;
    }
    // The cpu: where the task was last switched in before it completed (the text trace
    // has microseconds: 1 us of slack), else the cpu its real-time thread was pinned to
    // (seen during the run), else the one it asked for.
    if let Some(cpu) = t.pid.and_then(|p| s.task_cpus.get(&p)) {
        c.cpu = Some(*cpu);
    }
    let pid = t.pid.map(|p| p as i32);
    if let Some(p) = pid {
        if let Some(sw) = s.switches.iter().rev().find(|x| {
            x.next_pid == p && x.ts_ns <= m.done + 1_000 && x.ts_ns + 1_000_000_000 > m.release
        }) {
            c.cpu = Some(sw.cpu as usize);
        }
    }
    let resp = (m.done - m.release).max(1);
    let mut shares: Vec<(Cause, u64)> = Vec::new();
    if let Some(cpu) = c.cpu {
        let a = s.samples.iter().rposition(|x| x.ts_ns <= m.release);
        let b = s.samples.iter().position(|x| x.ts_ns >= m.done);
        if let (Some(a), Some(b)) = (a, b) {
            let (a, b) = (&s.samples[a], &s.samples[b]);
            if let (Some(ca), Some(cb)) = (a.cpus.get(cpu), b.cpus.get(cpu)) {
                let span = (b.ts_ns - a.ts_ns).max(1);
                let steal = cb.steal_ns.saturating_sub(ca.steal_ns);
                let irq = (cb.irq_ns + cb.softirq_ns).saturating_sub(ca.irq_ns + ca.softirq_ns);
                c.steal_ns = Some(steal);
                c.irq_ns = Some(irq);
                c.sample_span_ns = Some(span);
                let pro = |v: u64| (v as u128 * resp.min(span) as u128 / span as u128) as u64;
                shares.push((Cause::Steal, pro(steal)));
                shares.push((Cause::Interrupts, pro(irq)));
            }
            c.softirqs = deltas(&s.softirq_layout, a, b, cpu, |x| &x.softirqs);
        }
        // The interrupt counts, from the rarer reads of /proc/interrupts around it.
        let a = s
            .samples
            .iter()
            .rposition(|x| x.has_irqs() && x.ts_ns <= m.release);
        let b = s
            .samples
            .iter()
            .position(|x| x.has_irqs() && x.ts_ns >= m.done);
        if let (Some(a), Some(b)) = (a, b) {
            let (a, b) = (&s.samples[a], &s.samples[b]);
            c.irqs = deltas(&s.layout, a, b, cpu, |x| &x.irqs);
            c.irq_span_ns = Some((b.ts_ns - a.ts_ns).max(1));
        }
        let ran = ran_on(s, idx, cpu as u16, m.release, m.done, pid, tasks);
        for (cause, kind) in [
            (Cause::FlotillaTask, "flotilla"),
            (Cause::ForeignProcess, "process"),
            (Cause::KernelThread, "kernel"),
            (Cause::IdleWakeup, "idle"),
        ] {
            shares.push((
                cause,
                ran.iter().filter(|r| r.kind == kind).map(|r| r.ns).sum(),
            ));
        }
        c.ran_instead = ran.into_iter().take(TOP).collect();
    }
    if let Some(&(cause, ns)) = shares.iter().max_by_key(|x| x.1) {
        if ns > 0 && 2 * ns >= m.lateness {
            c.cause = cause;
        }
    }
    c
}

/// The counts (`which`: interrupts or softirqs, against `layout`) of `cpu` from sample `a`
/// to `b`, nonzero, most first, at most [`TOP`].
fn deltas(
    layout: &IrqLayout,
    a: &super::Sample,
    b: &super::Sample,
    cpu: usize,
    which: impl Fn(&super::Sample) -> &Vec<u64>,
) -> Vec<IrqCount> {
    let (a, b) = (which(a), which(b));
    let nc = layout.cpus.len();
    let Some(col) = layout.cpus.iter().position(|&c| c == cpu) else {
        return Vec::new();
    };
    let mut v: Vec<IrqCount> = layout
        .sources
        .iter()
        .enumerate()
        .filter_map(|(i, src)| {
            let w = i * nc + col;
            let d = b.get(w)?.saturating_sub(*a.get(w)?);
            (d > 0).then(|| IrqCount {
                source: src.clone(),
                count: d,
            })
        })
        .collect();
    v.sort_by_key(|x| std::cmp::Reverse(x.count));
    v.truncate(TOP);
    v
}

/// Who ran on `cpu` in `[from, to]` except the task `own`, longest first.
fn ran_on(
    s: &Saved,
    idx: &CpuIndex,
    cpu: u16,
    from: u64,
    to: u64,
    own: Option<i32>,
    tasks: &[(String, u32)],
) -> Vec<RanInstead> {
    let Some(list) = idx.0.get(&cpu) else {
        return Vec::new();
    };
    let sw = |i: usize| &s.switches[list[i]];
    // Who ran at `from`: the last switch before it, or the first one after it left.
    let first_after = list.partition_point(|&i| s.switches[i].ts_ns <= from);
    let (mut cur, mut comm) = if first_after > 0 {
        let x = sw(first_after - 1);
        (x.next_pid, x.next_comm)
    } else if first_after < list.len() {
        let x = sw(first_after);
        (x.prev_pid, x.prev_comm)
    } else {
        return Vec::new();
    };
    let mut at = from;
    let mut time: HashMap<(i32, u32), u64> = HashMap::new();
    let mut i = first_after;
    loop {
        let (end, next) = if i < list.len() && sw(i).ts_ns < to {
            (sw(i).ts_ns, Some(sw(i)))
        } else {
            (to, None)
        };
        if Some(cur) != own {
            *time.entry((cur, comm)).or_default() += end.saturating_sub(at);
        }
        let Some(x) = next else { break };
        at = end;
        cur = x.next_pid;
        comm = x.next_comm;
        i += 1;
    }
    let launcher = std::process::id() as i32;
    let mut v: Vec<RanInstead> = time
        .into_iter()
        .filter(|&(_, ns)| ns > 0)
        .map(|((pid, comm), ns)| {
            let name = s.comms.name(comm).to_owned();
            let info = s.pids.get(&pid);
            let tgid = info.map_or(pid, |i: &PidInfo| i.tgid);
            let task = if tgid == launcher {
                Some("launcher".to_owned())
            } else {
                tasks
                    .iter()
                    .rev()
                    .find(|(_, p)| *p as i32 == tgid)
                    .map(|(n, _)| n.clone())
            };
            let kind = if pid == 0 {
                "idle"
            } else if task.is_some() {
                "flotilla"
            } else if info.map_or_else(|| kernel_by_name(&name), |i| i.kernel) {
                "kernel"
            } else {
                "process"
            };
            RanInstead {
                comm: name,
                pid,
                kind: kind.into(),
                task,
                ns,
            }
        })
        .collect();
    v.sort_by(|a, b| b.ns.cmp(&a.ns).then(a.pid.cmp(&b.pid)));
    v
}

/// A kernel thread, by its name alone (for threads gone before they were resolved).
fn kernel_by_name(comm: &str) -> bool {
    [
        "kworker/",
        "ksoftirqd/",
        "rcu_",
        "migration/",
        "irq/",
        "kthreadd",
        "cpuhp/",
        "kcompactd",
        "kswapd",
        "watchdog/",
        "khugepaged",
        "jbd2/",
        "idle_inject/",
    ]
    .iter()
    .any(|p| comm.starts_with(p))
}

impl MissReport {
    /// A few lines of text summarising the causes (for `report.md` and the launcher's
    /// printout).
    pub fn summary_lines(&self) -> Vec<String> {
        let mut v = Vec::new();
        if self.logged == 0 {
            v.push(format!(
                "No deadline miss in the timing logs ({} counted by the tasks).",
                self.counted
            ));
        } else {
            let causes: Vec<String> = self
                .causes
                .ranked()
                .iter()
                .map(|(c, n)| format!("{c} {n}"))
                .collect();
            v.push(format!(
                "{} deadline misses in the timing logs ({} counted by the tasks), put down to: {}{}.",
                self.logged,
                self.counted,
                causes.join(", "),
                if self.causes.without_context > 0 {
                    format!(
                        " ({} of the unknown outside every saved window)",
                        self.causes.without_context
                    )
                } else {
                    String::new()
                }
            ));
        }
        // What ran instead, summed over the itemised misses.
        let mut by: Vec<(String, u64, u64)> = Vec::new();
        for m in &self.misses {
            for r in m.ran_instead.iter().filter(|r| r.kind != "idle") {
                let name = match &r.task {
                    Some(t) => format!("{t} ({})", r.comm),
                    None => format!("{} ({}, pid {})", r.comm, r.kind, r.pid),
                };
                match by.iter_mut().find(|x| x.0 == name) {
                    Some(x) => {
                        x.1 += r.ns;
                        x.2 += 1;
                    }
                    None => by.push((name, r.ns, 1)),
                }
            }
        }
        by.sort_by_key(|x| std::cmp::Reverse(x.1));
        if !by.is_empty() {
            let top: Vec<String> = by
                .iter()
                .take(TOP)
                .map(|(n, ns, k)| format!("{n} {:.1} ms in {k}", *ns as f64 / 1e6))
                .collect();
            v.push(format!(
                "Ran instead during the {} itemised misses: {}.",
                self.misses.len(),
                top.join("; ")
            ));
        }
        v.push(format!(
            "Context: /proc/stat and /proc/softirqs every {} ms, /proc/interrupts every {} ms and at the end of each window, {}; scheduler trace {}; {} windows cut for {} rises of the miss count{}.",
            self.sample_ms,
            self.irq_ms,
            if self.recorder_cpus.is_empty() {
                "the recorder beside the real-time tasks (no cpu free of them)".to_string()
            } else {
                format!("the recorder on cpus {:?} (off the real-time tasks)", self.recorder_cpus)
            },
            self.trace,
            self.windows,
            self.rises,
            if self.lost_events > 0 {
                format!(", {} trace events lost", self.lost_events)
            } else {
                String::new()
            }
        ));
        v.extend(self.notes.iter().cloned());
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exec::timing_log::{self, TimingLog};
    use crate::miss::proc::{CpuTimes, IrqLayout};
    use crate::miss::trace::Switch;
    use crate::miss::Sample;

    /// A task with one miss in three cycles (1 ms deadline): cycle 1 released at 2 ms,
    /// woken 0.9 ms late because pid 9 `hog` ran on cpu 1 from 2.05 ms, completed at 3.2 ms.
    fn fixture(dir: &std::path::Path) -> (Vec<TaskLog>, Saved) {
        let w = timing_log::width(0);
        let mut log = TimingLog::new(w, 3);
        for (k, rel, wake, done) in [
            (0u64, 1_000_000u64, 1_010_000u64, 1_100_000u64),
            (1, 2_000_000, 2_900_000, 3_200_000),
            (2, 3_000_000, 3_300_000, 3_400_000),
        ] {
            let mut r = vec![NONE; w];
            r[col::K] = k;
            r[col::RELEASE] = rel;
            r[col::WAKE] = wake;
            r[col::DONE] = done;
            log.push(&r);
        }
        let p = timing_log::path(dir, "sensor");
        log.write(&p, 0, 0, 1_000_000).unwrap();
        let logs = vec![TaskLog {
            name: "sensor".into(),
            pid: Some(77),
            cpu: Some(0),
            deadline_ns: 1_000_000,
            counted: 1,
            log: LoadedLog::read(&p, 0, 0).map_err(|e| e.to_string()),
        }];
        let mut s = Saved::default();
        let (hog, me, idle) = (
            s.comms.intern("hog"),
            s.comms.intern("flotilla"),
            s.comms.intern("swapper/1"),
        );
        let sw = |ts, prev_pid, prev_comm, next_pid, next_comm| Switch {
            ts_ns: ts,
            cpu: 1,
            prev_pid,
            next_pid,
            next_comm,
            prev_comm,
        };
        s.switches = vec![
            sw(1_005_000, 0, idle, 77, me),
            sw(1_100_000, 77, me, 0, idle),
            sw(2_050_000, 0, idle, 9, hog),
            sw(2_900_000, 9, hog, 77, me),
            sw(3_200_000, 77, me, 0, idle),
        ];
        s.layout = IrqLayout {
            cpus: vec![0, 1],
            sources: vec!["LOC (Local timer interrupts)".into(), "RES".into()],
        };
        s.softirq_layout = IrqLayout {
            cpus: vec![0, 1],
            sources: vec!["TIMER".into(), "NET_RX".into()],
        };
        let at = |ts, steal, loc, net| Sample {
            ts_ns: ts,
            cpus: vec![
                CpuTimes::default(),
                CpuTimes {
                    steal_ns: steal,
                    ..Default::default()
                },
            ],
            softirqs: vec![0, 4, 0, net],
            irqs: vec![0, loc, 0, 0],
        };
        s.samples = vec![at(0, 0, 10, 1), at(5_000_000, 0, 15, 3)];
        s.windows = vec![(0, 5_000_000)];
        (logs, s)
    }

    #[test]
    fn a_miss_behind_a_foreign_process_is_put_down_to_it() {
        let dir = std::env::temp_dir().join(format!("flotilla-explain-{}", std::process::id()));
        let (logs, saved) = fixture(&dir);
        let r = explain(&logs, &saved, &[("sensor".into(), 77)], 0, true);
        assert_eq!((r.counted, r.logged), (1, 1));
        assert_eq!(r.causes.total(), 1);
        assert_eq!(r.causes.foreign_process, 1);
        let m = &r.misses[0];
        assert_eq!((m.task.as_str(), m.k, m.cpu), ("sensor", 1, Some(1)));
        assert_eq!(
            (m.lateness_ns, m.wake_ns, m.response_ns),
            (200_000, 900_000, 1_200_000)
        );
        assert_eq!(m.ran_instead[0].comm, "hog");
        assert_eq!(m.ran_instead[0].kind, "process");
        assert_eq!(m.ran_instead[0].ns, 850_000);
        // The idle cpu from release to the hog's start.
        assert!(m
            .ran_instead
            .iter()
            .any(|x| x.kind == "idle" && x.ns == 50_000));
        assert_eq!(
            m.irqs,
            vec![IrqCount {
                source: "LOC (Local timer interrupts)".into(),
                count: 5
            }]
        );
        assert_eq!(m.irq_span_ns, Some(5_000_000));
        assert_eq!(
            m.softirqs,
            vec![IrqCount {
                source: "NET_RX".into(),
                count: 2
            }]
        );
        assert_eq!(m.steal_ns, Some(0));
        assert_eq!(m.cause, Cause::ForeignProcess);
        assert!(
            r.summary_lines()[0].contains("a foreign process 1"),
            "{:?}",
            r.summary_lines()
        );
        // Outside every window: counted, unknown, without context.
        let mut s2 = saved;
        s2.windows = vec![(4_000_000, 5_000_000)];
        let r = explain(&logs, &s2, &[], 0, false);
        assert_eq!(
            (r.causes.unknown, r.causes.without_context, r.logged),
            (1, 1, 1)
        );
        assert_eq!(r.misses[0].cpu, Some(0), "the pinned cpu without the trace");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn without_the_trace_the_cpu_seen_in_the_run_and_the_rarer_interrupt_reads_are_used() {
        let dir = std::env::temp_dir().join(format!("flotilla-explain-nt-{}", std::process::id()));
        let (mut logs, mut saved) = fixture(&dir);
        // No trace, no pinned cpu asked for: the cpu its real-time thread had in the run.
        saved.switches.clear();
        logs[0].cpu = None;
        saved.task_cpus.insert(77, 1);
        // /proc/interrupts only at 0 and 9 ms; cheap samples at 0, 1 and 5 ms.
        let mut mid = saved.samples[0].clone();
        mid.ts_ns = 1_000_000;
        mid.irqs.clear();
        let mut late = saved.samples[1].clone();
        late.ts_ns = 9_000_000;
        late.irqs = vec![0, 40, 0, 0];
        saved.samples[1].irqs.clear();
        saved.samples.insert(1, mid);
        saved.samples.push(late);
        saved.windows = vec![(0, 9_000_000)];
        let r = explain(&logs, &saved, &[("sensor".into(), 77)], 0, false);
        let m = &r.misses[0];
        assert_eq!(m.cpu, Some(1));
        // Steal and softirqs over the cheap samples bracketing 2..3.2 ms (1 and 5 ms).
        assert_eq!(m.sample_span_ns, Some(4_000_000));
        assert_eq!(m.softirqs[0].count, 2);
        // Interrupts over the two reads of /proc/interrupts (0 and 9 ms).
        assert_eq!(m.irq_span_ns, Some(9_000_000));
        assert_eq!(m.irqs[0].count, 30);
        assert!(m.ran_instead.is_empty());
        assert!(r.notes.iter().any(|n| n.contains("no scheduler trace")));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn steal_explains_a_miss_on_an_otherwise_idle_cpu() {
        let dir = std::env::temp_dir().join(format!("flotilla-explain-st-{}", std::process::id()));
        let (logs, mut saved) = fixture(&dir);
        // No hog: the cpu idles; 5 ms of steal over the 5-ms span is 1.2 ms of the response.
        saved.switches.retain(|x| x.next_pid != 9);
        saved.switches[2].prev_pid = 0;
        saved.samples[1].cpus[1].steal_ns = 5_000_000;
        let r = explain(&logs, &saved, &[("sensor".into(), 77)], 0, true);
        assert_eq!(r.misses[0].cause, Cause::Steal);
        assert_eq!(r.causes.steal, 1);
        // Without steal the idle cpu's late wake-up is the cause.
        saved.samples[1].cpus[1].steal_ns = 0;
        let r = explain(&logs, &saved, &[("sensor".into(), 77)], 0, true);
        assert_eq!(r.misses[0].cause, Cause::IdleWakeup);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
