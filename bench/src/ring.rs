//! `flotilla-bench wake-ring`: the bare cost of the wake-ups of a lockstep step.
//!
//! The lockstep executor runs its processes on one CPU and hands each step on through a
//! chain of blocking wake-ups. This benchmark keeps only that chain: P processes pinned to
//! one CPU (SCHED_FIFO where permitted) form a ring; member i sleeps on its own wake-up
//! `ring<s>/i` (a [`Listener`] of this project's transport) and, when woken, notifies
//! `ring<s>/(i+1) mod P` (a [`Notifier`]); no data is moved and nothing is computed (unless
//! `--touch` asks for a per-hop cache footprint). One round, P hops, is what one lockstep step
//! of P processes spends on waking each other.
//!
//! The bench process is ring member 0 and the coordinator; members 1..P are copies of the
//! bench binary (the hidden `wake-ring-peer` subcommand) started through the runtime's
//! [`Supervisor`]. Each peer reads control lines from a pipe inherited as `--ctl-fd` and
//! answers on its stdout. For every segment (one wake-up kind, one repetition):
//!
//! 1. `L <kind> <segment>`: every member opens a [`Transport`] of that kind and its
//!    listener, and answers `LISTENING`;
//! 2. `C`: every member opens its notifier to the next member (whose listener exists by
//!    now), and answers `READY`;
//! 3. `G`: every member enters the ring; member 0 starts round 0 with the first notify, so
//!    every member is listening before any notification is sent and none is lost. After its
//!    last round a peer closes its ports and answers `DONE`.
//!
//! Kinds alternate segment by segment (the order rotated each repetition) so that machine
//! noise hits all of them alike, and only the measured kind's ports exist during a segment.
//! Every listener wait has a timeout; a member without a wake-up for [`RING_STALL_NS`] ends
//! the run with an error, and a watchdog thread kills every peer when one dies or the run
//! makes no progress for [`STALL_LIMIT`]. Whatever happens, the peers are killed and
//! reaped and the run's iceoryx2 and futex files removed.

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::process::ChildStdout;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use flotilla_runtime::transport::Wake;
use flotilla_runtime::{
    apply_rt, cleanup_stale, now_ns, ChildSpec, LatencyRecorder, Listener, Notifier, Percentiles,
    RtOutcome, RtRequest, RunId, SpawnOptions, Supervisor, Transport, TransportOptions,
};
use serde::Serialize;
use serde_json::{json, Value};

use crate::conditions::{describe_rt, Machine};

/// Tag of the iceoryx2 runs of this benchmark (for `cleanup_stale`).
const RUN_TAG: &str = "ring";
/// Timeout of one listener wait (repeated until [`RING_STALL_NS`]).
const LISTENER_WAIT: Duration = Duration::from_millis(100);
/// A ring member without a wake-up for this long ends the run with an error.
pub const RING_STALL_NS: u64 = 5_000_000_000;
/// Without progress for this long the watchdog kills every peer.
pub const STALL_LIMIT: Duration = Duration::from_secs(20);
/// After the watchdog killed the peers, how long it waits for the bench to end by itself
/// before it removes the run's files and exits.
const WATCHDOG_GRACE: Duration = Duration::from_secs(10);
/// Most ring members (iceoryx2 services are opened for up to 136 nodes).
pub const MAX_PROCS: usize = 64;
/// Largest `--touch` buffer.
pub const MAX_TOUCH: usize = 256 << 20;
/// Cache line size assumed by `--touch`.
const LINE: usize = 64;

/// A wake-up kind as named on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WakeKind {
    /// Futex words in shared memory ([`Wake::Futex`]).
    Futex,
    /// iceoryx2 semaphore events ([`Wake::Semaphore`]).
    Semaphore,
    /// iceoryx2 unix-datagram events ([`Wake::Iceoryx2`]).
    Iceoryx2,
}

impl WakeKind {
    /// The name used on the command line, in tables and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            WakeKind::Futex => "futex",
            WakeKind::Semaphore => "semaphore",
            WakeKind::Iceoryx2 => "iceoryx2",
        }
    }

    /// The transport's wake-up kind.
    pub fn wake(self) -> Wake {
        match self {
            WakeKind::Futex => Wake::Futex,
            WakeKind::Semaphore => Wake::Semaphore,
            WakeKind::Iceoryx2 => Wake::Iceoryx2,
        }
    }

    fn parse(s: &str) -> Result<WakeKind> {
        <WakeKind as ValueEnum>::from_str(s, false).map_err(|_| {
            anyhow::anyhow!("unknown wake-up kind {s:?} (allowed: futex, semaphore, iceoryx2)")
        })
    }
}

/// Options of `flotilla-bench wake-ring`.
#[derive(Debug, Clone, Args)]
pub struct RingArgs {
    /// Ring members (processes), the bench process included; 12 is a lockstep step of the
    /// paper's graph.
    #[arg(long, default_value_t = 12)]
    pub procs: usize,
    /// Timed rounds per segment (one kind, one repetition); a round is `--procs` hops.
    #[arg(long, default_value_t = 20_000)]
    pub rounds: usize,
    /// Untimed rounds at the start of every segment.
    #[arg(long, default_value_t = 100)]
    pub warmup: usize,
    /// Repetitions; the kinds alternate within each.
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Wake-up kinds.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "futex,semaphore,iceoryx2"
    )]
    pub wake: Vec<WakeKind>,
    /// CPU of every ring member.
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    /// SCHED_FIFO priority of every ring member (0: stay SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Bytes of a private buffer each member writes per hop, one byte per 64-byte line (0:
    /// none).
    #[arg(long, default_value_t = 0)]
    pub touch: usize,
}

/// Options of the hidden peer subcommand (handed over by the bench process).
#[derive(Debug, Clone, Args)]
pub struct RingPeerArgs {
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    prefix: String,
    /// iceoryx2 root folder of the run.
    #[arg(long)]
    root: String,
    /// This member's index (1..procs).
    #[arg(long)]
    index: usize,
    /// Ring members.
    #[arg(long)]
    procs: usize,
    /// CPU to pin to.
    #[arg(long)]
    cpu: usize,
    /// SCHED_FIFO priority (0: none).
    #[arg(long)]
    priority: i32,
    /// Per-hop buffer bytes.
    #[arg(long)]
    touch: usize,
    /// Timed rounds per segment.
    #[arg(long)]
    rounds: usize,
    /// Untimed rounds per segment.
    #[arg(long)]
    warmup: usize,
    /// Read end of the control pipe.
    #[arg(long)]
    ctl_fd: RawFd,
}

fn check_args(a: &RingArgs) -> Result<()> {
    if !(2..=MAX_PROCS).contains(&a.procs) {
        bail!("--procs {}: a ring needs 2 to {MAX_PROCS} members", a.procs);
    }
    if a.rounds == 0 {
        bail!("--rounds 0: at least 1 timed round is needed");
    }
    if a.reps == 0 {
        bail!("--reps 0: at least 1 repetition is needed");
    }
    if a.wake.is_empty() {
        bail!("--wake: give at least one kind (allowed: futex, semaphore, iceoryx2)");
    }
    if !(0..=99).contains(&a.priority) {
        bail!(
            "--priority {}: allowed are 1..=99 (SCHED_FIFO) or 0 (SCHED_OTHER)",
            a.priority
        );
    }
    let cpus = flotilla_runtime::rt::cpu_count();
    if a.cpu >= cpus {
        bail!(
            "--cpu {}: this machine has {cpus} online cpus (allowed: 0..={})",
            a.cpu,
            cpus - 1
        );
    }
    if a.touch > MAX_TOUCH {
        bail!(
            "--touch {}: at most {MAX_TOUCH} bytes (256 MiB) are allowed",
            a.touch
        );
    }
    if a.rounds.checked_add(a.warmup).is_none() {
        bail!("--rounds {} + --warmup {} overflow", a.rounds, a.warmup);
    }
    Ok(())
}

/// The service name of member `i`'s wake-up in segment `seg`.
fn wake_name(seg: usize, i: usize) -> String {
    format!("ring{seg}/{i}")
}

// ---------------------------------------------------------------------------------------
// One ring member's ports and work

/// The ports of one member for one segment. Field order is drop order: ports before the
/// node they were made from.
struct Ports {
    notifier: Option<Notifier>,
    listener: Listener,
    next: String,
    _transport: Transport,
}

impl Ports {
    /// Opens the transport of `kind` and this member's listener.
    fn listen(
        run: &RunId,
        kind: WakeKind,
        seg: usize,
        index: usize,
        procs: usize,
    ) -> Result<Ports> {
        let options = TransportOptions {
            wake: kind.wake(),
            ..TransportOptions::default()
        };
        let transport = Transport::open_with(run, &format!("ring{index}"), options)
            .with_context(|| format!("opening the {} transport", kind.name()))?;
        let own = wake_name(seg, index);
        let listener = transport
            .listener(&own)
            .with_context(|| format!("opening listener {own}"))?;
        Ok(Ports {
            notifier: None,
            listener,
            next: wake_name(seg, (index + 1) % procs),
            _transport: transport,
        })
    }

    /// Opens the notifier of the next member's wake-up (whose listener exists by now).
    fn connect(&mut self) -> Result<()> {
        let n = self
            ._transport
            .notifier(&self.next)
            .with_context(|| format!("opening notifier {}", self.next))?;
        self.notifier = Some(n);
        Ok(())
    }

    /// Sleeps until woken; an error after [`RING_STALL_NS`] without a wake-up, or at the
    /// first timeout after `abort` gives a reason.
    #[inline]
    fn wait(&self, round: usize, abort: &impl Fn() -> Option<String>) -> Result<()> {
        let mut since: Option<u64> = None;
        loop {
            if self.listener.wait(LISTENER_WAIT)? {
                return Ok(());
            }
            // A timeout (or a signal): only now is the clock read.
            if let Some(why) = abort() {
                bail!("round {round} on {}: {why}", self.listener.name());
            }
            let now = now_ns();
            let start = *since.get_or_insert(now);
            if now - start >= RING_STALL_NS {
                bail!(
                    "no wake-up on {} for {} s in round {round}: a ring member is dead or stuck",
                    self.listener.name(),
                    RING_STALL_NS / 1_000_000_000
                );
            }
        }
    }

    /// Wakes the next member.
    #[inline]
    fn notify(&self) -> Result<()> {
        let n = self.notifier.as_ref().context("notifier not connected")?;
        if n.notify()? == 0 {
            bail!("no listener on {}: the next ring member is gone", n.name());
        }
        Ok(())
    }
}

/// The per-hop cache footprint of `--touch`.
struct Touch(Vec<u8>);

impl Touch {
    fn new(bytes: usize) -> Touch {
        let mut t = Touch(vec![0; bytes]);
        // Fault every page in before the first round.
        t.hop(1);
        t
    }

    /// Writes one byte per 64-byte line of the buffer.
    #[inline]
    fn hop(&mut self, round: usize) {
        if self.0.is_empty() {
            return;
        }
        let v = round as u8;
        for b in self.0.iter_mut().step_by(LINE) {
            *b = v;
        }
        // The writes must happen although nothing reads them.
        std::hint::black_box(&mut self.0);
    }
}

// ---------------------------------------------------------------------------------------
// The peer process

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}

fn reply(line: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(line.as_bytes())?;
    out.write_all(b"\n")?;
    out.flush()?;
    Ok(())
}

/// Entry point of the hidden `wake-ring-peer` subcommand: ring member `--index`.
pub fn peer(a: RingPeerArgs) -> Result<()> {
    let res = peer_session(&a);
    if let Err(e) = &res {
        // The bench reads this line; if it is gone too, stderr still tells.
        let _ = reply(&format!("E {}", one_line(e)));
    }
    res
}

fn peer_session(a: &RingPeerArgs) -> Result<()> {
    // SAFETY: F_GETFD only checks that the descriptor exists.
    if a.ctl_fd < 0 || unsafe { libc::fcntl(a.ctl_fd, libc::F_GETFD) } < 0 {
        bail!("control descriptor {} not inherited", a.ctl_fd);
    }
    // SAFETY: the descriptor was inherited for exactly this use and nothing else owns it.
    let ctl = unsafe { OwnedFd::from_raw_fd(a.ctl_fd) };
    set_cloexec(ctl.as_raw_fd(), true)?;
    let mut ctl = BufReader::new(File::from(ctl));
    let rt = apply_rt(&RtRequest {
        cpu: Some(a.cpu),
        priority: (a.priority > 0).then_some(a.priority),
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let run = RunId::from_parts(a.prefix.clone(), a.root.clone());
    let mut touch = Touch::new(a.touch);
    reply(&format!("HELLO {}", serde_json::to_string(&rt)?))?;
    let mut ports: Option<Ports> = None;
    let mut line = String::new();
    loop {
        line.clear();
        if ctl.read_line(&mut line)? == 0 {
            bail!("the bench process closed the control pipe");
        }
        let mut it = line.split_whitespace();
        match it.next() {
            Some("L") => {
                let kind = WakeKind::parse(it.next().context("L without a kind")?)?;
                let seg: usize = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .context("L without a segment number")?;
                // The previous segment's ports (if any) go first.
                drop(ports.take());
                ports = Some(Ports::listen(&run, kind, seg, a.index, a.procs)?);
                reply("LISTENING")?;
            }
            Some("C") => {
                ports.as_mut().context("C before L")?.connect()?;
                reply("READY")?;
            }
            Some("G") => {
                let p = ports.take().context("G before L")?;
                for r in 0..a.warmup + a.rounds {
                    p.wait(r, &|| None)?;
                    touch.hop(r);
                    p.notify()?;
                }
                drop(p);
                reply("DONE")?;
            }
            Some("Q") => return Ok(()),
            other => bail!("unexpected control line {other:?}"),
        }
    }
}

fn set_cloexec(fd: RawFd, on: bool) -> Result<()> {
    let flag = if on { libc::FD_CLOEXEC } else { 0 };
    // SAFETY: plain fcntl on a descriptor we own.
    if unsafe { libc::fcntl(fd, libc::F_SETFD, flag) } < 0 {
        bail!("fcntl(F_SETFD): {}", std::io::Error::last_os_error());
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// The bench process (member 0 and coordinator)

/// The bench's end of one peer: its control pipe and its stdout.
struct PeerCtl {
    index: usize,
    pid: u32,
    ctl: File,
    out: BufReader<ChildStdout>,
}

impl PeerCtl {
    fn send(&mut self, line: &str) -> Result<()> {
        self.ctl
            .write_all(format!("{line}\n").as_bytes())
            .with_context(|| {
                format!(
                    "writing to ring member {} (pid {}): it has exited",
                    self.index, self.pid
                )
            })
    }

    /// Reads lines until one starting with `word`; returns the rest of it.
    fn expect(&mut self, word: &str) -> Result<String> {
        let mut line = String::new();
        loop {
            line.clear();
            if self.out.read_line(&mut line)? == 0 {
                bail!(
                    "ring member {} (pid {}) exited while the bench waited for {word}",
                    self.index,
                    self.pid
                );
            }
            let l = line.trim_end();
            if let Some(msg) = l.strip_prefix("E ") {
                bail!(
                    "ring member {} (pid {}) failed: {msg}",
                    self.index,
                    self.pid
                );
            }
            if let Some(rest) = l.strip_prefix(word) {
                return Ok(rest.trim().to_owned());
            }
            eprintln!("ring member {}: {l}", self.index);
        }
    }
}

/// Removes the run's files when dropped (declared first, so dropped last).
struct RunGuard(RunId);

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.0.cleanup();
    }
}

/// Kills every peer when one dies or the run stalls (a peer stuck in a blocking call would
/// block the bench too); the bench then fails on the closed pipes or the ring's timeouts.
struct Watchdog {
    progress: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    /// Why the watchdog killed the peers, once it has.
    fired: Arc<std::sync::Mutex<Option<String>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    fn start(pids: Vec<(usize, u32)>, run: RunId) -> Result<Watchdog> {
        let progress = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let fired = Arc::new(std::sync::Mutex::new(None));
        let (p, d, f) = (progress.clone(), done.clone(), fired.clone());
        let handle = std::thread::Builder::new()
            .name("wake-ring watchdog".into())
            .spawn(move || {
                let mut last = 0;
                let mut since = std::time::Instant::now();
                while !d.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(100));
                    let dead = pids.iter().find(|(_, pid)| crate::procs::is_zombie(*pid));
                    let now = p.load(Ordering::SeqCst);
                    if now != last {
                        last = now;
                        since = std::time::Instant::now();
                    }
                    let stalled = since.elapsed() > STALL_LIMIT;
                    if (dead.is_none() && !stalled) || d.load(Ordering::SeqCst) {
                        continue;
                    }
                    let why = match dead {
                        Some((i, pid)) => format!(
                            "ring member {i} (pid {pid}) exited; the watchdog killed the others"
                        ),
                        None => format!(
                            "no progress for {STALL_LIMIT:?}; the watchdog killed every ring member"
                        ),
                    };
                    eprintln!("flotilla-bench wake-ring: {why}");
                    if let Ok(mut g) = f.lock() {
                        *g = Some(why);
                    }
                    for (_, pid) in &pids {
                        // SAFETY: kill(2) on the process group of our own child, which the
                        // bench reaps only after this thread has ended.
                        unsafe { libc::kill(-(*pid as libc::pid_t), libc::SIGKILL) };
                    }
                    let t = std::time::Instant::now();
                    while t.elapsed() < WATCHDOG_GRACE {
                        if d.load(Ordering::SeqCst) {
                            return;
                        }
                        std::thread::sleep(Duration::from_millis(50));
                    }
                    eprintln!(
                        "flotilla-bench wake-ring: the bench did not end by itself; removing the run's files, exiting"
                    );
                    run.cleanup();
                    std::process::exit(3);
                }
            })
            .context("starting the watchdog thread")?;
        Ok(Watchdog {
            progress,
            done,
            fired,
            handle: Some(handle),
        })
    }

    #[inline]
    fn tick(&self) {
        self.progress.fetch_add(1, Ordering::Relaxed);
    }

    /// Why the watchdog killed the peers, if it has.
    fn fired(&self) -> Option<String> {
        self.fired.lock().ok().and_then(|g| g.clone())
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// One timed segment: one kind, one repetition.
struct Segment {
    kind: WakeKind,
    rep: usize,
    /// Wall time of the timed rounds, ns.
    wall_ns: u64,
    /// Per-round durations.
    rounds: LatencyRecorder,
}

/// Member 0's part of a segment: starts every round and times it.
fn lead(
    p: &Ports,
    touch: &mut Touch,
    warmup: usize,
    rounds: usize,
    rec: &mut LatencyRecorder,
    watchdog: &Watchdog,
) -> Result<u64> {
    let abort = || watchdog.fired();
    for r in 0..warmup {
        touch.hop(r);
        p.notify()?;
        p.wait(r, &abort)?;
    }
    let t0 = now_ns();
    let mut prev = t0;
    for r in warmup..warmup + rounds {
        touch.hop(r);
        p.notify()?;
        p.wait(r, &abort)?;
        let t = now_ns();
        rec.record(t - prev);
        prev = t;
        if r % 1024 == 0 {
            watchdog.tick();
        }
    }
    Ok(prev - t0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// Runs `flotilla-bench wake-ring`; prints the table and returns the JSON document.
pub fn run(a: &RingArgs) -> Result<Value> {
    check_args(a)?;
    let mut kinds = a.wake.clone();
    let mut seen = Vec::new();
    kinds.retain(|k| {
        let new = !seen.contains(k);
        seen.push(*k);
        new
    });
    let machine = Machine::read();
    let stale = cleanup_stale(RUN_TAG);
    // Declared first: dropped last, after the peers are reaped and every port is closed.
    let guard = RunGuard(RunId::new_unique(RUN_TAG));
    let run_id = guard.0.clone();
    let options = SpawnOptions {
        capture_stdout: true,
        ..SpawnOptions::default()
    };
    let mut sup = Supervisor::spawn_with(Vec::<ChildSpec>::new(), &options)?;
    match session(a, &kinds, &run_id, &mut sup, &options, machine, stale.len()) {
        Ok(v) => Ok(v),
        Err(e) => {
            let ends = sup.terminate_all(Duration::from_millis(500));
            run_id.cleanup();
            let left = run_id.leftovers();
            let ends: Vec<String> = ends.iter().map(|e| format!("{e:?}")).collect();
            Err(e.context(format!(
                "wake-ring failed; ring members ended: [{}]; iceoryx2 files left after cleanup: {}",
                ends.join(", "),
                if left.is_empty() {
                    "none".to_string()
                } else {
                    format!("{left:?}")
                }
            )))
        }
    }
}

fn session(
    a: &RingArgs,
    kinds: &[WakeKind],
    run_id: &RunId,
    sup: &mut Supervisor,
    options: &SpawnOptions,
    machine: Machine,
    stale: usize,
) -> Result<Value> {
    let exe = std::env::current_exe().context("own executable")?;
    let mut peers: Vec<PeerCtl> = Vec::new();
    for index in 1..a.procs {
        let mut fds = [0 as RawFd; 2];
        // SAFETY: pipe2 writes two descriptors into `fds`.
        if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
            bail!("pipe2: {}", std::io::Error::last_os_error());
        }
        // SAFETY: both descriptors are new and owned here only.
        let (rd, wr) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
        // Only the read end is inherited, and only by this peer (it is closed here right
        // after the spawn; no other thread starts processes meanwhile).
        set_cloexec(rd.as_raw_fd(), false)?;
        let name = format!("ring{index}");
        let spec = ChildSpec::new(
            name.clone(),
            &exe,
            [
                "wake-ring-peer".to_string(),
                "--prefix".into(),
                run_id.prefix.clone(),
                "--root".into(),
                run_id.root.to_string_lossy().into_owned(),
                "--index".into(),
                index.to_string(),
                "--procs".into(),
                a.procs.to_string(),
                "--cpu".into(),
                a.cpu.to_string(),
                "--priority".into(),
                a.priority.to_string(),
                "--touch".into(),
                a.touch.to_string(),
                "--rounds".into(),
                a.rounds.to_string(),
                "--warmup".into(),
                a.warmup.to_string(),
                "--ctl-fd".into(),
                rd.as_raw_fd().to_string(),
            ],
        );
        let pid = sup
            .add(spec, options)
            .with_context(|| format!("starting ring member {index}"))?;
        drop(rd);
        let out = sup
            .take_stdout(&name)
            .with_context(|| format!("stdout of ring member {index}"))?;
        peers.push(PeerCtl {
            index,
            pid,
            ctl: File::from(wr),
            out: BufReader::new(out),
        });
    }
    // Started before our own RT setup, so it stays unpinned and SCHED_OTHER.
    let watchdog = Watchdog::start(
        peers.iter().map(|p| (p.index, p.pid)).collect(),
        run_id.clone(),
    )?;
    let prio = (a.priority > 0).then_some(a.priority);
    let own_rt = apply_rt(&RtRequest {
        cpu: Some(a.cpu),
        priority: prio,
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let mut rts: Vec<RtOutcome> = vec![own_rt];
    for p in &mut peers {
        let hello = p.expect("HELLO")?;
        rts.push(
            serde_json::from_str(&hello)
                .with_context(|| format!("RT report of ring member {}", p.index))?,
        );
        watchdog.tick();
    }
    let mut touch = Touch::new(a.touch);
    let fifo = rts.iter().filter(|r| r.fifo_granted).count();
    let pinned = rts.iter().filter(|r| r.affinity_granted).count();
    let locked = rts.iter().filter(|r| r.mlockall_granted).count();
    let mut warnings: Vec<String> = rts.iter().flat_map(|r| r.warnings.clone()).collect();
    warnings.sort();
    warnings.dedup();

    println!(
        "flotilla-bench wake-ring: {} processes on cpu {} wake each other in a ring (listener i -> notifier i+1), no data, no work; a round = {} hops = the wake-ups of one lockstep step of {} processes",
        a.procs, a.cpu, a.procs, a.procs
    );
    machine.print();
    println!(
        "# load        {}",
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
    println!(
        "# member 0    pid {} (this process), {}",
        std::process::id(),
        describe_rt(&rts[0], Some(a.cpu), prio)
    );
    println!(
        "# members     {} of {} SCHED_FIFO{}, {} of {} pinned to cpu {}, {} of {} mlockall",
        fifo,
        a.procs,
        prio.map_or(String::new(), |p| format!(" {p}")),
        pinned,
        a.procs,
        a.cpu,
        locked,
        a.procs
    );
    for w in &warnings {
        println!("# WARNING     {w}");
    }
    if prio.is_some() && fifo < a.procs {
        println!(
            "# WARNING     SCHED_FIFO refused for {} of {} members: they ran under SCHED_OTHER (figures include CFS scheduling)",
            a.procs - fifo,
            a.procs
        );
    }
    println!(
        "# settings    {} timed rounds (+{} untimed) per segment, {} reps, kinds alternated (order rotated per rep): {}; touch {} B per hop ({} lines)",
        a.rounds,
        a.warmup,
        a.reps,
        kinds.iter().map(|k| k.name()).collect::<Vec<_>>().join(","),
        a.touch,
        a.touch.div_ceil(LINE)
    );
    println!(
        "# iceoryx2    run prefix {} root {}",
        run_id.prefix,
        run_id.root.display()
    );
    if stale > 0 {
        println!("# removed {stale} leftovers of earlier killed wake-ring runs");
    }
    let _ = std::io::stdout().flush();

    let mut segments: Vec<Segment> = Vec::new();
    let t_start = now_ns();
    for rep in 0..a.reps {
        for j in 0..kinds.len() {
            let kind = kinds[(j + rep) % kinds.len()];
            let seg = segments.len();
            let what = || format!("{} rep {}", kind.name(), rep + 1);
            for p in &mut peers {
                p.send(&format!("L {} {seg}", kind.name()))?;
            }
            let mut ports = Ports::listen(run_id, kind, seg, 0, a.procs).with_context(what)?;
            for p in &mut peers {
                p.expect("LISTENING").with_context(what)?;
            }
            watchdog.tick();
            for p in &mut peers {
                p.send("C")?;
            }
            ports.connect().with_context(what)?;
            for p in &mut peers {
                p.expect("READY").with_context(what)?;
            }
            watchdog.tick();
            for p in &mut peers {
                p.send("G")?;
            }
            let mut rec = LatencyRecorder::new();
            let wall_ns = lead(&ports, &mut touch, a.warmup, a.rounds, &mut rec, &watchdog)
                .with_context(|| format!("ring member 0, {}", what()))?;
            for p in &mut peers {
                p.expect("DONE").with_context(what)?;
            }
            drop(ports);
            watchdog.tick();
            segments.push(Segment {
                kind,
                rep,
                wall_ns,
                rounds: rec,
            });
        }
    }
    let elapsed_s = (now_ns() - t_start) as f64 / 1e9;

    // From here on the peers are expected to exit.
    drop(watchdog);
    for p in &mut peers {
        p.send("Q")?;
    }
    drop(peers);
    let ends = sup.wait_all(Duration::from_secs(5));
    if sup.running() > 0 {
        bail!(
            "{} ring members did not exit within 5 s of the end",
            sup.running()
        );
    }
    if let Some(bad) = ends.iter().find(|e| !e.success()) {
        bail!("a ring member ended badly: {bad:?}");
    }
    run_id.cleanup();
    let leftovers = run_id.leftovers();

    // Report.
    println!();
    println!(
        "{:<10} {:>5} {:>12} {:>12} {:>13} {:>13} {:>11} {:>11} {:>11}",
        "wake",
        "reps",
        "hop us med",
        "hop us min",
        "round us med",
        "round us min",
        "round p50",
        "round p99",
        "round max"
    );
    let mut rows = Vec::new();
    for &kind in kinds {
        let segs: Vec<&Segment> = segments.iter().filter(|s| s.kind == kind).collect();
        let per_round: Vec<f64> = segs
            .iter()
            .map(|s| s.wall_ns as f64 / a.rounds as f64 / 1000.0)
            .collect();
        let per_hop: Vec<f64> = per_round.iter().map(|r| r / a.procs as f64).collect();
        let mut pooled = LatencyRecorder::new();
        for s in &segs {
            pooled
                .merge(&s.rounds)
                .context("merging round histograms")?;
        }
        let p: Percentiles = pooled.percentiles();
        let round_med = median(per_round.clone());
        let round_min = per_round.iter().copied().fold(f64::INFINITY, f64::min);
        let hop_med = median(per_hop.clone());
        let hop_min = per_hop.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{:<10} {:>5} {:>12.2} {:>12.2} {:>13.2} {:>13.2} {:>11.2} {:>11.2} {:>11.2}",
            kind.name(),
            segs.len(),
            hop_med,
            hop_min,
            round_med,
            round_min,
            us(p.p50),
            us(p.p99),
            us(p.max)
        );
        rows.push(json!({
            "wake": kind.name(),
            "reps": segs.len(),
            "hop_us": {"median": hop_med, "min": hop_min, "per_rep": per_hop},
            "round_us": {"median": round_med, "min": round_min, "per_rep": per_round},
            "round_distribution_us": {
                "count": p.count,
                "min": us(p.min),
                "p50": us(p.p50),
                "p90": us(p.p90),
                "p99": us(p.p99),
                "p999": us(p.p999),
                "max": us(p.max),
                "mean": us(p.mean),
            },
        }));
    }
    println!();
    println!("(hop = wall time of a segment's timed rounds / (rounds x procs); med and min over the reps; round p50/p99/max: single rounds, all reps pooled, us)");
    println!(
        "measured in {elapsed_s:.1} s; ring members exited 0; iceoryx2 files left after cleanup: {}",
        if leftovers.is_empty() {
            "none".to_string()
        } else {
            format!("{leftovers:?}")
        }
    );
    let members: Vec<Value> = rts
        .iter()
        .enumerate()
        .map(|(i, rt)| {
            let pid = if i == 0 {
                std::process::id()
            } else {
                sup.pids().get(i - 1).map_or(0, |(_, p)| *p)
            };
            json!({"index": i, "pid": pid, "rt": rt})
        })
        .collect();
    Ok(json!({
        "bench": "wake-ring",
        "machine": machine,
        "load_average": std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim(),
        "conditions": {
            "cpu": a.cpu,
            "priority": a.priority,
            "fifo_granted_all": fifo == a.procs,
            "fifo_granted": fifo,
            "pinned": pinned,
            "mlockall": locked,
            "members": members,
            "warnings": warnings,
        },
        "settings": {
            "procs": a.procs,
            "rounds": a.rounds,
            "warmup": a.warmup,
            "reps": a.reps,
            "wake": kinds.iter().map(|k| k.name()).collect::<Vec<_>>(),
            "touch_bytes": a.touch,
        },
        "segments": segments.iter().map(|s| json!({
            "wake": s.kind.name(),
            "rep": s.rep + 1,
            "wall_ms": s.wall_ns as f64 / 1e6,
            "round_us_mean": s.wall_ns as f64 / a.rounds as f64 / 1000.0,
        })).collect::<Vec<_>>(),
        "iceoryx2_prefix": run_id.prefix,
        "iceoryx2_root": run_id.root,
        "leftovers": leftovers,
        "elapsed_s": elapsed_s,
        "rows": rows,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> RingArgs {
        RingArgs {
            procs: 12,
            rounds: 10,
            warmup: 0,
            reps: 1,
            wake: vec![WakeKind::Futex],
            cpu: 0,
            priority: 80,
            touch: 0,
        }
    }

    #[test]
    fn bad_options_are_named() {
        let mut a = args();
        a.procs = 1;
        assert!(check_args(&a)
            .unwrap_err()
            .to_string()
            .contains("--procs 1"));
        let mut a = args();
        a.cpu = 100_000;
        assert!(check_args(&a)
            .unwrap_err()
            .to_string()
            .contains("--cpu 100000"));
        let mut a = args();
        a.priority = 120;
        assert!(check_args(&a)
            .unwrap_err()
            .to_string()
            .contains("--priority"));
        let mut a = args();
        a.touch = MAX_TOUCH + 1;
        assert!(check_args(&a).unwrap_err().to_string().contains("--touch"));
        assert!(check_args(&args()).is_ok());
    }

    #[test]
    fn kinds_parse_by_name() {
        for k in [WakeKind::Futex, WakeKind::Semaphore, WakeKind::Iceoryx2] {
            assert_eq!(WakeKind::parse(k.name()).unwrap(), k);
        }
        assert!(WakeKind::parse("eventfd").is_err());
    }

    #[test]
    fn touch_writes_one_byte_per_line() {
        let mut t = Touch::new(200);
        t.hop(7);
        let written: Vec<usize> = (0..200).filter(|&i| t.0[i] == 7).collect();
        assert_eq!(written, vec![0, 64, 128, 192]);
    }

    #[test]
    fn median_of_even_and_odd() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
