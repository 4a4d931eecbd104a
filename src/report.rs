//! The paper's run report, `<out>/report.json`, as one typed value: what `flotilla launch`
//! and `flotilla soak` write, and what `report.md`, the benchmarks and the tests read
//! ([`RunReport::read`]). A renamed or retyped field fails to compile or to parse, instead
//! of reading as 0. `docs/report-format.md` documents every field; a test checks the two
//! against each other.
//!
//! Keys are written in alphabetical order (the file is serialised through
//! `serde_json::Value`), absent values as `null`.

use std::path::Path;

use anyhow::{Context, Result};
use flotilla_runtime::launch::{Outage, ResourceCheck};
use flotilla_runtime::metrics::Percentiles;
use flotilla_runtime::rt::RtOutcome;
use flotilla_runtime::MissPolicy;
use flotilla_tasks::metrics::ControlMetrics;
use serde::{Deserialize, Serialize};

use crate::config::LockstepWake;

/// The version of the report's format (the placeholder the launcher reserves at the start
/// and the compact report after a failure carry the same).
pub const REPORT_VERSION: u32 = 1;

/// `<out>/report.json` of a launch or soak of the paper's graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// [`REPORT_VERSION`].
    pub version: u32,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// How the run ended: `completed`, `interrupted (SIGINT/SIGTERM)`, `failed: <reason>`,
    /// `constraint_violated` or `numeric_fault`.
    pub outcome: String,
    /// With a verdict outcome: what was found.
    pub verdict: Option<String>,
    /// One line per task that reported an error or wrote no result.
    pub errors: Vec<String>,
    /// Non-zero exits and signals seen while stopping the children.
    pub child_events_at_teardown: Vec<String>,
    /// Scenario 1..4.
    pub scenario: u8,
    /// `none`, `eq73`, `eq74` or `custom`.
    pub disturbance: String,
    /// Planned duration (s).
    pub duration_s: f64,
    /// From spawning the children to the end of the teardown (s).
    pub wall_time_s: f64,
    /// Duration of the final terminate (ms).
    pub teardown_ms: f64,
    /// The plant's time from T0 to the end of its loop (s).
    pub loop_s: Option<f64>,
    /// `duration_s / loop_s`.
    pub realtime_factor: Option<f64>,
    /// Wall time of the in-process oracle run (s).
    pub inprocess_wall_s: f64,
    /// The control step (ns).
    pub period_ns: u64,
    /// Processes of the graph.
    pub processes: usize,
    /// SHA-256 of the resolved configuration.
    pub config_hash: String,
    /// The build's identity (`None` when it could not be read).
    pub build_id: Option<String>,
    /// The run's iceoryx2 names.
    pub run: RunNames,
    /// One row per process, in start order.
    pub tasks: Vec<TaskReport>,
    /// Outages, in the order they were noticed.
    pub outages: Vec<Outage>,
    /// Sum of the tasks' deadline misses.
    pub deadline_misses_total: u64,
    /// Sum of the tasks' cycles.
    pub cycles_total: u64,
    /// Sensor-to-actuator latency (ns).
    pub latency_ns: Option<Pct>,
    /// Input publication to the plant's wake (ns).
    pub pickup_ns: Option<Pct>,
    /// Fail-safe engagements.
    pub failsafe_engagements: Option<u64>,
    /// Vessel-cycles under the fail-safe.
    pub failsafe_cycles: Option<u64>,
    /// max |z_j| / bound_j of the true pose (real time).
    pub true_constraint_ratio: Option<f64>,
    /// The same, over the vessel-cycles under the fail-safe.
    pub failsafe_constraint_ratio: Option<f64>,
    /// Commands the plant refused to apply.
    pub commands_refused: Option<u64>,
    /// New commands whose data was too old (real time).
    pub commands_from_stale_data: Option<u64>,
    /// Trajectory rows not written.
    pub dropped_trajectory_rows: Option<u64>,
    /// Fleet metrics of the graph run.
    pub metrics: Option<ControlMetrics>,
    /// Per-vessel metrics of the graph run.
    pub vessels: Option<Vec<ControlMetrics>>,
    /// Timing held against the observers' convergence.
    pub timing_vs_convergence: TimingVsConvergence,
    /// What the machine granted.
    pub machine: MachineReport,
    /// Lockstep: the wake-up kind; `None` in real time.
    pub lockstep_wake: Option<LockstepWake>,
    /// Real time: spawn to the last task ready (s).
    pub startup_s: Option<f64>,
    /// The run's determinism fingerprint; `None` when a task left no result.
    pub output_digest: Option<String>,
    /// The in-process oracle's fingerprint.
    pub inprocess_output_digest: String,
    /// `flotilla soak` only: its checks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soak: Option<SoakReport>,
}

/// The run's iceoryx2 prefix and root folder (both removed at teardown).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunNames {
    /// Service-name prefix.
    pub prefix: String,
    /// Root folder.
    pub root: String,
}

/// Percentiles of a histogram (ns, except `count`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pct {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest.
    pub max: u64,
    /// Mean.
    pub mean: u64,
    /// Values recorded.
    pub count: u64,
}

impl From<&Percentiles> for Pct {
    fn from(p: &Percentiles) -> Pct {
        Pct {
            p50: p.p50,
            p99: p.p99,
            p999: p.p999,
            max: p.max,
            mean: p.mean,
            count: p.count,
        }
    }
}

/// One process's row: its name and pid, and what its result said (`None`: it wrote none,
/// and the row says `"result": null`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskReport {
    /// Task name.
    pub name: String,
    /// Process id.
    pub pid: u32,
    /// The task's figures, when it wrote a result.
    #[serde(flatten)]
    pub run: Option<TaskRun>,
    /// `null` when the task wrote no result (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result: Option<serde_json::Value>,
}

/// What a task's result says, in its report row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRun {
    /// The CPU it asked for.
    pub cpu: Option<usize>,
    /// `SCHED_FIFO` or `SCHED_OTHER` (obtained).
    pub policy: String,
    /// SCHED_FIFO priority asked for.
    pub priority: Option<i32>,
    /// Deadline-miss policy.
    pub miss_policy: MissPolicy,
    /// Period (ns).
    pub period_ns: u64,
    /// Release offset from T0 (ns).
    pub phase_ns: u64,
    /// Completed cycles.
    pub cycles: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Releases skipped.
    pub skipped: u64,
    /// Cycles on an unchanged input.
    pub stale_inputs: u64,
    /// Wake - release (ns).
    pub jitter_ns: Pct,
    /// End - wake (ns).
    pub exec_ns: Pct,
    /// End - release (ns).
    pub response_ns: Pct,
    /// The runtime's share of exec (ns); `None` if undecodable.
    pub overhead_ns: Option<Pct>,
    /// Input samples overwritten unseen.
    pub lost_inputs: u64,
    /// Real time: when it was ready (s from T0).
    pub ready_s: Option<f64>,
    /// Restarts by the launcher.
    pub restarts: u32,
    /// This result is a resumed replacement's.
    pub resumed: bool,
    /// Numeric faults, `(t_s, description)`.
    pub faults: Vec<(f64, String)>,
    /// It ran to the end.
    pub completed: bool,
    /// Why it stopped early.
    pub error: Option<String>,
    /// What its real-time setup obtained.
    pub rt: RtOutcome,
}

/// Timing against the observers' convergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingVsConvergence {
    /// Fleet metrics of the in-process oracle.
    pub inprocess: ControlMetrics,
    /// Fleet metrics of the graph run.
    pub graph: Option<ControlMetrics>,
    /// max(HGO, DO convergence) of the graph run, or the duration.
    pub observers_converged_by_s: f64,
    /// Misses in the timeline buckets before that time.
    pub deadline_misses_before_convergence: u64,
    /// The worst release jitter in those buckets (ns).
    pub worst_jitter_before_convergence_ns: u64,
}

/// What the machine is and granted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MachineReport {
    /// `uname -r`.
    pub kernel: String,
    /// CPUs online.
    pub cpus: usize,
    /// The clock source.
    pub clocksource: String,
    /// A PREEMPT_RT kernel.
    pub preempt_rt: bool,
    /// The launcher holds a `/dev/cpu_dma_latency` = 0 request.
    pub cpu_dma_latency_granted: bool,
    /// Every task that asked for SCHED_FIFO got it.
    pub sched_fifo_granted: bool,
    /// Every task that asked for a CPU got it.
    pub affinity_granted: bool,
    /// Every task that asked for mlockall got it.
    pub mlockall_granted: bool,
    /// The tasks' real-time warnings, `<task>: <warning>`.
    pub warnings: Vec<String>,
}

/// `flotilla soak`'s section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakReport {
    /// The soak's duration (s).
    pub duration_s: f64,
    /// Each check and its figures.
    pub checks: Vec<SoakCheck>,
    /// Every resource check.
    pub resources: Vec<ResourceCheck>,
    /// Per task: first against last resource check.
    pub growth: Vec<Growth>,
    /// Misses per million cycles (`None`: no cycles).
    pub misses_per_million: Option<f64>,
    /// Samples lost by the non-drain tasks.
    pub lost_inputs: u64,
}

/// One soak check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakCheck {
    /// What is checked.
    pub name: String,
    /// Whether it held.
    pub pass: bool,
    /// The figures.
    pub detail: String,
}

/// One task's resources, first against last check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Growth {
    /// Task name.
    pub task: String,
    /// Resident KiB at the first check.
    pub rss_kib_first: u64,
    /// Resident KiB at the last check.
    pub rss_kib_last: u64,
    /// Last - first (KiB).
    pub rss_growth_kib: i64,
    /// The same per hour.
    pub rss_growth_kib_per_hour: f64,
    /// Open descriptors at the first check.
    pub fds_first: u64,
    /// Open descriptors at the last check.
    pub fds_last: u64,
}

impl RunReport {
    /// Reads `<dir>/report.json`; refuses another format version.
    pub fn read(dir: &Path) -> Result<RunReport> {
        let path = dir.join(flotilla_runtime::launch::REPORT_FILE);
        let bytes =
            std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let r: RunReport = serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a run report", path.display()))?;
        anyhow::ensure!(
            r.version == REPORT_VERSION,
            "{}: `version` = {} but this build reads version {REPORT_VERSION}",
            path.display(),
            r.version
        );
        Ok(r)
    }

    /// The report as JSON with its keys in alphabetical order.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a report serialises")
    }

    /// The row of task `name`.
    pub fn task(&self, name: &str) -> Option<&TaskReport> {
        self.tasks.iter().find(|t| t.name == name)
    }

    /// Whether every soak check passed (`None` for a launch).
    pub fn soak_passed(&self) -> Option<bool> {
        self.soak.as_ref().map(|s| s.checks.iter().all(|c| c.pass))
    }
}

/// `<out>/summary.json` of `flotilla sim`: the in-process run's outcome and metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `completed`, `constraint_violated` or `numeric_fault`.
    pub outcome: String,
    /// With a verdict outcome: what was found.
    pub verdict: Option<String>,
    /// Always `in-process`.
    pub executor: String,
    /// Scenario 1..4.
    pub scenario: u8,
    /// `none`, `eq73`, `eq74` or `custom`.
    pub disturbance: String,
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Control step h (s).
    pub step_s: f64,
    /// Steps run.
    pub steps: u64,
    /// Fleet size.
    pub vessels_n: usize,
    /// Wall time of the executor's loop (s).
    pub wall_time_s: f64,
    /// SHA-256 of the resolved configuration.
    pub config_hash: String,
    /// The run's determinism fingerprint.
    pub output_digest: String,
    /// Fleet metrics.
    pub metrics: ControlMetrics,
    /// Per-vessel metrics.
    pub vessels: Vec<ControlMetrics>,
}

impl Summary {
    /// Reads `<dir>/summary.json`.
    pub fn read(dir: &Path) -> Result<Summary> {
        let path = dir.join("summary.json");
        let bytes =
            std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a run summary", path.display()))
    }

    /// The summary as JSON with its keys in alphabetical order.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a summary serialises")
    }
}
