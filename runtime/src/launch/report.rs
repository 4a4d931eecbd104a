//! The launch report (`<out>/report.json`): how a run ended ([`Ending`], the
//! application's [`Verdict`]), one [`TaskRow`] per task, and the [`Report`] the launcher
//! writes from the tasks' results.

use serde::{Deserialize, Serialize};

use std::path::Path;

use crate::app::TaskResult;
use crate::exec::process::Mode;
use crate::graph::TaskSpec;
use crate::metrics::TaskMetrics;

use super::{LaunchError, REPORT_FILE, REPORT_VERSION};

/// How a run ended. Serialized as one string: `"completed"`, `"failed: <why>"`,
/// `"interrupted"`, `"constraint_violated"` or `"numeric_fault"`.
///
/// The last two are the application's verdict on a run whose tasks all completed
/// ([`App::judge`]): the runtime knows nothing of what the tasks control, so it never
/// decides them itself.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Ending {
    /// Every task ran to the end of the run and wrote its result.
    Completed,
    /// A task failed, or the run could not start or end properly.
    Failed(String),
    /// Ctrl-C or SIGTERM stopped the run.
    Interrupted,
    /// The tasks completed, but the application found a constraint of its loop broken
    /// (for the paper: the true error reached its barrier bound).
    ConstraintViolated,
    /// The tasks completed, but the application found its state non-finite (NaN or
    /// infinity).
    NumericFault,
}

impl Ending {
    /// Whether the run completed (and the application found nothing wrong in it).
    pub fn is_completed(&self) -> bool {
        *self == Ending::Completed
    }

    /// Whether the application's verdict failed a run whose tasks completed
    /// ([`Ending::ConstraintViolated`] or [`Ending::NumericFault`]).
    pub fn is_verdict(&self) -> bool {
        matches!(self, Ending::ConstraintViolated | Ending::NumericFault)
    }
}

/// The application's judgement of a run whose tasks completed ([`App::judge`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verdict {
    /// [`Ending::ConstraintViolated`] or [`Ending::NumericFault`] (any other value is
    /// ignored).
    pub ending: Ending,
    /// What was found, in one line (e.g. the figure and its limit).
    pub detail: String,
}

/// The application's judgement of one part of the controlled system, e.g. one vessel of
/// a fleet ([`App::judge_parts`]): across hosts a part whose tasks ran on a host that was
/// lost is reported lost, and the others are judged on their own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartVerdict {
    /// The part (e.g. `vessel 2`).
    pub name: String,
    /// The tasks that serve it only (a host that ran one of them and was lost loses the
    /// part).
    pub tasks: Vec<String>,
    /// The application's figure for it (the paper: the worst true max |z|/bound), if any.
    pub ratio: Option<f64>,
    /// Its constraint held.
    pub held: bool,
}

impl std::fmt::Display for Ending {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ending::Completed => f.write_str("completed"),
            Ending::Failed(why) => write!(f, "failed: {why}"),
            Ending::Interrupted => f.write_str("interrupted"),
            Ending::ConstraintViolated => f.write_str("constraint_violated"),
            Ending::NumericFault => f.write_str("numeric_fault"),
        }
    }
}

impl From<Ending> for String {
    fn from(e: Ending) -> String {
        e.to_string()
    }
}

impl TryFrom<String> for Ending {
    type Error = String;
    fn try_from(s: String) -> Result<Ending, String> {
        match s.as_str() {
            "completed" => Ok(Ending::Completed),
            "interrupted" => Ok(Ending::Interrupted),
            "constraint_violated" => Ok(Ending::ConstraintViolated),
            "numeric_fault" => Ok(Ending::NumericFault),
            _ => match s.strip_prefix("failed: ") {
                Some(why) => Ok(Ending::Failed(why.to_string())),
                None => Err(format!(
                    "outcome {s:?} is none of \"completed\", \"failed: ...\", \"interrupted\", \"constraint_violated\", \"numeric_fault\""
                )),
            },
        }
    }
}

fn local_host() -> String {
    crate::graph::LOCAL_HOST.to_owned()
}

/// Release jitter of a task (ns): in real time the wake-up's lateness after the planned
/// release; in lockstep the wait for inputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Jitter {
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest.
    pub max_ns: u64,
}

/// One task's row of the [`Report`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRow {
    /// Task name.
    pub name: String,
    /// Task type.
    pub kind: String,
    /// The host it ran on (`local` on one machine).
    #[serde(default = "local_host")]
    pub host: String,
    /// Its own period (ns).
    pub period_ns: u64,
    /// Its release offset (ns).
    pub phase_ns: u64,
    /// Cycles run (0 when the task wrote no result).
    pub cycles: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Releases skipped by the miss policy.
    pub skipped: u64,
    /// Steps on an input that was not new.
    pub stale_inputs: u64,
    /// Outputs published.
    pub published: u64,
    /// Release jitter.
    pub jitter: Jitter,
    /// The digest of its published outputs (16 hex digits), if it wrote a result.
    pub digest: Option<String>,
    /// It ran to the end of the run.
    pub completed: bool,
    /// Why it did not, if known.
    pub error: Option<String>,
    /// What the task reported about itself ([`crate::task::Task::report`]).
    pub extras: Option<serde_json::Value>,
}

/// What a launch did: `<out>/report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// [`REPORT_VERSION`].
    pub version: u32,
    /// How the graph was stepped.
    pub mode: Mode,
    /// How the run ended.
    pub outcome: Ending,
    /// What the application's verdict found, when it failed a completed run
    /// ([`Ending::ConstraintViolated`], [`Ending::NumericFault`]).
    #[serde(default)]
    pub verdict: Option<String>,
    /// The run's planned length (s).
    pub duration_s: f64,
    /// Wall-clock time of the launch, from the first spawn to the last child reaped (s).
    pub wall_s: f64,
    /// Real time: from spawning the tasks until the last was ready (s).
    pub startup_s: Option<f64>,
    /// The run's determinism fingerprint: [`combine`] of the task digests in graph order;
    /// `None` when a task wrote no result.
    pub output_digest: Option<String>,
    /// The run's iceoryx2 prefix (its shared memory is gone when the report is written).
    pub prefix: String,
    /// One row per task, in graph order.
    pub tasks: Vec<TaskRow>,
    /// Real time: the context of the deadline misses ([`crate::miss`]).
    #[serde(default)]
    pub misses: Option<crate::miss::MissReport>,
    /// Real time: the placement the tasks got and its schedulability check
    /// ([`crate::placement::Plan`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placement: Option<crate::placement::Plan>,
    /// Lockstep: the cpus the launcher's threads were kept on while the tasks ran, off
    /// the chain's ([`crate::placement::lockstep`]); absent when they were not moved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub launcher_cpus: Option<Vec<usize>>,
}

impl Report {
    /// Reads `<dir>/report.json`.
    pub fn read(dir: &Path) -> Result<Report, LaunchError> {
        let path = dir.join(REPORT_FILE);
        let bytes = std::fs::read(&path).map_err(|source| LaunchError::Io {
            what: "cannot read",
            path: path.clone(),
            source,
        })?;
        let r: Report = serde_json::from_slice(&bytes).map_err(|e| LaunchError::Format {
            path: path.clone(),
            msg: e.to_string(),
        })?;
        if r.version != REPORT_VERSION {
            return Err(LaunchError::Format {
                path,
                msg: format!(
                    "`version` = {} but this build reads version {REPORT_VERSION}",
                    r.version
                ),
            });
        }
        Ok(r)
    }
}

pub(super) fn row(t: &TaskSpec, r: Option<TaskResult>) -> TaskRow {
    let mut row = TaskRow {
        name: t.name.clone(),
        kind: t.kind.clone(),
        host: t.host.clone(),
        period_ns: t.period_ns,
        phase_ns: t.phase_ns,
        cycles: 0,
        deadline_misses: 0,
        skipped: 0,
        stale_inputs: 0,
        published: 0,
        jitter: Jitter::default(),
        digest: None,
        completed: false,
        error: Some("the task wrote no result".into()),
        extras: None,
    };
    if let Some(r) = r {
        row.period_ns = r.period_ns;
        row.phase_ns = r.phase_ns;
        row.cycles = r.metrics.cycles;
        row.deadline_misses = r.metrics.deadline_misses;
        row.skipped = r.metrics.skipped;
        row.stale_inputs = r.metrics.stale_inputs;
        row.published = r.published;
        if let Ok(m) = TaskMetrics::from_wire(&r.metrics) {
            let j = m.summary().jitter;
            row.jitter = Jitter {
                p50_ns: j.p50,
                p99_ns: j.p99,
                max_ns: j.max,
            };
        }
        row.digest = Some(format!("{:016x}", r.digest));
        row.completed = r.completed;
        row.error = r.error;
        row.extras = r.extras;
    }
    row
}
