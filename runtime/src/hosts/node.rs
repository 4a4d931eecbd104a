//! One host's share of a multi-host run: `node --host NAME --plan FILE --config FILE
//! --out DIR`, started by the launcher of [`super::launcher`] in the host's namespace.
//!
//! The node is the launcher of its host ([`crate::launch::launch`] with a
//! [`HostRole`]): it starts the host's tasks (one process each, iceoryx2 between them),
//! supervises them and writes the host's `report.json` in `DIR`. Its own process is also
//! the host's bridge ([`crate::net::bridge`]): a thread forwarding the crossing edges
//! (with one more for its send side, rung by the producers of what it sends), started on
//! the host's run before the tasks and stopped after them;
//! what it did goes to `DIR/bridge.json`. Over its Zenoh session it answers the
//! launcher's clock queries and, once its tasks are ready, waits for the common epoch.
//!
//! In lockstep the bridge is the lockstep one ([`crate::net::lockstep`]): it carries the
//! acks too, the tasks whose output it sends notify it, and the node holds the
//! `ctl/running/<host>` token while its tasks run.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::app::{self, App, BuildEnv};
use crate::block::PortType;
use crate::exec::process::Mode;
use crate::graph::{BridgePlan, Graph};
use crate::launch::{HostHooks, HostRole, LaunchOptions, Report};
use crate::net::bridge::{self, BridgeOptions, BridgeReport};
use crate::net::bridge_rt::{boost_zenoh_threads, BridgeRt};
use crate::net::{Token, ZenohNet, ZenohOptions};
use crate::run::RunId;
use crate::transport::TransportOptions;

use super::control::{serve_clock, EpochWait};
use super::HostsPlan;

/// The arguments of `node`.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// The host whose share this node runs.
    #[arg(long)]
    pub host: String,
    /// The resolved hosts plan (`hosts.resolved.json`, written by the launcher).
    #[arg(long)]
    pub plan: PathBuf,
    /// The resolved configuration (`config.resolved.json`).
    #[arg(long)]
    pub config: PathBuf,
    /// The host's run folder (its `report.json`, `bridge.json`, `tasks/`).
    #[arg(long)]
    pub out: PathBuf,
}

/// The file of a host's bridge report in its run folder.
pub const BRIDGE_FILE: &str = "bridge.json";

struct Hooks {
    net: Arc<ZenohNet>,
    host: String,
    epoch: EpochWait,
    plan: BridgePlan,
    options: BridgeOptions,
    /// Lockstep: the tasks' transport options (their wake-up kind), for the bridge.
    lockstep: Option<TransportOptions>,
    /// Real time: the bridge's transport, with the run's wake-up kind (the chain words
    /// it notifies are the tasks' listeners, its doorbell their notifiers).
    rt_transport: TransportOptions,
    /// Lockstep: held while this host's tasks run.
    running: Mutex<Option<Token>>,
    /// What the bridge thread and the Zenoh threads obtained (set by the bridge thread,
    /// completed once every host is ready).
    rt: Arc<Mutex<BridgeRt>>,
    rt_ask: (Option<i32>, Option<usize>),
    stop: Arc<AtomicBool>,
    thread: Mutex<Option<std::thread::JoinHandle<Result<BridgeReport, String>>>>,
    report: Mutex<Option<Result<BridgeReport, String>>>,
}

impl HostHooks for Hooks {
    fn started(&self, run: &RunId) {
        let (run, net, plan, o, stop) = (
            run.clone(),
            self.net.clone(),
            self.plan.clone(),
            self.options.clone(),
            self.stop.clone(),
        );
        let lockstep = self.lockstep.clone();
        let rt_transport = self.rt_transport.clone();
        let (rt, (prio, cpu)) = (self.rt.clone(), self.rt_ask);
        let t = std::thread::Builder::new()
            .name("bridge".into())
            .spawn(move || {
                // Before anything else: the bridge thread's own policy, inherited by any
                // thread it starts (lockstep's receiver), and the Zenoh threads up now.
                *rt.lock().unwrap_or_else(|e| e.into_inner()) = BridgeRt::apply(prio, cpu);
                match lockstep {
                    Some(topts) => {
                        crate::net::lockstep::run(&o.host, &plan, &run, &topts, &net, &stop)
                            .map_err(|e| e.to_string())
                    }
                    None => bridge::run(&plan, &run, &rt_transport, &net, &o, &stop)
                        .map_err(|e| e.to_string()),
                }
            });
        match t {
            Ok(t) => *self.thread.lock().unwrap_or_else(|e| e.into_inner()) = Some(t),
            Err(e) => {
                *self.report.lock().unwrap_or_else(|e| e.into_inner()) =
                    Some(Err(format!("cannot start the bridge thread: {e}")))
            }
        }
    }

    fn epoch(&self, _proposal_ns: u64) -> Result<u64, String> {
        let epoch = self.epoch.wait(&self.net, Duration::from_secs(60));
        // Every host is ready, so every link is up: the Zenoh threads started since the
        // bridge did (the rx runtime comes with the first link) get the bridge's policy.
        boost_zenoh_threads(&mut self.rt.lock().unwrap_or_else(|e| e.into_inner()));
        epoch
    }

    fn stopping(&self) {
        // Our tasks are gone: the other hosts' lockstep bridges may stop sending to us.
        drop(
            self.running
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .take(),
        );
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.lock().unwrap_or_else(|e| e.into_inner()).take() {
            let r = t
                .join()
                .unwrap_or_else(|_| Err("the bridge thread panicked".into()));
            *self.report.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
        }
    }
}

/// Why a node could not run its host's share.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The plan, the configuration or the graph was refused.
    #[error("host {host}: {msg}")]
    Setup {
        /// The host.
        host: String,
        /// What is wrong.
        msg: String,
    },
    /// The launch did not start.
    #[error(transparent)]
    Launch(#[from] crate::launch::LaunchError),
}

/// Runs host `args.host`'s share of the plan (see the module doc); returns the host's
/// report (also in `args.out`), with the bridge's in `args.out/bridge.json`.
pub fn node<A: App>(args: &NodeArgs, mut opts: LaunchOptions) -> Result<Report, NodeError> {
    let setup = |msg: String| NodeError::Setup {
        host: args.host.clone(),
        msg,
    };
    let plan: HostsPlan = app::read_json(&args.plan, 1 << 20).map_err(|e| setup(e.to_string()))?;
    let me = plan
        .host(&args.host)
        .ok_or_else(|| setup(format!("not a host of {}", args.plan.display())))?
        .clone();
    let cfg: A::Config = app::read_config(&args.config).map_err(|e| setup(e.to_string()))?;
    let (graph, tasks) =
        app::build::<A>(&cfg, &BuildEnv::default()).map_err(|e| setup(e.to_string()))?;
    let types: Vec<PortType> = tasks.iter().map(|t| t.output_type()).collect();
    drop(tasks);
    let placed =
        Graph::structure(plan.apply(graph.spec.clone())).map_err(|e| setup(e.to_string()))?;
    let lockstep = plan.mode == Mode::Lockstep;
    let run_options = A::run_options(&cfg);
    let shared_wake = run_options.wake == crate::transport::Wake::Futex;
    let bridge_plan = placed.bridge_plan_for(&args.host, &types, lockstep, shared_wake);
    // The tasks whose output the bridge sends feed its rings (and notify it in lockstep).
    let bridged: Vec<String> = me
        .tasks
        .iter()
        .filter(|n| {
            placed.find(n).is_some_and(|i| {
                let out = &placed.spec.tasks[i].output;
                bridge_plan.send.iter().any(|(t, _)| t == out)
            })
        })
        .cloned()
        .collect();
    let zopts = ZenohOptions {
        listen: vec![me.listen.clone()],
        connect: plan
            .hosts
            .iter()
            .filter(|h| h.name != me.name)
            .map(|h| h.listen.clone())
            .chain([plan.launcher.clone()])
            .collect(),
        lowlatency: false,
    };
    let net = Arc::new(ZenohNet::open(&zopts, &plan.domain).map_err(|e| setup(e.to_string()))?);
    let _clock = serve_clock(&net, &args.host).map_err(|e| setup(e.to_string()))?;
    let epoch = EpochWait::new(&net, &args.host).map_err(|e| setup(e.to_string()))?;
    let running = if lockstep {
        Some(
            net.token(&crate::net::lockstep::running_token(&args.host))
                .map_err(|e| setup(e.to_string()))?,
        )
    } else {
        None
    };
    let mut faults = plan.links.clone();
    for inj in run_options.inject.clone() {
        faults.extend(inj.links);
    }
    let hooks = Arc::new(Hooks {
        net: net.clone(),
        host: args.host.clone(),
        epoch,
        plan: bridge_plan,
        options: BridgeOptions {
            host: args.host.clone(),
            period_ns: plan.bridge_period_ns,
            faults,
            ..BridgeOptions::default()
        },
        lockstep: lockstep.then(|| app::transport_options(&graph, &run_options, Mode::Lockstep)),
        rt_transport: TransportOptions {
            wake: run_options.wake,
            ..TransportOptions::default()
        },
        running: Mutex::new(running),
        rt: Arc::new(Mutex::new(BridgeRt::default())),
        rt_ask: (plan.bridge_priority, plan.bridge_cpu),
        stop: Arc::new(AtomicBool::new(false)),
        thread: Mutex::new(None),
        report: Mutex::new(None),
    });
    opts.host = Some(HostRole {
        name: args.host.clone(),
        tasks: me.tasks.clone(),
        bridged,
        hooks: hooks.clone(),
    });
    opts.tag = format!("{}{}", opts.tag, args.host.replace(['-', '_'], ""));
    let report = crate::launch::launch::<A>(&cfg, plan.mode, &args.out, &opts);
    // The bridge stops with the run; on an early error it may still be running.
    hooks.stopping();
    let bridge = hooks
        .report
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .take()
        .unwrap_or_else(|| Err("the bridge never started".into()));
    let rt = hooks.rt.lock().unwrap_or_else(|e| e.into_inner()).clone();
    for w in &rt.warnings {
        eprintln!("{}: warning: {w}", args.host);
    }
    let doc = match bridge.map(|r| BridgeReport { rt, ..r }) {
        Ok(r) => serde_json::to_value(&r).unwrap_or_default(),
        Err(e) => serde_json::json!({ "host": hooks.host, "error": e }),
    };
    let path = args.out.join(BRIDGE_FILE);
    let _ = std::fs::create_dir_all(&args.out);
    let _ = crate::files::write_atomic(&path, &serde_json::to_vec_pretty(&doc).unwrap_or_default());
    Ok(report?)
}
