//! The one reader of Linux's `/proc` that the launcher, the benchmarks and the tests share:
//! a process's state, parent and CPU times (`/proc/<pid>/stat`), its arguments
//! (`cmdline`), resident memory (`status`) and open descriptors (`fd`), the processes of
//! the machine, and the machine's load and CPU model.
//!
//! Every function reads the file once and returns `None` (or an empty list) when the
//! process is gone or the file cannot be read: a process can end between two reads.

/// The fields of `/proc/<pid>/stat` that Flotilla uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stat {
    /// The command name (between the parentheses).
    pub comm: String,
    /// The state letter (`R`, `S`, `D`, `T`, `Z`, `X`, ...).
    pub state: char,
    /// The parent's pid.
    pub ppid: u32,
    /// User time (clock ticks).
    pub utime: u64,
    /// System time (clock ticks).
    pub stime: u64,
    /// User time of the reaped children (clock ticks).
    pub cutime: u64,
    /// System time of the reaped children (clock ticks).
    pub cstime: u64,
    /// Every field after the command name, as text (field 3 of `proc(5)` is index 0).
    pub fields: Vec<String>,
}

impl Stat {
    /// Whether the process is a zombie (exited, waiting to be reaped) or dead.
    pub fn is_zombie(&self) -> bool {
        matches!(self.state, 'Z' | 'X')
    }
}

/// `/proc/<pid>/stat`, parsed.
pub fn stat(pid: u32) -> Option<Stat> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let open = s.find('(')?;
    let close = s.rfind(')')?;
    let fields: Vec<String> = s[close + 1..]
        .split_whitespace()
        .map(str::to_owned)
        .collect();
    let num = |i: usize| fields.get(i).and_then(|v| v.parse::<u64>().ok());
    Some(Stat {
        comm: s[open + 1..close].to_owned(),
        state: fields.first()?.chars().next()?,
        ppid: num(1)? as u32,
        utime: num(11)?,
        stime: num(12)?,
        cutime: num(13)?,
        cstime: num(14)?,
        fields,
    })
}

/// Whether `pid` exists and is neither a zombie nor dead.
pub fn alive(pid: u32) -> bool {
    stat(pid).is_some_and(|s| !s.is_zombie())
}

/// Whether `pid` is a zombie (exited, not yet reaped).
pub fn is_zombie(pid: u32) -> bool {
    stat(pid).is_some_and(|s| s.is_zombie())
}

/// The arguments of `pid` (`/proc/<pid>/cmdline`, split at the NULs).
pub fn args(pid: u32) -> Option<Vec<String>> {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    Some(
        raw.split(|&b| b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect(),
    )
}

/// The command line of `pid`, its arguments joined by spaces.
pub fn cmdline(pid: u32) -> Option<String> {
    args(pid).map(|a| a.join(" "))
}

/// Resident memory (KiB, `VmRSS` of `/proc/<pid>/status`).
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// A process's proportional set size (KiB): each resident page counted as its share among
/// the processes that map it, so that summing over processes counts a shared page once.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Pss {
    /// All of it.
    pub total_kib: u64,
    /// Private anonymous memory (heap, stacks, preallocated buffers).
    pub anon_kib: u64,
    /// File-backed (the executable and libraries).
    pub file_kib: u64,
    /// Shared memory (iceoryx2's segments in /dev/shm).
    pub shmem_kib: u64,
}

impl core::ops::AddAssign for Pss {
    fn add_assign(&mut self, o: Pss) {
        self.total_kib += o.total_kib;
        self.anon_kib += o.anon_kib;
        self.file_kib += o.file_kib;
        self.shmem_kib += o.shmem_kib;
    }
}

/// `pid`'s PSS from `/proc/<pid>/smaps_rollup`; `None` if it is gone or unreadable.
pub fn pss(pid: u32) -> Option<Pss> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l[name.len()..].split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    Some(Pss {
        total_kib: field("Pss:")?,
        anon_kib: field("Pss_Anon:").unwrap_or(0),
        file_kib: field("Pss_File:").unwrap_or(0),
        shmem_kib: field("Pss_Shmem:").unwrap_or(0),
    })
}

/// Page faults the calling thread has taken, minor and major (`getrusage(RUSAGE_THREAD)`,
/// one system call); `None` if the call fails.
pub fn thread_page_faults() -> Option<u64> {
    // SAFETY: getrusage fills the zeroed struct it is given and reads nothing else.
    let mut u: libc::rusage = unsafe { core::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    (rc == 0).then(|| (u.ru_minflt as u64).saturating_add(u.ru_majflt as u64))
}

/// CPU time this process's threads have run, in ns: the scheduler's own count, the first
/// field of `/proc/self/schedstat` (it includes a virtual machine's steal time, as every
/// CPU clock of a guest does). `None` where the file is missing (no schedstats).
pub fn self_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// The scheduler's three counters of one thread (`/proc/thread-self/schedstat`,
/// `Documentation/scheduler/sched-stats.rst`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SchedCounters {
    /// Time spent on a cpu (ns): the thread's CPU time, kernel paths included (and, in a
    /// virtual machine, the steal time while it was on a vcpu).
    pub exec_ns: u64,
    /// Time spent runnable on a run queue, waiting for a cpu (ns).
    pub run_delay_ns: u64,
    /// Times the thread was put on a cpu.
    pub pcount: u64,
}

impl SchedCounters {
    /// Parses the file's one line (`exec run_delay pcount`); `None` unless three numbers.
    pub fn parse(text: &[u8]) -> Option<SchedCounters> {
        let mut v = [0u64; 3];
        let mut i = 0;
        let mut in_num = false;
        for &b in text {
            match b {
                b'0'..=b'9' => {
                    if i >= 3 {
                        return None;
                    }
                    v[i] = v[i].checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
                    in_num = true;
                }
                b' ' | b'\n' | b'\t' => {
                    if in_num {
                        i += 1;
                        in_num = false;
                    }
                }
                _ => return None,
            }
        }
        i += in_num as usize;
        (i == 3).then_some(SchedCounters {
            exec_ns: v[0],
            run_delay_ns: v[1],
            pcount: v[2],
        })
    }

    /// `self - earlier`, counter by counter (0 where a counter went backwards).
    pub fn since(&self, earlier: &SchedCounters) -> SchedCounters {
        SchedCounters {
            exec_ns: self.exec_ns.saturating_sub(earlier.exec_ns),
            run_delay_ns: self.run_delay_ns.saturating_sub(earlier.run_delay_ns),
            pcount: self.pcount.saturating_sub(earlier.pcount),
        }
    }
}

/// The calling thread's `/proc/thread-self/schedstat`, opened once and re-read with one
/// `pread` into a stack buffer: no allocation, one system call (about 2 us on these
/// virtual machines, so the real-time loop reads it only outside its timed part, on
/// sampled cycles).
pub struct ThreadSched {
    file: std::fs::File,
}

impl ThreadSched {
    /// Opens the file for the calling thread (only that thread may read it meaningfully);
    /// `None` where the kernel has no schedstats.
    pub fn open() -> Option<ThreadSched> {
        let file = std::fs::File::open("/proc/thread-self/schedstat").ok()?;
        let t = ThreadSched { file };
        t.read()?;
        Some(t)
    }

    /// The counters now.
    #[inline]
    pub fn read(&self) -> Option<SchedCounters> {
        use std::os::unix::fs::FileExt;
        let mut buf = [0u8; 96];
        let n = self.file.read_at(&mut buf, 0).ok()?;
        SchedCounters::parse(&buf[..n])
    }
}

/// Open file descriptors of `pid` (entries of `/proc/<pid>/fd`).
pub fn open_fds(pid: u32) -> Option<u64> {
    Some(std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64)
}

/// Every pid of the machine (the numeric entries of `/proc`).
pub fn pids() -> Vec<u32> {
    std::fs::read_dir("/proc")
        .map(|d| {
            d.flatten()
                .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// The live children of `parent`.
pub fn children(parent: u32) -> Vec<u32> {
    pids()
        .into_iter()
        .filter(|&p| stat(p).is_some_and(|s| s.ppid == parent && !s.is_zombie()))
        .collect()
}

/// The first field of `/proc/loadavg` (the 1-minute load); NaN if unreadable.
pub fn load1() -> f64 {
    loadavg()
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN)
}

/// `/proc/loadavg`, trimmed (empty if unreadable).
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.trim().to_owned())
        .unwrap_or_default()
}

/// The CPU's model name (the first `model name` of `/proc/cpuinfo`).
pub fn cpu_model() -> Option<String> {
    let s = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    s.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|v| v.trim().to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_reads_as_itself() {
        let me = std::process::id();
        let s = stat(me).expect("our own stat");
        assert!(alive(me) && !is_zombie(me));
        assert_eq!(s.ppid, std::os::unix::process::parent_id());
        assert!(args(me).is_some_and(|a| !a.is_empty()));
        assert!(rss_kib(me).is_some_and(|k| k > 0));
        assert!(open_fds(me).is_some_and(|n| n >= 3));
        assert!(pids().contains(&me));
        assert!(children(std::os::unix::process::parent_id()).contains(&me));
        assert!(load1() >= 0.0);
        // A pid that cannot exist.
        assert!(stat(u32::MAX).is_none() && !alive(u32::MAX));
    }

    #[test]
    fn schedstat_line_parses_and_rejects_what_is_not_three_numbers() {
        let c = SchedCounters::parse(b"359850370 23175357 15\n").unwrap();
        assert_eq!(
            c,
            SchedCounters {
                exec_ns: 359850370,
                run_delay_ns: 23175357,
                pcount: 15
            }
        );
        assert_eq!(SchedCounters::parse(b"1 2 3").unwrap().pcount, 3);
        for bad in [
            &b""[..],
            b"1 2",
            b"1 2 3 4",
            b"1 x 3",
            b"99999999999999999999 1 1",
        ] {
            assert!(SchedCounters::parse(bad).is_none(), "{bad:?}");
        }
        let later = SchedCounters {
            exec_ns: 10,
            run_delay_ns: 1,
            pcount: 20,
        };
        let d = later.since(&c);
        assert_eq!((d.exec_ns, d.run_delay_ns, d.pcount), (0, 0, 5));
    }

    #[test]
    fn this_thread_counts_its_own_cpu_time() {
        let t = ThreadSched::open().expect("schedstats on Linux");
        let a = t.read().unwrap();
        // Spin until the thread's CPU clock has moved by a millisecond.
        let mut b = t.read().unwrap();
        while b.exec_ns < a.exec_ns + 1_000_000 {
            std::hint::black_box(0u64.wrapping_add(1));
            b = t.read().unwrap();
        }
        assert!(b.since(&a).exec_ns >= 1_000_000 && b.pcount >= a.pcount);
    }
}
