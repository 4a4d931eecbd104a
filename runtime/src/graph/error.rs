//! Why a graph is refused: one variant per check, each naming the task and the field.

/// Why a graph was refused. Each names the task and the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// The tick is zero.
    #[error("graph: `tick_ns` must be above 0")]
    ZeroTick,
    /// The graph has no task.
    #[error("graph: no tasks")]
    Empty,
    /// Two tasks share a name.
    #[error("graph: task {0:?}: `name` is used by two tasks")]
    DuplicateName(String),
    /// A name iceoryx2 or a file cannot hold.
    #[error("graph: task {0:?}: `name` must be 1-64 characters of letters, digits, '.', '_', '-'")]
    BadName(String),
    /// A period that is not a positive multiple of the tick.
    #[error("graph: task {task:?}: `period_ns` = {period_ns} is not a positive multiple of the base tick ({tick_ns} ns)")]
    Period {
        /// Task.
        task: String,
        /// Its period.
        period_ns: u64,
        /// The tick.
        tick_ns: u64,
    },
    /// A phase at or beyond the period.
    #[error(
        "graph: task {task:?}: `phase_ns` = {phase_ns} must be below its period ({period_ns} ns)"
    )]
    Phase {
        /// Task.
        task: String,
        /// Its phase.
        phase_ns: u64,
        /// Its period.
        period_ns: u64,
    },
    /// A deadline beyond the period.
    #[error("graph: task {task:?}: `deadline_ns` = {deadline_ns} must be at most its period ({period_ns} ns)")]
    Deadline {
        /// Task.
        task: String,
        /// Its deadline.
        deadline_ns: u64,
        /// Its period.
        period_ns: u64,
    },
    /// A priority outside 1..=99.
    #[error("graph: task {task:?}: `priority` = {priority} is outside 1..=99")]
    Priority {
        /// Task.
        task: String,
        /// The value.
        priority: i32,
    },
    /// A topic two tasks publish.
    #[error("graph: task {second:?}: `output` {topic:?} is already published by task {first:?} (one producer per topic)")]
    TwoProducers {
        /// Topic.
        topic: String,
        /// The first producer.
        first: String,
        /// The second.
        second: String,
    },
    /// A topic nobody publishes.
    #[error("graph: task {task:?}: `inputs` topic {topic:?} has no producer")]
    NoProducer {
        /// Task.
        task: String,
        /// Topic.
        topic: String,
    },
    /// An input whose type differs from its producer's output.
    #[error("graph: task {task:?}: `inputs` topic {topic:?} carries {found} but the task reads {expected}")]
    TypeMismatch {
        /// Task.
        task: String,
        /// Topic.
        topic: String,
        /// What the task reads.
        expected: &'static str,
        /// What the producer publishes.
        found: &'static str,
    },
    /// A task given more or fewer inputs than its type reads.
    #[error(
        "graph: task {task:?}: `inputs` lists {given} topics, its type {kind:?} reads {declared}"
    )]
    InputCount {
        /// Task.
        task: String,
        /// Its kind.
        kind: String,
        /// How many the type reads.
        declared: usize,
        /// How many the graph gives.
        given: usize,
    },
    /// A cycle of plain edges.
    #[error("graph: task {task:?}: `inputs` close a cycle without a delay ({path}); mark one edge of it `delay = true`")]
    Cycle {
        /// A task on the cycle.
        task: String,
        /// The cycle, as task names.
        path: String,
    },
    /// A delay edge whose consumer must run after its producer in the same tick.
    #[error("graph: task {task:?}: `inputs` topic {topic:?} is a delay edge, but its producer also feeds this task within the tick")]
    DelayOrder {
        /// Task.
        task: String,
        /// Topic.
        topic: String,
    },
    /// A drain task that is read, or that reads nothing or a delay edge.
    #[error("graph: task {task:?}: `drain` = true {why}")]
    Drain {
        /// Task.
        task: String,
        /// What is wrong.
        why: String,
    },
    /// A task on a host the graph does not list.
    #[error("graph: task {task:?}: `host` = {host:?} is not one of the graph's hosts ({known})")]
    UnknownHost {
        /// Task.
        task: String,
        /// The host it names.
        host: String,
        /// The hosts there are.
        known: String,
    },
    /// A host name that cannot be used (in a key expression, a namespace, a file).
    #[error("graph: `hosts` entry {0:?} must be 1-32 characters of letters, digits, '_', '-' (and unique)")]
    BadHost(String),
    /// An unknown task type.
    #[error("graph: task {task:?}: `kind` {kind:?} is not a task type of this application (known: {known})")]
    UnknownKind {
        /// Task.
        task: String,
        /// The kind.
        kind: String,
        /// Registered kinds.
        known: String,
    },
    /// An event-chained release that cannot work.
    #[error("graph: task {task:?}: `trigger` = {topic:?} {why}")]
    Trigger {
        /// Task.
        task: String,
        /// The trigger topic it names.
        topic: String,
        /// What is wrong.
        why: String,
    },
}
