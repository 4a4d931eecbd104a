//! Driving the real `flotilla launch` binary as a subprocess for the graph benchmarks
//! (`graph`, `throughput`, `scale`): writing a configuration, running the launcher, measuring
//! the CPU time of its children, reading `report.json` and the per-task results, checking
//! for leftovers, and watching the machine for other real-time processes meanwhile.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use flotilla::config::Config;
use flotilla::harness::{LaunchChild, Streams};
use flotilla::report::RunReport;
use flotilla_runtime::metrics::TaskMetricsWire;
use flotilla_runtime::procfs;
use flotilla_runtime::{LatencyRecorder, Percentiles, RunId, TaskMetrics};
use serde::Serialize;
use serde_json::{json, Value};

/// The `flotilla` executable: `$FLOTILLA_BIN`, else next to this executable (or one folder
/// up, for a test binary in `deps/`).
pub fn flotilla_exe() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("FLOTILLA_BIN") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        bail!("FLOTILLA_BIN={} is not a file", p.display());
    }
    let me = std::env::current_exe().context("cannot find this executable")?;
    let dir = me.parent().context("executable without a folder")?;
    for d in [Some(dir), dir.parent()].into_iter().flatten() {
        let p = d.join("flotilla");
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "no `flotilla` executable next to {} (looked in {} and its parent); build it with \
         `cargo build --release -p flotilla` (or `cargo build --release --workspace`), or set \
         FLOTILLA_BIN to its path",
        me.display(),
        dir.display()
    )
}

/// Staggers observers over [200, 450) us and controllers over [450, 950) us of the 1 ms
/// period: the configured stagger (40 and 60 us in the paper) unless N vessels would not fit,
/// then 250/N and 500/N us. Returns (observer stagger, controller stagger).
pub fn fit_staggers(cfg: &mut Config) -> (f64, f64) {
    let n = cfg.vessels.len().max(1) as f64;
    let period_us = cfg.step * 1e6;
    let t = &mut cfg.graph.tasks;
    let obs_room = (0.45 * period_us - t.observer.phase_us).max(0.0);
    let ctl_room = (0.95 * period_us - t.controller.phase_us).max(0.0);
    t.observer.stagger_us = t.observer.stagger_us.min(obs_room / n);
    t.controller.stagger_us = t.controller.stagger_us.min(ctl_room / n);
    (t.observer.stagger_us, t.controller.stagger_us)
}

/// Writes `cfg` as TOML to `path` and checks that it loads back (validated) unchanged.
pub fn write_config(cfg: &Config, path: &Path) -> Result<()> {
    let text = toml::to_string(cfg).context("configuration to TOML")?;
    std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    let back = Config::load(path).with_context(|| format!("re-reading {}", path.display()))?;
    if back != *cfg {
        bail!(
            "{} does not read back as the configuration written",
            path.display()
        );
    }
    Ok(())
}

/// A folder of the bench's own, removed on drop unless kept.
pub struct WorkDir {
    /// The folder.
    pub path: PathBuf,
    /// Keep it (`--keep`).
    pub keep: bool,
}

impl WorkDir {
    /// `<tmp>/flotilla-bench-<name>-<pid>`, created empty.
    pub fn new(name: &str, keep: bool) -> Result<WorkDir> {
        let path =
            std::env::temp_dir().join(format!("flotilla-bench-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(WorkDir { path, keep })
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Ticks per second of /proc's times.
fn clk_tck() -> f64 {
    // SAFETY: sysconf has no memory-safety preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// CPU time of the launcher and of its reaped children (its tasks), from /proc/<pid>/stat,
/// and the launcher's whole rusage from wait4. The totals are the scheduler's runtime; the
/// split into user and system time is sampled at the tick on kernels with tick-based CPU
/// accounting and is then not reliable for tasks that wake every millisecond.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct CpuUse {
    /// cutime of the launcher at the last read before it exited: the tasks' user time, s.
    pub tasks_user_s: f64,
    /// cstime likewise: the tasks' system time, s.
    pub tasks_sys_s: f64,
    /// The launcher's own utime + stime at the last read, s.
    pub launcher_s: f64,
    /// wait4's rusage of the launcher (itself plus every reaped descendant), user + sys, s.
    pub rusage_total_s: f64,
    /// Reads of /proc/<launcher>/stat.
    pub reads: u64,
}

impl CpuUse {
    /// The tasks' user + system time, s.
    pub fn tasks_s(&self) -> f64 {
        self.tasks_user_s + self.tasks_sys_s
    }
}

/// One task's histograms, from `<out>/tasks/<name>.json`.
pub struct TaskData {
    /// Task name.
    pub name: String,
    /// Timing histograms and counters.
    pub metrics: TaskMetrics,
    /// The runtime's own cost per cycle (real time only).
    pub overhead: Option<LatencyRecorder>,
}

/// What one `flotilla launch` gave.
pub struct LaunchRun {
    /// The command line.
    pub command: String,
    /// Exit code (None: killed by a signal).
    pub exit_code: Option<i32>,
    /// Wall time of the launcher process, s.
    pub wall_s: f64,
    /// CPU time.
    pub cpu: CpuUse,
    /// report.json.
    pub report: RunReport,
    /// Per task, in the report's order.
    pub tasks: Vec<TaskData>,
    /// The plant's sensor-to-actuator latency and pickup histograms.
    pub latency: Option<LatencyRecorder>,
    /// Command published -> plant's next wake.
    pub pickup: Option<LatencyRecorder>,
    /// iceoryx2 files of the run left after the launcher exited.
    pub leftovers: Vec<String>,
    /// The launcher's stderr (progress lines dropped).
    pub stderr: String,
    /// The tasks' CPU over the middle of the run (when asked for).
    pub steady: SteadyCpu,
    /// The largest summed PSS of the launcher and its tasks seen while the run was due to
    /// run (from its first second to its scheduled end), when asked for.
    pub memory: Option<MemorySample>,
    /// The same over the whole launch, the tasks' teardown included.
    pub memory_peak: Option<MemorySample>,
}

/// The summed proportional set size of a run's processes at one moment.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MemorySample {
    /// Seconds after the launcher started.
    pub at_s: f64,
    /// The sum over the processes.
    pub sum: procfs::Pss,
    /// Processes summed (the launcher and its children).
    pub processes: usize,
    /// Per process: its task name (`launcher` for the launcher) and PSS.
    pub per_process: Vec<(String, procfs::Pss)>,
}

impl MemorySample {
    /// The launcher `pid` and its children now.
    pub fn take(pid: u32, at_s: f64) -> MemorySample {
        let mut m = MemorySample {
            at_s,
            ..MemorySample::default()
        };
        let mut add = |name: String, p: procfs::Pss| {
            m.sum += p;
            m.processes += 1;
            m.per_process.push((name, p));
        };
        if let Some(p) = procfs::pss(pid) {
            add("launcher".into(), p);
        }
        for (child, info) in scan_procs() {
            if info.ppid != pid {
                continue;
            }
            let name = procfs::args(child)
                .and_then(|a| {
                    a.windows(2)
                        .find(|w| w[0] == "--name")
                        .map(|w| w[1].clone())
                })
                .unwrap_or(info.comm);
            if let Some(p) = procfs::pss(child) {
                add(name, p);
            }
        }
        m
    }
}

impl LaunchRun {
    /// `report.outcome`.
    pub fn outcome(&self) -> String {
        self.report.outcome.clone()
    }

    /// SCHED_FIFO, affinity and mlockall all granted to every task.
    pub fn rt_granted(&self) -> bool {
        let m = &self.report.machine;
        m.sched_fifo_granted && m.affinity_granted && m.mlockall_granted
    }

    /// One line of what the run's tasks were granted, from `report.machine`.
    pub fn describe_conditions(&self) -> String {
        let m = &self.report.machine;
        let g = |granted: bool| if granted { "granted" } else { "REFUSED" };
        let qos = if m.cpu_dma_latency_granted {
            ", cpu_dma_latency 0 held"
        } else {
            ", cpu_dma_latency REFUSED"
        };
        format!(
            "SCHED_FIFO {}, affinity {}, mlockall {} (all {} tasks){qos}; kernel {}, clocksource {}{}; outcome {}; {} warning(s)",
            g(m.sched_fifo_granted),
            g(m.affinity_granted),
            g(m.mlockall_granted),
            self.report.processes,
            m.kernel,
            m.clocksource,
            if m.preempt_rt { ", PREEMPT_RT" } else { "" },
            self.outcome(),
            m.warnings.len()
        )
    }

    /// Every task's jitter (lockstep: wait) histogram merged.
    pub fn pooled(&self) -> Result<TaskMetrics> {
        self.pooled_where(|_| true)
    }

    /// [`Self::pooled`] over the tasks whose name `keep` accepts.
    pub fn pooled_where(&self, keep: impl Fn(&str) -> bool) -> Result<TaskMetrics> {
        let mut all = TaskMetrics::new();
        for t in self.tasks.iter().filter(|t| keep(&t.name)) {
            all.merge(&t.metrics)?;
        }
        Ok(all)
    }

    /// Whether task `name` is on the real-time path: in the report's placement (drain
    /// tasks, the recorder, are not), or, without a placement, any task but the recorder.
    pub fn is_realtime_task(&self, name: &str) -> bool {
        match &self.report.placement {
            Some(p) => p.tasks.iter().any(|t| t.name == name),
            None => name != "recorder",
        }
    }

    /// The JSON summary of this run kept by the benchmarks.
    pub fn summary_json(&self) -> Value {
        json!({
            "command": self.command,
            "exit_code": self.exit_code,
            "wall_s": self.wall_s,
            "cpu": self.cpu,
            "outcome": self.outcome(),
            "run": self.report.run,
            "machine": self.report.machine,
            "processes": self.report.processes,
            "deadline_misses_total": self.report.deadline_misses_total,
            "cycles_total": self.report.cycles_total,
            "leftovers": self.leftovers,
            "steady_cpu_percent": self.steady,
            "launcher_stderr": self.stderr,
        })
    }
}

/// What to launch.
pub struct LaunchSpec<'a> {
    /// `--config`.
    pub config: &'a Path,
    /// `--duration` (s).
    pub duration: f64,
    /// `--out` (created by the launcher; removed first if present).
    pub out: &'a Path,
    /// `--mode lockstep`.
    pub lockstep: bool,
    /// Kill the launcher (SIGTERM, then SIGKILL) after this long.
    pub timeout: Duration,
    /// Measure the tasks' CPU between these two times after the start (the middle of the
    /// run), see [`SteadyCpu`].
    pub window: Option<(Duration, Duration)>,
    /// `--live ADDR`: serve the Foxglove live view.
    pub live: Option<String>,
    /// Sample the summed PSS of the launcher and its tasks every 0.5 s from the first
    /// second on, keeping the largest while the run is due to run ([`LaunchRun::memory`]:
    /// up to the start-up estimate [`startup_s`] plus the duration) and over the
    /// whole launch ([`LaunchRun::memory_peak`]).
    pub memory: bool,
}

/// The middle half of a real-time run of `processes` tasks lasting `duration` s, after the
/// launcher's start-up, estimated: the start gate opens once every task is ready (0.09 s
/// for 12 tasks here, taken as 0.1 s + 5 ms per task) and T0 follows 50 ms + 2 ms per
/// task later.
pub fn middle_window(processes: usize, duration: f64) -> (Duration, Duration) {
    let start = startup_s(processes);
    (
        Duration::from_secs_f64(start + 0.25 * duration),
        Duration::from_secs_f64(start + 0.75 * duration),
    )
}

/// The estimated time from the launcher's start to T0 for `processes` tasks (s), see
/// [`middle_window`].
pub fn startup_s(processes: usize) -> f64 {
    0.15 + 0.007 * processes as f64
}

/// Runs `flotilla launch` and reads what it wrote. Fails when the launcher wrote no
/// report; a launch that ended badly but wrote its report is returned (see `exit_code` and
/// `outcome()`).
pub fn launch(spec: &LaunchSpec) -> Result<LaunchRun> {
    let exe = flotilla_exe()?;
    let _ = std::fs::remove_dir_all(spec.out);
    let mut args: Vec<String> = vec![
        "launch".into(),
        "--config".into(),
        spec.config.display().to_string(),
        "--duration".into(),
        format!("{}", spec.duration),
        "--out".into(),
        spec.out.display().to_string(),
    ];
    if spec.lockstep {
        args.push("--mode".into());
        args.push("lockstep".into());
    }
    if let Some(a) = &spec.live {
        args.push("--live".into());
        args.push(a.clone());
    }
    let command = std::iter::once(exe.display().to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    let child = LaunchChild::start(&exe, &args, Streams::Capture)?;
    let tck = clk_tck();
    let mut cpu = CpuUse::default();
    let mut win0: Option<(Instant, BTreeMap<String, f64>)> = None;
    let mut steady = SteadyCpu::default();
    let mut memory: Option<MemorySample> = None;
    let mut memory_peak: Option<MemorySample> = None;
    let mut next_memory = Duration::from_secs(1);
    let ended = child.wait_polling(spec.timeout, |pid, waited| {
        if spec.memory && waited >= next_memory {
            next_memory = waited + Duration::from_millis(500);
            let m = MemorySample::take(pid, waited.as_secs_f64());
            let larger = |x: &Option<MemorySample>| {
                m.processes > 1 && x.as_ref().is_none_or(|x| m.sum.total_kib > x.sum.total_kib)
            };
            // The run's scheduled end: T0 after the start-up, then the duration.
            let due = startup_s(m.processes.saturating_sub(1)) + spec.duration;
            if waited.as_secs_f64() <= due && larger(&memory) {
                memory = Some(m.clone());
            }
            if larger(&memory_peak) {
                memory_peak = Some(m);
            }
        }
        // The launcher's times while it runs: once it is reaped its /proc entry is gone.
        if let Some(s) = procfs::stat(pid) {
            cpu.launcher_s = (s.utime + s.stime) as f64 / tck;
            cpu.tasks_user_s = s.cutime as f64 / tck;
            cpu.tasks_sys_s = s.cstime as f64 / tck;
            cpu.reads += 1;
        }
        if let Some((a, b)) = spec.window {
            if win0.is_none() && waited >= a {
                win0 = Some((Instant::now(), task_runtimes(pid)));
            } else if steady.window_s == 0.0 && waited >= b {
                if let Some((t0, r0)) = &win0 {
                    let r1 = task_runtimes(pid);
                    let dt = t0.elapsed().as_secs_f64();
                    steady.window_s = dt;
                    for (name, ms) in r1 {
                        if let Some(m0) = r0.get(&name) {
                            steady
                                .tasks
                                .insert(name, (ms - m0) * 1e-3 * 100.0 / dt.max(1e-9));
                        }
                    }
                }
            }
        }
    })?;
    let wall_s = ended.wall_s;
    cpu.rusage_total_s = ended.rusage_s;
    let exit_code = ended.status.code();
    let stderr: String = ended
        .stderr
        .lines()
        .filter(|l| !l.trim_start().starts_with("t = ") && !l.trim().is_empty())
        .collect::<Vec<_>>()
        .join("\n");
    let report = RunReport::read(spec.out).with_context(|| {
        format!(
            "{command} exited with {exit_code:?}; stderr: {}",
            stderr.replace('\n', " | ")
        )
    })?;
    let mut tasks = Vec::new();
    for t in &report.tasks {
        let name = t.name.clone();
        let path = spec.out.join("tasks").join(format!("{name}.json"));
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue; // the report says "no result" for it
        };
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let wire: TaskMetricsWire = serde_json::from_value(v["metrics"].clone()).with_context(|| {
            format!(
                "{}: `metrics` is not the runtime's TaskMetricsWire (is {} built from the same source as this bench? `cargo build --release --workspace`)",
                path.display(),
                exe.display()
            )
        })?;
        let metrics = TaskMetrics::from_wire(&wire)?;
        let overhead = v["overhead"]
            .as_str()
            .filter(|s| !s.is_empty())
            .map(LatencyRecorder::decode)
            .transpose()?;
        tasks.push(TaskData {
            name,
            metrics,
            overhead,
        });
    }
    // Sensor to actuator: the controllers' sample-to-publication latency (the plant
    // applies a command from its publication); pickup: the plant's.
    let (mut latency, mut pickup): (Option<LatencyRecorder>, Option<LatencyRecorder>) =
        (None, None);
    for entry in std::fs::read_dir(spec.out.join("tasks"))?.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_controller = name.starts_with("controller.");
        if !(is_controller || name == "plant.json") {
            continue;
        }
        let v: Value = serde_json::from_str(&std::fs::read_to_string(entry.path())?)?;
        let key = if is_controller { "latency" } else { "pickup" };
        let Some(h) = v[key].as_str().map(LatencyRecorder::decode).transpose()? else {
            continue;
        };
        let slot = if is_controller {
            &mut latency
        } else {
            &mut pickup
        };
        match slot {
            Some(acc) => acc.merge(&h)?,
            None => *slot = Some(h),
        }
    }
    let prefix = report.run.prefix.clone();
    let root = report.run.root.clone();
    let leftovers = if prefix.is_empty() {
        vec!["report.json has no run.prefix".to_owned()]
    } else {
        RunId::from_parts(prefix, root)
            .leftovers()
            .iter()
            .map(|p| p.display().to_string())
            .collect()
    };
    Ok(LaunchRun {
        command,
        exit_code,
        wall_s,
        cpu,
        report,
        tasks,
        latency,
        pickup,
        leftovers,
        stderr,
        steady,
        memory,
        memory_peak,
    })
}

/// A processes's scheduling facts from /proc.
struct ProcInfo {
    ppid: u32,
    comm: String,
    kthread: bool,
    /// 1 SCHED_FIFO, 2 SCHED_RR.
    policy: u32,
    rt_priority: u32,
}

fn scan_procs() -> BTreeMap<u32, ProcInfo> {
    let mut out = BTreeMap::new();
    for pid in procfs::pids() {
        let Some(s) = procfs::stat(pid) else {
            continue;
        };
        let f = &s.fields;
        let num = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
        out.insert(
            pid,
            ProcInfo {
                ppid: s.ppid,
                comm: s.comm.clone(),
                kthread: num(6) & 0x0020_0000 != 0,
                policy: num(38) as u32,
                rt_priority: num(37) as u32,
            },
        );
    }
    out
}

/// One look at the machine: foreign (not ours) user-space real-time processes.
#[derive(Debug, Clone)]
struct Sample {
    at: Instant,
    /// `comm:prio` of every foreign SCHED_FIFO/RR user process.
    foreign_rt: Vec<String>,
    load1: f64,
}

/// Samples the machine once a second from a background thread: which user-space SCHED_FIFO
/// or SCHED_RR processes exist that are not this process or its descendants (other people's
/// real-time jobs compete with the measurement), and the load average.
pub struct Watcher {
    stop: Arc<AtomicBool>,
    samples: Arc<Mutex<Vec<Sample>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

fn sample_now() -> Sample {
    let me = std::process::id();
    let procs = scan_procs();
    let ours = |mut pid: u32| {
        for _ in 0..64 {
            if pid == me {
                return true;
            }
            match procs.get(&pid) {
                Some(p) if p.ppid != 0 && p.ppid != pid => pid = p.ppid,
                _ => return false,
            }
        }
        false
    };
    let foreign_rt = procs
        .iter()
        .filter(|(pid, p)| {
            !p.kthread && (p.policy == 1 || p.policy == 2) && **pid != me && !ours(**pid)
        })
        .map(|(_, p)| format!("{}:{}", p.comm, p.rt_priority))
        .collect();
    Sample {
        at: Instant::now(),
        foreign_rt,
        load1: procfs::load1(),
    }
}

/// Foreign real-time activity over an interval.
#[derive(Debug, Clone, Serialize)]
pub struct Activity {
    /// Samples taken.
    pub samples: usize,
    /// Samples that saw at least one foreign real-time process.
    pub samples_with_foreign_rt: usize,
    /// Most foreign real-time processes seen at once.
    pub max_foreign_rt: usize,
    /// Their names (comm:priority), with the most processes of that name seen at once.
    pub foreign_rt: BTreeMap<String, usize>,
    /// 1-minute load average at the first and last sample.
    pub load1_first: f64,
    /// Likewise at the last.
    pub load1_last: f64,
}

impl Activity {
    /// `none seen in 20 samples` or `up to 12 at once, in 5 of 20 samples (5 x flotilla:77, ...)`
    /// (`comm:priority`, with the most of that name at once).
    pub fn describe(&self) -> String {
        let base = if self.samples_with_foreign_rt == 0 {
            format!("none seen in {} samples", self.samples)
        } else {
            let mut names: Vec<_> = self.foreign_rt.iter().collect();
            names.sort_by(|a, b| b.1.cmp(a.1));
            let shown: Vec<String> = names
                .iter()
                .take(4)
                .map(|(n, c)| format!("{c} x {n}"))
                .collect();
            format!(
                "up to {} at once, in {} of {} samples ({}{})",
                self.max_foreign_rt,
                self.samples_with_foreign_rt,
                self.samples,
                shown.join(", "),
                if names.len() > 4 { ", ..." } else { "" }
            )
        };
        format!(
            "{base}; load average {:.2} -> {:.2}",
            self.load1_first, self.load1_last
        )
    }
}

impl Watcher {
    /// Starts sampling now (first sample taken before returning).
    pub fn start() -> Watcher {
        let stop = Arc::new(AtomicBool::new(false));
        let samples = Arc::new(Mutex::new(vec![sample_now()]));
        let (s2, v2) = (stop.clone(), samples.clone());
        let handle = std::thread::Builder::new()
            .name("bench-watcher".into())
            .spawn(move || {
                while !s2.load(Ordering::Relaxed) {
                    for _ in 0..10 {
                        std::thread::sleep(Duration::from_millis(100));
                        if s2.load(Ordering::Relaxed) {
                            return;
                        }
                    }
                    let s = sample_now();
                    if let Ok(mut v) = v2.lock() {
                        v.push(s);
                    }
                }
            })
            .ok();
        Watcher {
            stop,
            samples,
            handle,
        }
    }

    /// Takes one more sample now (e.g. at the end of a run).
    pub fn sample(&self) {
        let s = sample_now();
        if let Ok(mut v) = self.samples.lock() {
            v.push(s);
        }
    }

    /// What was seen between `from` and `to`.
    pub fn between(&self, from: Instant, to: Instant) -> Activity {
        let v = self.samples.lock().map(|v| v.clone()).unwrap_or_default();
        let inside: Vec<&Sample> = v.iter().filter(|s| s.at >= from && s.at <= to).collect();
        let mut foreign: BTreeMap<String, usize> = BTreeMap::new();
        for s in &inside {
            let mut here: BTreeMap<&str, usize> = BTreeMap::new();
            for n in &s.foreign_rt {
                *here.entry(n.as_str()).or_insert(0) += 1;
            }
            for (n, c) in here {
                let e = foreign.entry(n.to_owned()).or_insert(0);
                *e = (*e).max(c);
            }
        }
        Activity {
            samples: inside.len(),
            samples_with_foreign_rt: inside.iter().filter(|s| !s.foreign_rt.is_empty()).count(),
            max_foreign_rt: inside.iter().map(|s| s.foreign_rt.len()).max().unwrap_or(0),
            foreign_rt: foreign,
            load1_first: inside.first().map_or(f64::NAN, |s| s.load1),
            load1_last: inside.last().map_or(f64::NAN, |s| s.load1),
        }
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The scheduler's runtime (ms, `se.sum_exec_runtime` of /proc/<pid>/sched, kernels with
/// CONFIG_SCHED_DEBUG) of every child of `parent` that runs `flotilla task --name X`, by
/// task name; empty when /proc/<pid>/sched is not there.
fn task_runtimes(parent: u32) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for (pid, p) in scan_procs() {
        if p.ppid != parent {
            continue;
        }
        let Some(args) = procfs::args(pid) else {
            continue;
        };
        let Some(name) = args.windows(2).find(|w| w[0] == "--name").map(|w| &w[1]) else {
            continue;
        };
        let Ok(sched) = std::fs::read_to_string(format!("/proc/{pid}/sched")) else {
            continue;
        };
        if let Some(ms) = sched
            .lines()
            .find(|l| l.starts_with("se.sum_exec_runtime"))
            .and_then(|l| l.split(':').nth(1))
            .and_then(|v| v.trim().parse::<f64>().ok())
        {
            out.insert(name.to_owned(), ms);
        }
    }
    out
}

/// Each task's CPU share (% of one cpu) over a window in the middle of the run, from the
/// scheduler's runtime at the window's two ends.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SteadyCpu {
    /// Window length, s.
    pub window_s: f64,
    /// Task name -> % of one cpu.
    pub tasks: BTreeMap<String, f64>,
}

impl SteadyCpu {
    /// Sum per pinned cpu (task -> cpu from report.json's `tasks[].cpu`), % of that cpu.
    pub fn per_cpu(&self, report: &RunReport) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        for (name, pct) in &self.tasks {
            let cpu = report
                .task(name)
                .and_then(|t| t.run.as_ref())
                .and_then(|t| t.cpu)
                .map_or("unpinned".to_owned(), |c| format!("cpu{c}"));
            *out.entry(cpu).or_insert(0.0) += pct;
        }
        out
    }

    /// `cpu0 12 %, cpu1 97 % (middle 7.5 s, 12 tasks)` or `not measured`.
    pub fn describe(&self, report: &RunReport) -> String {
        if self.tasks.is_empty() {
            return "not measured (no /proc/<pid>/sched)".into();
        }
        let per: Vec<String> = self
            .per_cpu(report)
            .iter()
            .map(|(c, p)| format!("{c} {p:.0} %"))
            .collect();
        format!(
            "{} (middle {:.1} s, {} tasks)",
            per.join(", "),
            self.window_s,
            self.tasks.len()
        )
    }
}

/// This process's reaped children's CPU (user + system) so far, s.
pub fn children_cpu_s() -> f64 {
    // SAFETY: an all-zero rusage is valid; getrusage only writes it.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointer to a rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

/// ns -> us with one decimal, `-` for none.
pub fn us1(ns: Option<u64>) -> String {
    ns.map_or_else(|| "-".into(), |v| format!("{:.1}", v as f64 / 1e3))
}

/// Percentiles in us for JSON.
pub fn pct_us_json(p: &Percentiles) -> Value {
    let us = |v: u64| v as f64 / 1000.0;
    json!({
        "count": p.count, "p50": us(p.p50), "p99": us(p.p99), "p999": us(p.p999),
        "max": us(p.max), "mean": us(p.mean),
    })
}

/// Iterates the recorded values of an hdrhistogram (ns) into whole-microsecond buckets
/// (truncated, as cyclictest records), at each hdr bucket's median equivalent value.
pub fn hdr_to_us_buckets(h: &hdrhistogram::Histogram<u64>, len: usize) -> crate::stats::UsBuckets {
    let mut b = crate::stats::UsBuckets::new(len);
    for v in h.iter_recorded() {
        let ns = h.median_equivalent(v.value_iterated_to());
        let us = ns / 1000;
        let n = v.count_at_value();
        match b.counts.get_mut(us as usize) {
            Some(c) => *c += n,
            None => b.overflow += n,
        }
    }
    if !h.is_empty() {
        b.max_us = h.max() / 1000;
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staggers_fit_the_period() {
        for n in [1, 5, 10, 20, 50, 100] {
            let mut c = Config::paper().with_fleet(n);
            let (o, k) = fit_staggers(&mut c);
            let t = &c.graph.tasks;
            assert!(t.observer.phase_us + (n - 1) as f64 * o < 450.0, "n {n}");
            assert!(t.controller.phase_us + (n - 1) as f64 * k < 950.0, "n {n}");
            c.validate("x").unwrap();
            if n <= 5 {
                assert_eq!((o, k), (40.0, 60.0), "the paper's staggers kept");
            }
        }
    }

    #[test]
    fn config_round_trips_through_toml() {
        let mut c = Config::paper().with_fleet(20);
        fit_staggers(&mut c);
        c.duration = 1.5;
        let dir = WorkDir::new("unit-toml", false).unwrap();
        let p = dir.path.join("c.toml");
        write_config(&c, &p).unwrap();
        assert_eq!(Config::load(&p).unwrap().vessels.len(), 20);
    }

    #[test]
    fn us_buckets_from_hdr_truncate() {
        let mut h = flotilla_runtime::metrics::new_histogram();
        for ns in [999, 1_500, 20_700, 20_100, 3_000_000] {
            h.record(ns).unwrap();
        }
        let b = hdr_to_us_buckets(&h, 100);
        assert_eq!(b.counts[0], 1);
        assert_eq!(b.counts[1], 1);
        assert_eq!(b.counts[20], 2);
        assert_eq!(b.overflow, 1);
        assert_eq!(b.max_us, 3000);
    }

    #[test]
    fn the_watcher_does_not_count_this_process() {
        let w = Watcher::start();
        w.sample();
        let a = w.between(Instant::now() - Duration::from_secs(5), Instant::now());
        assert!(a.samples >= 2);
        assert!(!a.describe().is_empty());
    }
}
