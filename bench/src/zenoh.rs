//! `flotilla-bench zenoh`: one-way latency of a block over Zenoh between two network
//! namespaces, against raw UDP between the same two namespaces in the same run.
//!
//! Two namespaces joined by a bridge (the runtime's [`Fabric`], as `launch --hosts` makes
//! them); a sender in the first, a receiver in the second, each a process of this
//! binary (`zenoh-peer`). The sender publishes a block of `--size` bytes every `--period-us`,
//! in rounds that alternate Zenoh (the runtime's [`ZenohNet`] sender: peer mode, tcp or
//! udp link, express, drop on congestion, as a bridge sends) and UDP (one `send` of the
//! block to the receiver's socket), so that both see the same machine. Each block carries
//! its CLOCK_MONOTONIC send time; the two namespaces share one kernel and so one clock, so
//! the receiver's arrival time minus it is the true one-way latency. The receiver takes
//! Zenoh blocks in Zenoh's callback (as soon as Zenoh has them) and UDP blocks in a
//! thread blocked in `recv`. Root is needed for the namespaces.

use std::io::Write;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use flotilla_runtime::block::PortType;
use flotilla_runtime::hosts::netns::Fabric;
use flotilla_runtime::metrics::{LatencyRecorder, Percentiles};
use flotilla_runtime::net::bridge_rt::{boost_zenoh_threads, BridgeRt};
use flotilla_runtime::net::{
    set_zenoh_runtime_env, EdgeSender, ZenohNet, ZenohOptions, ZENOH_RUNTIME_DEFAULT,
    ZENOH_RUNTIME_ENV,
};
use flotilla_runtime::now_ns;
use zenoh::Wait;

/// Options of `zenoh`.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohArgs {
    /// Blocks per transport (split into rounds).
    #[arg(long, default_value_t = 5000)]
    pub count: u64,
    /// Blocks per round (the transports alternate round by round).
    #[arg(long, default_value_t = 500)]
    pub round: u64,
    /// Block size (bytes); 200 is the paper's CommandBlock, 12856 its PlantBlock.
    #[arg(long, default_value_t = 200)]
    pub size: usize,
    /// Time between two blocks (us).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// The Zenoh link: tcp or udp.
    #[arg(long, default_value = "tcp")]
    pub link: String,
    /// SCHED_FIFO priority of both sides' threads (sender, UDP receiver, Zenoh's
    /// threads), as a host's bridge runs (`bridge_priority`, 70); 0 (the default):
    /// SCHED_OTHER for both, the transports' own cost.
    #[arg(long, default_value_t = 0)]
    pub priority: i32,
    /// Zenoh's low-latency transport (no batching queue, QoS off) instead of the
    /// ordinary one the hosts' bridges use.
    #[arg(long)]
    pub lowlatency: bool,
}

/// Options of the hidden `zenoh-peer`.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohPeerArgs {
    /// `send` or `recv`.
    #[arg(long)]
    pub role: String,
    /// This side's address.
    #[arg(long)]
    pub me: String,
    /// The other side's address.
    #[arg(long)]
    pub peer: String,
    #[command(flatten)]
    pub bench: ZenohArgs,
    /// Receiver: where to write its result (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

const ZENOH_PORT: u16 = 7447;
const UDP_PORT: u16 = 7450;
/// The first bytes of every block: kind (0 zenoh, 1 udp, 2 end), seq, send time.
const STAMP: usize = 24;

fn stamp(buf: &mut [u8], kind: u64, seq: u64) {
    buf[0..8].copy_from_slice(&kind.to_le_bytes());
    buf[8..16].copy_from_slice(&seq.to_le_bytes());
    buf[16..24].copy_from_slice(&now_ns().to_le_bytes());
}

fn read_stamp(b: &[u8]) -> Option<(u64, u64, u64)> {
    if b.len() < STAMP {
        return None;
    }
    let w = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap());
    Some((w(0), w(8), w(16)))
}

/// A block type for the key (the bench's bytes are its own: the key needs a layout).
fn port() -> PortType {
    PortType::of::<flotilla_runtime::block::Tick>()
}

/// What the receiver measured, per transport.
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct PeerResult {
    /// Zenoh one-way latency (ns).
    pub zenoh: Percentiles,
    /// UDP one-way latency (ns).
    pub udp: Percentiles,
}

/// The hidden peer: one side of the measurement, in its namespace.
pub fn peer(a: ZenohPeerArgs) -> Result<()> {
    let b = &a.bench;
    let ep = |addr: &str| format!("{}/{addr}:{ZENOH_PORT}", b.link);
    let prio = (b.priority > 0).then_some(b.priority);
    if a.role == "recv" {
        let net = ZenohNet::open(
            &ZenohOptions {
                listen: vec![ep(&a.me)],
                connect: vec![],
                lowlatency: b.lowlatency,
            },
            "bench",
        )?;
        let rt = Arc::new(Mutex::new(BridgeRt::apply(prio, None)));
        let rtc = rt.clone();
        let z = Arc::new(Mutex::new((LatencyRecorder::new(), 0u64)));
        let zc = z.clone();
        let key = flotilla_runtime::net::edge_key("bench", "block", &port());
        let _sub = net
            .session()
            .declare_subscriber(key)
            .callback(move |s| {
                let now = now_ns();
                // Only the measured blocks (kind 0), not the warm-up ones.
                match read_stamp(&s.payload().to_bytes()) {
                    Some((0, _, t)) => {
                        let mut g = zc.lock().unwrap();
                        g.0.record_between(t, now);
                        g.1 += 1;
                    }
                    // A warm-up block: Zenoh's receiving threads exist by now.
                    Some((3, 0, _)) => boost_zenoh_threads(&mut rtc.lock().unwrap()),
                    _ => {}
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscriber: {e}"))?;
        let sock = UdpSocket::bind((a.me.as_str(), UDP_PORT))?;
        sock.set_read_timeout(Some(Duration::from_secs(20)))?;
        let mut udp = LatencyRecorder::new();
        let mut buf = vec![0u8; 65536];
        // Ready: the sender waits for this line on our stdout.
        println!("ready");
        std::io::stdout().flush()?;
        while let Ok(n) = sock.recv(&mut buf) {
            let now = now_ns();
            match read_stamp(&buf[..n]) {
                Some((2, _, _)) => break,
                Some((_, _, t)) => udp.record_between(t, now),
                None => {}
            }
        }
        std::thread::sleep(Duration::from_millis(200));
        let r = PeerResult {
            zenoh: z.lock().unwrap().0.percentiles(),
            udp: udp.percentiles(),
        };
        if let Some(p) = &a.out {
            std::fs::write(p, serde_json::to_vec_pretty(&r)?)?;
        }
        return Ok(());
    }
    // The sender.
    let net = ZenohNet::open(
        &ZenohOptions {
            listen: vec![],
            connect: vec![ep(&a.peer)],
            lowlatency: b.lowlatency,
        },
        "bench",
    )?;
    let t0 = Instant::now();
    while net.peers() == 0 {
        if t0.elapsed() > Duration::from_secs(10) {
            bail!("the Zenoh session never reached the receiver");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut rt = BridgeRt::apply(prio, None);
    let mut tx = net.sender("block", &port())?;
    let sock = UdpSocket::bind((a.me.as_str(), 0))?;
    sock.connect((a.peer.as_str(), UDP_PORT))?;
    let mut buf = vec![0u8; b.size.max(STAMP)];
    // Warm-up: let the subscriber's declaration arrive and both paths settle.
    for i in 0..200 {
        stamp(&mut buf, 3, i);
        tx.send(&buf)?;
        std::thread::sleep(Duration::from_millis(2));
    }
    boost_zenoh_threads(&mut rt);
    let period = b.period_us * 1000;
    let mut next = now_ns();
    let (mut zs, mut us) = (0u64, 0u64);
    let mut kind = 0;
    while zs < b.count || us < b.count {
        for _ in 0..b.round {
            flotilla_runtime::sleep_until_ns(next);
            next += period;
            if kind == 0 && zs < b.count {
                stamp(&mut buf, 0, zs);
                tx.send(&buf)?;
                zs += 1;
            } else if kind == 1 && us < b.count {
                stamp(&mut buf, 1, us);
                let _ = sock.send(&buf);
                us += 1;
            }
        }
        kind = 1 - kind;
    }
    std::thread::sleep(Duration::from_millis(100));
    stamp(&mut buf, 2, 0);
    for _ in 0..5 {
        let _ = sock.send(&buf[..STAMP]);
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// The benchmark (see the module doc).
pub fn run(a: &ZenohArgs) -> Result<serde_json::Value> {
    if a.size < STAMP || a.size > 60_000 {
        bail!("--size {}: must be from {STAMP} to 60000 bytes", a.size);
    }
    if a.priority < 0 || a.priority > 99 {
        bail!(
            "--priority {}: must be 0 (SCHED_OTHER) or a SCHED_FIFO priority 1-99",
            a.priority
        );
    }
    if a.link != "tcp" && a.link != "udp" {
        bail!("--link {}: must be tcp or udp", a.link);
    }
    flotilla_runtime::hosts::netns::need_root().map_err(|e| anyhow::anyhow!(e))?;
    let fabric = Fabric::new(2).map_err(|e| anyhow::anyhow!(e))?;
    let exe = std::env::current_exe()?.display().to_string();
    let dir = std::env::temp_dir().join(format!("flotilla-bench-zenoh-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = dir.join("result.json");
    let common = |role: &str, me: &str, peer: &str| -> Vec<String> {
        let mut v: Vec<String> = [
            "zenoh-peer",
            "--role",
            role,
            "--me",
            me,
            "--peer",
            peer,
            "--count",
            &a.count.to_string(),
            "--round",
            &a.round.to_string(),
            "--size",
            &a.size.to_string(),
            "--period-us",
            &a.period_us.to_string(),
            "--link",
            &a.link,
            "--priority",
            &a.priority.to_string(),
        ]
        .map(String::from)
        .to_vec();
        if a.lowlatency {
            v.push("--lowlatency".into());
        }
        if role == "recv" {
            v.extend(["--out".into(), result.display().to_string()]);
        }
        v
    };
    let (s_addr, r_addr) = (fabric.hosts[0].1.clone(), fabric.hosts[1].1.clone());
    let (exe_r, args_r) = fabric.command(1, &exe, &common("recv", &r_addr, &s_addr));
    let mut recv = std::process::Command::new(exe_r);
    set_zenoh_runtime_env(&mut recv);
    let mut recv = recv
        .args(args_r)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .context("start the receiver")?;
    {
        use std::io::BufRead;
        let mut line = String::new();
        let mut rd = std::io::BufReader::new(recv.stdout.take().context("receiver stdout")?);
        rd.read_line(&mut line)?;
        if line.trim() != "ready" {
            let _ = recv.kill();
            bail!("the receiver did not start: {line:?}");
        }
    }
    let (exe_s, args_s) = fabric.command(0, &exe, &common("send", &s_addr, &r_addr));
    let mut send = std::process::Command::new(exe_s);
    set_zenoh_runtime_env(&mut send);
    let st = send.args(args_s).status()?;
    let rs = recv.wait()?;
    drop(fabric);
    if !st.success() || !rs.success() {
        bail!("sender {st}, receiver {rs}");
    }
    let r: PeerResult = serde_json::from_slice(&std::fs::read(&result)?)?;
    let _ = std::fs::remove_dir_all(&dir);
    let us = |ns: u64| ns as f64 / 1e3;
    let mut out = format!(
        "one-way latency of a {} B block between two network namespaces (veth pairs on one bridge), every {} us, {} blocks per transport in alternating rounds of {}; Zenoh over {} (peer mode, express, drop on congestion, {} transport, ZENOH_RUNTIME {:?}); threads {}\n",
        a.size,
        a.period_us,
        a.count,
        a.round,
        a.link,
        if a.lowlatency { "low-latency" } else { "ordinary" },
        std::env::var(ZENOH_RUNTIME_ENV).unwrap_or_else(|_| ZENOH_RUNTIME_DEFAULT.into()),
        if a.priority > 0 { format!("SCHED_FIFO {}", a.priority) } else { "SCHED_OTHER".into() }
    );
    out += &format!(
        "{:<8} {:>7} {:>9} {:>9} {:>9} {:>9}\n",
        "", "count", "p50 us", "p99 us", "p99.9 us", "max us"
    );
    for (n, p) in [("zenoh", &r.zenoh), ("udp", &r.udp)] {
        out += &format!(
            "{n:<8} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1}\n",
            p.count,
            us(p.p50),
            us(p.p99),
            us(p.p999),
            us(p.max)
        );
    }
    let ratio = r.zenoh.p50 as f64 / r.udp.p50.max(1) as f64;
    let ratio99 = r.zenoh.p99 as f64 / r.udp.p99.max(1) as f64;
    out += &format!("zenoh / udp at p50: {ratio:.2} (goal: within 2); at p99: {ratio99:.2}");
    println!("{out}");
    Ok(serde_json::json!({
        "size": a.size, "period_us": a.period_us, "count": a.count, "round": a.round,
        "link": a.link, "zenoh": r.zenoh, "udp": r.udp,
        "ratio_p50": ratio, "ratio_p99": ratio99,
    }))
}
