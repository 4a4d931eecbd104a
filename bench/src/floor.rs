//! The process floor of a real-time cycle (issue 17, goal 1): one process per task of the
//! graph, each an absolute `clock_nanosleep` loop at the task's period, cpu and priority
//! and nothing else, its thread's CPU counters read exactly as the graph's tasks read
//! theirs (`/proc/thread-self/schedstat`, one cycle in `sample_every`, before the wait and
//! after the cycle). Threads of cyclictest share one address space and these processes do
//! not: a switch between two of them pays for the change of address space, as a switch
//! between two of the graph's tasks does.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use flotilla_runtime::clock::{now_ns, sleep_until_ns};
use flotilla_runtime::metrics::LatencyRecorder;
use flotilla_runtime::procfs::ThreadSched;
use flotilla_runtime::rt::{self, RtRequest};
use serde::{Deserialize, Serialize};

/// One floor process (started by the graph benchmark; not for direct use).
#[derive(Args, Debug, Clone)]
pub struct SleeperArgs {
    /// Period (ns).
    #[arg(long)]
    pub period_ns: u64,
    /// First release, CLOCK_MONOTONIC (ns).
    #[arg(long)]
    pub start_ns: u64,
    /// Releases.
    #[arg(long)]
    pub cycles: u64,
    /// Pin to this cpu.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority.
    #[arg(long)]
    pub priority: Option<i32>,
    /// Read the counters around one cycle in this many.
    #[arg(long, default_value_t = 16)]
    pub sample_every: u64,
}

/// What one floor process measured (its one line of JSON on stdout).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SleeperResult {
    /// Wake-ups.
    pub cycles: u64,
    /// The loop thread's CPU time over its loop (ns).
    pub loop_cpu_ns: u64,
    /// Sampled cycles' CPU time, encoded histogram (ns).
    pub cpu_cycle: String,
    /// Whether SCHED_FIFO and the affinity were granted.
    pub rt_granted: bool,
}

/// The floor process's loop.
pub fn sleeper(a: SleeperArgs) -> Result<()> {
    let got = rt::apply(&RtRequest {
        cpu: a.cpu,
        priority: a.priority,
        mlockall: true,
        timer_slack_ns: Some(1),
    });
    let sched = ThreadSched::open().context("no /proc/thread-self/schedstat")?;
    let mut hist = LatencyRecorder::new();
    let start = sched.read().context("schedstat unreadable")?;
    let mut release = a.start_ns;
    for k in 0..a.cycles {
        let armed = (a.sample_every > 0 && k.is_multiple_of(a.sample_every))
            .then(|| sched.read())
            .flatten();
        sleep_until_ns(release);
        // The cycle's "work": one clock read, as a task stamps its wake-up.
        std::hint::black_box(now_ns());
        if let (Some(x), Some(y)) = (armed, sched.read()) {
            hist.record(y.since(&x).exec_ns);
        }
        release += a.period_ns;
    }
    let end = sched.read().context("schedstat unreadable")?;
    let r = SleeperResult {
        cycles: a.cycles,
        loop_cpu_ns: end.since(&start).exec_ns,
        cpu_cycle: hist.encode()?,
        rt_granted: got.fifo_granted && (a.cpu.is_none() || got.affinity_granted),
    };
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

/// The floor of a whole graph: its processes' results pooled.
pub struct Floor {
    /// Processes.
    pub processes: usize,
    /// Wake-ups of all of them.
    pub cycles: u64,
    /// Their loops' CPU time (ns).
    pub loop_cpu_ns: u64,
    /// Sampled cycles' CPU time, all processes.
    pub cpu_cycle: LatencyRecorder,
    /// Every process got SCHED_FIFO and its cpu.
    pub rt_granted: bool,
    /// The processes' summed PSS, when asked for.
    pub pss: Option<flotilla_runtime::procfs::Pss>,
}

impl Floor {
    /// CPU per wake-up over the loops (us).
    pub fn cpu_us_per_cycle(&self) -> Option<f64> {
        (self.cycles > 0).then(|| self.loop_cpu_ns as f64 / 1e3 / self.cycles as f64)
    }
}

/// Runs one floor process per `(cpu, priority)` at `period_ns` for `duration`, all
/// released together, and pools their results; with `pss_after`, their summed PSS is read
/// once, that long after the start (the first release is 0.5 s after it).
pub fn run(
    placement: &[(Option<usize>, Option<i32>)],
    period_ns: u64,
    duration: Duration,
    sample_every: u64,
    pss_after: Option<Duration>,
) -> Result<Floor> {
    let exe = std::env::current_exe()?;
    let cycles = (duration.as_nanos() as u64 / period_ns).max(1);
    // Time for every process to start and lock its memory before the first release.
    let start_ns = now_ns() + 500_000_000;
    let mut children = Vec::new();
    for (cpu, prio) in placement {
        let mut c = Command::new(&exe);
        c.arg("sleeper")
            .args(["--period-ns", &period_ns.to_string()])
            .args(["--start-ns", &start_ns.to_string()])
            .args(["--cycles", &cycles.to_string()])
            .args(["--sample-every", &sample_every.to_string()]);
        if let Some(cpu) = cpu {
            c.args(["--cpu", &cpu.to_string()]);
        }
        if let Some(p) = prio {
            c.args(["--priority", &p.to_string()]);
        }
        children.push(
            c.stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .context("starting a floor process")?,
        );
    }
    let deadline = Instant::now() + duration + Duration::from_secs(30);
    let pss = pss_after.map(|d| {
        std::thread::sleep(d);
        let mut sum = flotilla_runtime::procfs::Pss::default();
        for c in &children {
            if let Some(p) = flotilla_runtime::procfs::pss(c.id()) {
                sum += p;
            }
        }
        sum
    });
    let mut floor = Floor {
        processes: placement.len(),
        cycles: 0,
        loop_cpu_ns: 0,
        cpu_cycle: LatencyRecorder::new(),
        rt_granted: true,
        pss,
    };
    let mut failure = None;
    for mut c in children {
        while c.try_wait()?.is_none() {
            if Instant::now() > deadline {
                let _ = c.kill();
                failure.get_or_insert_with(|| "a floor process did not finish in time".into());
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let o = c.wait_with_output()?;
        if !o.status.success() {
            failure.get_or_insert_with(|| {
                format!(
                    "a floor process exited with {}: {}",
                    o.status,
                    String::from_utf8_lossy(&o.stderr).trim()
                )
            });
            continue;
        }
        let r: SleeperResult = serde_json::from_slice(&o.stdout)
            .with_context(|| format!("floor output {:?}", String::from_utf8_lossy(&o.stdout)))?;
        floor.cycles += r.cycles;
        floor.loop_cpu_ns += r.loop_cpu_ns;
        floor
            .cpu_cycle
            .merge(&LatencyRecorder::decode(&r.cpu_cycle)?)?;
        floor.rt_granted &= r.rt_granted;
    }
    if let Some(f) = failure {
        bail!("{f}");
    }
    Ok(floor)
}
