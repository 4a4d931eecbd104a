//! The real-time treatment of a host's bridge and of its Zenoh session's threads.
//!
//! The bridge forwards the crossing edges (the vessels' commands to the sea, the sea's
//! state to the vessels); Zenoh's own threads (its tokio runtimes `app-N`, `acc-N`,
//! `tx-N`, `rx-N`, `net-N`) write and read the links. Under SCHED_OTHER they share what the
//! SCHED_FIFO tasks leave with every other process of the machine (a build, say), and on
//! a loaded 2-CPU machine they got a third of it: commands waited 0.1-0.3 s in Zenoh's
//! queues and socket buffers and the sea's plant went to its fail-safe (docs/multi-host.md,
//! "The bridge's priority"). So the bridge thread and the session's threads run under
//! SCHED_FIFO at the hosts file's `bridge_priority` (70 by default: below the paper's
//! tasks, 77-80, above every SCHED_OTHER process), pinned to `bridge_cpu` if one is given.
//! What the system refuses falls back to SCHED_OTHER with a warning, as for every task
//! ([`crate::rt::apply`]), and the bridge's report says what was granted.
//!
//! Zenoh creates its runtimes lazily (the rx runtime when the first link comes up), and a
//! thread inherits its creator's policy: [`boost_zenoh_threads`] is called when the
//! bridge starts and again once every host is ready (every link up), and treats only the
//! threads it has not treated yet.

use serde::{Deserialize, Serialize};

use crate::rt::{self, RtRequest};

/// What the bridge and its Zenoh threads obtained: `bridge.json` `rt`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BridgeRt {
    /// SCHED_FIFO priority asked for (`None`: SCHED_OTHER, `bridge_priority = 0`).
    pub priority: Option<i32>,
    /// CPU asked for (`None`: unpinned).
    pub cpu: Option<usize>,
    /// The bridge thread runs under SCHED_FIFO at `priority`.
    pub fifo_granted: bool,
    /// The bridge thread is pinned to `cpu`.
    pub affinity_granted: bool,
    /// Zenoh threads of the node given the same priority (and cpu).
    pub zenoh_threads: u64,
    /// One line per thing asked for and not obtained.
    pub warnings: Vec<String>,
    /// Thread ids treated so far (not reported).
    #[serde(skip)]
    treated: Vec<i32>,
}

impl BridgeRt {
    /// Applies `priority` and `cpu` to the calling thread (the bridge) and to the Zenoh
    /// threads that exist now.
    pub fn apply(priority: Option<i32>, cpu: Option<usize>) -> BridgeRt {
        let out = rt::apply(&RtRequest {
            cpu,
            priority,
            mlockall: false,
            timer_slack_ns: None,
        });
        let mut r = BridgeRt {
            priority,
            cpu,
            fifo_granted: out.fifo_granted,
            affinity_granted: out.affinity_granted,
            warnings: out
                .warnings
                .into_iter()
                .map(|w| format!("bridge: {w}"))
                .collect(),
            ..BridgeRt::default()
        };
        boost_zenoh_threads(&mut r);
        r
    }
}

/// Whether a thread name is one of Zenoh's runtime threads (`app-N`, `acc-N`, `tx-N`,
/// `rx-N`, `net-N`).
pub fn is_zenoh_thread(comm: &str) -> bool {
    let comm = comm.trim_end();
    ["app-", "acc-", "tx-", "rx-", "net-"].iter().any(|p| {
        comm.strip_prefix(p)
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// Gives every Zenoh thread of this process not treated yet `r.priority` and `r.cpu`
/// (see the module doc); refusals become warnings of `r` (one per kind of refusal).
pub fn boost_zenoh_threads(r: &mut BridgeRt) {
    if r.priority.is_none() && r.cpu.is_none() {
        return;
    }
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        push_once(
            &mut r.warnings,
            "zenoh threads: /proc/self/task unreadable".into(),
        );
        return;
    };
    for e in dir.flatten() {
        let Some(tid) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        if r.treated.contains(&tid) {
            continue;
        }
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        if !is_zenoh_thread(&comm) {
            continue;
        }
        r.treated.push(tid);
        let mut ok = true;
        if let Some(c) = r.cpu {
            if let Err(w) = pin_thread(tid, c) {
                ok = false;
                push_once(
                    &mut r.warnings,
                    format!("zenoh threads: cpu {c} refused: {w}"),
                );
            }
        }
        if let Some(p) = r.priority {
            let param = libc::sched_param { sched_priority: p };
            // SAFETY: a thread id of this process; `param` is valid.
            if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
                ok = false;
                push_once(
                    &mut r.warnings,
                    format!(
                        "zenoh threads: SCHED_FIFO priority {p} refused ({}); running under SCHED_OTHER",
                        std::io::Error::last_os_error()
                    ),
                );
            }
        }
        if ok {
            r.zenoh_threads += 1;
        }
    }
}

fn push_once(v: &mut Vec<String>, w: String) {
    if !v.contains(&w) {
        v.push(w);
    }
}

fn pin_thread(tid: i32, cpu: usize) -> Result<(), String> {
    if cpu >= rt::cpu_count() {
        return Err(format!("only {} CPUs", rt::cpu_count()));
    }
    rt::set_affinity(tid, &[cpu])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenohs_runtime_threads_are_told_from_others() {
        for n in ["app-0", "acc-3", "tx-0", "rx-12", "net-1\n"] {
            assert!(is_zenoh_thread(n), "{n}");
        }
        for n in [
            "bridge",
            "ctrl-c",
            "flotilla",
            "rx-",
            "tx-a",
            "tokio-runtime-w",
            "app",
        ] {
            assert!(!is_zenoh_thread(n), "{n}");
        }
    }

    #[test]
    fn sched_other_asks_for_nothing_and_treats_no_thread() {
        let r = BridgeRt::apply(None, None);
        assert!(!r.fifo_granted && !r.affinity_granted);
        assert_eq!(r.zenoh_threads, 0);
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn a_cpu_beyond_the_machine_falls_back_with_a_warning() {
        let cpu = rt::cpu_count() + 3;
        let r = std::thread::spawn(move || BridgeRt::apply(None, Some(cpu)))
            .join()
            .expect("thread");
        assert!(!r.affinity_granted);
        assert!(
            r.warnings.iter().any(|w| w.contains(&format!("{cpu}"))),
            "{:?}",
            r.warnings
        );
    }
}
