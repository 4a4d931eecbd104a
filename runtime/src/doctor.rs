//! `doctor`: a preflight of what decides real-time behaviour on this machine, each fact
//! with a verdict and, where it is not right, what to change. `launch` records the same
//! checks in its report (`machine.preflight`), so a run's figures carry the conditions
//! they were measured under.
//!
//! Everything is read from files (`/proc`, `/sys`) under a root folder, which is `/` on
//! a real machine and a prepared tree in the tests, and from the process's own limits.
//! Nothing is changed: the doctor only says what to change.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// How a fact bears on real-time behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// As a real-time loop wants it.
    Ok,
    /// Works, but costs latency or jitter: the advice says what to change.
    Warn,
    /// Defeats a real-time feature (SCHED_FIFO refused, memory not lockable, a slow clock).
    Bad,
    /// The machine does not say (a file missing, e.g. no cpufreq in a virtual machine).
    Unknown,
}

impl Verdict {
    fn label(self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::Warn => "warn",
            Verdict::Bad => "BAD",
            Verdict::Unknown => "?",
        }
    }
}

/// One fact of the preflight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// What is checked (`preemption`, `rt_throttling`, ...).
    pub name: String,
    /// What the machine has.
    pub value: String,
    /// How it bears on a real-time loop.
    pub verdict: Verdict,
    /// What to change (empty when the verdict is `ok`).
    pub advice: String,
}

/// The process limits and identity the checks need (read from the process, or given by a
/// test).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Effective user id (0: root, which may raise its own limits).
    pub euid: u32,
    /// `RLIMIT_RTPRIO` soft limit (`None`: unlimited).
    pub rtprio: Option<u64>,
    /// `RLIMIT_MEMLOCK` soft limit in bytes (`None`: unlimited).
    pub memlock: Option<u64>,
}

impl Limits {
    /// This process's.
    pub fn current() -> Limits {
        let get = |r| {
            let mut lim = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            // SAFETY: `lim` is valid for writes.
            if unsafe { libc::getrlimit(r, &mut lim) } != 0 {
                return Some(0);
            }
            (lim.rlim_cur != libc::RLIM_INFINITY).then_some(lim.rlim_cur)
        };
        Limits {
            // SAFETY: geteuid has no preconditions.
            euid: unsafe { libc::geteuid() },
            rtprio: get(libc::RLIMIT_RTPRIO),
            memlock: get(libc::RLIMIT_MEMLOCK),
        }
    }
}

/// The highest SCHED_FIFO priority the runtime's defaults ask for.
const FIFO_PRIORITY: u64 = 80;
/// Memory a task process locks, with margin (an executable of some 50 MB mapped).
const MEMLOCK_NEEDED: u64 = 256 << 20;
/// An idle state whose exit latency exceeds this (us) delays a wake-up visibly.
const DEEP_IDLE_US: u64 = 10;

/// The preflight of this machine.
pub fn preflight() -> Vec<Check> {
    preflight_at(Path::new("/"), &Limits::current())
}

/// The preflight with `/proc` and `/sys` read under `root`.
pub fn preflight_at(root: &Path, lim: &Limits) -> Vec<Check> {
    let fs = Files(root.to_path_buf());
    vec![
        preemption(&fs),
        rt_throttling(&fs),
        rtprio(lim),
        memlock(lim),
        isolated_cpus(&fs),
        transparent_huge_pages(&fs),
        governor(&fs),
        idle_states(&fs),
        timer_slack(&fs),
        clocksource(&fs),
        virtual_machine(&fs),
    ]
}

/// Files under a root.
struct Files(PathBuf);

impl Files {
    fn read(&self, p: &str) -> Option<String> {
        std::fs::read_to_string(self.0.join(p.trim_start_matches('/')))
            .ok()
            .map(|s| s.trim().to_owned())
    }

    /// The cpu folders `cpu0`, `cpu1`, ... under `/sys/devices/system/cpu`, in order.
    fn cpus(&self) -> Vec<String> {
        let mut v: Vec<(u32, String)> = std::fs::read_dir(self.0.join("sys/devices/system/cpu"))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let n = name.strip_prefix("cpu")?.parse::<u32>().ok()?;
                Some((n, name))
            })
            .collect();
        v.sort();
        v.into_iter().map(|(_, n)| n).collect()
    }
}

fn check(name: &str, value: impl Into<String>, verdict: Verdict, advice: &str) -> Check {
    Check {
        name: name.into(),
        value: value.into(),
        verdict,
        advice: if verdict == Verdict::Ok {
            String::new()
        } else {
            advice.into()
        },
    }
}

fn preemption(fs: &Files) -> Check {
    const ADVICE: &str = "a PREEMPT_RT kernel bounds the worst-case wake-up latency (Debian: linux-image-rt-amd64); without it a wake-up can wait for a kernel section (several ms on a busy machine)";
    if fs.read("/sys/kernel/realtime").as_deref() == Some("1") {
        return check("preemption", "PREEMPT_RT", Verdict::Ok, "");
    }
    // A PREEMPT_DYNAMIC kernel names its current model in parentheses.
    if let Some(p) = fs.read("/sys/kernel/debug/sched/preempt") {
        let model = p
            .split_whitespace()
            .find(|w| w.starts_with('('))
            .map(|w| w.trim_matches(|c| c == '(' || c == ')').to_owned())
            .unwrap_or(p.clone());
        return check(
            "preemption",
            format!("PREEMPT_DYNAMIC ({model}), not PREEMPT_RT"),
            Verdict::Warn,
            ADVICE,
        );
    }
    let version = fs.read("/proc/version").unwrap_or_default();
    let model = ["PREEMPT_RT", "PREEMPT_DYNAMIC", "PREEMPT"]
        .into_iter()
        .find(|m| version.split_whitespace().any(|w| w == *m));
    match model {
        Some("PREEMPT_RT") => check("preemption", "PREEMPT_RT", Verdict::Ok, ""),
        Some(m) => check(
            "preemption",
            format!("{m}, not PREEMPT_RT"),
            Verdict::Warn,
            ADVICE,
        ),
        None if version.is_empty() => check(
            "preemption",
            "unknown (no /proc/version)",
            Verdict::Unknown,
            ADVICE,
        ),
        None => check(
            "preemption",
            "no forced preemption (voluntary or none)",
            Verdict::Warn,
            ADVICE,
        ),
    }
}

fn rt_throttling(fs: &Files) -> Check {
    let Some(v) = fs.read("/proc/sys/kernel/sched_rt_runtime_us") else {
        return check(
            "rt_throttling",
            "unknown",
            Verdict::Unknown,
            "no /proc/sys/kernel/sched_rt_runtime_us",
        );
    };
    let period = fs
        .read("/proc/sys/kernel/sched_rt_period_us")
        .and_then(|p| p.parse::<i64>().ok())
        .unwrap_or(1_000_000);
    match v.parse::<i64>() {
        Ok(-1) => check("rt_throttling", "off (sched_rt_runtime_us = -1)", Verdict::Ok, ""),
        Ok(0) => check(
            "rt_throttling",
            "sched_rt_runtime_us = 0: no time at all for real-time tasks",
            Verdict::Bad,
            "SCHED_FIFO tasks never run: set kernel.sched_rt_runtime_us = 950000 (a container may need its cpu.rt_runtime_us too)",
        ),
        Ok(us) if us * 100 >= period * 95 => check(
            "rt_throttling",
            format!("{us} us of every {period} us"),
            Verdict::Ok,
            "",
        ),
        Ok(us) => check(
            "rt_throttling",
            format!("{us} us of every {period} us"),
            Verdict::Warn,
            "real-time tasks are stopped for the rest of each period once they used this much: set kernel.sched_rt_runtime_us = 950000",
        ),
        Err(_) => check(
            "rt_throttling",
            v,
            Verdict::Unknown,
            "unreadable sched_rt_runtime_us",
        ),
    }
}

fn rtprio(lim: &Limits) -> Check {
    const ADVICE: &str = "SCHED_FIFO will be refused and the tasks fall back to SCHED_OTHER: run as root, give the binary CAP_SYS_NICE (setcap cap_sys_nice+ep), or set `<user> - rtprio 80` in /etc/security/limits.conf";
    if lim.euid == 0 {
        return check("rtprio", "root (may raise RLIMIT_RTPRIO)", Verdict::Ok, "");
    }
    match lim.rtprio {
        None => check("rtprio", "RLIMIT_RTPRIO unlimited", Verdict::Ok, ""),
        Some(p) if p >= FIFO_PRIORITY => {
            check("rtprio", format!("RLIMIT_RTPRIO {p}"), Verdict::Ok, "")
        }
        Some(p) => check(
            "rtprio",
            format!("RLIMIT_RTPRIO {p} (the defaults ask for {FIFO_PRIORITY})"),
            Verdict::Bad,
            ADVICE,
        ),
    }
}

fn memlock(lim: &Limits) -> Check {
    if lim.euid == 0 {
        return check(
            "memlock",
            "root (may raise RLIMIT_MEMLOCK)",
            Verdict::Ok,
            "",
        );
    }
    match lim.memlock {
        None => check("memlock", "RLIMIT_MEMLOCK unlimited", Verdict::Ok, ""),
        Some(b) if b >= MEMLOCK_NEEDED => check(
            "memlock",
            format!("RLIMIT_MEMLOCK {} MiB", b >> 20),
            Verdict::Ok,
            "",
        ),
        Some(b) => check(
            "memlock",
            format!("RLIMIT_MEMLOCK {} KiB", b >> 10),
            Verdict::Bad,
            "mlockall fails and page faults can stall a cycle: set `<user> - memlock unlimited` in /etc/security/limits.conf (or ulimit -l unlimited)",
        ),
    }
}

fn isolated_cpus(fs: &Files) -> Check {
    let iso = fs
        .read("/sys/devices/system/cpu/isolated")
        .unwrap_or_default();
    let nohz = fs
        .read("/sys/devices/system/cpu/nohz_full")
        .filter(|s| !s.is_empty() && s != "(null)")
        .unwrap_or_default();
    if iso.is_empty() {
        return check(
            "isolated_cpus",
            "none",
            Verdict::Warn,
            "every other process may run on the tasks' cpus: boot with isolcpus=<cpus> nohz_full=<cpus> (or a cpuset) and pin the tasks there (on a 2-cpu machine this leaves one cpu to the rest)",
        );
    }
    let value = if nohz.is_empty() {
        format!("{iso} (nohz_full none)")
    } else {
        format!("{iso} (nohz_full {nohz})")
    };
    check("isolated_cpus", value, Verdict::Ok, "")
}

fn transparent_huge_pages(fs: &Files) -> Check {
    let Some(v) = fs.read("/sys/kernel/mm/transparent_hugepage/enabled") else {
        return check("transparent_huge_pages", "not available", Verdict::Ok, "");
    };
    // The current choice is in brackets: `always [madvise] never`.
    let current = v
        .split_whitespace()
        .find(|w| w.starts_with('['))
        .map(|w| w.trim_matches(|c| c == '[' || c == ']').to_owned())
        .unwrap_or(v.clone());
    if current == "always" {
        check(
            "transparent_huge_pages",
            "always",
            Verdict::Warn,
            "khugepaged and fault-time compaction can stall a task for ms: echo madvise > /sys/kernel/mm/transparent_hugepage/enabled (or transparent_hugepage=madvise at boot)",
        )
    } else {
        check("transparent_huge_pages", current, Verdict::Ok, "")
    }
}

fn governor(fs: &Files) -> Check {
    let govs: Vec<String> = fs
        .cpus()
        .iter()
        .filter_map(|c| {
            fs.read(&format!(
                "/sys/devices/system/cpu/{c}/cpufreq/scaling_governor"
            ))
        })
        .collect();
    if govs.is_empty() {
        return check(
            "cpu_governor",
            "no cpufreq (a virtual machine, or fixed frequency: the host decides)",
            Verdict::Unknown,
            "nothing to set here; on bare metal use the performance governor",
        );
    }
    let mut kinds = govs.clone();
    kinds.sort();
    kinds.dedup();
    let value = kinds.join(", ");
    if kinds == ["performance"] {
        check("cpu_governor", value, Verdict::Ok, "")
    } else {
        check(
            "cpu_governor",
            value,
            Verdict::Warn,
            "frequency changes add latency and change execution times: cpupower frequency-set -g performance",
        )
    }
}

fn idle_states(fs: &Files) -> Check {
    let driver = fs
        .read("/sys/devices/system/cpu/cpuidle/current_driver")
        .unwrap_or_else(|| "none".into());
    // Enabled states of cpu0 deeper than DEEP_IDLE_US.
    let base = "/sys/devices/system/cpu/cpu0/cpuidle";
    let mut deep = Vec::new();
    for s in 0..16 {
        let Some(name) = fs.read(&format!("{base}/state{s}/name")) else {
            break;
        };
        let latency = fs
            .read(&format!("{base}/state{s}/latency"))
            .and_then(|l| l.parse::<u64>().ok())
            .unwrap_or(0);
        let disabled = fs.read(&format!("{base}/state{s}/disable")).as_deref() == Some("1");
        if !disabled && latency > DEEP_IDLE_US {
            deep.push(format!("{name} {latency} us"));
        }
    }
    let qos = std::fs::OpenOptions::new()
        .write(true)
        .open(fs.0.join("dev/cpu_dma_latency"))
        .is_ok();
    let value = if deep.is_empty() {
        format!("driver {driver}, no enabled state deeper than {DEEP_IDLE_US} us")
    } else {
        format!("driver {driver}, deep states {}", deep.join(", "))
    };
    let value = format!(
        "{value}; /dev/cpu_dma_latency {}",
        if qos { "writable" } else { "not writable" }
    );
    if deep.is_empty() || qos {
        // The launcher holds /dev/cpu_dma_latency = 0 while a graph runs.
        check("idle_states", value, Verdict::Ok, "")
    } else {
        check(
            "idle_states",
            value,
            Verdict::Warn,
            "a wake-up from a deep idle state is late by its exit latency, and the launcher cannot hold /dev/cpu_dma_latency = 0: run as root, or boot with processor.max_cstate=1 (or idle=poll)",
        )
    }
}

fn timer_slack(fs: &Files) -> Check {
    let Some(ns) = fs
        .read("/proc/self/timerslack_ns")
        .and_then(|s| s.parse::<u64>().ok())
    else {
        return check(
            "timer_slack",
            "unknown",
            Verdict::Unknown,
            "no /proc/self/timerslack_ns",
        );
    };
    // SCHED_FIFO threads get no slack, and a task can ask for its own
    // (`RtParams::timer_slack_ns`), which covers the SCHED_OTHER fallback.
    let verdict = if ns <= 1_000_000 {
        Verdict::Ok
    } else {
        Verdict::Warn
    };
    check(
        "timer_slack",
        format!("{ns} ns for a plain process (SCHED_FIFO threads have none)"),
        verdict,
        "a task left at SCHED_OTHER wakes up to this late: give the tasks a timer_slack_ns in their real-time parameters",
    )
}

fn clocksource(fs: &Files) -> Check {
    let cur = fs
        .read("/sys/devices/system/clocksource/clocksource0/current_clocksource")
        .unwrap_or_default();
    let avail = fs
        .read("/sys/devices/system/clocksource/clocksource0/available_clocksource")
        .unwrap_or_default();
    match cur.as_str() {
        "" => check("clocksource", "unknown", Verdict::Unknown, "no clocksource in /sys"),
        "tsc" | "kvm-clock" | "arch_sys_counter" => check(
            "clocksource",
            format!("{cur} (available: {avail})"),
            Verdict::Ok,
            "",
        ),
        _ => check(
            "clocksource",
            format!("{cur} (available: {avail})"),
            Verdict::Bad,
            "every clock read traps to a slow device (about 1 us or more): use tsc if offered (clocksource=tsc at boot), and check why the kernel marked it unstable (dmesg | grep -i tsc)",
        ),
    }
}

fn virtual_machine(fs: &Files) -> Check {
    let cpuinfo = fs.read("/proc/cpuinfo").unwrap_or_default();
    let hyper = cpuinfo
        .lines()
        .filter(|l| l.starts_with("flags"))
        .any(|l| l.split_whitespace().any(|w| w == "hypervisor"));
    // Steal time since boot, as a share of all cpu time (`cpu` line of /proc/stat).
    let steal = fs.read("/proc/stat").and_then(|s| {
        let f: Vec<u64> = s
            .lines()
            .next()?
            .split_whitespace()
            .skip(1)
            .filter_map(|x| x.parse().ok())
            .collect();
        let total: u64 = f.iter().take(8).sum();
        (total > 0 && f.len() >= 8).then(|| f[7] as f64 / total as f64)
    });
    let steal = steal.map_or("unknown".to_string(), |s| format!("{:.2} %", 100.0 * s));
    if hyper {
        check(
            "virtual_machine",
            format!("yes (steal time since boot {steal})"),
            Verdict::Warn,
            "the host can preempt a vcpu at any time (misses that no setting here removes) and steal time counts into every CPU clock: use dedicated, pinned vcpus or bare metal for hard deadlines",
        )
    } else {
        check(
            "virtual_machine",
            format!("no hypervisor flag (steal time since boot {steal})"),
            Verdict::Ok,
            "",
        )
    }
}

/// Options of the `doctor` command (every application's, see [`crate::cli`]).
#[derive(Debug, Clone, clap::Args)]
pub struct DoctorArgs {
    /// Also write the checks as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Exit 1 when a check is bad (for a CI job that must run on a tuned machine).
    #[arg(long)]
    pub strict: bool,
}

/// Runs `doctor`: prints the preflight of this machine (and writes its JSON); returns the
/// exit code (0, or 1 with `--strict` and a bad check), or an error naming the file that
/// could not be written.
pub fn command(args: &DoctorArgs) -> Result<u8, String> {
    let checks = preflight();
    print!("{}", render(&checks));
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&checks).map_err(|e| e.to_string())? + "\n";
        std::fs::write(p, text).map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        println!("wrote {}", p.display());
    }
    let bad = checks.iter().any(|c| c.verdict == Verdict::Bad);
    Ok(u8::from(args.strict && bad))
}

/// The checks as a table with the advice under each row that has one, and a summary line.
pub fn render(checks: &[Check]) -> String {
    let w = checks.iter().map(|c| c.name.len()).max().unwrap_or(0);
    let mut s = String::new();
    for c in checks {
        s += &format!("{:>4}  {:w$}  {}\n", c.verdict.label(), c.name, c.value);
        if !c.advice.is_empty() {
            s += &format!("{:>4}  {:w$}  -> {}\n", "", "", c.advice);
        }
    }
    let count = |v| checks.iter().filter(|c| c.verdict == v).count();
    s += &format!(
        "{} ok, {} to improve, {} bad, {} unknown\n",
        count(Verdict::Ok),
        count(Verdict::Warn),
        count(Verdict::Bad),
        count(Verdict::Unknown)
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A machine tree under a temporary folder.
    struct Tree(PathBuf);

    impl Tree {
        fn new(tag: &str) -> Tree {
            let d =
                std::env::temp_dir().join(format!("flotilla-doctor-{tag}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Tree(d)
        }
        fn put(&self, p: &str, v: &str) -> &Tree {
            let f = self.0.join(p.trim_start_matches('/'));
            std::fs::create_dir_all(f.parent().unwrap()).unwrap();
            std::fs::write(f, format!("{v}\n")).unwrap();
            self
        }
        fn get(&self, lim: &Limits, name: &str) -> Check {
            preflight_at(&self.0, lim)
                .into_iter()
                .find(|c| c.name == name)
                .unwrap()
        }
    }

    impl Drop for Tree {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    const USER: Limits = Limits {
        euid: 1000,
        rtprio: Some(0),
        memlock: Some(8 << 20),
    };
    const ROOT: Limits = Limits {
        euid: 0,
        rtprio: Some(0),
        memlock: Some(8 << 20),
    };

    #[test]
    fn a_tuned_rt_machine_passes_every_check_it_can_see() {
        let t = Tree::new("tuned");
        t.put("/sys/kernel/realtime", "1")
            .put("/proc/sys/kernel/sched_rt_runtime_us", "-1")
            .put("/sys/devices/system/cpu/isolated", "1")
            .put("/sys/devices/system/cpu/nohz_full", "1")
            .put(
                "/sys/kernel/mm/transparent_hugepage/enabled",
                "always madvise [never]",
            )
            .put(
                "/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor",
                "performance",
            )
            .put(
                "/sys/devices/system/cpu/cpu1/cpufreq/scaling_governor",
                "performance",
            )
            .put(
                "/sys/devices/system/cpu/cpuidle/current_driver",
                "intel_idle",
            )
            .put("/sys/devices/system/cpu/cpu0/cpuidle/state0/name", "POLL")
            .put("/sys/devices/system/cpu/cpu0/cpuidle/state0/latency", "0")
            .put("/proc/self/timerslack_ns", "50000")
            .put(
                "/sys/devices/system/clocksource/clocksource0/current_clocksource",
                "tsc",
            )
            .put("/proc/cpuinfo", "flags : fpu sse2")
            .put("/proc/stat", "cpu 10 0 10 100 0 0 0 0 0 0");
        let all = preflight_at(&t.0, &ROOT);
        assert_eq!(all.len(), 11);
        for c in &all {
            assert_eq!(c.verdict, Verdict::Ok, "{c:?}");
            assert!(c.advice.is_empty());
        }
        assert_eq!(t.get(&ROOT, "isolated_cpus").value, "1 (nohz_full 1)");
    }

    #[test]
    fn each_wrong_setting_is_named_with_what_to_change() {
        let t = Tree::new("wrong");
        t.put("/proc/version", "Linux version 6.18 #1 SMP PREEMPT_DYNAMIC")
            .put("/proc/sys/kernel/sched_rt_runtime_us", "0")
            .put(
                "/sys/kernel/mm/transparent_hugepage/enabled",
                "[always] madvise never",
            )
            .put(
                "/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor",
                "powersave",
            )
            .put("/sys/devices/system/cpu/cpu0/cpuidle/state1/name", "C6")
            .put("/sys/devices/system/cpu/cpu0/cpuidle/state0/name", "POLL")
            .put("/sys/devices/system/cpu/cpu0/cpuidle/state1/latency", "133")
            .put(
                "/sys/devices/system/clocksource/clocksource0/current_clocksource",
                "hpet",
            )
            .put("/proc/cpuinfo", "flags : fpu hypervisor")
            .put("/proc/stat", "cpu 10 0 10 70 0 0 0 10 0 0");
        let v = |lim: &Limits, n: &str| t.get(lim, n).verdict;
        assert_eq!(v(&USER, "preemption"), Verdict::Warn);
        assert!(t.get(&USER, "preemption").value.contains("PREEMPT_DYNAMIC"));
        assert_eq!(v(&USER, "rt_throttling"), Verdict::Bad);
        assert_eq!(v(&USER, "rtprio"), Verdict::Bad);
        assert_eq!(v(&USER, "memlock"), Verdict::Bad);
        assert_eq!(v(&ROOT, "rtprio"), Verdict::Ok, "root raises its own limit");
        assert_eq!(v(&USER, "isolated_cpus"), Verdict::Warn);
        assert_eq!(v(&USER, "transparent_huge_pages"), Verdict::Warn);
        assert_eq!(v(&USER, "cpu_governor"), Verdict::Warn);
        // No /dev/cpu_dma_latency in the tree: a deep state cannot be held off.
        let idle = t.get(&USER, "idle_states");
        assert_eq!(idle.verdict, Verdict::Warn);
        assert!(idle.value.contains("C6 133 us"), "{}", idle.value);
        assert_eq!(v(&USER, "clocksource"), Verdict::Bad);
        let vm = t.get(&USER, "virtual_machine");
        assert_eq!(vm.verdict, Verdict::Warn);
        assert!(vm.value.contains("10.00 %"), "{}", vm.value);
        for c in preflight_at(&t.0, &USER) {
            assert_eq!(c.advice.is_empty(), c.verdict == Verdict::Ok, "{c:?}");
        }
        let text = render(&preflight_at(&t.0, &USER));
        assert!(text.contains("-> SCHED_FIFO tasks never run"), "{text}");
        assert!(
            text.ends_with("0 ok, 6 to improve, 4 bad, 1 unknown\n"),
            "{text}"
        );
    }

    #[test]
    fn a_missing_fact_is_unknown_not_a_failure() {
        let t = Tree::new("empty");
        let all = preflight_at(&t.0, &USER);
        assert_eq!(all.len(), 11);
        assert_eq!(t.get(&USER, "cpu_governor").verdict, Verdict::Unknown);
        assert_eq!(t.get(&USER, "clocksource").verdict, Verdict::Unknown);
        assert_eq!(t.get(&USER, "preemption").verdict, Verdict::Unknown);
    }

    #[test]
    fn this_machine_answers_every_check() {
        let all = preflight();
        assert_eq!(all.len(), 11);
        let names: Vec<&str> = all.iter().map(|c| c.name.as_str()).collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "{names:?}");
    }
}
