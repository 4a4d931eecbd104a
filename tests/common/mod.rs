//! Helpers shared by the integration tests: the real binary, unique folders, and a guard
//! that never leaves a launcher (and so its process graph) behind.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use flotilla::harness::{LaunchChild, Streams};
pub use flotilla::report::RunReport;
use std::ffi::OsStr;

static GRAPH: Mutex<()> = Mutex::new(());

/// One real-time graph test at a time within a test binary: hold the guard while the
/// graph runs. The machines have 2 CPUs, and the observers and controllers of every graph
/// share cpu 1. Two graphs at once (the twin-launch test) cost the controllers a few of
/// their deadlines; three at once starve them, the plant's fail-safe cuts their vessels'
/// thrust, and the barrier breaks. That was CI's failure when the barrier and twin-launch
/// tests ran side by side (docs/architecture.md 9, with the figures).
pub fn graph_slot() -> MutexGuard<'static, ()> {
    GRAPH.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
}

/// A fresh, unique folder for one test, removed on drop.
pub struct TmpDir(pub PathBuf);

impl TmpDir {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("flotilla-it-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TmpDir(d)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TmpDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A launcher child (the product's one harness, `flotilla::harness`), stopped (SIGTERM,
/// then SIGKILL) if the test ends early.
pub struct Launch(LaunchChild);

impl Launch {
    pub fn start(args: &[&str], out: &Path) -> Self {
        let mut all: Vec<&OsStr> = args.iter().map(OsStr::new).collect();
        all.push(OsStr::new("--out"));
        all.push(out.as_os_str());
        let exe = Path::new(env!("CARGO_BIN_EXE_flotilla"));
        Launch(LaunchChild::start(exe, &all, Streams::Capture).unwrap())
    }

    pub fn pid(&self) -> u32 {
        self.0.pid()
    }

    /// Waits up to `timeout` for the launcher to end.
    pub fn wait(self, timeout: Duration) -> Output {
        match self.0.wait(timeout) {
            Ok(e) => Output {
                status: e.status,
                stdout: e.stdout.into_bytes(),
                stderr: e.stderr.into_bytes(),
            },
            Err(e) => panic!("{e}"),
        }
    }
}

/// Runs a launch to its end.
pub fn launch(args: &[&str], out: &Path, timeout: Duration) -> Output {
    Launch::start(args, out).wait(timeout)
}

/// The typed report a launch wrote in `out`.
pub fn report(out: &Path) -> RunReport {
    RunReport::read(out).unwrap_or_else(|e| panic!("{e:#}"))
}

pub fn pid_alive(pid: u32) -> bool {
    // Zombies of our own children do not count: the launcher reaps its children.
    flotilla_runtime::procfs::alive(pid)
}

/// Asserts a run left no process, no shared memory and no root folder behind.
pub fn assert_clean(report: &RunReport) {
    let prefix = report.run.prefix.clone();
    let root = PathBuf::from(&report.run.root);
    // Children are reaped before the launcher exits, so no pid may still run.
    for t in &report.tasks {
        let pid = t.pid;
        assert!(!pid_alive(pid), "task {} (pid {pid}) still runs", t.name);
    }
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(shm.is_empty(), "left in /dev/shm: {shm:?}");
    assert!(!root.exists(), "root folder {} left", root.display());
}

/// Live processes whose command line contains `needle` (and, if given, whose parent is
/// `parent`), read from /proc so the tests need no procps.
pub fn processes(parent: Option<u32>, needle: &str) -> Vec<i32> {
    use flotilla_runtime::procfs;
    procfs::pids()
        .into_iter()
        // Each argument followed by a space, as /proc writes them followed by a NUL.
        .filter(|&pid| procfs::cmdline(pid).is_some_and(|c| format!("{c} ").contains(needle)))
        .filter(|&pid| match procfs::stat(pid) {
            Some(s) => !s.is_zombie() && parent.is_none_or(|p| s.ppid == p),
            None => false,
        })
        .map(|pid| pid as i32)
        .collect()
}

/// The text of configs/paper.toml, the base that tests modify.
pub fn paper_toml() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml")).unwrap()
}

/// The longest stall of the machine the barrier of the paper's setup is known to ride
/// out, with margin, from `flotilla-bench freeze` (every task of a scenario-4 launch frozen
/// with SIGSTOP; the figures are in docs/BENCHMARKS.md, "Freezes"). Longer than that, the
/// vessels drift under the plant's zero-thrust fail-safe out of their 5-cm bound before
/// any controller runs again.
pub const STALL_TOLERANCE_NS: u64 = 300_000_000;

/// The longest any task of a run was late (its worst release jitter; a late start shows
/// here too), ns.
pub fn worst_lateness_ns(r: &RunReport) -> u64 {
    r.tasks
        .iter()
        .filter_map(|t| t.run.as_ref().map(|x| x.jitter_ns.max))
        .max()
        .unwrap_or(0)
}

/// The timing facts of a run's report, for a failure message.
pub fn timing_summary(r: &RunReport) -> String {
    let mut s = format!(
        "outcome {}, misses {} in {} cycles, fail-safe {} engagements / {} vessel-cycles, \
         SCHED_FIFO granted {}; per task: worst lateness ms, ready s from T0:",
        r.outcome,
        r.deadline_misses_total,
        r.cycles_total,
        r.failsafe_engagements.unwrap_or(0),
        r.failsafe_cycles.unwrap_or(0),
        r.machine.sched_fifo_granted,
    );
    for t in &r.tasks {
        let x = t.run.as_ref();
        s += &format!(
            " {} {:.1} {:.3};",
            t.name,
            x.map_or(0, |x| x.jitter_ns.max) as f64 * 1e-6,
            x.and_then(|x| x.ready_s).unwrap_or(f64::NAN),
        );
    }
    s
}

/// What a real-time run did to the barrier constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Barrier {
    /// max |z|/bound stayed below 1.
    Held(f64),
    /// Broken in a run where the machine stalled longer than [`STALL_TOLERANCE_NS`]:
    /// the ratio and the worst lateness (ns).
    BrokenAfterStall(f64, u64),
    /// Broken although the machine kept time.
    Broken(f64),
}

/// Judges the fleet's and every vessel's constraint ratio of a real-time report.
pub fn barrier(r: &RunReport) -> Barrier {
    let mut ratio = r
        .metrics
        .as_ref()
        .map_or(f64::INFINITY, |m| m.constraint_ratio);
    for v in r.vessels.iter().flatten() {
        ratio = ratio.max(v.constraint_ratio);
    }
    let late = worst_lateness_ns(r);
    if ratio > 0.0 && ratio < 1.0 {
        Barrier::Held(ratio)
    } else if late > STALL_TOLERANCE_NS {
        Barrier::BrokenAfterStall(ratio, late)
    } else {
        Barrier::Broken(ratio)
    }
}

/// Asserts that the barrier held in a real-time run; a break after a stall longer than
/// [`STALL_TOLERANCE_NS`] is only noted, with the run's timing facts.
pub fn assert_barrier(r: &RunReport) {
    match barrier(r) {
        Barrier::Held(_) => {}
        Barrier::BrokenAfterStall(ratio, late) => eprintln!(
            "note: the machine stalled {:.0} ms and the barrier broke (ratio {ratio:.3}) in \
             {}: not judged. {}",
            late as f64 * 1e-6,
            r.run.prefix,
            timing_summary(r)
        ),
        Barrier::Broken(ratio) => panic!(
            "constraint ratio {ratio} without a long stall: {}",
            timing_summary(r)
        ),
    }
}

/// Asserts that a launch exited 0 (else shows its stderr) and returns the report it wrote
/// in `dir`.
pub fn report_of_success(out: &Output, dir: &Path) -> RunReport {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    report(dir)
}

/// Writes configs/paper.toml followed by `extra` to `<dir>/<name>.toml`; returns its path.
pub fn paper_with(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{}\n{extra}", paper_toml())).unwrap();
    path
}

/// Pid of the launcher's child running task `name` (waits up to 20 s for it).
pub fn task_pid(launcher: u32, name: &str) -> i32 {
    let start = Instant::now();
    loop {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "task {name} did not start"
        );
        if let Some(&pid) = processes(Some(launcher), &format!("task --name {name} ")).first() {
            return pid;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Freezes the whole real-time graph of `launcher` (plant, sensor and every vessel's
/// observer and controller; the recorder keeps running) for `freeze`, `after` from now:
/// a machine that stops, as a VM's host preemption does.
pub fn freeze_graph(launcher: u32, vessels: usize, after: Duration, freeze: Duration) {
    let mut names = vec!["plant".to_string(), "sensor".to_string()];
    for i in 0..vessels {
        names.push(format!("observer.{i}"));
        names.push(format!("controller.{i}"));
    }
    let pids: Vec<i32> = names.iter().map(|n| task_pid(launcher, n)).collect();
    std::thread::sleep(after);
    for &p in &pids {
        signal(p, libc::SIGSTOP);
    }
    std::thread::sleep(freeze);
    for &p in &pids {
        signal(p, libc::SIGCONT);
    }
}

/// Sends `sig` to `pid` (errors ignored: the process may be gone).
pub fn signal(pid: i32, sig: i32) {
    // SAFETY: kill has no memory-safety preconditions.
    unsafe {
        libc::kill(pid, sig);
    }
}
