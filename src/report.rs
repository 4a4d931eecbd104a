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
    /// What the recorder wrote to `record.mcap` (`None` without its result).
    pub record_mcap: Option<crate::record::McapWritten>,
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
    /// The measured timing against what the control tolerates ([`crate::budget`]);
    /// `None` with `budget.search = false` or without the plant's result.
    #[serde(default)]
    pub margins: Option<crate::budget::Margins>,
    /// The `vessels` deployment shape: per vessel, how stale the leader's broadcast was
    /// at its controller (absent in the paper's graph).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leader: Option<Vec<flotilla_tasks::shape::LeaderStaleness>>,
    /// Real time: the context of every deadline miss (`graph.miss_context`; absent when
    /// off and in lockstep).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misses: Option<flotilla_runtime::miss::MissReport>,
    /// Real time: the placement the tasks got (cpu, priority, estimated C) and the
    /// schedulability check (per-cpu utilization, bound, response-time analysis); absent
    /// in lockstep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placement: Option<flotilla_runtime::placement::Plan>,
    /// Lockstep: the cpus the launcher's threads (oracle run, timing-budget search, start
    /// gate, supervision) were kept on while the tasks ran, off the chain's cpu; absent
    /// when they were not moved (the chain not pinned, no other cpu, or real time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub launcher_cpus: Option<Vec<usize>>,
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
    /// CPU time of the task's process over its life (ns, the scheduler's count from
    /// `/proc/self/schedstat`); `null` where the kernel does not give it.
    #[serde(default)]
    pub cpu_ns: Option<u64>,
    /// Real time: the loop thread's CPU time from ready to the end of its loop (ns).
    #[serde(default)]
    pub loop_cpu_ns: Option<u64>,
    /// Real time: page faults the loop's thread took from ready to the end of its loop.
    #[serde(default)]
    pub loop_page_faults: Option<u64>,
    /// Real time, sampled cycles: the thread's CPU time per cycle, the kernel's sleep and
    /// wake-up paths included (ns); `None` when not sampled.
    #[serde(default)]
    pub cpu_cycle_ns: Option<Pct>,
    /// Sampled cycles that ran in one piece: CPU time minus the step's (ns).
    #[serde(default)]
    pub cpu_overhead_ns: Option<Pct>,
    /// Sampled cycles: time runnable but waiting for a cpu (ns).
    #[serde(default)]
    pub run_delay_ns: Option<Pct>,
    /// Cycles sampled for the three above.
    #[serde(default)]
    pub cpu_samples: u64,
    /// Of them, cycles taken off the cpu at least once between wake-up and end.
    #[serde(default)]
    pub cpu_preempted: u64,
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
    /// Each event of the graph run (fleet: steps, stalls, fail-safe episodes) with the
    /// timing from its start to the observers' re-convergence.
    #[serde(default)]
    pub events: Vec<EventTiming>,
}

/// One event of a launch, the observers' recovery after it, and the timing over it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventTiming {
    /// `disturbance_step`, `stall` or `failsafe`.
    pub kind: flotilla_tasks::convergence::EventKind,
    /// When it began (s since T0).
    pub start_s: f64,
    /// When it ended (s since T0).
    pub end_s: f64,
    /// DO re-convergence after the end (s; `None`: not before the end of the run).
    pub do_reconverged_s: Option<f64>,
    /// HGO re-convergence after the end (s).
    pub hgo_reconverged_s: Option<f64>,
    /// end_s + the later of the two, or `None` if either never re-converged.
    pub reconverged_by_s: Option<f64>,
    /// Misses of all tasks in the timeline buckets from the event's start to
    /// `reconverged_by_s` (to the end of the run without one).
    pub deadline_misses: u64,
    /// The worst release jitter in those buckets (ns).
    pub worst_jitter_ns: u64,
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
    /// The preflight of the machine at the launch (`flotilla doctor`'s checks: name,
    /// value, verdict, advice).
    #[serde(default)]
    pub preflight: Vec<flotilla_runtime::doctor::Check>,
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

/// The most a report or summary may hold (a soak of a day keeps a resource check a
/// minute: well below this).
const MAX_REPORT_BYTES: u64 = 64 << 20;

/// A report file's bytes, refusing a larger one than [`MAX_REPORT_BYTES`] (the runtime's
/// bounded reader, as for configurations and task results).
fn read(path: &Path) -> Result<Vec<u8>> {
    flotilla_runtime::app::read_at_most(path, MAX_REPORT_BYTES)
        .with_context(|| format!("cannot read {}", path.display()))
}

impl RunReport {
    /// Reads `<dir>/report.json`; refuses another format version.
    pub fn read(dir: &Path) -> Result<RunReport> {
        let path = dir.join(flotilla_runtime::launch::REPORT_FILE);
        let bytes = read(&path)?;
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
    /// The `vessels` deployment shape: per vessel, how stale the leader's broadcast was
    /// at its controller (absent in the paper's graph).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leader: Option<Vec<flotilla_tasks::shape::LeaderStaleness>>,
}

impl Summary {
    /// Reads `<dir>/summary.json`.
    pub fn read(dir: &Path) -> Result<Summary> {
        let path = dir.join("summary.json");
        let bytes = read(&path)?;
        serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a run summary", path.display()))
    }

    /// The summary as JSON with its keys in alphabetical order.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a summary serialises")
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    fn metrics() -> ControlMetrics {
        let xyz = flotilla_tasks::metrics::Xyz {
            x: 1.0,
            y: 2.0,
            psi: 3.0,
        };
        ControlMetrics {
            ise: xyz,
            iae: xyz,
            itae: xyz,
            overshoot: xyz,
            settling_time_s: Some(1.0),
            constraint_ratio: 0.5,
            hgo_convergence_s: Some(1.0),
            do_convergence_s: Some(1.0),
            true_constraint_ratio: 0.5,
            convergence: convergence(),
            t_ix_s: Some(1.0),
            invalid_samples: 0,
            nonfinite_state_samples: 0,
            saturated_s: flotilla_tasks::metrics::Uvr {
                u: 0.1,
                v: 0.2,
                r: 0.0,
            },
        }
    }

    /// Convergence figures with every optional part present.
    fn convergence() -> flotilla_tasks::convergence::ConvergenceMetrics {
        use flotilla_tasks::convergence::{ConvergenceEvent, EventKind, Uvr};
        let uvr = Uvr::new([Some(1.0), Some(2.0), Some(3.0)]);
        flotilla_tasks::convergence::ConvergenceMetrics {
            do_last_entry_s: Some(1.0),
            hgo_last_entry_s: Some(1.0),
            do_convergence_axis_s: uvr,
            hgo_convergence_axis_s: uvr,
            do_in_band_fraction: Some(0.9),
            hgo_in_band_fraction: Some(0.9),
            t_ix_axis_s: uvr,
            t_ix_k2_over_sigma: uvr,
            events: vec![ConvergenceEvent {
                kind: EventKind::Stall,
                start_s: 1.0,
                end_s: 1.2,
                do_reconverged_s: Some(0.1),
                hgo_reconverged_s: Some(0.1),
            }],
            events_dropped: 0,
        }
    }

    /// A report with every optional part present.
    fn full() -> RunReport {
        let pct = Pct {
            p50: 1,
            p99: 2,
            p999: 3,
            max: 4,
            mean: 1,
            count: 5,
        };
        RunReport {
            version: REPORT_VERSION,
            mode: "realtime".into(),
            outcome: "completed".into(),
            verdict: Some("v".into()),
            errors: vec!["e".into()],
            child_events_at_teardown: vec![],
            scenario: 4,
            disturbance: "eq73".into(),
            duration_s: 2.0,
            wall_time_s: 3.0,
            teardown_ms: 0.1,
            loop_s: Some(2.0),
            realtime_factor: Some(1.0),
            inprocess_wall_s: 0.01,
            period_ns: 1_000_000,
            processes: 13,
            config_hash: "h".into(),
            build_id: Some("b".into()),
            run: RunNames {
                prefix: "p".into(),
                root: "/r".into(),
            },
            tasks: vec![TaskReport {
                name: "plant".into(),
                pid: 1,
                run: Some(TaskRun {
                    cpu: Some(1),
                    policy: "SCHED_FIFO".into(),
                    priority: Some(80),
                    miss_policy: MissPolicy::default(),
                    period_ns: 1,
                    phase_ns: 0,
                    cycles: 1,
                    deadline_misses: 0,
                    skipped: 0,
                    stale_inputs: 0,
                    jitter_ns: pct,
                    exec_ns: pct,
                    response_ns: pct,
                    overhead_ns: Some(pct),
                    lost_inputs: 0,
                    cpu_ns: Some(1),
                    loop_cpu_ns: Some(1),
                    loop_page_faults: Some(1),
                    cpu_cycle_ns: Some(pct),
                    cpu_overhead_ns: Some(pct),
                    run_delay_ns: Some(pct),
                    cpu_samples: 1,
                    cpu_preempted: 0,
                    ready_s: Some(-0.1),
                    restarts: 0,
                    resumed: false,
                    faults: vec![(1.0, "f".into())],
                    completed: true,
                    error: None,
                    rt: RtOutcome::default(),
                }),
                result: None,
            }],
            outages: vec![Outage {
                task: "sensor".into(),
                cause: "c".into(),
                noticed_s: 1.0,
                died: false,
                restarted_s: None,
                recovered_s: Some(1.5),
            }],
            deadline_misses_total: 0,
            cycles_total: 1,
            latency_ns: Some(pct),
            pickup_ns: Some(pct),
            failsafe_engagements: Some(0),
            failsafe_cycles: Some(0),
            true_constraint_ratio: Some(0.5),
            failsafe_constraint_ratio: Some(0.0),
            commands_refused: Some(0),
            commands_from_stale_data: Some(0),
            dropped_trajectory_rows: Some(0),
            record_mcap: Some(crate::record::McapWritten {
                messages: 1,
                errors: 0,
                error: Some("x".into()),
            }),
            metrics: Some(metrics()),
            vessels: Some(vec![metrics()]),
            timing_vs_convergence: TimingVsConvergence {
                inprocess: metrics(),
                graph: Some(metrics()),
                observers_converged_by_s: 1.0,
                deadline_misses_before_convergence: 0,
                worst_jitter_before_convergence_ns: 0,
                events: vec![EventTiming {
                    kind: flotilla_tasks::convergence::EventKind::Stall,
                    start_s: 1.0,
                    end_s: 1.2,
                    do_reconverged_s: Some(0.1),
                    hgo_reconverged_s: Some(0.05),
                    reconverged_by_s: Some(1.3),
                    deadline_misses: 3,
                    worst_jitter_ns: 200_000_000,
                }],
            },
            machine: MachineReport {
                kernel: "k".into(),
                cpus: 2,
                clocksource: "tsc".into(),
                preempt_rt: false,
                cpu_dma_latency_granted: true,
                sched_fifo_granted: true,
                affinity_granted: true,
                mlockall_granted: true,
                preflight: vec![flotilla_runtime::doctor::Check {
                    name: "preemption".into(),
                    value: "PREEMPT_DYNAMIC (voluntary), not PREEMPT_RT".into(),
                    verdict: flotilla_runtime::doctor::Verdict::Warn,
                    advice: "a PREEMPT_RT kernel bounds the worst-case wake-up latency".into(),
                }],
                warnings: vec![],
            },
            lockstep_wake: Some(LockstepWake::Futex),
            startup_s: Some(0.1),
            output_digest: Some("d".into()),
            inprocess_output_digest: "d".into(),
            soak: Some(SoakReport {
                duration_s: 2.0,
                checks: vec![SoakCheck {
                    name: "n".into(),
                    pass: true,
                    detail: "d".into(),
                }],
                resources: vec![ResourceCheck {
                    t_s: 1.0,
                    tasks: vec![("plant".into(), Some((1, 2)))],
                }],
                growth: vec![Growth {
                    task: "plant".into(),
                    rss_kib_first: 1,
                    rss_kib_last: 1,
                    rss_growth_kib: 0,
                    rss_growth_kib_per_hour: 0.0,
                    fds_first: 1,
                    fds_last: 1,
                }],
                misses_per_million: Some(0.0),
                lost_inputs: 0,
            }),
            margins: Some(margins()),
            leader: Some(vec![flotilla_tasks::shape::LeaderStaleness {
                between: flotilla_tasks::shape::Between::Extrapolate,
                updates: 40,
                stale_cycles: 1960,
                longest_stale_cycles: 49,
                lost: 0,
                no_leader_cycles: 0,
                age_max_s: 0.049,
                age_mean_s: 0.0245,
            }]),
            misses: Some(misses()),
            placement: Some(placement()),
            launcher_cpus: Some(vec![1]),
        }
    }

    fn placement() -> flotilla_runtime::placement::Plan {
        use flotilla_runtime::placement::{CpuLoad, PlacedTask, Plan, Schedulability, Verdict};
        Plan {
            tasks: vec![PlacedTask {
                name: "sensor".into(),
                cpu: Some(0),
                priority: Some(79),
                cpu_auto: true,
                priority_auto: true,
                c_ns: 25_000,
                c_from: "calibration".into(),
                period_ns: 1_000_000,
                deadline_ns: 1_000_000,
                response_ns: Some(50_000),
            }],
            cpus: vec![CpuLoad {
                cpu: 0,
                tasks: 2,
                utilization: 0.05,
                bound: 0.83,
                capacity: 0.95,
                schedulable: true,
                worst: Some(("sensor".into(), Some(50_000), 1_000_000)),
            }],
            verdict: Verdict::Schedulable,
            check: Schedulability::Refuse,
            unpinned: vec!["x".into()],
            c_source: "c".into(),
        }
    }

    fn misses() -> flotilla_runtime::miss::MissReport {
        use flotilla_runtime::miss::{Cause, CauseCounts, IrqCount, MissContext, RanInstead};
        flotilla_runtime::miss::MissReport {
            sample_ms: 5.0,
            irq_ms: 1000.0,
            recorder_cpus: vec![2],
            trace: "sched_switch from ftrace instance i".into(),
            trace_available: true,
            lost_events: 0,
            rises: 1,
            windows: 1,
            saved_full: false,
            counted: 1,
            logged: 1,
            causes: CauseCounts {
                foreign_process: 1,
                ..Default::default()
            },
            misses: vec![MissContext {
                task: "sensor".into(),
                k: 7,
                release_s: 0.007,
                wake_ns: 900_000,
                response_ns: 1_200_000,
                lateness_ns: 200_000,
                cpu: Some(1),
                steal_ns: Some(0),
                irq_ns: Some(0),
                sample_span_ns: Some(5_000_000),
                softirqs: vec![IrqCount {
                    source: "TIMER".into(),
                    count: 2,
                }],
                irqs: vec![IrqCount {
                    source: "LOC (Local timer interrupts)".into(),
                    count: 5,
                }],
                irq_span_ns: Some(1_000_000_000),
                ran_instead: vec![RanInstead {
                    comm: "hog".into(),
                    pid: 9,
                    kind: "process".into(),
                    task: None,
                    ns: 900_000,
                }],
                cause: Cause::ForeignProcess,
            }],
            notes: vec!["n".into()],
        }
    }

    fn margins() -> crate::budget::Margins {
        let m = crate::budget::Margin {
            measured: 0.001,
            tolerated: 0.3,
            margin: 300.0,
            at_least: false,
        };
        crate::budget::Margins {
            tolerances: crate::budget::Tolerances {
                stall_onsets: vec![crate::budget::StallTolerance {
                    onset_s: 5.0,
                    tolerated_s: 0.3,
                    broke_at_s: Some(0.31),
                }],
                stall_s: 0.3,
                delay_s: 0.006,
                drop_prob: 0.4,
                runs: 40,
                search_cpu_s: 2.0,
                from_cache: false,
            },
            stall: m.clone(),
            lateness: m.clone(),
            misses: m,
            min_margin: 2.0,
        }
    }

    fn keys(v: &serde_json::Value, out: &mut BTreeSet<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    out.insert(k.clone());
                    keys(x, out);
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|x| keys(x, out)),
            _ => {}
        }
    }

    /// The backticked names of `text`, split at dots (`run.prefix` gives `run`, `prefix`).
    fn names(text: &str) -> BTreeSet<String> {
        text.split('`')
            .skip(1)
            .step_by(2)
            .flat_map(|t| t.trim_end_matches("[]").split('.'))
            .map(|s| s.trim_end_matches("[]").to_string())
            .filter(|s| {
                !s.is_empty()
                    && s.chars()
                        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            })
            .collect()
    }

    /// The part of `doc` from the heading `from` to the next heading of the same level.
    fn section<'a>(doc: &'a str, from: &str) -> &'a str {
        let a = doc
            .find(from)
            .unwrap_or_else(|| panic!("no section {from}"));
        let rest = &doc[a + from.len()..];
        let end = rest.find("\n### ").or_else(|| rest.find("\n## "));
        &rest[..end.unwrap_or(rest.len())]
    }

    #[test]
    fn a_full_report_reads_back_as_itself() {
        let r = full();
        let back: RunReport = serde_json::from_value(r.to_value()).unwrap();
        assert_eq!(back, r);
        // A task without a result is written as the format has it.
        let none = TaskReport {
            name: "x".into(),
            pid: 2,
            run: None,
            result: Some(serde_json::Value::Null),
        };
        let v = serde_json::to_value(&none).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"name": "x", "pid": 2, "result": null})
        );
        let back: TaskReport = serde_json::from_value(v).unwrap();
        assert!(back.run.is_none());
    }

    #[test]
    fn report_format_md_documents_every_field_and_no_other() {
        let doc = include_str!("../docs/report-format.md");
        let mut fields = BTreeSet::new();
        keys(&full().to_value(), &mut fields);
        // Every field of the report is named somewhere in the page.
        let documented = names(doc);
        let missing: Vec<_> = fields.difference(&documented).collect();
        assert!(
            missing.is_empty(),
            "report fields not in docs/report-format.md: {missing:?}"
        );
        // Every name in the first column of the report's own tables is a field.
        let mut listed = BTreeSet::new();
        for s in [
            "### report.json: top level",
            "### report.json: a task object",
            "### The soak section",
        ] {
            for line in section(doc, s).lines().filter(|l| l.starts_with("| `")) {
                let first = line.split('|').nth(1).unwrap_or("");
                listed.extend(names(first));
            }
        }
        assert!(listed.len() > 60, "the tables were read: {listed:?}");
        let unknown: Vec<_> = listed.difference(&fields).collect();
        assert!(
            unknown.is_empty(),
            "docs/report-format.md lists fields the report lacks: {unknown:?}"
        );
    }
}
