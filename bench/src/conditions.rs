//! Facts about the machine and the real-time treatment a benchmark really got, printed at the
//! top of every table and stored in its JSON.

use flotilla_runtime::{machine_info, RtOutcome};
use serde::Serialize;

/// The machine a benchmark ran on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// Online CPUs (`nproc`).
    pub cpus: usize,
    /// `uname -r`.
    pub kernel: String,
    /// First `model name` of /proc/cpuinfo.
    pub cpu_model: String,
    /// Current clocksource.
    pub clocksource: String,
    /// `/sys/kernel/realtime` says PREEMPT_RT.
    pub preempt_rt: bool,
    /// RLIMIT_RTPRIO soft limit.
    pub rtprio_limit: u64,
    /// Effective uid (0 may use SCHED_FIFO whatever the rlimit).
    pub euid: u32,
    /// cpuidle driver (`haltpoll`, `intel_idle`, ...) or `none`.
    pub cpuidle_driver: String,
    /// UTC date and time of the run, `YYYY-MM-DD HH:MM:SS UTC`.
    pub date_utc: String,
}

fn read_trim(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_owned())
        .unwrap_or_default()
}

/// First `model name` line of /proc/cpuinfo, or `unknown`.
pub fn cpu_model() -> String {
    flotilla_runtime::procfs::cpu_model()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Current UTC time as `YYYY-MM-DD HH:MM:SS UTC` (civil-from-days, no time zone database).
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400);
    // Howard Hinnant's days-to-civil algorithm.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

impl Machine {
    /// Reads the facts now.
    pub fn read() -> Machine {
        let m = machine_info();
        let mut cpuidle_driver = read_trim("/sys/devices/system/cpu/cpuidle/current_driver");
        if cpuidle_driver.is_empty() {
            cpuidle_driver = "none".into();
        }
        Machine {
            cpus: m.cpus,
            kernel: m.kernel,
            cpu_model: cpu_model(),
            clocksource: m.clocksource,
            preempt_rt: m.preempt_rt,
            rtprio_limit: m.rtprio_limit,
            // SAFETY: geteuid has no failure mode.
            euid: unsafe { libc::geteuid() },
            cpuidle_driver,
            date_utc: utc_now(),
        }
    }

    /// Prints the facts, one `#` line each.
    pub fn print(&self) {
        println!("# date        {}", self.date_utc);
        println!(
            "# machine     {} cpus, {}, kernel {}{}",
            self.cpus,
            self.cpu_model,
            self.kernel,
            if self.preempt_rt { " (PREEMPT_RT)" } else { "" }
        );
        println!(
            "# clock       clocksource {}, cpuidle driver {}",
            self.clocksource, self.cpuidle_driver
        );
        println!(
            "# privileges  euid {}, RLIMIT_RTPRIO {}",
            self.euid, self.rtprio_limit
        );
    }
}

/// One line saying what `o` granted, e.g. `cpu 0 pinned, SCHED_FIFO 80, mlockall`.
pub fn describe_rt(o: &RtOutcome, cpu: Option<usize>, prio: Option<i32>) -> String {
    let mut parts = Vec::new();
    match (cpu, o.affinity_granted) {
        (Some(c), true) => parts.push(format!("pinned to cpu {c}")),
        (Some(c), false) => parts.push(format!("NOT pinned (cpu {c} refused)")),
        (None, _) => parts.push("unpinned".into()),
    }
    match (prio, o.fifo_granted) {
        (Some(p), true) => parts.push(format!("SCHED_FIFO {p}")),
        (Some(p), false) => parts.push(format!("SCHED_OTHER (SCHED_FIFO {p} refused)")),
        (None, _) => parts.push("SCHED_OTHER (FIFO not requested)".into()),
    }
    parts.push(if o.mlockall_granted {
        "mlockall".into()
    } else {
        "no mlockall".into()
    });
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_now_has_the_expected_shape() {
        let s = utc_now();
        assert_eq!(s.len(), 23, "{s}");
        assert!(s.starts_with("20"), "{s}");
        assert!(s.ends_with(" UTC"));
    }
}
