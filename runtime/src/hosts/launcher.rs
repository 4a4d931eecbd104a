//! `launch --hosts FILE`: the whole multi-host graph started from one place.
//!
//! [`launch_hosts`] places the graph's tasks on the file's hosts, refuses what cannot run
//! (nothing started), makes the hosts ([`Fabric`]: one network and mount namespace each,
//! or plain processes with `isolation = "none"`), writes `<out>/config.resolved.json` and
//! `<out>/hosts.resolved.json`, and starts one node per host (`node --host NAME`, its run
//! folder `<out>/hosts/<NAME>`). Once every host's tasks are ready it measures each host's
//! clock offset by round trip and publishes the common epoch over Zenoh; then it waits for
//! the nodes. A node that dies is a lost host: named in the report, the others go on.
//! The report (`<out>/report.json`, [`HostsReport`]) has one row per host (its outcome,
//! clock offset and bridge) and one row per task of the graph, each naming its host.
//!
//! Cleanup on every path (return, error, Ctrl-C, a panic's unwinding): the fabric's drop
//! kills whatever is left in the namespaces and removes them, their veths and the bridge;
//! each host's private tmpfs goes with its mount namespace.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::control::{measure_offset, publish_epoch, ReadyWatch};
use super::netns::{self, Fabric, HOST_RUNS_DIR};
use super::node::BRIDGE_FILE;
use super::parts::{self, PartRow};
use super::{HostPlan, HostsError, HostsFile, HostsPlan, Isolation};
use crate::app::{self, App, BuildEnv};
use crate::block::combine;
use crate::clock::now_ns;
use crate::exec::process::Mode;
use crate::graph::Graph;
use crate::launch::{LaunchOptions, Report, TaskRow, CONFIG_FILE, REPORT_FILE};
use crate::net::{ZenohNet, ZenohOptions};

/// The version of [`HostsReport`].
pub const HOSTS_REPORT_VERSION: u32 = 1;

/// The resolved plan's file in the run folder.
pub const PLAN_FILE: &str = "hosts.resolved.json";

/// One host's row of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostRow {
    /// The host.
    pub name: String,
    /// Its network namespace (none without isolation).
    pub namespace: Option<String>,
    /// Its address.
    pub address: String,
    /// Its tasks.
    pub tasks: Vec<String>,
    /// How its share ended (its own report's outcome, or why there is none).
    pub outcome: String,
    /// The node's exit code (`None`: killed by a signal, or never reaped).
    pub exit_code: Option<i32>,
    /// The node died before the end of the run, or wrote no report.
    pub lost: bool,
    /// Its clock minus the launcher's (ns), measured by round trip before the epoch.
    pub clock_offset_ns: Option<i64>,
    /// The round trip of that measurement (ns): the offset is good to half of it.
    pub clock_rtt_ns: Option<u64>,
    /// Its bridge's report (`bridge.json`), as the node wrote it.
    pub bridge: Option<serde_json::Value>,
    /// The `tbf` limit of its outgoing link (kbit/s; `rate_kbit` of the hosts file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_kbit: Option<u32>,
}

/// Zenoh traffic summed over the bridges.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ZenohCounts {
    /// Blocks the bridges sent over Zenoh.
    pub sent: u64,
    /// Blocks the producers published on crossing edges that their bridge never saw.
    pub missed: u64,
    /// Blocks that arrived over Zenoh (one per receiving host and block).
    pub arrived: u64,
    /// Blocks that never arrived (gaps in the sequence numbers at the receiver).
    pub lost: u64,
    /// Blocks the injected link faults dropped.
    pub injected_lost: u64,
}

/// `<out>/report.json` of a multi-host launch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostsReport {
    /// [`HOSTS_REPORT_VERSION`].
    pub version: u32,
    /// How the graph was stepped.
    pub mode: Mode,
    /// `completed`, or `failed: <why>` (a lost host is named here).
    pub outcome: String,
    /// The hosts whose node died or wrote no report.
    pub lost_hosts: Vec<String>,
    /// The run's planned length (s).
    pub duration_s: f64,
    /// From the first node started to the last reaped (s).
    pub wall_s: f64,
    /// The run's Zenoh domain.
    pub domain: String,
    /// How the hosts were kept apart.
    pub isolation: Isolation,
    /// [`combine`] of every task's digest in graph order (`None`: a task wrote none).
    pub output_digest: Option<String>,
    /// Zenoh traffic.
    pub zenoh: ZenohCounts,
    /// One row per host.
    pub hosts: Vec<HostRow>,
    /// One row per task, in graph order, each naming its host.
    pub tasks: Vec<TaskRow>,
    /// Namespaces or links that could not be removed (empty after a clean end).
    pub leftovers: Vec<String>,
    /// The application's parts (the paper: its vessels), each judged on its own or named
    /// lost with its host ([`super::parts`]); empty when the application has none.
    #[serde(default)]
    pub parts: Vec<PartRow>,
    /// Every part that was not lost held (`None`: no part was judged).
    #[serde(default)]
    pub parts_held: Option<bool>,
}

fn free_port(addr: &str) -> Result<u16, HostsError> {
    std::net::TcpListener::bind((addr, 0))
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| HostsError::Invalid(format!("no free port on {addr}: {e}")))
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> HostsError + '_ {
    move |e| HostsError::File {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

/// A started node.
struct Node {
    child: Child,
    exit: Option<std::process::ExitStatus>,
}

fn sigterm(c: &Child) {
    // SAFETY: kill has no memory preconditions.
    unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
}

/// Launches `cfg`'s graph on the hosts of `file` (see the module doc) and writes
/// `<out>/report.json`. `Err` only when nothing was started, or the report could not be
/// written.
pub fn launch_hosts<A: App>(
    cfg: &A::Config,
    file: &HostsFile,
    mode: Mode,
    out: &Path,
    opts: &LaunchOptions,
) -> Result<HostsReport, HostsError> {
    let who = &opts.name;
    if mode == Mode::Lockstep && file.protocol == super::Protocol::Udp {
        return Err(HostsError::Invalid(
            "--mode lockstep across hosts needs reliable links: protocol = \"udp\" loses blocks; use protocol = \"tcp\"".into(),
        ));
    }
    let (graph, _) = app::build::<A>(cfg, &BuildEnv::default())
        .map_err(|e| HostsError::Invalid(e.to_string()))?;
    let placed = Graph::structure(file.place(graph.spec.clone())?)
        .map_err(|e| HostsError::Invalid(format!("hosts file: {e}")))?;
    for h in &file.hosts {
        if placed.tasks_on(&h.name).is_empty() {
            return Err(HostsError::Invalid(format!(
                "hosts file: host {:?} has no task",
                h.name
            )));
        }
    }
    let duration_s = A::run_options(cfg).duration_s;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let _ = std::fs::remove_file(out.join(REPORT_FILE));
    let cfg_path = out.join(CONFIG_FILE);
    let json = serde_json::to_vec_pretty(cfg).map_err(|e| HostsError::Invalid(e.to_string()))?;
    crate::files::write_atomic(&cfg_path, &json).map_err(|e| io(&cfg_path)(e.source))?;

    let stop = crate::supervisor::install_stop_handler();
    let fabric = match file.isolation {
        Isolation::Netns => Some(Fabric::new(file.hosts.len()).map_err(HostsError::Invalid)?),
        Isolation::None => None,
    };
    if let Some(f) = &fabric {
        for (k, h) in file.hosts.iter().enumerate() {
            if let Some(r) = h.rate_kbit {
                f.limit_rate(k, r).map_err(HostsError::Invalid)?;
            }
        }
    }
    let launcher_addr = fabric
        .as_ref()
        .map_or("127.0.0.1".to_string(), |f| f.launcher_addr.clone());
    let mut hosts = Vec::new();
    for (k, h) in file.hosts.iter().enumerate() {
        let (namespace, address, port) = match &fabric {
            Some(f) => (Some(f.hosts[k].0.clone()), f.hosts[k].1.clone(), 7447),
            None => (None, "127.0.0.1".to_string(), free_port("127.0.0.1")?),
        };
        hosts.push(HostPlan {
            name: h.name.clone(),
            namespace,
            listen: HostsPlan::endpoint(file.protocol, &address, port),
            address,
            tasks: placed
                .tasks_on(&h.name)
                .iter()
                .map(|&i| placed.spec.tasks[i].name.clone())
                .collect(),
        });
    }
    let launcher_ep =
        HostsPlan::endpoint(file.protocol, &launcher_addr, free_port(&launcher_addr)?);
    let domain = format!("r{:x}t{:x}", std::process::id(), now_ns() & 0xffff_ffff);
    let plan = HostsPlan {
        domain: domain.clone(),
        mode,
        isolation: file.isolation,
        bridge_period_ns: file.bridge_period_us * 1000,
        bridge_priority: (file.bridge_priority > 0).then_some(file.bridge_priority),
        bridge_cpu: file.bridge_cpu,
        launcher: launcher_ep.clone(),
        links: file.links.clone(),
        hosts,
    };
    let plan_path = out.join(PLAN_FILE);
    let json = serde_json::to_vec_pretty(&plan).map_err(|e| HostsError::Invalid(e.to_string()))?;
    crate::files::write_atomic(&plan_path, &json).map_err(|e| io(&plan_path)(e.source))?;

    let net = ZenohNet::open(
        &ZenohOptions {
            listen: vec![launcher_ep],
            connect: Vec::new(),
            lowlatency: false,
        },
        &domain,
    )
    .map_err(|e| HostsError::Invalid(e.to_string()))?;
    let mut ready = ReadyWatch::new(&net).map_err(|e| HostsError::Invalid(e.to_string()))?;

    // The nodes.
    let started = Instant::now();
    let program = opts.program.display().to_string();
    let mut nodes: Vec<Node> = Vec::new();
    for (k, h) in plan.hosts.iter().enumerate() {
        let dir = out.join("hosts").join(&h.name);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let mut args: Vec<String> = opts.leading_args.clone();
        args.extend(
            [
                "node",
                "--host",
                &h.name,
                "--plan",
                &plan_path.display().to_string(),
                "--config",
                &cfg_path.display().to_string(),
                "--out",
                &dir.display().to_string(),
            ]
            .map(String::from),
        );
        let (exe, argv) = match &fabric {
            Some(f) => f.command(k, &program, &args),
            None => (program.clone(), args),
        };
        let log = std::fs::File::create(dir.join("node.log")).map_err(io(&dir))?;
        let mut c = Command::new(exe);
        c.args(argv)
            .stdin(Stdio::null())
            .stdout(log.try_clone().map_err(io(&dir))?)
            .stderr(log);
        if fabric.is_some() {
            c.env(crate::run::RUNS_DIR_ENV, HOST_RUNS_DIR);
        }
        crate::net::set_zenoh_runtime_env(&mut c);
        // Its own process group: a terminal's Ctrl-C reaches the launcher only, which
        // passes one SIGTERM on (a second signal would end a node's teardown at once).
        std::os::unix::process::CommandExt::process_group(&mut c, 0);
        match c.spawn() {
            Ok(child) => nodes.push(Node { child, exit: None }),
            Err(e) => {
                for n in &mut nodes {
                    let _ = n.child.kill();
                    let _ = n.child.wait();
                }
                return Err(HostsError::Invalid(format!(
                    "cannot start node {}: {e}",
                    h.name
                )));
            }
        }
    }
    if opts.verbose {
        eprintln!(
            "{who}: {} hosts ({}), domain {domain}, output {}",
            plan.hosts.len(),
            match file.isolation {
                Isolation::Netns => "network namespaces",
                Isolation::None => "processes on loopback",
            },
            out.display()
        );
    }
    let poll = |nodes: &mut Vec<Node>| {
        for n in nodes.iter_mut().filter(|n| n.exit.is_none()) {
            if let Ok(Some(s)) = n.child.try_wait() {
                n.exit = Some(s);
            }
        }
    };
    // Every host ready, or one gone, or too long.
    let mut failure: Option<String> = None;
    let startup = opts.startup_timeout + Duration::from_secs(20);
    loop {
        poll(&mut nodes);
        let r = ready.poll();
        if plan.hosts.iter().all(|h| r.contains(&h.name)) {
            break;
        }
        if let Some(k) = nodes.iter().position(|n| n.exit.is_some()) {
            failure = Some(format!(
                "host {} ended before the start",
                plan.hosts[k].name
            ));
            break;
        }
        if stop.load(Ordering::Relaxed) {
            failure = Some("interrupted".into());
            break;
        }
        if started.elapsed() > startup {
            let waiting: Vec<&str> = plan
                .hosts
                .iter()
                .filter(|h| !r.contains(&h.name))
                .map(|h| h.name.as_str())
                .collect();
            failure = Some(format!(
                "hosts not ready within {} s: {}",
                startup.as_secs(),
                waiting.join(", ")
            ));
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut offsets = vec![None; plan.hosts.len()];
    if failure.is_none() {
        for (k, h) in plan.hosts.iter().enumerate() {
            offsets[k] = measure_offset(&net, &h.name, 8);
        }
        let epoch = now_ns() + 300_000_000 + 20_000_000 * plan.hosts.len() as u64;
        if let Err(e) = publish_epoch(&net, epoch) {
            failure = Some(e.to_string());
        }
    }
    if failure.is_some() {
        for n in &nodes {
            sigterm(&n.child);
        }
    }
    // The nodes end by themselves after the run (or on SIGTERM); a stop is passed on.
    let deadline = Instant::now() + Duration::from_secs_f64(duration_s + 30.0);
    let mut termed = failure.is_some();
    while nodes.iter().any(|n| n.exit.is_none()) {
        poll(&mut nodes);
        if !termed && stop.load(Ordering::Relaxed) {
            termed = true;
            failure.get_or_insert_with(|| "interrupted".into());
            for n in &nodes {
                sigterm(&n.child);
            }
        }
        if Instant::now() > deadline {
            for n in nodes.iter_mut().filter(|n| n.exit.is_none()) {
                let _ = n.child.kill();
                n.exit = n.child.wait().ok();
            }
            failure.get_or_insert_with(|| "hosts still running 30 s after the run's end".into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let wall_s = started.elapsed().as_secs_f64();
    drop(ready);
    drop(net);
    let pid = std::process::id();
    drop(fabric);
    let leftovers = match file.isolation {
        Isolation::Netns => netns::leftovers_of(pid),
        Isolation::None => Vec::new(),
    };

    // The report.
    let mut host_rows = Vec::new();
    let mut rows: Vec<Option<TaskRow>> = vec![None; placed.len()];
    let mut zc = ZenohCounts::default();
    let mut lost_hosts = Vec::new();
    for (k, h) in plan.hosts.iter().enumerate() {
        let dir = out.join("hosts").join(&h.name);
        let rep = Report::read(&dir).ok();
        let bridge: Option<serde_json::Value> =
            app::read_json(&dir.join(BRIDGE_FILE), 1 << 22).ok();
        if let Some(edges) = bridge.as_ref().and_then(|b| b["edges"].as_array()) {
            for e in edges {
                let n = |f: &str| e[f].as_u64().unwrap_or(0);
                if e["direction"] == "send" {
                    zc.sent += n("forwarded");
                    zc.missed += n("missed");
                } else {
                    zc.arrived += n("arrived");
                    zc.lost += n("lost");
                    zc.injected_lost += n("injected_lost");
                }
            }
        }
        let exit = nodes[k].exit;
        let ok_exit = exit.is_some_and(|s| s.success());
        let outcome = match &rep {
            Some(r) => r.outcome.to_string(),
            None => format!("failed: the node wrote no report (exit {exit:?})"),
        };
        let lost = rep.is_none() || exit.is_some_and(|s| s.code().is_none());
        if lost {
            lost_hosts.push(h.name.clone());
        }
        if let Some(r) = rep {
            for t in r.tasks {
                if let Some(i) = placed.find(&t.name) {
                    rows[i] = Some(TaskRow {
                        host: h.name.clone(),
                        ..t
                    });
                }
            }
        }
        let _ = ok_exit;
        host_rows.push(HostRow {
            name: h.name.clone(),
            namespace: h.namespace.clone(),
            address: h.address.clone(),
            tasks: h.tasks.clone(),
            outcome,
            exit_code: exit.and_then(|s| s.code()),
            lost,
            clock_offset_ns: offsets[k].map(|o| o.offset_ns),
            clock_rtt_ns: offsets[k].map(|o| o.rtt_ns),
            bridge,
            rate_kbit: file.hosts[k].rate_kbit,
        });
    }
    let tasks: Vec<TaskRow> = rows
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.unwrap_or_else(|| {
                let t = &placed.spec.tasks[i];
                missing_row(t)
            })
        })
        .collect();
    let digests: Option<Vec<u64>> = tasks
        .iter()
        .map(|t| {
            t.digest
                .as_deref()
                .and_then(|d| u64::from_str_radix(d, 16).ok())
        })
        .collect();
    let outcome = match failure {
        Some(f) if f == "interrupted" => "interrupted".to_string(),
        Some(f) => format!("failed: {f}"),
        // A lost host first: in lockstep the others then fail waiting for it.
        None => match host_rows
            .iter()
            .find(|h| h.lost)
            .or_else(|| host_rows.iter().find(|h| h.outcome != "completed"))
        {
            None => "completed".into(),
            Some(h) if h.lost => format!("failed: host {} was lost: {}", h.name, h.outcome),
            Some(h) => format!("failed: host {}: {}", h.name, h.outcome),
        },
    };
    let results = parts::results_by_host(&placed, &plan, out);
    let parts = parts::judge::<A>(cfg, &placed, &results, &lost_hosts);
    let parts_held = parts::held(&parts);
    let report = HostsReport {
        version: HOSTS_REPORT_VERSION,
        mode,
        outcome,
        lost_hosts,
        duration_s,
        wall_s,
        domain,
        isolation: file.isolation,
        output_digest: digests.map(|d| combine(&d)),
        zenoh: zc,
        hosts: host_rows,
        tasks,
        leftovers,
        parts,
        parts_held,
    };
    let path = out.join(REPORT_FILE);
    let json =
        serde_json::to_vec_pretty(&report).map_err(|e| HostsError::Invalid(e.to_string()))?;
    crate::files::write_atomic(&path, &json).map_err(|e| io(&path)(e.source))?;
    Ok(report)
}

fn missing_row(t: &crate::graph::TaskSpec) -> TaskRow {
    TaskRow {
        name: t.name.clone(),
        kind: t.kind.clone(),
        host: t.host.clone(),
        period_ns: t.period_ns,
        phase_ns: t.phase_ns,
        cycles: 0,
        deadline_misses: 0,
        skipped: 0,
        stale_inputs: 0,
        published: 0,
        jitter: Default::default(),
        digest: None,
        completed: false,
        error: Some("its host wrote no result for it".into()),
        extras: None,
    }
}

/// Where a hosts file's run goes by default: `runs/NAME-hosts-<time>`.
pub fn default_out(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from(format!("runs/{name}-hosts-{secs}"))
}
