//! The timed session of the bench process (member 0 and coordinator): starts the peers,
//! runs every segment (the kinds alternated, the order rotated per repetition), leads the
//! rounds and hands the segments to the report.

use std::fs::File;
use std::io::{BufReader, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use flotilla_runtime::{
    apply_rt, now_ns, ChildSpec, LatencyRecorder, RtOutcome, RtRequest, RunId, SpawnOptions,
    Supervisor,
};
use serde_json::{json, Value};

use crate::conditions::{describe_rt, Machine};

use super::guards::Watchdog;
use super::peer::set_cloexec;
use super::peer_ctl::PeerCtl;
use super::ports::Ports;
use super::report::table;
use super::touch::Touch;
use super::{RingArgs, WakeKind, LINE};

/// One timed segment: one kind, one repetition.
pub(super) struct Segment {
    pub(super) kind: WakeKind,
    pub(super) rep: usize,
    /// Wall time of the timed rounds, ns.
    pub(super) wall_ns: u64,
    /// Per-round durations.
    pub(super) rounds: LatencyRecorder,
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

pub(super) fn session(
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
    println!("# load        {}", flotilla_runtime::procfs::loadavg());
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
    let rows = table(a, kinds, &segments)?;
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
        "load_average": flotilla_runtime::procfs::loadavg(),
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
