//! One process of the graph (`flotilla task ...`, started by the launcher): a role of
//! `flotilla-tasks` wired to iceoryx2 ports, stepped either by the real-time cycle timer
//! or, in lockstep, as soon as its inputs for step k have arrived.
//!
//! Real time: the plant is the sea. Each cycle it integrates every vessel over the time
//! that really passed, switching to a new command at the moment it was published (zero-order
//! hold from arrival), so a late controller really costs its vessel. The other roles step
//! with h = period on the latest blocks and count stale inputs.
//!
//! Lockstep: logical time; the plant advances exactly one period per step, and every role
//! sees exactly the blocks the in-process executor would give it, so the trajectory equals
//! the in-process one bit for bit.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use flotilla_ipc_types::{
    service, CommandBlock, ControllerStateBlock, DisturbanceBlock, Headed, ObserverStateBlock,
    PlantBlock, SensorBlock, StatusBlock, FLAG_NUMERIC_ERROR, FLAG_VALID,
};
use flotilla_runtime::clock::now_ns;
use flotilla_runtime::cycle::{CycleTimer, MissPolicy, Release};
use flotilla_runtime::metrics::{CycleBatch, LatencyRecorder, TaskMetrics, TaskMetricsWire};
use flotilla_runtime::rt::{self, RtOutcome};
use flotilla_runtime::transport::{
    Block, Listener, Publisher, Subscriber, Transport, TransportOptions, Wake,
};
use flotilla_runtime::{install_stop_handler, RunId};
use flotilla_tasks::metrics::ControlMetrics;
use flotilla_tasks::roles::{ControllerTask, ObserverTask, PlantTask, SensorTask};
use serde::{Deserialize, Serialize};

use crate::config::{Config, FaultConfig, LockstepWake};
use crate::exec::graph::{self, task_name, Role, TaskInstance};
use crate::exec::sea::{Arrival, Sea};
use crate::exec::timing_log::{self, col, TimingLog, NONE};
use crate::record::{block_ratio, Recorder};

/// How the graph is stepped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Wall clock, fixed cycles, absolute deadlines.
    Realtime,
    /// Logical time: each step as soon as its inputs have arrived.
    Lockstep,
}

/// Arguments of `flotilla task` (set by the launcher, not meant to be typed).
#[derive(Debug, Clone, clap::Args)]
pub struct TaskArgs {
    /// Task name (`plant`, `sensor`, `observer.<i>`, `controller.<i>`).
    #[arg(long)]
    pub name: String,
    /// Resolved configuration (JSON written by the launcher).
    #[arg(long)]
    pub config: PathBuf,
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    pub prefix: String,
    /// Root folder of the run.
    #[arg(long)]
    pub root: PathBuf,
    /// Common epoch T0 (CLOCK_MONOTONIC ns).
    #[arg(long)]
    pub epoch_ns: u64,
    /// Stepping mode.
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// Run folder; the result goes to `<out>/tasks/<name>.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Real time: once ready, announce it and wait for the epoch on stdin (the
    /// launcher's start gate, `flotilla_runtime::gate`); `--epoch-ns` is then replaced.
    #[arg(long)]
    pub start_gate: bool,
    /// A restart: join the running graph at the next release instead of the epoch.
    #[arg(long)]
    pub join: bool,
    /// A restart: resume from this saved state block.
    #[arg(long)]
    pub resume: Option<PathBuf>,
}

/// Misses and worst jitter per time bucket, for "what happened before the observers
/// converged" and plots of misses over time.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Timeline {
    /// Bucket width (s).
    pub bucket_s: f64,
    /// Deadline misses per bucket.
    pub misses: Vec<u32>,
    /// Worst release jitter per bucket (ns).
    pub max_jitter_ns: Vec<u64>,
}

impl Timeline {
    fn new(duration_s: f64) -> Self {
        let bucket_s = 0.1;
        let n = (duration_s / bucket_s).ceil() as usize + 2;
        Self {
            bucket_s,
            misses: vec![0; n],
            max_jitter_ns: vec![0; n],
        }
    }

    #[inline]
    fn record(&mut self, t_s: f64, jitter_ns: u64, missed: bool) {
        let b = ((t_s.max(0.0) / self.bucket_s) as usize).min(self.misses.len() - 1);
        self.misses[b] += missed as u32;
        self.max_jitter_ns[b] = self.max_jitter_ns[b].max(jitter_ns);
    }

    /// Misses and worst jitter in the buckets that start before `t_s`.
    pub fn before(&self, t_s: f64) -> (u64, u64) {
        let n = ((t_s / self.bucket_s).ceil() as usize).min(self.misses.len());
        (
            self.misses[..n].iter().map(|&m| m as u64).sum(),
            self.max_jitter_ns[..n].iter().copied().max().unwrap_or(0),
        )
    }
}

/// What the plant adds to its result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlantResult {
    /// Sensor-to-actuator latency (sample -> command applied), encoded histogram.
    pub latency: String,
    /// Command published -> noticed by the plant, encoded histogram.
    pub pickup: String,
    /// Per-vessel control metrics.
    pub vessels: Vec<ControlMetrics>,
    /// Fleet aggregate.
    pub fleet: ControlMetrics,
    /// Trajectory rows that did not fit in the buffer.
    pub dropped_rows: u64,
    /// Times a vessel's commands went stale and the fail-safe was engaged.
    pub failsafe_engagements: u64,
    /// Vessel-cycles spent under the fail-safe.
    pub failsafe_cycles: u64,
    /// Real time: max |z| / bound from the true state at the plant's own times.
    pub true_constraint_ratio: f64,
    /// The same over the cycles a vessel spent under the fail-safe (0 if none).
    pub failsafe_constraint_ratio: f64,
    /// Real time: commands applied before their publication time because a vessel already
    /// had `sea::MAX_PENDING` commands waiting (expected 0).
    #[serde(default)]
    pub commands_applied_early: u64,
}

/// What a task reports to the launcher (`<out>/tasks/<name>.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskResult {
    /// Task name.
    pub name: String,
    /// Role.
    pub role: Role,
    /// Vessel index.
    pub index: usize,
    /// Process id.
    pub pid: u32,
    /// CPU asked for.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority asked for.
    pub priority: Option<i32>,
    /// Miss policy.
    pub policy: MissPolicy,
    /// Period (ns).
    pub period_ns: u64,
    /// Phase (ns).
    pub phase_ns: u64,
    /// What the real-time setup obtained.
    pub rt: RtOutcome,
    /// Timing counters and histograms (lockstep: `jitter` holds the wait for inputs).
    pub metrics: TaskMetricsWire,
    /// Misses and jitter over time.
    pub timeline: Timeline,
    /// The task ran to the end of the run.
    pub completed: bool,
    /// Why the task stopped early, if it did.
    pub error: Option<String>,
    /// Input samples never seen: gaps in the sequence numbers of the blocks this task read
    /// (a newer one overwrote them first, because a side was late).
    pub lost_inputs: u64,
    /// Numeric faults: (time s, what happened); the task held its safe output.
    pub faults: Vec<(f64, String)>,
    /// The task was a restart that resumed from a saved state.
    pub resumed: bool,
    /// Real time: execution time minus the task's own step (ports, timer, bookkeeping),
    /// encoded histogram.
    pub overhead: String,
    /// Seconds from the epoch to the end of the task's loop (lockstep: the time the run took).
    pub loop_s: f64,
    /// Real time: seconds from the epoch to the moment the task was ready (ports open,
    /// real-time setup done, about to wait at the start gate; negative: before the epoch,
    /// as planned; positive: a restart, or a late start whose first releases ran late).
    /// `None` if it never got there, and in lockstep.
    #[serde(default)]
    pub ready_s: Option<f64>,
    /// Plant only.
    pub plant: Option<PlantResult>,
}

/// Path of a task's result file.
pub fn result_path(out: &Path, name: &str) -> PathBuf {
    out.join("tasks").join(format!("{name}.json"))
}

/// `flotilla task`: runs one task and writes its result; the error (if any) is also in
/// the result file.
pub fn main(args: &TaskArgs) -> Result<()> {
    let stop = install_stop_handler();
    flotilla_runtime::transport::quiet_iceoryx2_logs();
    let text = std::fs::read(&args.config)
        .with_context(|| format!("cannot read {}", args.config.display()))?;
    let cfg: Config = serde_json::from_slice(&text).context("resolved configuration")?;
    let all = match args.mode {
        Mode::Realtime => graph::instances(&cfg),
        Mode::Lockstep => graph::lockstep_instances(&cfg),
    };
    let inst = all
        .into_iter()
        .find(|t| t.name == args.name)
        .with_context(|| format!("no task named {:?} in this graph", args.name))?;
    // Lockstep tasks become real-time at once (their ticker threads inherit the cpu);
    // real-time tasks only when ready, so that their start-up (iceoryx2 ports, page
    // faults) runs under SCHED_OTHER and cannot hold off a running graph's tasks.
    let rt_outcome = (args.mode == Mode::Lockstep).then(|| rt::apply(&inst.rt));
    let run = RunId::from_parts(args.prefix.clone(), args.root.clone());
    let mut tlog = if args.mode == Mode::Realtime && cfg.graph.timing_log_s > 0.0 {
        let period_s = inst.cycle.period_ns as f64 * 1e-9;
        let records = (cfg.graph.timing_log_s.min(cfg.duration) / period_s).ceil() as usize + 2;
        TimingLog::new(timing_log::width(inst.role, cfg.vessels.len()), records)
    } else {
        TimingLog::new(0, 0)
    };
    if args.join || args.resume.is_some() {
        tlog.set_restarted();
    }
    let mut ctx = Ctx {
        cfg: &cfg,
        inst: &inst,
        args,
        stop,
        timeline: Timeline::new(cfg.duration),
        metrics: TaskMetrics::new(),
        batch: CycleBatch::new(),
        plant: None,
        completed: false,
        lost: 0,
        overhead: LatencyRecorder::new(),
        faults: Vec::new(),
        tlog,
        ready_ns: None,
        epoch_ns: args.epoch_ns,
        rt: rt_outcome,
    };
    let outcome = Transport::open_with(&run, &args.name, transport_options(&cfg, args.mode))
        .map_err(anyhow::Error::from)
        .and_then(|tr| ctx.run_role(&tr));
    // Lockstep cycles still in the batch, however the run ended.
    ctx.batch.flush(&mut ctx.metrics);
    // The timing log is written whether or not the run went well: a bad run is the one
    // worth replaying.
    let logged = ctx.tlog.write(
        &timing_log::path(&args.out, &args.name),
        inst.role,
        inst.index,
        ctx.epoch_ns,
        inst.cycle.period_ns,
    );
    let outcome = outcome.and(logged);
    let result = TaskResult {
        name: inst.name.clone(),
        role: inst.role,
        index: inst.index,
        pid: std::process::id(),
        cpu: inst.rt.cpu,
        priority: inst.rt.priority,
        policy: inst.cycle.policy,
        period_ns: inst.cycle.period_ns,
        phase_ns: inst.cycle.phase_ns,
        rt: ctx.rt.take().unwrap_or_else(|| RtOutcome {
            warnings: vec!["not applied: the task stopped before it was ready".into()],
            ..Default::default()
        }),
        metrics: ctx.metrics.to_wire()?,
        timeline: ctx.timeline,
        completed: ctx.completed,
        error: outcome.as_ref().err().map(|e| format!("{e:#}")),
        lost_inputs: ctx.lost,
        faults: ctx.faults,
        resumed: args.resume.is_some(),
        overhead: ctx.overhead.encode()?,
        loop_s: now_ns().saturating_sub(ctx.epoch_ns) as f64 * 1e-9,
        ready_s: ctx
            .ready_ns
            .map(|r| (r as i128 - ctx.epoch_ns as i128) as f64 * 1e-9),
        plant: ctx.plant,
    };
    let path = result_path(&args.out, &args.name);
    std::fs::create_dir_all(path.parent().expect("has parent"))?;
    std::fs::write(&path, serde_json::to_vec(&result)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    outcome
}

/// The transport limits of a task and its wake-ups (`graph.lockstep_wake`; only lockstep
/// uses them). Lockstep sizes the data services to the graph: the
/// most-read block is the sensor's (N observers and N controllers), and a publisher scans
/// every subscriber slot (128 by default) on each loan and send.
fn transport_options(cfg: &Config, mode: Mode) -> TransportOptions {
    let mut o = TransportOptions::default();
    // Nodes per service: the sensor block is read by all 2N + 1 other tasks, and with
    // semaphore events each listener's ticker is a node too (a fleet of more than 66
    // vessels would not fit the default 136).
    o.max_nodes = o.max_nodes.max(4 * cfg.vessels.len() + 8);
    if mode == Mode::Lockstep {
        let n = cfg.vessels.len();
        o.max_subscribers = 2 * n + 2;
        // iceoryx2 scans every listener slot on each notify: the most-listened wake-up is
        // the observers' (N listeners), the most-notified the plant's (N controllers),
        // plus one ticker per listener with semaphore events.
        o.max_listeners = n + 1;
        o.max_notifiers = n + 2;
    }
    o.wake = match cfg.graph.lockstep_wake {
        LockstepWake::Iceoryx2 => Wake::Iceoryx2,
        LockstepWake::Futex => Wake::Futex,
        LockstepWake::Semaphore => Wake::Semaphore,
    };
    o
}

struct Ctx<'a> {
    cfg: &'a Config,
    inst: &'a TaskInstance,
    args: &'a TaskArgs,
    stop: &'static AtomicBool,
    timeline: Timeline,
    metrics: TaskMetrics,
    /// Lockstep: `metrics`' histograms in batches (flushed once the role has returned).
    batch: CycleBatch,
    plant: Option<PlantResult>,
    completed: bool,
    lost: u64,
    overhead: LatencyRecorder,
    faults: Vec<(f64, String)>,
    /// Real time: every cycle's times and inputs, for `flotilla replay`.
    tlog: TimingLog,
    /// When the task was ready to start its cycle timer (real time).
    ready_ns: Option<u64>,
    /// The epoch T0: `--epoch-ns`, or the one the start gate delivered.
    epoch_ns: u64,
    /// What the real-time setup obtained, once applied.
    rt: Option<RtOutcome>,
}

/// Whether the configured numeric-fault injection hits `task` at time `t` (once: `done`
/// remembers it fired). The real-time controller and `flotilla replay` both ask this.
pub fn nan_due(f: &FaultConfig, task: &str, t: f64, done: &mut bool) -> bool {
    if *done || f.nan_task.as_deref() != Some(task) || t < f.nan_at_s {
        return false;
    }
    *done = true;
    true
}

/// What publishing one real-time step gave: the step's own time, the publication time
/// stamped into the block, and the block's flags.
struct Stamped {
    step_ns: u64,
    publish_ns: u64,
    flags: u32,
}

/// Publishes one real-time step: runs `step` into the loaned sample (timed), then stamps
/// the sample time of the input it was computed from and the publication time.
#[inline]
fn publish_step<O: Block + Headed + Default>(
    out: &mut Publisher<O>,
    sample_ns: u64,
    step: impl FnOnce(&mut O),
) -> Result<Stamped> {
    let mut st = Stamped {
        step_ns: 0,
        publish_ns: 0,
        flags: 0,
    };
    out.publish_with(|b| {
        let s0 = now_ns();
        step(b);
        st.step_ns = now_ns() - s0;
        let h = b.header_mut();
        h.sample_ns = sample_ns;
        h.publish_ns = now_ns();
        st.publish_ns = h.publish_ns;
        st.flags = h.flags;
    })?;
    Ok(st)
}

/// A timing-log record with the cycle's index, release and wake-up filled in.
#[inline]
fn log_record(rec: &mut [u64], rel: &Release) {
    rec.fill(NONE);
    rec[col::K] = rel.k;
    rec[col::RELEASE] = rel.release_ns;
    rec[col::WAKE] = rel.wake_ns;
}

/// Publishes the task's status block every few cycles.
struct Status {
    port: Publisher<StatusBlock>,
    every: u64,
    first: bool,
}

impl Status {
    fn new(tr: &Transport, name: &str, every: u64) -> Result<Self> {
        Ok(Self {
            port: tr.publisher(&service::status(name))?,
            every,
            first: true,
        })
    }

    #[inline]
    fn maybe(&mut self, k: u64, m: &TaskMetrics, worst_ratio: f64) -> Result<()> {
        if !k.is_multiple_of(self.every) && !self.first {
            return Ok(());
        }
        self.first = false;
        self.port.publish_with(|s| {
            s.header.seq = k / self.every;
            s.header.step = k;
            s.header.publish_ns = now_ns();
            s.header.flags = FLAG_VALID;
            s.cycles = m.cycles;
            s.deadline_misses = m.deadline_misses;
            s.skipped = m.skipped;
            s.stale_inputs = m.stale_inputs;
            s.worst_ratio = worst_ratio;
        })?;
        Ok(())
    }
}

/// The wake-up word (`service::wake` of this name) all observers sleep on in lockstep.
const OBSERVERS_WAKE: &str = "observers";

/// The wake-up word all controllers sleep on in lockstep with futex words.
const CONTROLLERS_WAKE: &str = "controllers";

/// Whether `s` holds a block of step `k`, receiving at most once and not at all when it
/// already holds one (lockstep: an input that arrived before the task slept is not looked
/// for again after its wake-up).
#[inline]
fn at_step<T: Block + Headed>(s: &mut Subscriber<T>, k: u64) -> Result<bool> {
    if s.held().is_some_and(|x| x.header().step == k) {
        return Ok(true);
    }
    Ok(s.latest_once()?.is_some_and(|x| x.header().step == k))
}

/// Counts the samples skipped between the last sequence number seen and `seq`.
#[inline]
fn count_gap(last: &mut Option<u64>, seq: u64, lost: &mut u64) {
    if let Some(l) = *last {
        *lost += seq.saturating_sub(l + 1);
    }
    *last = Some(seq);
}

/// Waits (blocking on the task's wake event, never spinning) until `ready` holds; `idle`
/// runs whenever a wait times out.
fn wait_for(
    listener: &Listener,
    stop: &AtomicBool,
    what: &str,
    k: u64,
    mut ready: impl FnMut() -> Result<bool>,
    idle: &dyn Fn() -> Result<()>,
) -> Result<()> {
    if ready()? {
        return Ok(());
    }
    // Not ready at once (most waits in lockstep). The clock is read only after a wait that
    // timed out (50 ms without a notification) or every 16th wake-up that did not make the
    // task ready, not on every wake-up: the 10 s bound starts at the first such reading.
    let mut start: Option<Instant> = None;
    let mut last_idle = None;
    let mut futile = 0u32;
    loop {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped while waiting for {what} of step {k}");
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
            // Waiting for a while: a subscriber that connected after our last publication
            // only gets it once we update our connections (start-up under load).
            last_idle = Some(now);
            idle()?;
        }
        if now - start > Duration::from_secs(10) {
            bail!("no {what} for step {k} within 10 s: an upstream task is gone or stuck");
        }
    }
}

impl Ctx<'_> {
    fn h(&self) -> f64 {
        self.cfg.step
    }

    fn lockstep(&self) -> bool {
        self.args.mode == Mode::Lockstep
    }

    /// The real-time cycle timer, once the task is ready: through the start gate when the
    /// launcher uses it (the epoch is known only then).
    fn timer(&mut self) -> Result<CycleTimer> {
        let f = &self.cfg.faults;
        if f.slow_start_task.as_deref() == Some(self.inst.name.as_str()) {
            std::thread::sleep(Duration::from_millis(f.slow_start_ms));
        }
        if self.rt.is_none() {
            self.rt = Some(rt::apply(&self.inst.rt));
        }
        self.ready_ns = Some(now_ns());
        if self.args.join {
            // A restarted task joins the running graph at its next release.
            return Ok(CycleTimer::new_from_now(self.epoch_ns, self.inst.cycle));
        }
        if self.args.start_gate {
            self.epoch_ns =
                flotilla_runtime::gate::announce_and_await(&self.args.root, &self.inst.name)
                    .context("start gate")?;
        }
        Ok(CycleTimer::new(self.epoch_ns, self.inst.cycle))
    }

    /// The saved state to resume from, if this is a restart.
    fn resume_block<T: flotilla_ipc_types::PlainData + flotilla_ipc_types::ZeroCopySend>(
        &self,
    ) -> Result<Option<T>> {
        let Some(p) = &self.args.resume else {
            return Ok(None);
        };
        let bytes =
            std::fs::read(p).with_context(|| format!("cannot read saved state {}", p.display()))?;
        let b = flotilla_ipc_types::load_block::<T>(&bytes).with_context(|| {
            format!(
                "saved state {} is not a state block of this build (layout v{})",
                p.display(),
                flotilla_ipc_types::LAYOUT_VERSION
            )
        })?;
        Ok(Some(b))
    }

    /// Whether the configured numeric-fault injection hits this task at time t.
    fn inject_nan(&self, t: f64, done: &mut bool) -> bool {
        nan_due(&self.cfg.faults, &self.inst.name, t, done)
    }

    fn end_ns(&self) -> u64 {
        self.epoch_ns + (self.cfg.duration * 1e9).round() as u64
    }

    /// Next real-time release, or None at the end of the run or on a stop request.
    fn next(&self, timer: &mut CycleTimer) -> Option<Release> {
        if self.stop.load(Ordering::Relaxed) {
            return None;
        }
        let rel = timer.wait_next();
        if rel.release_ns >= self.end_ns() || self.stop.load(Ordering::Relaxed) {
            return None;
        }
        Some(rel)
    }

    /// Completes a real-time cycle; true when the miss policy says abort.
    /// Completes a real-time cycle whose task step took `step_ns` (the rest of the
    /// execution time is the runtime's own cost), publishes the status every few cycles,
    /// and fails when the miss policy says abort.
    fn done(
        &mut self,
        timer: &mut CycleTimer,
        rel: &Release,
        step_ns: u64,
        status: &mut Status,
        worst: f64,
    ) -> Result<()> {
        let c = timer.complete(rel);
        self.overhead.record(c.exec_ns.saturating_sub(step_ns));
        let t = rel.release_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        self.timeline
            .record(t, rel.wake_ns - rel.release_ns, c.missed);
        status.maybe(rel.k, timer.metrics(), worst)?;
        if c.abort {
            bail!("deadline missed at cycle {} with policy abort", rel.k);
        }
        Ok(())
    }

    /// Completes a lockstep step: jitter holds the wait (from the previous step's
    /// publication, so it includes that send and its notifies), exec the work up to the
    /// publication's time stamp.
    fn done_lockstep(&mut self, t0: u64, t1: u64, t2: u64, k: u64) {
        self.batch
            .record(&mut self.metrics, t1 - t0, t2 - t1, t2 - t0, false);
        self.timeline.record(k as f64 * self.h(), t1 - t0, false);
    }

    fn wake(&self, tr: &Transport, to: &str) -> Result<Option<flotilla_runtime::Notifier>> {
        Ok(if self.lockstep() {
            Some(tr.notifier(&service::wake(to))?)
        } else {
            None
        })
    }

    fn listener(&self, tr: &Transport) -> Result<Option<Listener>> {
        Ok(if self.lockstep() {
            // The observers share one word: only the sensor wakes them, all at once.
            let name = match self.inst.role {
                Role::Observer => OBSERVERS_WAKE.to_owned(),
                Role::Controller => self.controller_wake(self.inst.index),
                _ => self.inst.name.clone(),
            };
            Some(tr.listener(&service::wake(&name))?)
        } else {
            None
        })
    }

    /// The wake-up of controller `i`. With futex words all controllers share one: the
    /// first observer's notify wakes all N with one `FUTEX_WAKE`, the others' find nobody
    /// asleep and make no system call; on one CPU the controllers, below the observers in
    /// priority, run only once every observer has published. iceoryx2 events cost a send
    /// or a post per listener and notify, so there each controller has its own.
    fn controller_wake(&self, i: usize) -> String {
        if self.cfg.graph.lockstep_wake == LockstepWake::Futex {
            CONTROLLERS_WAKE.to_owned()
        } else {
            task_name(Role::Controller, i)
        }
    }

    /// The lockstep loop of an observer or a controller: for every step k, wait until
    /// both inputs are of step k, step on them, publish (stamped with the first input's
    /// sample time), record the step's timing and publish the status every few steps.
    fn lockstep_pair<A: Block + Headed, B: Block + Headed, O: Block + Headed + Default>(
        &mut self,
        l: &Listener,
        what: &str,
        (a, b): (&mut Subscriber<A>, &mut Subscriber<B>),
        out: &mut Publisher<O>,
        status: &mut Status,
        mut step: impl FnMut(&A, &B, &mut O),
    ) -> Result<()> {
        flotilla_runtime::sleep_until_ns(self.epoch_ns);
        // t0 of a step is t2 of the one before: one clock read fewer per step.
        let mut t0 = now_ns();
        for k in 0..self.cfg.steps() {
            wait_for(
                l,
                self.stop,
                what,
                k,
                || Ok(at_step(a, k)? && at_step(b, k)?),
                &|| Ok(out.update_connections()?),
            )?;
            let (t1, mut t2) = (now_ns(), 0);
            let (x, y) = (a.held().expect("checked"), b.held().expect("checked"));
            out.publish_with(|o| {
                step(x, y, o);
                o.header_mut().sample_ns = x.header().sample_ns;
                t2 = now_ns();
                o.header_mut().publish_ns = t2;
            })?;
            self.done_lockstep(t0, t1, t2, k);
            status.maybe(k, &self.metrics, 0.0)?;
            t0 = t2;
        }
        Ok(())
    }

    fn run_role(&mut self, tr: &Transport) -> Result<()> {
        let r = match self.inst.role {
            Role::Plant => self.plant(tr),
            Role::Sensor => self.sensor(tr),
            Role::Observer => self.observer(tr),
            Role::Controller => self.controller(tr),
        };
        if r.is_ok() {
            self.completed = !self.stop.load(Ordering::Relaxed);
        }
        r
    }

    fn sensor(&mut self, tr: &Transport) -> Result<()> {
        let setup = self.cfg.setup();
        let h = self.h();
        let mut task = SensorTask::new(&setup);
        let mut plant: Subscriber<PlantBlock> = tr.subscriber(service::PLANT)?;
        let mut out: Publisher<SensorBlock> = tr.publisher(service::SENSOR)?;
        // Observers need this block last (after the plant's); controllers need their
        // observer's block after it, so only the observers are woken: all N by one notify
        // of their shared wake-up word (one FUTEX_WAKE, not N).
        if let Some(w) = self.wake(tr, OBSERVERS_WAKE)? {
            out.add_wake(w);
        }
        let mut status = Status::new(tr, &self.inst.name, 50)?;
        if let Some(l) = self.listener(tr)? {
            flotilla_runtime::sleep_until_ns(self.epoch_ns);
            // t0 of a step is t2 of the one before: one clock read fewer per step.
            let mut t0 = now_ns();
            for k in 0..self.cfg.steps() {
                wait_for(
                    &l,
                    self.stop,
                    "plant block",
                    k,
                    || at_step(&mut plant, k),
                    &|| Ok(out.update_connections()?),
                )?;
                let (t1, mut t2) = (now_ns(), 0);
                let p = plant.held().expect("checked");
                out.publish_with(|b| {
                    task.step(p, h, b);
                    b.header.sample_ns = p.header.sample_ns;
                    t2 = now_ns();
                    b.header.publish_ns = t2;
                })?;
                self.done_lockstep(t0, t1, t2, k);
                status.maybe(k, &self.metrics, 0.0)?;
                t0 = t2;
            }
            return Ok(());
        }
        let mut timer = self.timer()?;
        let mut last_seq = None;
        let mut rec = [NONE; 8];
        let r = (|| -> Result<()> {
            while let Some(rel) = self.next(&mut timer) {
                let mut step_ns = 0u64;
                log_record(&mut rec, &rel);
                let (p, fresh) = plant.latest_fresh()?;
                if let (Some(p), true) = (p, fresh) {
                    count_gap(&mut last_seq, p.header.seq, &mut self.lost);
                }
                if let Some(p) = p {
                    if !fresh {
                        timer.metrics_mut().record_stale();
                    }
                    rec[col::IN0] = p.header.seq;
                    let st = publish_step(&mut out, p.header.sample_ns, |b| task.step(p, h, b))?;
                    step_ns = st.step_ns;
                    rec[col::OUTPUT] = st.publish_ns;
                } else {
                    timer.metrics_mut().record_stale();
                }
                rec[col::DONE] = now_ns();
                self.tlog.push(&rec);
                self.done(&mut timer, &rel, step_ns, &mut status, 0.0)?;
            }
            Ok(())
        })();
        self.metrics = timer.take_metrics();
        r
    }

    fn observer(&mut self, tr: &Transport) -> Result<()> {
        let setup = self.cfg.setup();
        let i = self.inst.index;
        let h = self.h();
        let mut task = ObserverTask::new(&setup, i);
        let mut sensor: Subscriber<SensorBlock> = tr.subscriber(service::SENSOR)?;
        let mut plant: Subscriber<PlantBlock> = tr.subscriber(service::PLANT)?;
        let mut out: Publisher<DisturbanceBlock> = tr.publisher(&service::disturbance(i))?;
        if let Some(w) = self.wake(tr, &self.controller_wake(i))? {
            out.add_wake(w);
        }
        let mut status = Status::new(tr, &self.inst.name, 50)?;
        if let Some(l) = self.listener(tr)? {
            return self.lockstep_pair(
                &l,
                "sensor and plant blocks",
                (&mut sensor, &mut plant),
                &mut out,
                &mut status,
                |s, p, b| task.step(s, p, h, b),
            );
        }
        let mut state: Publisher<ObserverStateBlock> =
            tr.publisher(&service::state(&self.inst.name))?;
        if let Some(b) = self.resume_block::<ObserverStateBlock>()? {
            if !task.restore(&b) {
                bail!("saved state is of vessel {}, not {i}", b.vessel);
            }
        }
        let mut timer = self.timer()?;
        let mut last_seq = None;
        let mut rec = [NONE; 8];
        let r = (|| -> Result<()> {
            while let Some(rel) = self.next(&mut timer) {
                let mut step_ns = 0u64;
                log_record(&mut rec, &rel);
                let (s, fresh) = sensor.latest_fresh()?;
                if let (Some(s), true) = (s, fresh) {
                    count_gap(&mut last_seq, s.header.seq, &mut self.lost);
                }
                let p = plant.latest()?;
                match (s, p) {
                    (Some(s), Some(p)) => {
                        if !fresh {
                            timer.metrics_mut().record_stale();
                        }
                        rec[col::IN0] = s.header.seq;
                        rec[col::IN1] = p.header.seq;
                        let st =
                            publish_step(&mut out, s.header.sample_ns, |b| task.step(s, p, h, b))?;
                        step_ns = st.step_ns;
                        rec[col::OUTPUT] = st.publish_ns;
                        if st.flags & FLAG_NUMERIC_ERROR != 0 && self.faults.len() < 100 {
                            self.faults.push((s.header.t, "non-finite disturbance estimate; held the last finite one and flagged the block".into()));
                        }
                        state.publish_with(|b| task.save(b))?;
                    }
                    _ => timer.metrics_mut().record_stale(),
                }
                rec[col::DONE] = now_ns();
                self.tlog.push(&rec);
                self.done(&mut timer, &rel, step_ns, &mut status, 0.0)?;
            }
            Ok(())
        })();
        self.metrics = timer.take_metrics();
        r
    }

    fn controller(&mut self, tr: &Transport) -> Result<()> {
        let setup = self.cfg.setup();
        let i = self.inst.index;
        let h = self.h();
        let mut task = ControllerTask::new(&setup, i);
        let mut sensor: Subscriber<SensorBlock> = tr.subscriber(service::SENSOR)?;
        let mut dist: Subscriber<DisturbanceBlock> = tr.subscriber(&service::disturbance(i))?;
        let mut out: Publisher<CommandBlock> = tr.publisher(&service::command(i))?;
        if let Some(w) = self.wake(tr, "plant")? {
            out.add_wake(w);
        }
        let mut status = Status::new(tr, &self.inst.name, 50)?;
        if let Some(l) = self.listener(tr)? {
            return self.lockstep_pair(
                &l,
                "sensor and disturbance blocks",
                (&mut sensor, &mut dist),
                &mut out,
                &mut status,
                |s, d, b| task.step(s, d, h, b),
            );
        }
        let zero = DisturbanceBlock::default();
        let mut state: Publisher<ControllerStateBlock> =
            tr.publisher(&service::state(&self.inst.name))?;
        if let Some(b) = self.resume_block::<ControllerStateBlock>()? {
            if !task.restore(&b) {
                bail!("saved state is of vessel {}, not {i}", b.vessel);
            }
        }
        let mut injected = false;
        let mut faulty = Box::<SensorBlock>::default();
        // Timing injection (configured): extra delays, drops, a transport delay, stalls.
        let inj = &self.cfg.inject;
        let inject = inj.applies_to(&self.inst.name);
        let mut rng = flotilla_tasks::math::SplitMix64(
            inj.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5DEE_CE66,
        );
        let mut in_flight: std::collections::VecDeque<CommandBlock> =
            std::collections::VecDeque::with_capacity(inj.transport_delay_cycles as usize + 1);
        let mut timer = self.timer()?;
        let mut last_seq = None;
        let mut rec = [NONE; 8];
        let r = (|| -> Result<()> {
            while let Some(rel) = self.next(&mut timer) {
                let mut step_ns = 0u64;
                log_record(&mut rec, &rel);
                let (s, fresh) = sensor.latest_fresh()?;
                if let (Some(s), true) = (s, fresh) {
                    count_gap(&mut last_seq, s.header.seq, &mut self.lost);
                }
                let (d, dfresh) = dist.latest_fresh()?;
                if let Some(mut s) = s {
                    rec[col::IN0] = s.header.seq;
                    rec[col::IN1] = d.map_or(NONE, |d| d.header.seq);
                    if !fresh || !dfresh {
                        timer.metrics_mut().record_stale();
                    }
                    if self.inject_nan(s.header.t, &mut injected) {
                        // Fault injection (configured): a non-finite measurement for this vessel.
                        *faulty = *s;
                        faulty.vessels[i].eta[0] = f64::NAN;
                        s = &*faulty;
                    }
                    let d = d.unwrap_or(&zero);
                    let flags;
                    if inject {
                        let mut c = CommandBlock::default();
                        let s0 = now_ns();
                        task.step(s, d, h, &mut c);
                        step_ns = now_ns() - s0;
                        rec[col::OUTPUT] = now_ns();
                        c.header.sample_ns = s.header.sample_ns;
                        flags = c.header.flags;
                        in_flight.push_back(c);
                        if rng.unit() < inj.stall_prob {
                            let period = self.inst.cycle.period_ns;
                            flotilla_runtime::sleep_until_ns(
                                now_ns() + inj.stall_cycles as u64 * period,
                            );
                        }
                        if rng.unit() < inj.delay_prob {
                            flotilla_runtime::sleep_until_ns(
                                now_ns() + (inj.delay_us * 1e3) as u64,
                            );
                        }
                        if in_flight.len() > inj.transport_delay_cycles as usize {
                            let mut c = in_flight.pop_front().expect("non-empty");
                            if rng.unit() >= inj.drop_prob {
                                c.header.publish_ns = now_ns();
                                out.publish(&c)?;
                            }
                        }
                    } else {
                        let st =
                            publish_step(&mut out, s.header.sample_ns, |b| task.step(s, d, h, b))?;
                        step_ns = st.step_ns;
                        rec[col::OUTPUT] = st.publish_ns;
                        flags = st.flags;
                    }
                    if flags & FLAG_NUMERIC_ERROR != 0 && self.faults.len() < 100 {
                        self.faults.push((s.header.t, "non-finite command (NaN or infinity from its inputs); held the last safe command and flagged the block".into()));
                    }
                    state.publish_with(|b| task.save(b))?;
                } else {
                    timer.metrics_mut().record_stale();
                }
                rec[col::DONE] = now_ns();
                self.tlog.push(&rec);
                self.done(&mut timer, &rel, step_ns, &mut status, 0.0)?;
            }
            Ok(())
        })();
        self.metrics = timer.take_metrics();
        r
    }

    fn plant(&mut self, tr: &Transport) -> Result<()> {
        let cfg = self.cfg;
        let setup = cfg.setup();
        let n = setup.n();
        let h = self.h();
        let mut task = PlantTask::new(&setup);
        let mut out: Publisher<PlantBlock> = tr.publisher(service::PLANT)?;
        // Only the sensor: the observers also read this block, but they need the sensor's
        // block of the same step, which comes later and wakes them.
        if let Some(w) = self.wake(tr, "sensor")? {
            out.add_wake(w);
        }
        let mut cmd_subs: Vec<Subscriber<CommandBlock>> = (0..n)
            .map(|i| tr.subscriber(&service::command(i)))
            .collect::<Result<_, _>>()?;
        let mut dist_subs: Vec<Subscriber<DisturbanceBlock>> = (0..n)
            .map(|i| tr.subscriber(&service::disturbance(i)))
            .collect::<Result<_, _>>()?;
        let mut sensor: Subscriber<SensorBlock> = tr.subscriber(service::SENSOR)?;
        let mut status = Status::new(tr, &self.inst.name, 50)?;
        let mut block = Box::<PlantBlock>::default();
        let mut cmds = vec![CommandBlock::default(); n];
        let mut dists = vec![DisturbanceBlock::default(); n];
        let steps = cfg.steps();
        let rows = (steps / cfg.record_every + 2) as usize * n;
        let mut rec = Recorder::with_buffer(cfg, Some(&self.args.out), cfg.record_every, rows)?;
        let mut latency = LatencyRecorder::new();
        let mut pickup = LatencyRecorder::new();
        let mut worst = 0.0f64;
        let mut failsafe_engagements = 0u64;
        let mut failsafe_cycles = 0u64;
        let mut commands_applied_early = 0u64;
        let (mut true_ratio, mut failsafe_ratio) = (0.0f64, 0.0f64);
        let leader = flotilla_tasks::reference::Leader::new(&setup.reference);
        let bounds = flotilla_tasks::controller::Bounds::new(&setup.bounds);

        let result = if let Some(l) = self.listener(tr)? {
            flotilla_runtime::sleep_until_ns(self.epoch_ns);
            (|| -> Result<()> {
                for k in 0..steps {
                    let t0 = now_ns();
                    task.publish(k, &mut block);
                    block.header.sample_ns = t0;
                    block.header.publish_ns = now_ns();
                    out.publish(&block)?;
                    wait_for(
                        &l,
                        self.stop,
                        "commands",
                        k,
                        || {
                            for s in cmd_subs.iter_mut() {
                                if !at_step(s, k)? {
                                    return Ok(false);
                                }
                            }
                            Ok(true)
                        },
                        &|| Ok(out.update_connections()?),
                    )?;
                    let t1 = now_ns();
                    for (i, s) in cmd_subs.iter().enumerate() {
                        cmds[i] = *s.held().expect("checked");
                        task.set_command(i, &cmds[i].tau);
                        latency.record_between(cmds[i].header.sample_ns, cmds[i].header.publish_ns);
                    }
                    for (i, s) in dist_subs.iter_mut().enumerate() {
                        dists[i] = *s.latest_once()?.context("disturbance block missing")?;
                    }
                    let sb = sensor.latest_once()?.context("sensor block missing")?;
                    rec.record(k, h, &block, sb, &dists, &cmds)?;
                    worst = cmds.iter().map(block_ratio).fold(worst, f64::max);
                    task.advance_logical(k, h);
                    self.done_lockstep(t0, t1, now_ns(), k);
                    status.maybe(k, &self.metrics, worst)?;
                }
                Ok(())
            })()
        } else {
            let mut timer = self.timer()?;
            let mut sea = Sea::new(cfg, self.epoch_ns);
            let mut trec = vec![NONE; timing_log::width(Role::Plant, n)];
            let r = (|| -> Result<()> {
                while let Some(rel) = self.next(&mut timer) {
                    let now = rel.wake_ns;
                    let s0 = now_ns();
                    log_record(&mut trec, &rel);
                    let t_now = sea.begin(rel.release_ns);
                    for i in 0..n {
                        let c = cmd_subs[i].latest()?.copied();
                        let fresh = c.filter(|c| sea.is_fresh(i, c));
                        match sea.vessel(&mut task, i, rel.k, fresh.as_ref()) {
                            Arrival::Fresh { lost } => {
                                let c = fresh.expect("a fresh command");
                                self.lost += lost;
                                latency.record_between(c.header.sample_ns, c.header.publish_ns);
                                pickup.record_between(c.header.publish_ns, now);
                                let v = col::PLANT_VESSELS + 3 * i;
                                trec[v] = c.header.seq;
                                trec[v + 1] = c.header.publish_ns;
                                cmds[i] = c;
                            }
                            Arrival::Stale { engaged } => {
                                if rel.k > 0 {
                                    timer.metrics_mut().record_stale();
                                }
                                failsafe_engagements += engaged as u64;
                            }
                        }
                    }
                    let dt = sea.end(&mut task, rel.k, &mut block);
                    // The constraint as the sea sees it: true pose against the desired one now.
                    let b = bounds.at(t_now);
                    for (i, st) in task.plant.states.iter().enumerate() {
                        let d = leader.desired(t_now, &setup.vessels[i].offset);
                        let mut z = st.eta - d.eta;
                        z.z = flotilla_tasks::math::wrap_angle(z.z);
                        let r = flotilla_tasks::controller::Bounds::ratio(&b, &z);
                        true_ratio = true_ratio.max(r);
                        if sea.failsafe[i] {
                            failsafe_ratio = failsafe_ratio.max(r);
                            failsafe_cycles += 1;
                        }
                    }
                    let mut step_ns = now_ns() - s0;
                    // The sample is of the release instant (`Sea::begin`).
                    block.header.sample_ns = rel.release_ns;
                    block.header.publish_ns = now_ns();
                    trec[col::OUTPUT] = block.header.publish_ns;
                    out.publish(&block)?;
                    // Logging after the publication: latest estimates beside the truth.
                    for (i, s) in dist_subs.iter_mut().enumerate() {
                        if let Some(d) = s.latest()? {
                            dists[i] = *d;
                            trec[col::PLANT_VESSELS + 3 * i + 2] = d.header.seq;
                        }
                    }
                    let sb = sensor.latest()?;
                    // After the reads: replay orders this row after every sample it used.
                    trec[col::PLANT_ROW] = now_ns();
                    if let Some(sb) = sb {
                        if cmd_subs.iter().all(|s| s.held().is_some()) {
                            let r0 = now_ns();
                            trec[col::PLANT_SENSOR] = sb.header.seq;
                            rec.record(rel.k, dt, &block, sb, &dists, &cmds)?;
                            worst = cmds.iter().map(block_ratio).fold(worst, f64::max);
                            step_ns += now_ns() - r0;
                        }
                    }
                    trec[col::DONE] = now_ns();
                    self.tlog.push(&trec);
                    self.done(&mut timer, &rel, step_ns, &mut status, worst)?;
                }
                Ok(())
            })();
            commands_applied_early = sea.early;
            self.metrics = timer.take_metrics();
            r
        };
        let dropped_rows = rec.dropped_rows;
        let (vessels, fleet) = rec.finish()?;
        self.plant = Some(PlantResult {
            latency: latency.encode()?,
            pickup: pickup.encode()?,
            vessels,
            fleet,
            dropped_rows,
            failsafe_engagements,
            failsafe_cycles,
            true_constraint_ratio: true_ratio,
            failsafe_constraint_ratio: failsafe_ratio,
            commands_applied_early,
        });
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_configured_lockstep_wake_reaches_the_transport() {
        let mut c = Config::paper();
        assert_eq!(transport_options(&c, Mode::Lockstep).wake, Wake::Futex);
        c.graph.lockstep_wake = LockstepWake::Iceoryx2;
        let o = transport_options(&c, Mode::Lockstep);
        assert_eq!(o.wake, Wake::Iceoryx2);
        c.graph.lockstep_wake = LockstepWake::Semaphore;
        let o = transport_options(&c, Mode::Lockstep);
        assert_eq!(o.wake, Wake::Semaphore);
        let n = c.vessels.len();
        assert_eq!(o.max_subscribers, 2 * n + 2);
        assert_eq!((o.max_listeners, o.max_notifiers), (n + 1, n + 2));
        let big = Config::paper().with_fleet(100);
        for mode in [Mode::Lockstep, Mode::Realtime] {
            assert!(transport_options(&big, mode).max_nodes >= 4 * 100 + 8);
        }
        assert_eq!(
            transport_options(&c, Mode::Realtime).max_subscribers,
            TransportOptions::default().max_subscribers
        );
    }
}
