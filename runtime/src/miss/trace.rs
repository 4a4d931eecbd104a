//! The scheduler trace of the miss recorder: a private ftrace instance
//! (`<tracefs>/instances/flotilla-<pid>-<n>`) with the `sched_switch` event on the
//! `mono` trace clock (CLOCK_MONOTONIC, the clock of the timing logs), read by a thread of
//! the launcher from its `trace_pipe` into a ring of compact [`Switch`] records.
//!
//! The instance is removed when the [`Instance`] is dropped (at the end of a launch, also
//! after a failure or Ctrl-C); an instance left by a launcher that was killed is removed
//! by the next one ([`Instance::create`] removes every `flotilla-<pid>-*` whose pid is
//! gone). Where tracefs is missing or not permitted, [`Instance::create`] says why.

use std::collections::HashMap;
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// One `sched_switch`: cpu `cpu` left `prev_pid` for `next_pid` at `ts_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Switch {
    /// CLOCK_MONOTONIC time (ns; the text trace gives microseconds).
    pub ts_ns: u64,
    /// The cpu.
    pub cpu: u16,
    /// The thread that stopped running (0: idle).
    pub prev_pid: i32,
    /// The thread that runs from now on (0: idle).
    pub next_pid: i32,
    /// The command name of `next_pid` ([`Comms`] index).
    pub next_comm: u32,
    /// The command name of `prev_pid` ([`Comms`] index).
    pub prev_comm: u32,
}

/// The command names seen in the trace, each stored once.
#[derive(Debug, Default, Clone)]
pub struct Comms {
    index: HashMap<String, u32>,
    names: Vec<String>,
}

impl Comms {
    /// The index of `comm` (added if new).
    pub fn intern(&mut self, comm: &str) -> u32 {
        if let Some(&i) = self.index.get(comm) {
            return i;
        }
        let i = self.names.len() as u32;
        self.names.push(comm.to_owned());
        self.index.insert(comm.to_owned(), i);
        i
    }

    /// How many names.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether no name was seen.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The name of index `i` (`"?"` if unknown).
    pub fn name(&self, i: u32) -> &str {
        self.names.get(i as usize).map_or("?", String::as_str)
    }
}

/// Parses one line of `trace_pipe` holding a `sched_switch` event, e.g.
///
/// ```text
///   opt cgu.03-12321   [000] d..2. 54410.984090: sched_switch: prev_comm=opt cgu.03 prev_pid=12321 prev_prio=120 prev_state=R ==> next_comm=rcu_preempt next_pid=15 next_prio=120
/// ```
///
/// (command names may hold spaces). `None` for any other line.
pub fn parse_switch(line: &str, comms: &mut Comms) -> Option<Switch> {
    let (head, body) = line.split_once(": sched_switch: ")?;
    let ts = head.rsplit(' ').next()?;
    let (s, us) = ts.split_once('.')?;
    let ts_ns = s.parse::<u64>().ok()? * 1_000_000_000 + parse_frac_ns(us)?;
    let open = head.rfind('[')?;
    let close = open + head[open..].find(']')?;
    let cpu = head[open + 1..close].trim().parse().ok()?;
    let (prev, next) = body.split_once(" ==> ")?;
    let prev = prev.strip_prefix("prev_comm=")?;
    let at = prev.rfind(" prev_pid=")?;
    let prev_comm = &prev[..at];
    let prev_pid = prev[at + 10..].split(' ').next()?.parse().ok()?;
    let next = next.strip_prefix("next_comm=")?;
    let at = next.rfind(" next_pid=")?;
    let next_comm = &next[..at];
    let next_pid = next[at + 10..].split(' ').next()?.parse().ok()?;
    Some(Switch {
        ts_ns,
        cpu,
        prev_pid,
        next_pid,
        next_comm: comms.intern(next_comm),
        prev_comm: comms.intern(prev_comm),
    })
}

/// The digits after the point of a trace time stamp, in ns (`"984090"`: 984,090,000).
fn parse_frac_ns(d: &str) -> Option<u64> {
    if d.is_empty() || d.len() > 9 || !d.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some(d.parse::<u64>().ok()? * 10u64.pow(9 - d.len() as u32))
}

/// Where tracefs is mounted (`/proc/mounts`, then the two usual places).
pub fn tracefs_root() -> Option<PathBuf> {
    let mounts = std::fs::read_to_string("/proc/mounts").unwrap_or_default();
    let mounted = mounts.lines().find_map(|l| {
        let mut f = l.split_ascii_whitespace();
        let (_, at, kind) = (f.next()?, f.next()?, f.next()?);
        (kind == "tracefs").then(|| PathBuf::from(at))
    });
    mounted
        .into_iter()
        .chain(["/sys/kernel/tracing", "/sys/kernel/debug/tracing"].map(PathBuf::from))
        .find(|p| p.join("instances").is_dir())
}

static NEXT: AtomicU64 = AtomicU64::new(0);

/// A private ftrace instance recording `sched_switch`; removed when dropped.
#[derive(Debug)]
pub struct Instance {
    dir: PathBuf,
}

impl Instance {
    /// Makes the instance (removing those of launchers that are gone) and starts its
    /// `sched_switch` event on the `mono` clock with `buffer_kb` per cpu. `Err`: why the
    /// trace is not available here, in one line.
    pub fn create(buffer_kb: u32) -> Result<Instance, String> {
        let Some(root) = tracefs_root() else {
            return Err(
                "tracefs is not mounted (as root: mount -t tracefs nodev /sys/kernel/tracing)"
                    .into(),
            );
        };
        let instances = root.join("instances");
        remove_stale(&instances);
        let name = format!(
            "flotilla-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let dir = instances.join(name);
        if let Err(e) = std::fs::create_dir(&dir) {
            // SAFETY: geteuid has no preconditions.
            let root_user = unsafe { libc::geteuid() } == 0;
            let lockdown = std::fs::read_to_string("/sys/kernel/security/lockdown")
                .ok()
                .filter(|l| !l.contains("[none]"))
                .map(|l| format!(" (kernel lockdown: {})", l.trim()))
                .unwrap_or_default();
            return Err(if root_user {
                format!(
                    "cannot create an ftrace instance {}: {e}{lockdown}",
                    dir.display()
                )
            } else {
                format!(
                    "cannot create an ftrace instance {}: {e} (needs root){lockdown}",
                    dir.display()
                )
            });
        }
        let inst = Instance { dir };
        let set = |f: &str, v: &str| {
            std::fs::write(inst.dir.join(f), v)
                .map_err(|e| format!("cannot write {v:?} to {}: {e}", inst.dir.join(f).display()))
        };
        set("trace_clock", "mono")?;
        set("buffer_size_kb", &buffer_kb.to_string())?;
        set("events/sched/sched_switch/enable", "1")?;
        set("tracing_on", "1")?;
        Ok(inst)
    }

    /// The instance's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Opens the instance's `trace_pipe`, non-blocking (a reader polls it, so that it can
    /// stop when nothing comes).
    pub fn open_pipe(&self) -> std::io::Result<std::fs::File> {
        std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(self.dir.join("trace_pipe"))
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        remove(&self.dir);
    }
}

/// Stops and removes an instance (its readers must have closed its files).
fn remove(dir: &Path) {
    let _ = std::fs::write(dir.join("tracing_on"), "0");
    let _ = std::fs::write(dir.join("events/sched/sched_switch/enable"), "0");
    for _ in 0..50 {
        if std::fs::remove_dir(dir).is_ok() || !dir.exists() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Removes the `flotilla-<pid>-*` instances whose launcher is gone.
fn remove_stale(instances: &Path) {
    let Ok(d) = std::fs::read_dir(instances) else {
        return;
    };
    for e in d.flatten() {
        let n = e.file_name();
        let Some(pid) = n
            .to_str()
            .and_then(|n| n.strip_prefix("flotilla-"))
            .and_then(|r| r.split('-').next())
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != std::process::id() && !crate::procfs::alive(pid) {
            remove(&e.path());
        }
    }
}

/// The instances of this launcher process still present (for tests: none after a run).
pub fn own_instances() -> Vec<PathBuf> {
    let Some(root) = tracefs_root() else {
        return Vec::new();
    };
    let me = format!("flotilla-{}-", std::process::id());
    std::fs::read_dir(root.join("instances"))
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&me))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

/// Reads what `pipe` holds now into `buf`, parses its complete lines with `each`, and
/// keeps a partial last line in `buf` for the next call. Returns the bytes read (0:
/// nothing there now) and counts the `[LOST n EVENTS]` the kernel reports into `lost`.
pub fn drain_pipe(
    pipe: &mut std::fs::File,
    buf: &mut Vec<u8>,
    chunk: &mut [u8],
    lost: &mut u64,
    mut each: impl FnMut(&str),
) -> std::io::Result<usize> {
    let n = match pipe.read(chunk) {
        Ok(n) => n,
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(0),
        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => return Ok(0),
        Err(e) => return Err(e),
    };
    buf.extend_from_slice(&chunk[..n]);
    let Some(end) = buf.iter().rposition(|&b| b == b'\n') else {
        return Ok(n);
    };
    for line in buf[..end].split(|&b| b == b'\n') {
        let line = String::from_utf8_lossy(line);
        if let Some(i) = line.find("[LOST ") {
            *lost += line[i + 6..]
                .split(' ')
                .next()
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0);
            continue;
        }
        each(&line);
    }
    buf.drain(..=end);
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn switch_lines_parse_with_spaces_in_names() {
        let mut c = Comms::default();
        let l = "      opt cgu.03-12321   [001] d..2. 54410.984090: sched_switch: prev_comm=opt cgu.03 prev_pid=12321 prev_prio=120 prev_state=R+ ==> next_comm=rcu_preempt next_pid=15 next_prio=120";
        let s = parse_switch(l, &mut c).unwrap();
        assert_eq!(s.ts_ns, 54_410_984_090_000);
        assert_eq!((s.cpu, s.prev_pid, s.next_pid), (1, 12321, 15));
        assert_eq!(c.name(s.prev_comm), "opt cgu.03");
        assert_eq!(c.name(s.next_comm), "rcu_preempt");
        let idle = "<idle>-0 [000] d..2. 7.000001: sched_switch: prev_comm=swapper/0 prev_pid=0 prev_prio=120 prev_state=R ==> next_comm=flotilla next_pid=77 next_prio=49";
        let s = parse_switch(idle, &mut c).unwrap();
        assert_eq!(
            (s.ts_ns, s.cpu, s.prev_pid, s.next_pid),
            (7_000_001_000, 0, 0, 77)
        );
        assert_eq!(c.intern("flotilla"), s.next_comm);
        for bad in [
            "bash-1 [000] d..2. 1.5: sched_wakeup: comm=x pid=2",
            "bash-1 [000] d..2. x.5: sched_switch: prev_comm=a prev_pid=1 prev_prio=1 prev_state=S ==> next_comm=b next_pid=2 next_prio=1",
            "bash-1 [000] d..2. 1.5: sched_switch: prev_comm=a prev_pid=1",
            "",
        ] {
            assert!(parse_switch(bad, &mut c).is_none(), "{bad}");
        }
    }

    #[test]
    fn the_pipe_reader_keeps_partial_lines_and_counts_lost_events() {
        let dir = std::env::temp_dir().join(format!("flotilla-pipe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("pipe");
        let text = "a-1 [000] d..2. 1.000001: sched_switch: prev_comm=a prev_pid=1 prev_prio=1 prev_state=S ==> next_comm=b next_pid=2 next_prio=1\nCPU:1 [LOST 42 EVENTS]\nb-2 [000] d..2. 1.000";
        std::fs::write(&p, text).unwrap();
        let mut f = std::fs::File::open(&p).unwrap();
        let (mut buf, mut chunk, mut lost) = (Vec::new(), vec![0u8; 64 * 1024], 0);
        let mut c = Comms::default();
        let mut got = Vec::new();
        drain_pipe(&mut f, &mut buf, &mut chunk, &mut lost, |l| {
            got.extend(parse_switch(l, &mut c))
        })
        .unwrap();
        assert_eq!(got.len(), 1);
        assert_eq!(lost, 42);
        assert_eq!(buf, b"b-2 [000] d..2. 1.000");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
