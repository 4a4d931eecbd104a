//! Why a cycle missed (issue 17, goal 8): the context of every deadline miss of a
//! real-time launch, recorded by the launcher, never by a task.
//!
//! A [`Recorder`] runs one or two threads in the launcher's process, at SCHED_OTHER and,
//! where the placement leaves a cpu without real-time tasks, pinned there:
//!
//! - the **sampler** reads every cpu's steal, irq and softirq time (`/proc/stat`) and its
//!   softirq counts (`/proc/softirqs`) every [`MissOptions::sample_ms`], and every cpu's
//!   interrupt counts (`/proc/interrupts`) every [`MissOptions::irq_ms`] and at the end of
//!   each cut window, into a preallocated ring of the last [`MissOptions::ring_s`]
//!   seconds. The files stay open and are read with one `pread` each: on a kernel without
//!   full preemption a read is a stretch that a real-time wake-up on that cpu waits behind,
//!   and `/proc/interrupts` walks every possible interrupt number (64 us here, against
//!   10 us for `/proc/stat` and 6 us for `/proc/softirqs`), so it is the rare one;
//! - the **tracer** (opt-in, [`MissOptions::trace`]), where tracefs is there and
//!   permitted, reads the `sched_switch` events of a private ftrace instance ([`trace`])
//!   into a ring of compact records.
//!
//! The launcher's supervise loop tells the recorder the tasks' summed miss count from
//! their status blocks ([`Recorder::observe`]); when it rises, the sampler **cuts** the
//! window around it out of both rings (from [`BACK_NS`] before the rise to [`LAG_NS`]
//! after it, so that the trace reader has caught up) into the saved record: the first
//! [`FULL_CUTS`] rises, then one in [`SAMPLE_EVERY`]. After the run,
//! [`Recorder::finish`] matches every miss of the tasks' timing logs (task, release, wake,
//! done, lateness) with its cpu's steal and interrupt deltas and what ran on that cpu
//! during its response time ([`explain`]), and gives the `misses` section of the reports
//! ([`MissReport`]).

pub mod explain;
pub mod proc;
pub mod trace;

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::clock::now_ns;

pub use explain::{Cause, CauseCounts, IrqCount, MissContext, MissReport, RanInstead, TaskLog};
use proc::{CpuTimes, IrqLayout};
use trace::{Comms, Switch};

/// A cut starts this long before the rise of the miss count that asked for it (the
/// status blocks and the launcher's 20-ms poll report a miss tens of ms late).
pub const BACK_NS: u64 = 500_000_000;
/// A cut is made this long after the rise, once the trace reader has caught up.
pub const LAG_NS: u64 = 150_000_000;
/// Longest a cut waits for the trace reader to catch up with its end.
pub const MAX_WAIT_NS: u64 = 2_000_000_000;
/// Rises of the miss count that are all cut.
pub const FULL_CUTS: u64 = 32;
/// After [`FULL_CUTS`], one rise in this many is cut.
pub const SAMPLE_EVERY: u64 = 16;
/// Most trace records kept in cuts (32 bytes each).
pub const MAX_SAVED_SWITCHES: usize = 1 << 20;
/// Most `/proc` samples kept in cuts.
pub const MAX_SAVED_SAMPLES: usize = 20_000;

/// What the recorder does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissOptions {
    /// Period of the `/proc/stat` and `/proc/softirqs` samples (ms).
    pub sample_ms: f64,
    /// Period of the `/proc/interrupts` reads (ms), besides one at the end of each cut
    /// window.
    pub irq_ms: f64,
    /// Seconds of samples and trace the rings hold (at least the cut's lead plus two
    /// `/proc/interrupts` periods are kept).
    pub ring_s: f64,
    /// Trace `sched_switch` where tracefs allows it.
    pub trace: bool,
    /// Trace records the ring holds.
    pub trace_records: usize,
}

impl Default for MissOptions {
    /// 10-ms samples, `/proc/interrupts` every second, 2-s rings, no trace (a ring of
    /// 2^18 records when it is turned on).
    fn default() -> MissOptions {
        MissOptions {
            sample_ms: 10.0,
            irq_ms: 1000.0,
            ring_s: 2.0,
            trace: false,
            trace_records: 1 << 18,
        }
    }
}

/// One `/proc` sample: every cpu's times and softirq counts at `ts_ns`, and its
/// interrupt counts when `/proc/interrupts` was read with it.
#[derive(Debug, Clone, Default)]
pub struct Sample {
    /// CLOCK_MONOTONIC time of the read (ns).
    pub ts_ns: u64,
    /// Per cpu (index: cpu number).
    pub cpus: Vec<CpuTimes>,
    /// Softirq counts, source-major against [`Saved::softirq_layout`].
    pub softirqs: Vec<u64>,
    /// Interrupt counts, source-major ([`proc::parse_interrupts`]); empty when
    /// `/proc/interrupts` was not read with this sample.
    pub irqs: Vec<u64>,
}

impl Sample {
    /// Whether the sample holds interrupt counts.
    pub fn has_irqs(&self) -> bool {
        !self.irqs.is_empty()
    }
}

/// What a thread of the trace was (resolved while the run goes, from `/proc`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PidInfo {
    /// Its thread group (process) id.
    pub tgid: i32,
    /// A kernel thread.
    pub kernel: bool,
}

/// What the cuts saved, for [`explain`].
#[derive(Debug, Default)]
pub struct Saved {
    /// `/proc` samples, in time order.
    pub samples: Vec<Sample>,
    /// `sched_switch` records, in time order per cpu.
    pub switches: Vec<Switch>,
    /// The names of the records.
    pub comms: Comms,
    /// The layout of the samples' interrupt counts.
    pub layout: IrqLayout,
    /// The layout of the samples' softirq counts (`/proc/softirqs`).
    pub softirq_layout: IrqLayout,
    /// The cpu each task process's real-time thread is pinned to (by pid), as seen
    /// during the run (the cpu of a miss without the trace).
    pub task_cpus: HashMap<u32, usize>,
    /// The threads of the records, as resolved during the run.
    pub pids: HashMap<i32, PidInfo>,
    /// Windows cut: (from, to) CLOCK_MONOTONIC ns.
    pub windows: Vec<(u64, u64)>,
    /// A cut was cut short because [`MAX_SAVED_SWITCHES`] or [`MAX_SAVED_SAMPLES`] was
    /// reached.
    pub full: bool,
}

struct TraceRing {
    ring: VecDeque<Switch>,
    comms: Comms,
    lost: u64,
}

struct Shared {
    stop: AtomicBool,
    misses: AtomicU64,
    samples: Mutex<VecDeque<Sample>>,
    trace: Mutex<TraceRing>,
    saved: Mutex<Saved>,
    /// The launch's task processes (name, pid), latest first seen.
    tasks: Mutex<Vec<(String, u32)>>,
    layout: IrqLayout,
    softirq_layout: IrqLayout,
    /// The cpus of the tasks' real-time threads, by pid.
    task_cpus: Mutex<HashMap<u32, usize>>,
    /// The cpus the recorder's threads are pinned to (empty: not pinned), and a count of
    /// its changes (the tracer follows the sampler's choice).
    own_cpus: Mutex<Vec<usize>>,
    own_gen: AtomicU64,
    /// The launcher's cpus at the start.
    launcher_cpus: Vec<usize>,
    rises: AtomicU64,
    /// The time of the newest trace record read (0: none yet, or no trace).
    trace_upto: AtomicU64,
    /// The tracer runs.
    tracing: AtomicBool,
}

/// The miss recorder of one launch: its threads, rings and trace instance.
pub struct Recorder {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    instance: Option<trace::Instance>,
    trace_note: String,
    opts: MissOptions,
}

impl Recorder {
    /// Starts the sampler and, with [`MissOptions::trace`] and where tracefs allows it,
    /// the tracer.
    pub fn start(opts: MissOptions) -> Recorder {
        let layout =
            IrqLayout::of(&std::fs::read_to_string("/proc/interrupts").unwrap_or_default());
        let softirq_layout =
            IrqLayout::of(&std::fs::read_to_string("/proc/softirqs").unwrap_or_default());
        // The ring covers a cut's lead and the /proc/interrupts read before it.
        let ring_ms = (opts.ring_s * 1e3).max(BACK_NS as f64 * 1e-6 + 2.0 * opts.irq_ms);
        let n_samples = ((ring_ms / opts.sample_ms).ceil() as usize).max(2);
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            misses: AtomicU64::new(0),
            samples: Mutex::new(VecDeque::with_capacity(n_samples)),
            trace: Mutex::new(TraceRing {
                ring: VecDeque::with_capacity(if opts.trace { opts.trace_records } else { 0 }),
                comms: Comms::default(),
                lost: 0,
            }),
            saved: Mutex::new(Saved::default()),
            tasks: Mutex::new(Vec::new()),
            layout,
            softirq_layout,
            task_cpus: Mutex::new(HashMap::new()),
            own_cpus: Mutex::new(Vec::new()),
            own_gen: AtomicU64::new(0),
            launcher_cpus: crate::rt::allowed_cpus(),
            rises: AtomicU64::new(0),
            trace_upto: AtomicU64::new(0),
            tracing: AtomicBool::new(false),
        });
        let mut threads = Vec::new();
        let (mut instance, mut trace_note) = (None, String::from("off (graph.miss_trace = false)"));
        if opts.trace {
            match trace::Instance::create(4096) {
                Ok(inst) => match inst.open_pipe() {
                    Ok(pipe) => {
                        trace_note =
                            format!("sched_switch from ftrace instance {}", inst.dir().display());
                        shared.tracing.store(true, Ordering::Relaxed);
                        let s = shared.clone();
                        let cap = opts.trace_records;
                        if let Ok(h) = std::thread::Builder::new()
                            .name("miss-trace".into())
                            .spawn(move || trace_loop(&s, pipe, cap))
                        {
                            threads.push(h);
                        }
                        instance = Some(inst);
                    }
                    Err(e) => trace_note = format!("unavailable: cannot open trace_pipe: {e}"),
                },
                Err(why) => trace_note = format!("unavailable: {why}"),
            }
        }
        let s = shared.clone();
        if let Ok(h) = std::thread::Builder::new()
            .name("miss-sampler".into())
            .spawn(move || sample_loop(&s, opts, n_samples))
        {
            threads.push(h);
        }
        Recorder {
            shared,
            threads,
            instance,
            trace_note,
            opts,
        }
    }

    /// Whether the trace runs.
    pub fn tracing(&self) -> bool {
        self.instance.is_some()
    }

    /// What the trace is: its source, or why it is unavailable or off.
    pub fn trace_note(&self) -> &str {
        &self.trace_note
    }

    /// The supervise loop's news: the tasks' summed miss count and their processes.
    pub fn observe(&self, misses: u64, tasks: &[(String, u32)]) {
        self.shared.misses.fetch_max(misses, Ordering::Relaxed);
        if let Ok(mut t) = self.shared.tasks.lock() {
            for (n, p) in tasks {
                if !t.iter().any(|(m, q)| m == n && q == p) {
                    t.push((n.clone(), *p));
                }
            }
        }
    }

    /// Stops the threads and removes the trace instance, then explains every miss of
    /// `logs` ([`explain::explain`]).
    pub fn finish(mut self, logs: &[TaskLog], epoch_ns: u64) -> MissReport {
        self.stop();
        let mut saved = std::mem::take(&mut *self.shared.saved.lock().expect("saved"));
        saved.layout = self.shared.layout.clone();
        saved.softirq_layout = self.shared.softirq_layout.clone();
        saved.task_cpus = copy_of(&self.shared.task_cpus);
        let tasks = copy_of(&self.shared.tasks);
        let lost = self.shared.trace.lock().map(|t| t.lost).unwrap_or(0);
        let mut r = explain::explain(logs, &saved, &tasks, epoch_ns, self.tracing());
        r.sample_ms = self.opts.sample_ms;
        r.irq_ms = self.opts.irq_ms;
        r.recorder_cpus = copy_of(&self.shared.own_cpus);
        r.trace = self.trace_note.clone();
        r.trace_available = self.instance.is_some();
        r.lost_events = lost;
        r.rises = self.shared.rises.load(Ordering::Relaxed);
        r.windows = saved.windows.len() as u64;
        r.saved_full = saved.full;
        self.instance = None;
        r
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for h in self.threads.drain(..) {
            let _ = h.join();
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop();
        // The instance goes after its reader closed the pipe.
        self.instance = None;
    }
}

fn trace_loop(s: &Shared, mut pipe: std::fs::File, cap: usize) {
    let (mut buf, mut chunk) = (Vec::with_capacity(1 << 17), vec![0u8; 1 << 16]);
    let mut batch: Vec<Switch> = Vec::with_capacity(4096);
    let mut comms = Comms::default();
    let mut lost = 0u64;
    let mut gen = 0u64;
    while !s.stop.load(Ordering::Relaxed) {
        follow_pinning(s, &mut gen);
        let n = trace::drain_pipe(&mut pipe, &mut buf, &mut chunk, &mut lost, |l| {
            batch.extend(trace::parse_switch(l, &mut comms))
        });
        let Ok(mut t) = s.trace.lock() else { return };
        if !batch.is_empty() || t.lost != lost {
            for sw in batch.drain(..) {
                if t.ring.len() == cap {
                    t.ring.pop_front();
                }
                t.ring.push_back(sw);
            }
            t.lost = lost;
            if let Some(x) = t.ring.back() {
                s.trace_upto.store(x.ts_ns, Ordering::Relaxed);
            }
            // The ring's names: the reader's, shared at the end of each read.
            if t.comms.len() != comms.len() {
                t.comms = comms.clone();
            }
        }
        drop(t);
        match n {
            Ok(0) => std::thread::sleep(Duration::from_millis(5)),
            Ok(_) => {}
            Err(_) => return,
        }
    }
}

/// The `/proc` files of the samples, kept open and read with one `pread` each.
struct ProcFiles {
    stat: Option<std::fs::File>,
    softirqs: Option<std::fs::File>,
    interrupts: Option<std::fs::File>,
    buf: Vec<u8>,
}

impl ProcFiles {
    fn open() -> ProcFiles {
        let f = |p: &str| std::fs::File::open(p).ok();
        ProcFiles {
            stat: f("/proc/stat"),
            softirqs: f("/proc/softirqs"),
            interrupts: f("/proc/interrupts"),
            buf: vec![0; 1 << 16],
        }
    }
}

/// The whole of a kept-open `/proc` file, read from offset 0 in one `pread` (a seq_file
/// regenerates its text on every read; a second read at the end would generate it twice):
/// the buffer grows when the text filled it. Empty when the file is not there.
fn pread_all<'b>(f: &Option<std::fs::File>, buf: &'b mut Vec<u8>) -> &'b str {
    use std::os::unix::fs::FileExt;
    let Some(f) = f else { return "" };
    loop {
        match f.read_at(buf, 0) {
            Ok(n) if n == buf.len() && buf.len() < 1 << 24 => {
                let l = buf.len();
                buf.resize(2 * l, 0);
            }
            Ok(n) => return std::str::from_utf8(&buf[..n]).unwrap_or(""),
            Err(_) => return "",
        }
    }
}

fn read_sample(s: &Shared, files: &mut ProcFiles, into: &mut Sample, irqs: bool) {
    into.ts_ns = now_ns();
    let text = pread_all(&files.stat, &mut files.buf);
    proc::parse_stat(text, &mut into.cpus);
    let text = pread_all(&files.softirqs, &mut files.buf);
    into.softirqs.resize(s.softirq_layout.words(), 0);
    proc::parse_interrupts(text, &s.softirq_layout, &mut into.softirqs);
    into.irqs.clear();
    if irqs && s.layout.words() > 0 {
        let text = pread_all(&files.interrupts, &mut files.buf);
        into.irqs.resize(s.layout.words(), 0);
        proc::parse_interrupts(text, &s.layout, &mut into.irqs);
    }
}

/// How often the sampler looks for new task processes (their real-time cpus).
const PLACE_EVERY_NS: u64 = 500_000_000;

fn sample_loop(s: &Shared, opts: MissOptions, cap: usize) {
    let period = Duration::from_secs_f64(opts.sample_ms * 1e-3);
    let irq_period = (opts.irq_ms * 1e6) as u64;
    let mut files = ProcFiles::open();
    let mut seen = 0u64;
    let mut pending: Option<(u64, u64)> = None; // (from, due)
    let mut last_irqs = 0u64;
    let mut placed = (0usize, 0u64); // (tasks seen, when)
    let mut gen = 0u64;
    let mut next = std::time::Instant::now();
    loop {
        let stopping = s.stop.load(Ordering::Relaxed);
        let now = now_ns();
        let m = s.misses.load(Ordering::Relaxed);
        if m > seen {
            seen = m;
            let rise = s.rises.fetch_add(1, Ordering::Relaxed) + 1;
            if pending.is_none() && (rise <= FULL_CUTS || rise.is_multiple_of(SAMPLE_EVERY)) {
                pending = Some((now.saturating_sub(BACK_NS), now + LAG_NS));
            }
        }
        // A cut due now ends on a read of /proc/interrupts (the end of the bracket of every
        // miss in it): at most one a cut, and cuts are bounded (FULL_CUTS, then one rise in
        // SAMPLE_EVERY), so a storm of misses does not multiply the costly reads.
        let cutting = pending.is_some_and(|(_, due)| {
            // Due once the trace reader has caught up with the due time (a reader held up
            // on a loaded machine delays the cut, by at most MAX_WAIT_NS).
            let caught_up = !s.tracing.load(Ordering::Relaxed)
                || s.trace_upto.load(Ordering::Relaxed) >= due
                || now >= due + MAX_WAIT_NS;
            now >= due && caught_up
        });
        let irqs = stopping || cutting || now.saturating_sub(last_irqs) >= irq_period;
        // Reuse the oldest slot once the ring is full: no allocation in steady state; the
        // read itself is made without the ring's lock.
        let mut slot = match s.samples.lock() {
            Ok(mut ring) if ring.len() == cap => ring.pop_front().unwrap_or_default(),
            Ok(_) => Sample::default(),
            Err(_) => return,
        };
        read_sample(s, &mut files, &mut slot, irqs);
        if slot.has_irqs() {
            last_irqs = now;
        }
        match s.samples.lock() {
            Ok(mut ring) => ring.push_back(slot),
            Err(_) => return,
        }
        if let Some((from, _)) = pending.filter(|_| cutting || stopping) {
            cut(s, from, now_ns());
            pending = None;
        }
        if stopping {
            return;
        }
        // New task processes: keep the recorder off their real-time cpus where the
        // launcher may run elsewhere.
        let n_tasks = s.tasks.lock().map_or(0, |t| t.len());
        let changed = n_tasks != placed.0 || (n_tasks > 0 && now >= placed.1 + 10 * PLACE_EVERY_NS);
        if changed && now >= placed.1 + PLACE_EVERY_NS {
            placed = (n_tasks, now);
            place(s, &s.launcher_cpus);
        }
        follow_pinning(s, &mut gen);
        next += period;
        let now = std::time::Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

/// A copy of what `m` holds (the default if a thread panicked holding it).
fn copy_of<T: Clone + Default>(m: &Mutex<T>) -> T {
    m.lock().map(|v| v.clone()).unwrap_or_default()
}

/// Learns the real-time cpus of the launch's task processes (those of their threads at
/// SCHED_FIFO, SCHED_RR or SCHED_DEADLINE) and chooses the recorder's cpus: those of
/// `allowed` without real-time threads; none (not pinned) when every cpu has some.
fn place(s: &Shared, allowed: &[usize]) {
    let tasks = copy_of(&s.tasks);
    let mut rt = Vec::new();
    let mut own = HashMap::new();
    for (_, pid) in &tasks {
        let cpus = rt_cpus(*pid);
        if let [c] = cpus[..] {
            own.insert(*pid, c);
        }
        rt.extend(cpus);
    }
    if let Ok(mut m) = s.task_cpus.lock() {
        m.extend(own);
    }
    let free: Vec<usize> = allowed
        .iter()
        .copied()
        .filter(|c| !rt.contains(c))
        .collect();
    let choice = if rt.is_empty() { Vec::new() } else { free };
    if let Ok(mut c) = s.own_cpus.lock() {
        if *c != choice {
            *c = choice;
            s.own_gen.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Pins the calling recorder thread to the chosen cpus when the choice changed (back to
/// the launcher's cpus when it is empty).
fn follow_pinning(s: &Shared, gen: &mut u64) {
    let g = s.own_gen.load(Ordering::Relaxed);
    if g == *gen {
        return;
    }
    *gen = g;
    let cpus = copy_of(&s.own_cpus);
    let cpus = if cpus.is_empty() {
        s.launcher_cpus.clone()
    } else {
        cpus
    };
    let _ = crate::rt::set_affinity(0, &cpus);
}

/// The cpus of process `pid`'s real-time threads (sorted, without repeats).
fn rt_cpus(pid: u32) -> Vec<usize> {
    let mut cpus = Vec::new();
    let Ok(d) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return cpus;
    };
    for e in d.flatten() {
        let Some(tid) = e.file_name().to_str().and_then(|t| t.parse::<i32>().ok()) else {
            continue;
        };
        // SAFETY: sched_getscheduler has no preconditions (an unknown tid gives -1).
        let policy = unsafe { libc::sched_getscheduler(tid) };
        if ![
            libc::SCHED_FIFO,
            libc::SCHED_RR,
            6, /* SCHED_DEADLINE */
        ]
        .contains(&policy)
        {
            continue;
        }
        cpus.extend(crate::rt::thread_affinity(tid).unwrap_or_default());
    }
    cpus.sort_unstable();
    cpus.dedup();
    cpus
}

/// Copies what the rings hold of `[from, to]` (and was not copied yet) into the saved
/// record, and resolves the threads new in it.
fn cut(s: &Shared, from: u64, to: u64) {
    let Ok(mut saved) = s.saved.lock() else {
        return;
    };
    if let Ok(ring) = s.samples.lock() {
        // From the last sample before the window (to bracket its start), skipping what an
        // earlier cut saved.
        let last = saved.samples.last().map(|x| x.ts_ns);
        // ... and from the last one with interrupt counts before it (read more rarely).
        let start = ring.iter().rposition(|x| x.ts_ns < from).unwrap_or(0);
        let start = ring
            .iter()
            .take(start + 1)
            .rposition(Sample::has_irqs)
            .unwrap_or(start)
            .min(start);
        for x in ring.iter().skip(start) {
            if x.ts_ns > to {
                break;
            }
            if last.is_some_and(|l| x.ts_ns <= l) {
                continue;
            }
            if saved.samples.len() >= MAX_SAVED_SAMPLES {
                saved.full = true;
                break;
            }
            saved.samples.push(x.clone());
        }
    }
    let after_t = saved.switches.last().map_or(0, |x| x.ts_ns + 1).max(from);
    let mut new_pids = Vec::new();
    if let Ok(t) = s.trace.lock() {
        for x in t
            .ring
            .iter()
            .filter(|x| x.ts_ns >= after_t && x.ts_ns <= to)
        {
            if saved.switches.len() >= MAX_SAVED_SWITCHES {
                saved.full = true;
                break;
            }
            saved.switches.push(*x);
            for p in [x.prev_pid, x.next_pid] {
                if p > 0 && !saved.pids.contains_key(&p) && !new_pids.contains(&p) {
                    new_pids.push(p);
                }
            }
        }
        saved.comms = t.comms.clone();
    }
    for p in new_pids {
        if let Some(info) = pid_info(p) {
            saved.pids.insert(p, info);
        }
    }
    saved.windows.push((from, to));
}

/// A thread's process and whether it is a kernel thread (`/proc/<tid>/status`; `None`:
/// gone).
fn pid_info(tid: i32) -> Option<PidInfo> {
    let status = std::fs::read_to_string(format!("/proc/{tid}/status")).ok()?;
    let tgid = status
        .lines()
        .find_map(|l| l.strip_prefix("Tgid:"))?
        .trim()
        .parse()
        .ok()?;
    // PF_KTHREAD in the flags of /proc/<tid>/stat (field 9).
    let kernel = crate::procfs::stat(tid as u32)
        .and_then(|s| s.fields.get(6)?.parse::<u64>().ok())
        .is_some_and(|f| f & 0x0020_0000 != 0);
    Some(PidInfo { tgid, kernel })
}

/// The matching side of every local task of a launch that keeps deadlines (drain tasks
/// do not): its name, last pid, pinned cpu, deadline, counted misses and timing log.
pub fn task_logs(
    out: &std::path::Path,
    graph: &crate::graph::Graph,
    local: &[usize],
    results: &[Option<crate::app::TaskResult>],
    pids: &[(String, u32)],
) -> Vec<TaskLog> {
    local
        .iter()
        .zip(results)
        .filter(|(&i, _)| !graph.spec.tasks[i].drain)
        .map(|(&i, r)| {
            let t = &graph.spec.tasks[i];
            let path = crate::exec::timing_log::path(out, &t.name);
            TaskLog {
                name: t.name.clone(),
                pid: pids.iter().find(|(n, _)| *n == t.name).map(|p| p.1),
                cpu: t.cpu,
                deadline_ns: t.cycle().effective_deadline_ns(),
                counted: r.as_ref().map_or(0, |r| r.metrics.deadline_misses),
                log: if path.exists() {
                    crate::exec::timing_log::LoadedLog::read(&path, i, t.inputs.len())
                        .map_err(|e| e.to_string())
                } else {
                    Err("no timing log (graph.timing_log_s = 0, or the task wrote none)".into())
                },
            }
        })
        .collect()
}
