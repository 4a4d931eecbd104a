//! Real-time setup of the calling thread/process: CPU pinning, SCHED_FIFO, mlockall and
//! timer slack. Never fails: what the system refuses is reported as a warning and recorded
//! in the [`RtOutcome`] so the report can say what a run really had.

use serde::{Deserialize, Serialize};

/// What real-time treatment to ask for.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtRequest {
    /// Pin the calling thread to this CPU index.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority 1..=99 for the calling thread.
    pub priority: Option<i32>,
    /// Lock every page in memory as it is first touched (`MCL_CURRENT | MCL_FUTURE |
    /// MCL_ONFAULT`): a mapped page never touched (most of a 128-vessel block, the
    /// executable's cold code) is neither resident nor locked.
    pub mlockall: bool,
    /// Timer slack of the calling thread in ns (`PR_SET_TIMERSLACK`; 1 is the minimum).
    pub timer_slack_ns: Option<u64>,
}

/// What [`apply`] obtained.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtOutcome {
    /// The thread is pinned to the requested CPU.
    pub affinity_granted: bool,
    /// The thread runs under SCHED_FIFO with the requested priority.
    pub fifo_granted: bool,
    /// Memory is locked.
    pub mlockall_granted: bool,
    /// The requested timer slack is in effect.
    pub timer_slack_granted: bool,
    /// One line per thing requested and not obtained.
    pub warnings: Vec<String>,
}

/// Applies `req` to the calling thread (and, for mlockall, the process): memory lock,
/// then pinning, then SCHED_FIFO, then timer slack. Each part that the system refuses
/// leaves its `*_granted` false and adds a warning; nothing panics.
pub fn apply(req: &RtRequest) -> RtOutcome {
    let mut out = RtOutcome::default();

    // Locking is done first, before the thread is real-time, so that its work cannot hold
    // off other real-time threads on the CPU. With MCL_ONFAULT a page is locked at its
    // first touch, not at mapping: without it every mapped page was made resident (a
    // drain ring of 2000 fleet blocks, 51 MB, of which a 5-vessel run writes 4 %).
    if req.mlockall {
        // SAFETY: plain system call with constant flags.
        let rc =
            unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE | libc::MCL_ONFAULT) };
        if rc == 0 {
            out.mlockall_granted = true;
        } else {
            out.warnings.push(format!(
                "mlockall refused ({}); page faults may add latency",
                std::io::Error::last_os_error()
            ));
        }
    }

    if let Some(cpu) = req.cpu {
        match pin_to_cpu(cpu) {
            Ok(()) => out.affinity_granted = true,
            Err(e) => out
                .warnings
                .push(format!("cpu pinning to {cpu} refused: {e}")),
        }
    }

    if let Some(prio) = req.priority {
        if !(1..=99).contains(&prio) {
            out.warnings.push(format!(
                "SCHED_FIFO priority {prio} outside 1..=99, not applied"
            ));
        } else {
            let param = libc::sched_param {
                sched_priority: prio,
            };
            // SAFETY: pid 0 is the calling thread; `param` is valid.
            let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
            if rc == 0 {
                out.fifo_granted = true;
            } else {
                out.warnings.push(format!(
                    "SCHED_FIFO priority {prio} refused ({}); running under SCHED_OTHER",
                    std::io::Error::last_os_error()
                ));
            }
        }
    }

    if let Some(slack) = req.timer_slack_ns {
        let slack = slack.max(1);
        // SAFETY: PR_SET_TIMERSLACK takes an unsigned long value.
        let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack as libc::c_ulong, 0, 0, 0) };
        // SAFETY: PR_GET_TIMERSLACK returns the current slack.
        let now = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
        // Under SCHED_FIFO the kernel applies no slack at all and reports 0: that is better
        // than asked for, not a refusal.
        if rc == 0 && (now as u64) <= slack {
            out.timer_slack_granted = true;
        } else {
            out.warnings.push(format!(
                "timer slack {slack} ns not in effect (now {now} ns); wake-ups may be late by the slack"
            ));
        }
    }
    out
}

fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    let n = cpu_count();
    if cpu >= n {
        return Err(format!("only {n} CPUs"));
    }
    set_affinity(0, &[cpu])
}

/// Sets thread `tid`'s affinity to `cpus` (0: the calling thread; non-empty, each below
/// CPU_SETSIZE): the one `sched_setaffinity` of the runtime's pinning (tasks, bridges'
/// Zenoh threads, the launcher's threads in lockstep).
pub(crate) fn set_affinity(tid: libc::pid_t, cpus: &[usize]) -> Result<(), String> {
    if cpus.is_empty() {
        return Err("no cpu given".into());
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET is called only for indices
    // below CPU_SETSIZE, and sched_setaffinity reads the set it is given.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        for &c in cpus {
            if c >= libc::CPU_SETSIZE as usize {
                return Err(format!("cpu {c} beyond CPU_SETSIZE"));
            }
            libc::CPU_SET(c, &mut set);
        }
        if libc::sched_setaffinity(tid, core::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error().to_string());
        }
    }
    Ok(())
}

/// CPUs the calling thread may run on (its affinity mask), or the online CPUs if that
/// cannot be read.
pub fn allowed_cpus() -> Vec<usize> {
    thread_affinity(0).unwrap_or_else(|| (0..cpu_count()).collect())
}

/// Thread `tid`'s affinity mask as cpu numbers (0: the calling thread); `None` when it
/// cannot be read (the thread is gone, or not ours to ask).
pub fn thread_affinity(tid: i32) -> Option<Vec<usize>> {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity fills it, CPU_ISSET reads it
    // for indices below CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        if libc::sched_getaffinity(tid, core::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        Some(
            (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect(),
        )
    }
}

/// Number of online CPUs.
pub fn cpu_count() -> usize {
    // SAFETY: sysconf is always safe to call.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n > 0 {
        n as usize
    } else {
        core_affinity::get_core_ids().map_or(1, |v| v.len().max(1))
    }
}

/// Holds a PM QoS request on `/dev/cpu_dma_latency` (what cyclictest does by default): while
/// the returned file stays open, the kernel keeps CPUs out of deep idle states whose exit
/// latency exceeds `us` microseconds. `None` (with the reason) when not permitted.
pub fn request_cpu_latency(us: i32) -> Result<std::fs::File, String> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .map_err(|e| format!("cannot open /dev/cpu_dma_latency: {e}"))?;
    f.write_all(&us.to_ne_bytes())
        .map_err(|e| format!("cannot write /dev/cpu_dma_latency: {e}"))?;
    Ok(f)
}

/// Facts about the machine that shape timing results.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MachineInfo {
    /// Kernel release (`uname -r`).
    pub kernel: String,
    /// Online CPUs.
    pub cpus: usize,
    /// Current clocksource (e.g. `tsc`, `kvm-clock`), or `unknown`.
    pub clocksource: String,
    /// Kernel preemption model if the kernel tells (`/sys/kernel/realtime` = 1 means
    /// PREEMPT_RT), else empty.
    pub preempt_rt: bool,
    /// `RLIMIT_RTPRIO` soft limit (0 means SCHED_FIFO needs root/CAP_SYS_NICE).
    pub rtprio_limit: u64,
}

/// Reads [`MachineInfo`] (best effort: missing files give defaults).
pub fn machine_info() -> MachineInfo {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .map(|s| s.trim().to_owned())
            .unwrap_or_default()
    };
    let mut kernel = read("/proc/sys/kernel/osrelease");
    if kernel.is_empty() {
        kernel = "unknown".into();
    }
    let mut clocksource = read("/sys/devices/system/clocksource/clocksource0/current_clocksource");
    if clocksource.is_empty() {
        clocksource = "unknown".into();
    }
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `lim` is valid for writes.
    let rtprio_limit = if unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut lim) } == 0 {
        lim.rlim_cur
    } else {
        0
    };
    MachineInfo {
        kernel,
        cpus: cpu_count(),
        clocksource,
        preempt_rt: read("/sys/kernel/realtime") == "1",
        rtprio_limit,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_request_grants_nothing_and_warns_nothing() {
        let o = apply(&RtRequest::default());
        assert_eq!(o, RtOutcome::default());
    }

    #[test]
    fn impossible_requests_warn_instead_of_failing() {
        // Run in a thread so pinning and slack do not leak into other tests.
        let o = std::thread::spawn(|| {
            apply(&RtRequest {
                cpu: Some(100_000),
                priority: Some(0),
                mlockall: false,
                timer_slack_ns: None,
            })
        })
        .join()
        .unwrap();
        assert!(!o.affinity_granted && !o.fifo_granted);
        assert_eq!(o.warnings.len(), 2, "{:?}", o.warnings);
        let json = serde_json::to_string(&o).unwrap();
        assert!(json.contains("affinity_granted"));
    }

    #[test]
    fn pinning_and_slack_on_a_thread() {
        let cpu = *allowed_cpus().first().expect("some cpu");
        let o = std::thread::spawn(move || {
            let o = apply(&RtRequest {
                cpu: Some(cpu),
                priority: None,
                mlockall: false,
                timer_slack_ns: Some(1),
            });
            (o, allowed_cpus())
        })
        .join()
        .unwrap();
        // Pinning within our own mask and lowering our own slack are always permitted.
        assert!(o.0.affinity_granted, "{:?}", o.0.warnings);
        assert_eq!(o.1, vec![cpu]);
        assert!(o.0.timer_slack_granted, "{:?}", o.0.warnings);
    }

    #[test]
    fn machine_info_is_filled() {
        let m = machine_info();
        assert!(m.cpus >= 1);
        assert!(!m.kernel.is_empty());
        assert!(!m.clocksource.is_empty());
    }
}
