//! The ping process (`flotilla-bench transport`): starts the peer, runs the shuffled
//! batches over the control channel and hands the recorded round trips to the report.

use std::io::{BufRead, BufReader, Write};
use std::process::{ChildStdin, ChildStdout, Command, Stdio};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use flotilla_runtime::{
    apply_rt, cleanup_stale, now_ns, LatencyRecorder, RtOutcome, RtRequest, RunId,
};
use serde_json::{json, Value};

use crate::conditions::{describe_rt, Machine};

use super::fds::{make_fds, set_cloexec};
use super::guards::{PeerGuard, RunGuard, Watchdog};
use super::report::table;
use super::side::{open_side, Role};
use super::{combos, TransportArgs, RUN_TAG, SIZES};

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
    let (rows, goals) = table(&list, &recs);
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
