//! The graph as data: tasks, their timing and placement, and their inputs and output by
//! topic name, as an application writes them (serde, so a TOML file can hold them).

use serde::{Deserialize, Serialize};

use crate::cycle::{CycleSpec, MissPolicy};
use crate::rt::RtRequest;

/// One input of a task: a topic, and whether the edge is a one-period delay (it must be
/// for an edge that closes a cycle).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Edge {
    /// Topic name (another task's `output`).
    pub topic: String,
    /// A one-period delay edge.
    #[serde(default)]
    pub delay: bool,
}

impl Edge {
    /// A plain edge.
    pub fn on(topic: impl Into<String>) -> Edge {
        Edge {
            topic: topic.into(),
            delay: false,
        }
    }

    /// A one-period delay edge.
    pub fn delayed(topic: impl Into<String>) -> Edge {
        Edge {
            topic: topic.into(),
            delay: true,
        }
    }
}

/// One task of a graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Unique name (also its iceoryx2 node name).
    pub name: String,
    /// The task type, as the application registered it.
    pub kind: String,
    /// An index the application gives instances of one kind (e.g. a vessel).
    #[serde(default)]
    pub index: usize,
    /// Period (ns), a multiple of the graph's tick.
    pub period_ns: u64,
    /// Release offset within the period (ns), below the period (real time only).
    #[serde(default)]
    pub phase_ns: u64,
    /// Relative deadline (ns), at most the period; 0: the period.
    #[serde(default)]
    pub deadline_ns: u64,
    /// Deadline-miss policy.
    #[serde(default)]
    pub policy: MissPolicy,
    /// CPU to pin to.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority 1..=99 (none: SCHED_OTHER).
    #[serde(default)]
    pub priority: Option<i32>,
    /// Inputs, in the order the task reads them.
    #[serde(default)]
    pub inputs: Vec<Edge>,
    /// The topic this task publishes.
    pub output: String,
    /// A drain task (a recorder, a logger): it is fed *every* sample of its inputs, not
    /// the newest, through a ring per edge ([`Graph::ring_depth`]) that its process drains
    /// off the real-time path, once per period. It is stepped once for each base tick at
    /// which one of its inputs published, after those inputs, in every executor; no task
    /// may read its output, and no producer waits for it in real time.
    #[serde(default, skip_serializing_if = "core::ops::Not::not")]
    pub drain: bool,
    /// The host the task runs on ([`LOCAL_HOST`] by default): an edge whose producer and
    /// consumer are on different hosts crosses over Zenoh ([`crate::net`]), every other
    /// edge stays on iceoryx2. Any other name must be one of [`GraphSpec::hosts`].
    #[serde(default = "local_host", skip_serializing_if = "is_local")]
    pub host: String,
    /// Event-chained release (real time): the topic of one plain input whose arrival
    /// releases the task, instead of the timer at `epoch + phase + k * period`. Release k
    /// is the arrival of the trigger's sample of tick k; the deadline is measured from the
    /// release of the chain's time-triggered source (the first task up the trigger edges
    /// without a trigger), and a trigger that has not come by then releases the task
    /// anyway, on the newest inputs, as a timer would (counted stale and missed). The
    /// phase is ignored; the period must equal the trigger's producer's. Lockstep and
    /// in-process are data-driven already and do not change ([`crate::graph`] `chain`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trigger: Option<String>,
    /// Real time: when `cpu` is not set, the launcher chooses it
    /// ([`crate::placement`]: worst-fit by utilization, chains kept on one cpu). Without
    /// it, a task with no `cpu` is not pinned. Ignored for a drain task.
    #[serde(default, skip_serializing_if = "core::ops::Not::not")]
    pub auto_cpu: bool,
    /// Real time: when `priority` is not set, the launcher chooses it
    /// ([`crate::placement`]: deadline-monotonic, producers above consumers). Without it,
    /// a task with no `priority` runs under SCHED_OTHER. Ignored for a drain task.
    #[serde(default, skip_serializing_if = "core::ops::Not::not")]
    pub auto_priority: bool,
}

/// The host of a task that names none: the one machine of a single-host graph.
pub const LOCAL_HOST: &str = "local";

fn local_host() -> String {
    LOCAL_HOST.to_owned()
}

fn is_local(h: &str) -> bool {
    h == LOCAL_HOST
}

impl TaskSpec {
    /// The task's cycle.
    pub fn cycle(&self) -> CycleSpec {
        CycleSpec {
            period_ns: self.period_ns,
            phase_ns: self.phase_ns,
            deadline_ns: self.deadline_ns,
            policy: self.policy,
        }
    }

    /// The real-time treatment the task asks for (mlockall and timer slack come from the
    /// run's options).
    pub fn rt(&self, mlockall: bool, timer_slack_ns: Option<u64>) -> RtRequest {
        RtRequest {
            cpu: self.cpu,
            priority: self.priority,
            mlockall,
            timer_slack_ns,
        }
    }
}

/// A graph description.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSpec {
    /// The base tick (ns): every period is a multiple of it.
    pub tick_ns: u64,
    /// The tasks, in start order.
    pub tasks: Vec<TaskSpec>,
    /// The hosts the tasks may name besides [`LOCAL_HOST`] (none: a single-host graph).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<String>,
}
