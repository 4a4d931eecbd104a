//! A graph over several hosts (issue 18): the hosts file, its resolved plan, one host's
//! share of the run (`node --host NAME`, [`node`]) and the launcher that starts every
//! host from one place (`launch --hosts FILE`, [`launcher`]).
//!
//! Each host runs its own tasks as today (one process each, iceoryx2 between them, the
//! start gate, the supervisor) and one bridge ([`crate::net::bridge`]) in its node
//! process, which carries the edges that cross hosts over Zenoh. The launcher starts each
//! host in its own network namespace, with its own mount namespace whose `/dev/shm` and
//! run folder are a private tmpfs ([`netns`]), so that nothing passes between hosts but
//! Zenoh; it hands every host the common epoch over Zenoh and measures each host's clock
//! offset by round trip ([`control`]).
//!
//! One concept per file: the hosts file and the plan here; the Zenoh control exchange
//! (`control.rs`); the namespaces (`netns.rs`); the node (`node.rs`); the launcher and its
//! report (`launcher.rs`); the per-part verdict (`parts.rs`).

pub mod control;
pub mod launcher;
pub mod netns;
pub mod node;
pub mod parts;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::exec::process::Mode;
use crate::graph::GraphSpec;
use crate::net::LinkFaults;

/// How the hosts are kept apart on this machine.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Isolation {
    /// Each host in its own network and mount namespace (root needed).
    #[default]
    Netns,
    /// Each host a process of this namespace, with its own iceoryx2 run, over loopback
    /// (for machines without root; nothing but the run prefix keeps them apart).
    None,
}

/// The link protocol of the Zenoh sessions between hosts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// TCP (reliable link; Flotilla's blocks are still dropped, not queued, under
    /// congestion).
    #[default]
    Tcp,
    /// UDP (an unreliable link: a lost datagram is a lost block).
    Udp,
}

impl Protocol {
    fn name(self) -> &'static str {
        match self {
            Protocol::Tcp => "tcp",
            Protocol::Udp => "udp",
        }
    }
}

/// One host of the hosts file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostEntry {
    /// Its name (a `host` of the graph, or given its tasks here).
    pub name: String,
    /// Tasks placed on it (names, or `kind.*` for every task of a kind), overriding their
    /// `host` in the graph. Empty: the graph's own `host` fields decide.
    #[serde(default)]
    pub tasks: Vec<String>,
    /// The host's outgoing link limited to this rate (kbit/s) by the `tbf` qdisc on its
    /// veth (a radio link, e.g. 250), for the run's length: the veth and its qdisc go
    /// at the end. Only with `isolation = "netns"`. Absent: the veth's own rate.
    #[serde(default)]
    pub rate_kbit: Option<u32>,
}

/// The hosts file of `launch --hosts FILE` (TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostsFile {
    /// How hosts are kept apart (`netns`, the default, or `none`).
    #[serde(default)]
    pub isolation: Isolation,
    /// The data links' protocol (`tcp`, the default, or `udp`); the control exchange
    /// (epoch, clock) always uses TCP.
    #[serde(default)]
    pub protocol: Protocol,
    /// The bridges' send cycle (us): the longest a block published here waits before it
    /// is sent. A block is sent when its producer publishes it (the producer rings the
    /// bridge's doorbell, [`crate::net::bridge::DOORBELL`]), and one that arrives over
    /// Zenoh is forwarded when it comes (it wakes the bridge); the cycle is the fallback.
    #[serde(default = "default_bridge_period_us")]
    pub bridge_period_us: u64,
    /// SCHED_FIFO priority of each host's bridge thread and of its Zenoh session's
    /// threads (1-99; 0: SCHED_OTHER). 70 by default: below the paper's tasks (77-80),
    /// above every SCHED_OTHER process ([`crate::net::bridge_rt`]). Refused by the
    /// system: SCHED_OTHER with a warning in the bridge's report.
    #[serde(default = "default_bridge_priority")]
    pub bridge_priority: i32,
    /// The CPU the bridge thread and its Zenoh threads are pinned to (absent: unpinned,
    /// the scheduler places them). A CPU the machine lacks: unpinned, with a warning.
    #[serde(default)]
    pub bridge_cpu: Option<usize>,
    /// Link faults applied by the bridges (besides the application's `[[inject.links]]`).
    #[serde(default)]
    pub links: Vec<LinkFaults>,
    /// The hosts.
    pub hosts: Vec<HostEntry>,
    /// The application's configuration for this deployment: a file named relative to
    /// the hosts file, used when the command names none (`--config`). Absent: the
    /// command's own default.
    #[serde(default)]
    pub config: Option<String>,
}

fn default_bridge_period_us() -> u64 {
    200
}

/// The default [`HostsFile::bridge_priority`].
pub const DEFAULT_BRIDGE_PRIORITY: i32 = 70;

fn default_bridge_priority() -> i32 {
    DEFAULT_BRIDGE_PRIORITY
}

/// Why a hosts file or plan is refused.
#[derive(Debug, thiserror::Error)]
pub enum HostsError {
    /// A file could not be read or parsed.
    #[error("{path}: {msg}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// A value is refused (one line naming the field).
    #[error("{0}")]
    Invalid(String),
}

impl HostsFile {
    /// Reads and checks a hosts file.
    pub fn load(path: &Path) -> Result<HostsFile, HostsError> {
        let text = std::fs::read_to_string(path).map_err(|e| HostsError::File {
            path: path.display().to_string(),
            msg: e.to_string(),
        })?;
        let f: HostsFile = toml::from_str(&text).map_err(|e| HostsError::File {
            path: path.display().to_string(),
            msg: e.message().trim().to_string(),
        })?;
        f.check().map_err(|m| HostsError::File {
            path: path.display().to_string(),
            msg: m,
        })?;
        Ok(f)
    }

    /// The configuration file the hosts file at `path` names ([`HostsFile::config`]),
    /// relative to that file's folder.
    pub fn config_path(&self, path: &Path) -> Option<std::path::PathBuf> {
        let c = self.config.as_ref()?;
        Some(path.parent().unwrap_or(Path::new(".")).join(c))
    }

    fn check(&self) -> Result<(), String> {
        if self.hosts.is_empty() {
            return Err("`hosts`: at least one host is needed".into());
        }
        if !(50..=100_000).contains(&self.bridge_period_us) {
            return Err(format!(
                "`bridge_period_us` = {}: must be from 50 to 100000",
                self.bridge_period_us
            ));
        }
        if !(0..=99).contains(&self.bridge_priority) {
            return Err(format!(
                "`bridge_priority` = {}: must be from 1 to 99 (SCHED_FIFO), or 0 for SCHED_OTHER",
                self.bridge_priority
            ));
        }
        if let Some(c) = self.bridge_cpu.filter(|c| *c >= 1024) {
            return Err(format!(
                "`bridge_cpu` = {c}: must be a CPU index below 1024"
            ));
        }
        for (i, l) in self.links.iter().enumerate() {
            l.validate(i)
                .map_err(|e| e.to_string().replacen("inject.links", "links", 1))?;
        }
        let mut seen = std::collections::BTreeSet::new();
        for (i, h) in self.hosts.iter().enumerate() {
            if let Some(r) = h.rate_kbit {
                if !(8..=10_000_000).contains(&r) {
                    return Err(format!(
                        "`hosts[{i}].rate_kbit` = {r}: must be from 8 to 10000000 kbit/s"
                    ));
                }
                if self.isolation != Isolation::Netns {
                    return Err(format!(
                        "`hosts[{i}].rate_kbit` = {r}: needs `isolation = \"netns\"` (the tbf qdisc goes on the host's veth)"
                    ));
                }
            }
            let ok = !h.name.is_empty()
                && h.name.len() <= 32
                && h.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'));
            if !ok {
                return Err(format!(
                    "`hosts[{i}].name` = {:?}: must be 1-32 letters, digits, '_', '-'",
                    h.name
                ));
            }
            if !seen.insert(h.name.as_str()) {
                return Err(format!("`hosts[{i}].name` = {:?}: used twice", h.name));
            }
        }
        Ok(())
    }

    /// `spec` with the tasks placed on their hosts: the file's `tasks` lists first, the
    /// graph's own `host` otherwise; the graph's `hosts` become the file's. A task the file
    /// places twice, a pattern that matches nothing, or a task left on a host the file
    /// does not list is refused, naming it.
    pub fn place(&self, mut spec: GraphSpec) -> Result<GraphSpec, HostsError> {
        let mut placed: Vec<Option<&str>> = vec![None; spec.tasks.len()];
        for h in &self.hosts {
            for pat in &h.tasks {
                let mut any = false;
                for (i, t) in spec.tasks.iter().enumerate() {
                    let hit = match pat.strip_suffix(".*") {
                        Some(kind) => t.kind == kind,
                        None => t.name == *pat,
                    };
                    if hit {
                        if let Some(other) = placed[i].filter(|o| *o != h.name) {
                            return Err(HostsError::Invalid(format!(
                                "hosts file: task {:?} is placed on both {other:?} and {:?}",
                                t.name, h.name
                            )));
                        }
                        placed[i] = Some(&h.name);
                        any = true;
                    }
                }
                if !any {
                    return Err(HostsError::Invalid(format!(
                        "hosts file: host {:?}: `tasks` entry {pat:?} matches no task of the graph",
                        h.name
                    )));
                }
            }
        }
        for (t, p) in spec.tasks.iter_mut().zip(placed) {
            if let Some(h) = p {
                t.host = h.to_owned();
            }
            if !self.hosts.iter().any(|h| h.name == t.host) {
                return Err(HostsError::Invalid(format!(
                    "hosts file: task {:?}: `host` = {:?} is not one of the file's hosts ({})",
                    t.name,
                    t.host,
                    self.hosts
                        .iter()
                        .map(|h| h.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        }
        spec.hosts = self.hosts.iter().map(|h| h.name.clone()).collect();
        Ok(spec)
    }
}

/// One host of a resolved plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostPlan {
    /// Its name.
    pub name: String,
    /// Its network namespace (`None` without isolation).
    pub namespace: Option<String>,
    /// Its address.
    pub address: String,
    /// The endpoint its Zenoh session listens on.
    pub listen: String,
    /// The tasks it runs.
    pub tasks: Vec<String>,
}

/// What the launcher hands every node: `<out>/hosts.resolved.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostsPlan {
    /// The run's Zenoh domain (part of every key: two runs never read each other).
    pub domain: String,
    /// How the graph is stepped.
    pub mode: Mode,
    /// How the hosts are kept apart.
    pub isolation: Isolation,
    /// The bridges' cycle (ns).
    pub bridge_period_ns: u64,
    /// The bridges' SCHED_FIFO priority (`None`: SCHED_OTHER).
    #[serde(default)]
    pub bridge_priority: Option<i32>,
    /// The bridges' CPU (`None`: unpinned).
    #[serde(default)]
    pub bridge_cpu: Option<usize>,
    /// The launcher's Zenoh endpoint (control: epoch and clock).
    pub launcher: String,
    /// Link faults for the bridges.
    pub links: Vec<LinkFaults>,
    /// The placed graph's hosts.
    pub hosts: Vec<HostPlan>,
}

impl HostsPlan {
    /// The host named `name`.
    pub fn host(&self, name: &str) -> Option<&HostPlan> {
        self.hosts.iter().find(|h| h.name == name)
    }

    /// The task-to-host placement, applied to `spec`.
    pub fn apply(&self, mut spec: GraphSpec) -> GraphSpec {
        for t in &mut spec.tasks {
            if let Some(h) = self.hosts.iter().find(|h| h.tasks.contains(&t.name)) {
                t.host = h.name.clone();
            }
        }
        spec.hosts = self.hosts.iter().map(|h| h.name.clone()).collect();
        spec
    }

    /// An endpoint on `address` with `port` in `protocol`.
    pub fn endpoint(protocol: Protocol, address: &str, port: u16) -> String {
        format!("{}/{address}:{port}", protocol.name())
    }
}
