//! The hosts of a multi-host run on one machine: one network namespace per host, all
//! joined by veth pairs to one Linux bridge of the root namespace, which carries the
//! launcher's address. Names are unique per run (`fl<pid>n<c>x<k>`, the launcher's pid in
//! hex and a count): runs in parallel never collide, and the leftovers of a killed launcher are
//! recognised by its dead pid and removed by the next launch ([`remove_stale`]).
//!
//! Every host's processes run under `unshare --mount --propagation private`, with a
//! private tmpfs mounted on `/dev/shm` that also holds the host's run folders
//! (`FLOTILLA_RUNS_DIR`): the host's iceoryx2 files are its own, and go with its mount
//! namespace when its last process ends.
//!
//! Everything here shells out to `ip` (iproute2) and needs root; [`need_root`] says so
//! in one line.

use std::process::Command;

/// The private folder of a host's run roots, inside its private `/dev/shm`.
pub const HOST_RUNS_DIR: &str = "/dev/shm/flotilla-runs";

/// One line when this process cannot make namespaces.
pub fn need_root() -> Result<(), String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err(
            "network namespaces need root (ip netns, veth pairs): run as root, or set `isolation = \"none\"` in the hosts file"
                .into(),
        );
    }
    if Command::new("ip").arg("-V").output().is_err() {
        return Err("the `ip` command (iproute2) is missing".into());
    }
    Ok(())
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if !out.status.success() {
        return Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(())
}

fn ip_ns(ns: &str, args: &[&str]) -> Result<(), String> {
    let mut v = vec!["netns", "exec", ns, "ip"];
    v.extend_from_slice(args);
    ip(&v)
}

/// The namespaces, veths and bridge of one run; removed when dropped, on every path.
#[derive(Debug)]
pub struct Fabric {
    /// The bridge of the root namespace.
    pub bridge: String,
    /// The launcher's address on it.
    pub launcher_addr: String,
    /// Per host: its namespace and address.
    pub hosts: Vec<(String, String)>,
    /// The root ends of the veth pairs.
    veths: Vec<String>,
    made_bridge: bool,
}

/// The run's name stem: `fl<pid hex>n<count>` (a process may make several fabrics).
fn stem() -> String {
    static COUNT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let c = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("fl{:x}n{c}", std::process::id())
}

/// A free /24 of 10.0.0.0/8 for this run (none of this machine's routes overlap it).
fn free_subnet() -> Result<(u8, u8), String> {
    let routes = Command::new("ip")
        .args(["-4", "route", "show"])
        .output()
        .map_err(|e| format!("ip route: {e}"))?;
    let routes = String::from_utf8_lossy(&routes.stdout).to_string();
    let pid = std::process::id();
    for k in 0..4096u32 {
        let h = pid
            .wrapping_mul(2_654_435_761)
            .wrapping_add(k.wrapping_mul(40_503));
        let (a, b) = (100 + (h % 100) as u8, ((h >> 8) % 250) as u8);
        let net = format!("10.{a}.{b}.");
        if !routes.contains(&net) {
            return Ok((a, b));
        }
    }
    Err("no free 10.x.y.0/24 subnet for the hosts".into())
}

impl Fabric {
    /// Makes `n` namespaces joined by a bridge.
    pub fn new(n: usize) -> Result<Fabric, String> {
        need_root()?;
        remove_stale();
        let s = stem();
        let (a, b) = free_subnet()?;
        let bridge = format!("{s}br");
        let mut f = Fabric {
            bridge: bridge.clone(),
            launcher_addr: format!("10.{a}.{b}.1"),
            hosts: Vec::new(),
            veths: Vec::new(),
            made_bridge: false,
        };
        ip(&["link", "add", &bridge, "type", "bridge"])?;
        f.made_bridge = true;
        ip(&["addr", "add", &format!("10.{a}.{b}.1/24"), "dev", &bridge])?;
        ip(&["link", "set", &bridge, "up"])?;
        for k in 0..n {
            let ns = format!("{s}x{k}");
            let outer = format!("{s}v{k}");
            let addr = format!("10.{a}.{b}.{}", k + 2);
            ip(&["netns", "add", &ns])?;
            f.hosts.push((ns.clone(), addr.clone()));
            ip(&[
                "link", "add", &outer, "type", "veth", "peer", "name", "eth0", "netns", &ns,
            ])?;
            f.veths.push(outer.clone());
            ip(&["link", "set", &outer, "master", &bridge])?;
            ip(&["link", "set", &outer, "up"])?;
            ip_ns(&ns, &["addr", "add", &format!("{addr}/24"), "dev", "eth0"])?;
            ip_ns(&ns, &["link", "set", "eth0", "up"])?;
            ip_ns(&ns, &["link", "set", "lo", "up"])?;
        }
        Ok(f)
    }

    /// Limits host `k`'s outgoing link to `kbit` kbit/s: the `tbf` qdisc on its end of
    /// the veth (`eth0` in its namespace), with a bucket of 10 ms of the rate (at least
    /// 4 KiB, more than one frame) and packets queued at most 200 ms before they are
    /// dropped. It goes with the veth at the end of the run.
    pub fn limit_rate(&self, k: usize, kbit: u32) -> Result<(), String> {
        let burst = (kbit as u64 * 1000 / 8 / 100).max(4096);
        let (rate, burst) = (format!("{kbit}kbit"), burst.to_string());
        let args = [
            "netns",
            "exec",
            &self.hosts[k].0,
            "tc",
            "qdisc",
            "add",
            "dev",
            "eth0",
            "root",
            "tbf",
            "rate",
            &rate,
            "burst",
            &burst,
            "latency",
            "200ms",
        ];
        let out = Command::new("ip")
            .args(args)
            .output()
            .map_err(|e| format!("tc (tbf on host {k}): {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "tc qdisc add ... tbf rate {rate}: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(())
    }

    /// The command that runs `program args` as host `k`: in its namespace, in a private
    /// mount namespace with a private tmpfs on `/dev/shm` (and the run folders in it).
    pub fn command(&self, k: usize, program: &str, args: &[String]) -> (String, Vec<String>) {
        let mut v: Vec<String> = [
            "netns",
            "exec",
            &self.hosts[k].0,
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            "mount -t tmpfs -o size=1g,mode=1777 flotilla-shm /dev/shm && exec \"$0\" \"$@\"",
            program,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(args.iter().cloned());
        ("ip".into(), v)
    }

    /// Kills every process left in the namespaces (SIGKILL).
    pub fn kill_all(&self) {
        for (ns, _) in &self.hosts {
            kill_in(ns);
        }
    }
}

fn kill_in(ns: &str) {
    if let Ok(out) = Command::new("ip").args(["netns", "pids", ns]).output() {
        for pid in String::from_utf8_lossy(&out.stdout).split_whitespace() {
            if let Ok(p) = pid.parse::<i32>() {
                // SAFETY: kill has no memory preconditions; a pid that is gone is ESRCH.
                unsafe { libc::kill(p, libc::SIGKILL) };
            }
        }
    }
}

impl Drop for Fabric {
    fn drop(&mut self) {
        self.kill_all();
        // A pair goes with either end, at once (a namespace whose killed processes are
        // still exiting would keep its end a moment longer).
        for v in &self.veths {
            let _ = ip(&["link", "del", v]);
        }
        for (ns, _) in &self.hosts {
            let _ = ip(&["netns", "del", ns]);
        }
        if self.made_bridge {
            let _ = ip(&["link", "del", &self.bridge]);
        }
    }
}

/// What of this run's names is still there (namespaces, links): empty after a clean end.
pub fn leftovers_of(pid: u32) -> Vec<String> {
    let s = format!("fl{pid:x}n");
    let mut v = Vec::new();
    if let Ok(out) = Command::new("ip").args(["netns", "list"]).output() {
        for l in String::from_utf8_lossy(&out.stdout).lines() {
            let n = l.split_whitespace().next().unwrap_or("");
            if n.starts_with(&s) {
                v.push(format!("netns {n}"));
            }
        }
    }
    if let Ok(out) = Command::new("ip").args(["-o", "link", "show"]).output() {
        for l in String::from_utf8_lossy(&out.stdout).lines() {
            if let Some(n) = l.split(": ").nth(1) {
                let n = n.split('@').next().unwrap_or("");
                if n.starts_with(&s) && (n.ends_with("br") || n.contains('v')) {
                    v.push(format!("link {n}"));
                }
            }
        }
    }
    v
}

/// Removes the namespaces and links of launchers that are dead (a launcher killed by
/// SIGKILL leaves them; their names carry its pid).
pub fn remove_stale() {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else {
        return;
    };
    let mut pids = std::collections::BTreeSet::new();
    for l in String::from_utf8_lossy(&out.stdout).lines() {
        let n = l.split_whitespace().next().unwrap_or("");
        if let Some(rest) = n.strip_prefix("fl") {
            if let Some((hex, _)) = rest.split_once('n') {
                if let Ok(pid) = u32::from_str_radix(hex, 16) {
                    pids.insert(pid);
                }
            }
        }
    }
    for pid in pids {
        if std::path::Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        for what in leftovers_of(pid) {
            if let Some(ns) = what.strip_prefix("netns ") {
                kill_in(ns);
                let _ = ip(&["netns", "del", ns]);
            } else if let Some(l) = what.strip_prefix("link ") {
                let _ = ip(&["link", "del", l]);
            }
        }
    }
}
