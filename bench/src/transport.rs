//! `flotilla-bench transport`: one-way latency of a fixed-size block ping-pong between two
//! processes over five transports, two wake modes and several payload sizes.
//!
//! The bench process is the ping side; it re-executes itself as the pong side (the hidden
//! `transport-peer` subcommand). Both sides open every endpoint once, then the ping side
//! runs short batches of round trips, combination after combination in a freshly shuffled
//! order each round, so that whatever noise the machine makes hits every combination alike.
//! A batch is started and acknowledged over the peer's stdin/stdout; between batches both
//! processes sleep in a blocking read, which gives the kernel's own threads the cpus back.
//!
//! Transports: (a) `typed`: this project's `Publisher`/`Subscriber` (+ `Notifier`/`Listener`
//! for the blocking mode); (b) `raw`: iceoryx2 publish-subscribe and event services used
//! directly with the same service settings; (c) `uds`: a `SOCK_SEQPACKET` Unix socket pair;
//! (d) `udp`: two connected UDP sockets on 127.0.0.1; (e) `pipe`: a pair of pipes.
//! Modes: `busy` (try-receive in a loop) and `blocking` (listener wait / blocking read).
//! One-way latency is half the round trip.

use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, ValueEnum};
use flotilla_runtime::transport::{iceoryx2_config, quiet_iceoryx2_logs, Probe};
use flotilla_runtime::{
    apply_rt, cleanup_stale, now_ns, LatencyRecorder, Listener, Percentiles, Publisher, RtOutcome,
    RtRequest, RunId, Subscriber, Transport, TransportOptions,
};
use iceoryx2::prelude::{ipc, Node, NodeBuilder, NodeName, ServiceName, SignalHandlingMode};
use serde_json::{json, Value};

use crate::conditions::{describe_rt, Machine};
use crate::stats::{ratio, show_ratio};

/// Tag of the iceoryx2 runs of this benchmark (for `cleanup_stale`).
const RUN_TAG: &str = "bench";
/// A batch that takes longer than this is a failure (peer dead or wedged).
const BATCH_TIMEOUT_NS: u64 = 10_000_000_000;
/// Without progress for this long the watchdog kills the peer and ends the bench.
const STALL_LIMIT: Duration = Duration::from_secs(20);
/// Timeout of one listener wait (the wait is repeated until the batch deadline).
const LISTENER_WAIT: Duration = Duration::from_millis(100);
/// Payload sizes with an iceoryx2 block type (16-byte header + filler).
const SIZES: [usize; 4] = [64, 256, 1024, 4096];

/// Transports compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum Kind {
    /// (a) flotilla-runtime typed ports.
    Typed,
    /// (b) iceoryx2 used directly.
    Raw,
    /// (c) Unix domain socket, SOCK_SEQPACKET.
    Uds,
    /// (d) UDP on loopback.
    Udp,
    /// (e) a pipe each way.
    Pipe,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Typed => "typed",
            Kind::Raw => "raw-iox2",
            Kind::Uds => "uds",
            Kind::Udp => "udp",
            Kind::Pipe => "pipe",
        }
    }
    fn arg(self) -> &'static str {
        match self {
            Kind::Typed => "typed",
            Kind::Raw => "raw",
            Kind::Uds => "uds",
            Kind::Udp => "udp",
            Kind::Pipe => "pipe",
        }
    }
}

/// How the receiver waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum Mode {
    /// Try-receive in a loop.
    Busy,
    /// Sleep until woken (listener wait / blocking read).
    Blocking,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Busy => "busy",
            Mode::Blocking => "blocking",
        }
    }
}

/// Options of `flotilla-bench transport`.
#[derive(Debug, Clone, Args)]
pub struct TransportArgs {
    /// Recorded round trips per combination (transport x payload x mode).
    #[arg(long, default_value_t = 5000)]
    pub round_trips: usize,
    /// Recorded round trips per batch (combinations alternate batch by batch).
    #[arg(long, default_value_t = 100)]
    pub batch: usize,
    /// Unrecorded round trips at the start of every batch.
    #[arg(long, default_value_t = 5)]
    pub warmup: usize,
    /// Payload sizes in bytes (64, 256, 1024, 4096).
    #[arg(long, value_delimiter = ',', default_value = "64,256,4096")]
    pub payloads: Vec<usize>,
    /// Transports.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "typed,raw,uds,udp,pipe"
    )]
    pub transports: Vec<Kind>,
    /// Wake modes.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "busy,blocking"
    )]
    pub modes: Vec<Mode>,
    /// CPU of the ping (this) process.
    #[arg(long, default_value_t = 0)]
    pub ping_cpu: usize,
    /// CPU of the pong (peer) process.
    #[arg(long, default_value_t = 1)]
    pub pong_cpu: usize,
    /// SCHED_FIFO priority of both processes (0: stay SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Seed of the per-round shuffle of the combinations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Options of the hidden peer subcommand (handed over by the ping side).
#[derive(Debug, Clone, Args)]
pub struct PeerArgs {
    #[arg(long)]
    prefix: String,
    #[arg(long)]
    root: String,
    /// uds,udp,pipe-read,pipe-write descriptors inherited from the ping side.
    #[arg(long, value_delimiter = ',')]
    fds: Vec<RawFd>,
    #[arg(long)]
    cpu: usize,
    #[arg(long)]
    priority: i32,
    #[arg(long, value_delimiter = ',')]
    payloads: Vec<usize>,
    #[arg(long, value_enum, value_delimiter = ',')]
    transports: Vec<Kind>,
    #[arg(long, value_enum, value_delimiter = ',')]
    modes: Vec<Mode>,
    #[arg(long)]
    parent_pid: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Combo {
    kind: Kind,
    size: usize,
    mode: Mode,
}

/// Every combination, in an order both processes compute alike.
fn combos(kinds: &[Kind], sizes: &[usize], modes: &[Mode]) -> Vec<Combo> {
    let mut kinds = kinds.to_vec();
    kinds.sort();
    kinds.dedup();
    let mut sizes = sizes.to_vec();
    sizes.sort();
    sizes.dedup();
    let mut modes = modes.to_vec();
    modes.sort();
    modes.dedup();
    let mut out = Vec::new();
    for &size in &sizes {
        for &mode in &modes {
            for &kind in &kinds {
                out.push(Combo { kind, size, mode });
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// Endpoints

/// One side of one combination. The ping side calls `send` then `recv`; the pong side calls
/// `echo`. `begin` runs once at the start of every batch.
trait Endpoint {
    fn begin(&mut self) -> Result<()> {
        Ok(())
    }
    /// Sends the block carrying `seq`.
    fn send(&mut self, seq: u64) -> Result<()>;
    /// Waits for the block carrying `expect`.
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()>;
    /// Waits for a new block and sends its contents back.
    fn echo(&mut self, deadline_ns: u64) -> Result<()>;
}

/// A batch of round trips; implemented for every [`Endpoint`] so that the timed loop is
/// monomorphic (no dynamic call between the two clock reads).
trait Batch {
    fn ping(
        &mut self,
        seq: &mut u64,
        n: usize,
        warmup: usize,
        rec: &mut LatencyRecorder,
    ) -> Result<()>;
    fn pong(&mut self, n: usize) -> Result<()>;
}

impl<E: Endpoint> Batch for E {
    fn ping(
        &mut self,
        seq: &mut u64,
        n: usize,
        warmup: usize,
        rec: &mut LatencyRecorder,
    ) -> Result<()> {
        self.begin()?;
        let deadline = now_ns() + BATCH_TIMEOUT_NS;
        for i in 0..warmup + n {
            *seq += 1;
            let t0 = now_ns();
            self.send(*seq)?;
            self.recv(*seq, deadline)?;
            let t1 = now_ns();
            if i >= warmup {
                rec.record(t1 - t0);
            }
        }
        Ok(())
    }

    fn pong(&mut self, n: usize) -> Result<()> {
        self.begin()?;
        let deadline = now_ns() + BATCH_TIMEOUT_NS;
        for _ in 0..n {
            self.echo(deadline)?;
        }
        Ok(())
    }
}

#[inline]
fn check_deadline(spins: &mut u32, deadline_ns: u64, what: &str) -> Result<()> {
    *spins = spins.wrapping_add(1);
    if spins.is_multiple_of(1024) && now_ns() > deadline_ns {
        bail!(
            "{what}: no answer within {} s",
            BATCH_TIMEOUT_NS / 1_000_000_000
        );
    }
    Ok(())
}

/// (a) The runtime's typed latest-value ports.
struct TypedEnd<const N: usize> {
    tx: Publisher<Probe<N>>,
    rx: Subscriber<Probe<N>>,
    wake: Option<Listener>,
    block: Probe<N>,
    last: u64,
}

impl<const N: usize> TypedEnd<N> {
    fn open(t: &Transport, base: &str, out: &str, inp: &str, blocking: bool) -> Result<Self> {
        let mut tx = t.publisher::<Probe<N>>(&format!("{base}/{out}"))?;
        let rx = t.subscriber::<Probe<N>>(&format!("{base}/{inp}"))?;
        let wake = if blocking {
            tx.add_wake(t.notifier(&format!("{base}/{out}.wake"))?);
            Some(t.listener(&format!("{base}/{inp}.wake"))?)
        } else {
            None
        };
        let block = Probe::<N> {
            fill: [0xa5; N],
            ..Probe::default()
        };
        Ok(TypedEnd {
            tx,
            rx,
            wake,
            block,
            last: 0,
        })
    }

    /// Waits for a block newer than `after` (and, with `exact`, equal to it); returns its seq.
    #[inline]
    fn wait_for(&mut self, want: u64, exact: bool, deadline_ns: u64) -> Result<u64> {
        let mut spins = 0u32;
        loop {
            if let Some(l) = &self.wake {
                let woken = l.wait(LISTENER_WAIT)?;
                if !woken && now_ns() > deadline_ns {
                    bail!("typed: no wake-up before the deadline");
                }
            }
            let (v, fresh) = self.rx.latest_fresh()?;
            if fresh {
                let s = v.map_or(0, |p| p.seq);
                if (exact && s == want) || (!exact && s > want) {
                    return Ok(s);
                }
            }
            check_deadline(&mut spins, deadline_ns, "typed")?;
        }
    }
}

impl<const N: usize> Endpoint for TypedEnd<N> {
    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        self.block.seq = seq;
        self.tx.publish(&self.block)?;
        Ok(())
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        self.wait_for(expect, true, deadline_ns).map(|_| ())
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        self.last = self.wait_for(self.last, false, deadline_ns)?;
        let echoed = *self.rx.held().expect("a fresh sample is held");
        self.tx.publish(&echoed)?;
        Ok(())
    }
}

type RawPub<const N: usize> = iceoryx2::port::publisher::Publisher<ipc::Service, Probe<N>, ()>;
type RawSub<const N: usize> = iceoryx2::port::subscriber::Subscriber<ipc::Service, Probe<N>, ()>;
type RawNotifier = iceoryx2::port::notifier::Notifier<ipc::Service>;
type RawListener = iceoryx2::port::listener::Listener<ipc::Service>;

/// (b) iceoryx2 directly, with the services configured exactly as the runtime does.
struct RawEnd<const N: usize> {
    tx: RawPub<N>,
    rx: RawSub<N>,
    notifier: Option<RawNotifier>,
    listener: Option<RawListener>,
    block: Probe<N>,
    last: u64,
}

fn service_name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("service name {s:?}: {e:?}"))
}

impl<const N: usize> RawEnd<N> {
    fn open(
        node: &Node<ipc::Service>,
        base: &str,
        out: &str,
        inp: &str,
        blocking: bool,
    ) -> Result<Self> {
        let o = TransportOptions::default();
        let pubsub = |name: String| {
            node.service_builder(&service_name(&name)?)
                .publish_subscribe::<Probe<N>>()
                .enable_safe_overflow(true)
                .subscriber_max_buffer_size(1)
                .history_size(1)
                .subscriber_max_borrowed_samples(2)
                .max_publishers(o.max_publishers)
                .max_subscribers(o.max_subscribers)
                .max_nodes(o.max_nodes)
                .open_or_create()
                .map_err(|e| anyhow!("raw pub-sub {name}: {e:?}"))
        };
        let event = |name: String| {
            node.service_builder(&service_name(&name)?)
                .event()
                .max_notifiers(o.max_notifiers)
                .max_listeners(o.max_listeners)
                .max_nodes(o.max_nodes)
                .open_or_create()
                .map_err(|e| anyhow!("raw event {name}: {e:?}"))
        };
        let tx = pubsub(format!("{base}/{out}"))?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| anyhow!("raw publisher: {e:?}"))?;
        let rx = pubsub(format!("{base}/{inp}"))?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("raw subscriber: {e:?}"))?;
        let (notifier, listener) = if blocking {
            let n = event(format!("{base}/{out}.wake"))?
                .notifier_builder()
                .create()
                .map_err(|e| anyhow!("raw notifier: {e:?}"))?;
            let l = event(format!("{base}/{inp}.wake"))?
                .listener_builder()
                .create()
                .map_err(|e| anyhow!("raw listener: {e:?}"))?;
            (Some(n), Some(l))
        } else {
            (None, None)
        };
        let block = Probe::<N> {
            fill: [0xa5; N],
            ..Probe::default()
        };
        Ok(RawEnd {
            tx,
            rx,
            notifier,
            listener,
            block,
            last: 0,
        })
    }

    #[inline]
    fn wait(&self, deadline_ns: u64) -> Result<()> {
        if let Some(l) = &self.listener {
            let n = l
                .timed_wait(|_| {}, LISTENER_WAIT)
                .map_err(|e| anyhow!("raw listener wait: {e:?}"))?;
            if n == 0 && now_ns() > deadline_ns {
                bail!("raw: no wake-up before the deadline");
            }
        }
        Ok(())
    }

    #[inline]
    fn notify(&self) -> Result<()> {
        if let Some(n) = &self.notifier {
            n.notify().map_err(|e| anyhow!("raw notify: {e:?}"))?;
        }
        Ok(())
    }
}

impl<const N: usize> Endpoint for RawEnd<N> {
    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        self.block.seq = seq;
        let sample = self.tx.loan_uninit()?.write_payload(self.block);
        sample.send()?;
        self.notify()
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        let mut spins = 0u32;
        loop {
            self.wait(deadline_ns)?;
            let mut got = false;
            while let Some(s) = self.rx.receive()? {
                got |= s.payload().seq == expect;
            }
            if got {
                return Ok(());
            }
            check_deadline(&mut spins, deadline_ns, "raw")?;
        }
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        let mut spins = 0u32;
        loop {
            self.wait(deadline_ns)?;
            let mut newest = None;
            while let Some(s) = self.rx.receive()? {
                newest = Some(s);
            }
            if let Some(s) = newest {
                if s.payload().seq > self.last {
                    self.last = s.payload().seq;
                    let out = self.tx.loan_uninit()?.write_payload(*s.payload());
                    out.send()?;
                    drop(s);
                    return self.notify();
                }
            }
            check_deadline(&mut spins, deadline_ns, "raw")?;
        }
    }
}

fn errno() -> std::io::Error {
    std::io::Error::last_os_error()
}

fn put_seq(buf: &mut [u8], seq: u64) {
    buf[..8].copy_from_slice(&seq.to_ne_bytes());
}

fn get_seq(buf: &[u8]) -> u64 {
    u64::from_ne_bytes(buf[..8].try_into().expect("8 bytes"))
}

/// (c), (d) A connected message socket (SOCK_SEQPACKET Unix pair or connected UDP).
struct SockEnd {
    fd: RawFd,
    busy: bool,
    buf: Vec<u8>,
    what: &'static str,
}

impl SockEnd {
    fn new(fd: RawFd, size: usize, busy: bool, what: &'static str) -> SockEnd {
        let mut buf = vec![0xa5; size];
        put_seq(&mut buf, 0);
        SockEnd {
            fd,
            busy,
            buf,
            what,
        }
    }

    #[inline]
    fn send_buf(&mut self) -> Result<()> {
        loop {
            // SAFETY: buf is valid for buf.len() bytes of reads.
            let n = unsafe { libc::send(self.fd, self.buf.as_ptr().cast(), self.buf.len(), 0) };
            if n == self.buf.len() as isize {
                return Ok(());
            }
            let e = errno();
            if n < 0 && e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            bail!("{} send returned {n}: {e}", self.what);
        }
    }

    #[inline]
    fn recv_buf(&mut self, deadline_ns: u64) -> Result<()> {
        let flags = if self.busy { libc::MSG_DONTWAIT } else { 0 };
        let mut spins = 0u32;
        loop {
            // SAFETY: buf is valid for buf.len() bytes of writes.
            let n =
                unsafe { libc::recv(self.fd, self.buf.as_mut_ptr().cast(), self.buf.len(), flags) };
            if n == self.buf.len() as isize {
                return Ok(());
            }
            if n < 0 {
                let e = errno();
                match e.raw_os_error() {
                    Some(libc::EAGAIN) | Some(libc::EINTR) => {
                        check_deadline(&mut spins, deadline_ns, self.what)?;
                        continue;
                    }
                    _ => bail!("{} recv: {e}", self.what),
                }
            }
            bail!(
                "{} recv returned {n} bytes, not {} (peer gone?)",
                self.what,
                self.buf.len()
            );
        }
    }
}

impl Endpoint for SockEnd {
    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        put_seq(&mut self.buf, seq);
        self.send_buf()
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        self.recv_buf(deadline_ns)?;
        let got = get_seq(&self.buf);
        if got != expect {
            bail!("{}: got seq {got}, expected {expect}", self.what);
        }
        Ok(())
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        self.recv_buf(deadline_ns)?;
        self.send_buf()
    }
}

/// (e) One pipe each way.
struct PipeEnd {
    rfd: RawFd,
    wfd: RawFd,
    busy: bool,
    buf: Vec<u8>,
}

impl PipeEnd {
    fn new(rfd: RawFd, wfd: RawFd, size: usize, busy: bool) -> PipeEnd {
        PipeEnd {
            rfd,
            wfd,
            busy,
            buf: vec![0xa5; size],
        }
    }

    #[inline]
    fn write_buf(&mut self) -> Result<()> {
        let mut done = 0;
        while done < self.buf.len() {
            // SAFETY: the range is inside buf.
            let n = unsafe {
                libc::write(
                    self.wfd,
                    self.buf[done..].as_ptr().cast(),
                    self.buf.len() - done,
                )
            };
            if n > 0 {
                done += n as usize;
            } else if n < 0 && errno().kind() == std::io::ErrorKind::Interrupted {
                continue;
            } else {
                bail!("pipe write returned {n}: {}", errno());
            }
        }
        Ok(())
    }

    #[inline]
    fn read_buf(&mut self, deadline_ns: u64) -> Result<()> {
        let mut done = 0;
        let mut spins = 0u32;
        while done < self.buf.len() {
            // SAFETY: the range is inside buf.
            let n = unsafe {
                libc::read(
                    self.rfd,
                    self.buf[done..].as_mut_ptr().cast(),
                    self.buf.len() - done,
                )
            };
            if n > 0 {
                done += n as usize;
            } else if n == 0 {
                bail!("pipe closed by the peer");
            } else {
                let e = errno();
                match e.raw_os_error() {
                    Some(libc::EAGAIN) | Some(libc::EINTR) => {
                        check_deadline(&mut spins, deadline_ns, "pipe")?
                    }
                    _ => bail!("pipe read: {e}"),
                }
            }
        }
        Ok(())
    }
}

impl Endpoint for PipeEnd {
    fn begin(&mut self) -> Result<()> {
        set_nonblocking(self.rfd, self.busy)
    }

    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        put_seq(&mut self.buf, seq);
        self.write_buf()
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        self.read_buf(deadline_ns)?;
        let got = get_seq(&self.buf);
        if got != expect {
            bail!("pipe: got seq {got}, expected {expect}");
        }
        Ok(())
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        self.read_buf(deadline_ns)?;
        self.write_buf()
    }
}

// ---------------------------------------------------------------------------------------
// File descriptors shared with the peer

fn set_nonblocking(fd: RawFd, on: bool) -> Result<()> {
    // SAFETY: plain fcntl calls on a descriptor we own.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags < 0 {
            bail!("fcntl(F_GETFL): {}", errno());
        }
        let want = if on {
            flags | libc::O_NONBLOCK
        } else {
            flags & !libc::O_NONBLOCK
        };
        if want != flags && libc::fcntl(fd, libc::F_SETFL, want) < 0 {
            bail!("fcntl(F_SETFL): {}", errno());
        }
    }
    Ok(())
}

fn set_cloexec(fd: RawFd, on: bool) -> Result<()> {
    let flag = if on { libc::FD_CLOEXEC } else { 0 };
    // SAFETY: plain fcntl on a descriptor we own.
    if unsafe { libc::fcntl(fd, libc::F_SETFD, flag) } < 0 {
        bail!("fcntl(F_SETFD): {}", errno());
    }
    Ok(())
}

/// Socket and pipe descriptors of one side.
struct Fds {
    uds: OwnedFd,
    udp: OwnedFd,
    pipe_r: OwnedFd,
    pipe_w: OwnedFd,
}

impl Fds {
    fn raw(&self) -> [RawFd; 4] {
        [
            self.uds.as_raw_fd(),
            self.udp.as_raw_fd(),
            self.pipe_r.as_raw_fd(),
            self.pipe_w.as_raw_fd(),
        ]
    }
}

/// Creates both sides' descriptors, all close-on-exec.
fn make_fds() -> Result<(Fds, Fds)> {
    let mut sv = [0 as RawFd; 2];
    // SAFETY: sv is valid for two descriptors.
    if unsafe {
        libc::socketpair(
            libc::AF_UNIX,
            libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC,
            0,
            sv.as_mut_ptr(),
        )
    } != 0
    {
        bail!("socketpair(AF_UNIX, SOCK_SEQPACKET): {}", errno());
    }
    // SAFETY: freshly created descriptors, owned from here on.
    let (uds_a, uds_b) = unsafe { (OwnedFd::from_raw_fd(sv[0]), OwnedFd::from_raw_fd(sv[1])) };

    let a = std::net::UdpSocket::bind("127.0.0.1:0").context("udp bind")?;
    let b = std::net::UdpSocket::bind("127.0.0.1:0").context("udp bind")?;
    a.connect(b.local_addr()?).context("udp connect")?;
    b.connect(a.local_addr()?).context("udp connect")?;

    let pipe = || -> Result<(OwnedFd, OwnedFd)> {
        let mut p = [0 as RawFd; 2];
        // SAFETY: p is valid for two descriptors.
        if unsafe { libc::pipe2(p.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
            bail!("pipe2: {}", errno());
        }
        // SAFETY: freshly created descriptors.
        Ok(unsafe { (OwnedFd::from_raw_fd(p[0]), OwnedFd::from_raw_fd(p[1])) })
    };
    let (ping_to_pong_r, ping_to_pong_w) = pipe()?;
    let (pong_to_ping_r, pong_to_ping_w) = pipe()?;
    Ok((
        Fds {
            uds: uds_a,
            udp: OwnedFd::from(a),
            pipe_r: pong_to_ping_r,
            pipe_w: ping_to_pong_w,
        },
        Fds {
            uds: uds_b,
            udp: OwnedFd::from(b),
            pipe_r: ping_to_pong_r,
            pipe_w: pong_to_ping_w,
        },
    ))
}

// ---------------------------------------------------------------------------------------
// Both sides' endpoint sets

#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Ping,
    Pong,
}

/// Everything one side opened; dropped before the run's files are removed.
struct Side {
    // Field order is drop order: ports before the nodes they were made from.
    ends: Vec<Box<dyn Batch>>,
    _raw_node: Option<Node<ipc::Service>>,
    _typed: Option<Transport>,
    _fds: Fds,
}

fn open_side(run: &RunId, role: Role, combos: &[Combo], fds: Fds) -> Result<Side> {
    quiet_iceoryx2_logs();
    let (me, out, inp) = match role {
        Role::Ping => ("ping", "ping", "pong"),
        Role::Pong => ("pong", "pong", "ping"),
    };
    let typed = if combos.iter().any(|c| c.kind == Kind::Typed) {
        Some(Transport::open(run, &format!("bench-{me}"))?)
    } else {
        None
    };
    let raw_node = if combos.iter().any(|c| c.kind == Kind::Raw) {
        let config = iceoryx2_config(run)?;
        let name =
            NodeName::new(&format!("bench-raw-{me}")).map_err(|e| anyhow!("node name: {e:?}"))?;
        Some(
            NodeBuilder::new()
                .name(&name)
                .config(&config)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(|e| anyhow!("raw iceoryx2 node: {e:?}"))?,
        )
    } else {
        None
    };
    let [uds, udp, pipe_r, pipe_w] = fds.raw();
    let mut ends: Vec<Box<dyn Batch>> = Vec::with_capacity(combos.len());
    for c in combos {
        let blocking = c.mode == Mode::Blocking;
        let busy = !blocking;
        let base = format!("{}/{}/{}", c.kind.arg(), c.size, c.mode.name());
        let end: Box<dyn Batch> = match c.kind {
            Kind::Typed => {
                let t = typed.as_ref().expect("typed transport opened");
                typed_end(t, c.size, &base, out, inp, blocking)?
            }
            Kind::Raw => {
                let node = raw_node.as_ref().expect("raw node created");
                raw_end(node, c.size, &base, out, inp, blocking)?
            }
            Kind::Uds => Box::new(SockEnd::new(uds, c.size, busy, "uds")),
            Kind::Udp => Box::new(SockEnd::new(udp, c.size, busy, "udp")),
            Kind::Pipe => Box::new(PipeEnd::new(pipe_r, pipe_w, c.size, busy)),
        };
        ends.push(end);
    }
    Ok(Side {
        ends,
        _raw_node: raw_node,
        _typed: typed,
        _fds: fds,
    })
}

fn typed_end(
    t: &Transport,
    size: usize,
    base: &str,
    out: &str,
    inp: &str,
    blocking: bool,
) -> Result<Box<dyn Batch>> {
    Ok(match size {
        64 => Box::new(TypedEnd::<{ 64 - 16 }>::open(t, base, out, inp, blocking)?),
        256 => Box::new(TypedEnd::<{ 256 - 16 }>::open(t, base, out, inp, blocking)?),
        1024 => Box::new(TypedEnd::<{ 1024 - 16 }>::open(
            t, base, out, inp, blocking,
        )?),
        4096 => Box::new(TypedEnd::<{ 4096 - 16 }>::open(
            t, base, out, inp, blocking,
        )?),
        s => bail!("payload {s} B not supported (use one of {SIZES:?})"),
    })
}

fn raw_end(
    node: &Node<ipc::Service>,
    size: usize,
    base: &str,
    out: &str,
    inp: &str,
    blocking: bool,
) -> Result<Box<dyn Batch>> {
    Ok(match size {
        64 => Box::new(RawEnd::<{ 64 - 16 }>::open(node, base, out, inp, blocking)?),
        256 => Box::new(RawEnd::<{ 256 - 16 }>::open(
            node, base, out, inp, blocking,
        )?),
        1024 => Box::new(RawEnd::<{ 1024 - 16 }>::open(
            node, base, out, inp, blocking,
        )?),
        4096 => Box::new(RawEnd::<{ 4096 - 16 }>::open(
            node, base, out, inp, blocking,
        )?),
        s => bail!("payload {s} B not supported (use one of {SIZES:?})"),
    })
}

// ---------------------------------------------------------------------------------------
// The pong process

/// Entry point of the hidden `transport-peer` subcommand: the pong side.
pub fn peer(a: PeerArgs) -> Result<()> {
    // Die with the ping side, whatever happens to it.
    // SAFETY: plain prctl/getppid calls.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
        if libc::getppid() as u32 != a.parent_pid {
            bail!("the ping process is already gone");
        }
    }
    let [uds, udp, pipe_r, pipe_w] = <[RawFd; 4]>::try_from(a.fds.as_slice())
        .map_err(|_| anyhow!("expected 4 descriptors, got {:?}", a.fds))?;
    for fd in [uds, udp, pipe_r, pipe_w] {
        // SAFETY: F_GETFD only checks that the descriptor exists.
        if unsafe { libc::fcntl(fd, libc::F_GETFD) } < 0 {
            bail!("descriptor {fd} not inherited: {}", errno());
        }
        set_cloexec(fd, true)?;
    }
    // SAFETY: the descriptors were inherited for exactly this use and nothing else owns them.
    let fds = unsafe {
        Fds {
            uds: OwnedFd::from_raw_fd(uds),
            udp: OwnedFd::from_raw_fd(udp),
            pipe_r: OwnedFd::from_raw_fd(pipe_r),
            pipe_w: OwnedFd::from_raw_fd(pipe_w),
        }
    };
    let rt = apply_rt(&RtRequest {
        cpu: Some(a.cpu),
        priority: (a.priority > 0).then_some(a.priority),
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let run = RunId::from_parts(a.prefix, a.root);
    let list = combos(&a.transports, &a.payloads, &a.modes);
    let mut out = std::io::stdout().lock();
    let reply = |out: &mut std::io::StdoutLock<'_>, line: &str| -> Result<()> {
        out.write_all(line.as_bytes())?;
        out.flush()?;
        Ok(())
    };
    let mut side = match open_side(&run, Role::Pong, &list, fds) {
        Ok(s) => s,
        Err(e) => {
            reply(&mut out, &format!("E {}\n", one_line(&e)))?;
            return Err(e);
        }
    };
    reply(
        &mut out,
        &format!("READY {}\n", serde_json::to_string(&rt)?),
    )?;
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("B") => {
                let idx: usize = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .context("batch index")?;
                let n: usize = it
                    .next()
                    .and_then(|s| s.parse().ok())
                    .context("batch size")?;
                let end = side.ends.get_mut(idx).context("batch index out of range")?;
                match end.pong(n) {
                    Ok(()) => reply(&mut out, "D\n")?,
                    Err(e) => {
                        reply(&mut out, &format!("E {}\n", one_line(&e)))?;
                        return Err(e);
                    }
                }
            }
            Some("Q") => break,
            other => bail!("unexpected control line {other:?}"),
        }
    }
    drop(side);
    Ok(())
}

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}

// ---------------------------------------------------------------------------------------
// The ping process

/// Removes the run's iceoryx2 files when dropped, also on error.
struct RunGuard(RunId);

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.0.cleanup();
    }
}

/// Kills and reaps the peer when dropped unless it already exited.
struct PeerGuard(Option<Child>);

impl PeerGuard {
    fn pid(&self) -> u32 {
        self.0.as_ref().map_or(0, Child::id)
    }

    /// Waits up to `timeout` for a clean exit; kills it otherwise.
    fn finish(&mut self, timeout: Duration) -> Result<std::process::ExitStatus> {
        let child = self.0.as_mut().context("peer already reaped")?;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Some(status) = child.try_wait()? {
                self.0 = None;
                return Ok(status);
            }
            if std::time::Instant::now() > deadline {
                bail!("peer did not exit within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for PeerGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

/// Kills the peer, removes the run's files and ends the process when the measurement makes
/// no progress for [`STALL_LIMIT`] (a peer stuck in a blocking call would block us too).
struct Watchdog {
    progress: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    fn start(pid: u32, run: RunId) -> Watchdog {
        let progress = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (p, d) = (progress.clone(), done.clone());
        let handle = std::thread::spawn(move || {
            let mut last = 0;
            let mut since = std::time::Instant::now();
            while !d.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(250));
                let now = p.load(Ordering::SeqCst);
                let died = crate::procs::is_zombie(pid);
                if now != last && !died {
                    last = now;
                    since = std::time::Instant::now();
                } else if (died || since.elapsed() > STALL_LIMIT) && !d.load(Ordering::SeqCst) {
                    if died {
                        eprintln!(
                            "flotilla-bench transport: the peer {pid} died; cleaning up, exiting"
                        );
                    } else {
                        eprintln!(
                            "flotilla-bench transport: no progress for {STALL_LIMIT:?}; killing peer {pid}, cleaning up, exiting"
                        );
                    }
                    // SAFETY: signalling and reaping our own child.
                    unsafe {
                        libc::kill(pid as libc::pid_t, libc::SIGKILL);
                        libc::waitpid(pid as libc::pid_t, core::ptr::null_mut(), 0);
                    }
                    run.cleanup();
                    std::process::exit(3);
                }
            }
        });
        Watchdog {
            progress,
            done,
            handle: Some(handle),
        }
    }

    fn tick(&self) {
        self.progress.fetch_add(1, Ordering::SeqCst);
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

/// Reads the next control line of the peer; an `E` line becomes an error.
fn read_reply(r: &mut BufReader<ChildStdout>) -> Result<String> {
    let mut line = String::new();
    loop {
        line.clear();
        if r.read_line(&mut line)? == 0 {
            bail!("peer closed its control channel (it exited)");
        }
        let l = line.trim_end();
        if let Some(msg) = l.strip_prefix("E ") {
            bail!("peer failed: {msg}");
        }
        if l == "D" || l.starts_with("READY ") {
            return Ok(l.to_owned());
        }
        // Anything else is stray output of the peer; show it.
        eprintln!("peer: {l}");
    }
}

fn send_ctl(w: &mut ChildStdin, line: &str) -> Result<()> {
    w.write_all(line.as_bytes())
        .context("writing to the peer's control channel")
}

/// xorshift64*: a small deterministic generator for the shuffle.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = (self.next() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
    }
}

/// One-way latency in us from a round trip in ns.
fn one_way_us(rtt_ns: u64) -> f64 {
    rtt_ns as f64 / 2000.0
}

fn one_way_json(p: &Percentiles) -> Value {
    json!({
        "count": p.count,
        "min": one_way_us(p.min),
        "p50": one_way_us(p.p50),
        "p90": one_way_us(p.p90),
        "p99": one_way_us(p.p99),
        "p999": one_way_us(p.p999),
        "max": one_way_us(p.max),
        "mean": one_way_us(p.mean),
    })
}

/// Runs `flotilla-bench transport`; prints the table and returns the JSON document.
pub fn run(a: &TransportArgs) -> Result<Value> {
    if a.round_trips == 0 || a.batch == 0 {
        bail!("--round-trips and --batch must be positive");
    }
    for s in &a.payloads {
        if !SIZES.contains(s) {
            bail!("payload {s} B not supported (use one of {SIZES:?})");
        }
    }
    if a.transports.is_empty() || a.modes.is_empty() || a.payloads.is_empty() {
        bail!("nothing to measure");
    }
    let list = combos(&a.transports, &a.payloads, &a.modes);
    let machine = Machine::read();
    let prio = (a.priority > 0).then_some(a.priority);

    let stale = cleanup_stale(RUN_TAG);
    // Declaration order is drop order reversed: the run's files go last, after the peer is
    // reaped and every port is closed.
    let guard = RunGuard(RunId::new_unique(RUN_TAG));
    let run_id = guard.0.clone();
    let (mine, theirs) = make_fds()?;
    for fd in theirs.raw() {
        set_cloexec(fd, false)?;
    }
    let join = |v: Vec<String>| v.join(",");
    let mut cmd = Command::new(std::env::current_exe().context("own executable")?);
    cmd.arg("transport-peer")
        .arg("--prefix")
        .arg(&run_id.prefix)
        .arg("--root")
        .arg(&run_id.root)
        .arg("--fds")
        .arg(join(theirs.raw().iter().map(|f| f.to_string()).collect()))
        .arg("--cpu")
        .arg(a.pong_cpu.to_string())
        .arg("--priority")
        .arg(a.priority.to_string())
        .arg("--payloads")
        .arg(join(a.payloads.iter().map(|s| s.to_string()).collect()))
        .arg("--transports")
        .arg(join(
            a.transports.iter().map(|k| k.arg().to_owned()).collect(),
        ))
        .arg("--modes")
        .arg(join(a.modes.iter().map(|m| m.name().to_owned()).collect()))
        .arg("--parent-pid")
        .arg(std::process::id().to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let spawned = cmd.spawn().context("starting the pong process");
    // Our copies of the peer's descriptors: closed now, so that its death reads as EOF.
    drop(theirs);
    let mut peer = PeerGuard(Some(spawned?));
    let child = peer.0.as_mut().expect("just spawned");
    let mut ctl_in = child.stdin.take().context("peer stdin")?;
    let mut ctl_out = BufReader::new(child.stdout.take().context("peer stdout")?);
    // Started before our own RT setup, so it stays unpinned and SCHED_OTHER.
    let watchdog = Watchdog::start(peer.pid(), run_id.clone());

    let ready = read_reply(&mut ctl_out)?;
    let pong_rt: RtOutcome =
        serde_json::from_str(ready.trim_start_matches("READY ")).context("peer's RT report")?;
    watchdog.tick();
    let ping_rt = apply_rt(&RtRequest {
        cpu: Some(a.ping_cpu),
        priority: prio,
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let mut side = open_side(&run_id, Role::Ping, &list, mine)?;

    println!("flotilla-bench transport: one-way latency = round trip / 2 of a fixed-size block ping-pong between two processes");
    machine.print();
    println!(
        "# ping        pid {}, {}",
        std::process::id(),
        describe_rt(&ping_rt, Some(a.ping_cpu), prio)
    );
    println!(
        "# pong        pid {}, {}",
        peer.pid(),
        describe_rt(&pong_rt, Some(a.pong_cpu), prio)
    );
    for w in ping_rt.warnings.iter().chain(&pong_rt.warnings) {
        println!("# WARNING     {w}");
    }
    println!(
        "# settings    {} recorded round trips per combination in batches of {} (+{} unrecorded warm-up each), {} combinations shuffled round-robin (seed {})",
        a.round_trips,
        a.batch,
        a.warmup,
        list.len(),
        a.seed
    );
    println!(
        "# iceoryx2    run prefix {} root {} (typed: flotilla-runtime ports; raw-iox2: iceoryx2 services used directly, same service settings)",
        run_id.prefix,
        run_id.root.display()
    );
    if !stale.is_empty() {
        println!(
            "# removed {} leftovers of earlier killed bench runs",
            stale.len()
        );
    }
    let _ = std::io::stdout().flush();

    let mut recs: Vec<LatencyRecorder> = list.iter().map(|_| LatencyRecorder::new()).collect();
    let rounds = a.round_trips.div_ceil(a.batch);
    let mut order: Vec<usize> = (0..list.len()).collect();
    let mut rng = Rng(a.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let mut seq = 0u64;
    let t_start = now_ns();
    for r in 0..rounds {
        let n = a.batch.min(a.round_trips - r * a.batch);
        rng.shuffle(&mut order);
        for &i in &order {
            send_ctl(&mut ctl_in, &format!("B {i} {}\n", n + a.warmup))?;
            side.ends[i]
                .ping(&mut seq, n, a.warmup, &mut recs[i])
                .with_context(|| {
                    let c = list[i];
                    format!("{} {} B {}", c.kind.name(), c.size, c.mode.name())
                })?;
            read_reply(&mut ctl_out)?;
            watchdog.tick();
        }
    }
    let elapsed_s = (now_ns() - t_start) as f64 / 1e9;
    // From here on the peer is expected to exit: `finish` bounds the wait.
    drop(watchdog);
    send_ctl(&mut ctl_in, "Q\n")?;
    let status = peer.finish(Duration::from_secs(10))?;
    if !status.success() {
        bail!("peer exited with {status}");
    }
    drop(side);
    run_id.cleanup();
    let leftovers = run_id.leftovers();

    // Report.
    let pct: Vec<Percentiles> = recs.iter().map(LatencyRecorder::percentiles).collect();
    let find = |kind: Kind, size: usize, mode: Mode| {
        list.iter()
            .position(|c| *c == Combo { kind, size, mode })
            .map(|i| pct[i])
    };
    println!();
    println!(
        "{:<9} {:>7} {:<8} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "transport",
        "payload",
        "mode",
        "n",
        "p50 us",
        "p99 us",
        "p99.9 us",
        "max us",
        "p50/(a)",
        "p99/(a)"
    );
    let mut rows = Vec::new();
    for (i, c) in list.iter().enumerate() {
        let p = pct[i];
        let a_ref = find(Kind::Typed, c.size, c.mode);
        let r50 = a_ref.and_then(|t| ratio(p.p50 as f64, t.p50 as f64));
        let r99 = a_ref.and_then(|t| ratio(p.p99 as f64, t.p99 as f64));
        println!(
            "{:<9} {:>5} B {:<8} {:>7} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>8} {:>8}",
            c.kind.name(),
            c.size,
            c.mode.name(),
            p.count,
            one_way_us(p.p50),
            one_way_us(p.p99),
            one_way_us(p.p999),
            one_way_us(p.max),
            show_ratio(r50),
            show_ratio(r99)
        );
        rows.push(json!({
            "transport": c.kind.arg(),
            "payload_bytes": c.size,
            "mode": c.mode.name(),
            "round_trips": p.count,
            "one_way_us": one_way_json(&p),
            "ratio_to_typed": {"p50": r50, "p99": r99},
        }));
    }
    println!();
    let mut goals = Vec::new();
    let mut sizes: Vec<usize> = list.iter().map(|c| c.size).collect();
    sizes.dedup();
    let mut modes: Vec<Mode> = list.iter().map(|c| c.mode).collect();
    modes.sort();
    modes.dedup();
    for &size in &sizes {
        for &mode in &modes {
            let Some(t) = find(Kind::Typed, size, mode) else {
                continue;
            };
            let raw = find(Kind::Raw, size, mode).and_then(|r| ratio(t.p50 as f64, r.p50 as f64));
            let uds = find(Kind::Uds, size, mode).and_then(|u| ratio(u.p50 as f64, t.p50 as f64));
            let raw_met = raw.map(|r| r <= 1.1);
            let uds_met = uds.map(|r| r >= 10.0);
            let verdict = |m: Option<bool>| match m {
                Some(true) => "met",
                Some(false) => "NOT met",
                None => "not measured",
            };
            println!(
                "goal {:>4} B {:<8}: typed/raw-iox2 p50 = {} (<= 1.10: {}); uds/typed p50 = {} (>= 10: {})",
                size,
                mode.name(),
                show_ratio(raw),
                verdict(raw_met),
                show_ratio(uds),
                verdict(uds_met)
            );
            goals.push(json!({
                "payload_bytes": size,
                "mode": mode.name(),
                "typed_over_raw_p50": raw,
                "typed_within_1_1x_raw": raw_met,
                "uds_over_typed_p50": uds,
                "typed_10x_faster_than_uds": uds_met,
            }));
        }
    }
    println!(
        "measured in {elapsed_s:.1} s; peer exited {status}; iceoryx2 files left after cleanup: {}",
        if leftovers.is_empty() {
            "none".to_string()
        } else {
            format!("{leftovers:?}")
        }
    );
    Ok(json!({
        "bench": "transport",
        "machine": machine,
        "conditions": {
            "ping": {"pid": std::process::id(), "cpu": a.ping_cpu, "rt": ping_rt},
            "pong": {"pid": peer.pid(), "cpu": a.pong_cpu, "rt": pong_rt},
        },
        "settings": {
            "round_trips": a.round_trips,
            "batch": a.batch,
            "warmup_per_batch": a.warmup,
            "priority": a.priority,
            "seed": a.seed,
            "payloads": a.payloads,
            "transports": a.transports.iter().map(|k| k.arg()).collect::<Vec<_>>(),
            "modes": a.modes.iter().map(|m| m.name()).collect::<Vec<_>>(),
        },
        "iceoryx2_prefix": run_id.prefix,
        "iceoryx2_root": run_id.root,
        "leftovers": leftovers,
        "elapsed_s": elapsed_s,
        "rows": rows,
        "goals": goals,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combos_are_ordered_and_deduplicated() {
        let c = combos(
            &[Kind::Uds, Kind::Typed, Kind::Uds],
            &[256, 64],
            &[Mode::Blocking, Mode::Busy],
        );
        assert_eq!(c.len(), 8);
        assert_eq!(
            c[0],
            Combo {
                kind: Kind::Typed,
                size: 64,
                mode: Mode::Busy
            }
        );
        assert_eq!(c[7].size, 256);
        assert_eq!(c[7].mode, Mode::Blocking);
        assert_eq!(c[7].kind, Kind::Uds);
    }

    #[test]
    fn probe_sizes_match_payloads() {
        assert_eq!(core::mem::size_of::<Probe<{ 64 - 16 }>>(), 64);
        assert_eq!(core::mem::size_of::<Probe<{ 256 - 16 }>>(), 256);
        assert_eq!(core::mem::size_of::<Probe<{ 1024 - 16 }>>(), 1024);
        assert_eq!(core::mem::size_of::<Probe<{ 4096 - 16 }>>(), 4096);
    }

    #[test]
    fn shuffle_is_a_permutation() {
        let mut v: Vec<usize> = (0..30).collect();
        let mut r = Rng(7);
        r.shuffle(&mut v);
        let mut s = v.clone();
        s.sort();
        assert_eq!(s, (0..30).collect::<Vec<_>>());
        assert_ne!(v, s);
    }
}
