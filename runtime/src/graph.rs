//! The graph as data: tasks, their timing and placement, and their inputs and output by
//! topic name ([`GraphSpec`]); its validation and everything derived from its edges
//! ([`Graph`]): start order, the rate schedule, what a lockstep task waits for and whom it
//! wakes, and lockstep priorities. Nothing here is written per application.
//!
//! The file stays whole (about 900 lines outside its tests): the description, its checks
//! and what is derived from it are one concept, the [`Graph`] value, whose derivations
//! (order, waits, acks, priorities) rely on the invariants its checks establish.
//!
//! # Rate semantics
//!
//! Every task's period is an integer multiple of the base tick. A task is released at
//! every tick `t` with `t % period_ticks == 0`. Released at tick `t`, it reads of each
//! input the newest sample whose logical time is at most `t`, from producers earlier in
//! the topological order. An edge marked `delay` (which must close every cycle) delivers
//! instead the newest sample of a tick *before* `t`: nothing at tick 0. The in-process and
//! lockstep executors follow exactly this schedule; the real-time executor releases each
//! task at `epoch + phase + k * period` and reads the newest sample there is.
//!
//! A graph is checked before anything starts: here a cycle without a delay is refused,
//! and the same cycle with a delay edge is accepted.
//!
//! ```
//! use flotilla_runtime::block::{PortType, Tick};
//! use flotilla_runtime::graph::{Edge, Graph, GraphSpec, TaskSpec};
//!
//! let task = |name: &str, input: Edge| TaskSpec {
//!     name: name.into(), kind: name.into(), index: 0, period_ns: 1_000_000, phase_ns: 0,
//!     deadline_ns: 0, policy: Default::default(), cpu: None, priority: None,
//!     inputs: vec![input], output: name.into(), drain: false,
//! };
//! let ports = vec![(vec![PortType::of::<Tick>()], PortType::of::<Tick>()); 2];
//! let spec = |back: Edge| GraphSpec {
//!     tick_ns: 1_000_000,
//!     tasks: vec![task("a", back), task("b", Edge::on("a"))],
//! };
//! let err = Graph::new(spec(Edge::on("b")), &ports).unwrap_err();
//! assert!(err.to_string().contains("without a delay"), "{err}");
//! let g = Graph::new(spec(Edge::delayed("b")), &ports).unwrap();
//! assert_eq!(g.order, vec![0, 1]);
//! ```

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::block::PortType;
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
}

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
}

/// Seconds of samples a drain task's ring holds ([`Graph::ring_depth`]): how long the
/// drain task may stall before its producers overwrite samples it has not taken.
pub const RING_S: f64 = 2.0;

/// One input of a validated graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Input {
    /// The producing task (index into the graph's tasks).
    pub producer: usize,
    /// A one-period delay edge.
    pub delay: bool,
}

/// A validated graph and what its edges imply.
#[derive(Debug, Clone)]
pub struct Graph {
    /// The description.
    pub spec: GraphSpec,
    /// Per task, its inputs' producers.
    pub inputs: Vec<Vec<Input>>,
    /// Per task, its period in ticks.
    pub period_ticks: Vec<u64>,
    /// The order in which the in-process executor steps the tasks released at a tick:
    /// producers before consumers of plain edges, consumers before producers of delay
    /// edges.
    pub order: Vec<usize>,
    /// Per task (lockstep): the tasks whose progress it must see before it overwrites its
    /// output, because they read its previous sample and nothing else makes it wait for
    /// them (derived, see [`Graph::acks`]).
    pub acks: Vec<Vec<usize>>,
}

fn name_ok(n: &str) -> bool {
    !n.is_empty()
        && n.len() <= 64
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

fn topic_ok(n: &str) -> bool {
    !n.is_empty()
        && n.len() <= 128
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-' | '/'))
}

impl Graph {
    /// Validates a description against the port types of its tasks (`ports[i]` = task
    /// i's input types and output type, from [`crate::task::AnyTask`]).
    pub fn new(spec: GraphSpec, ports: &[(Vec<PortType>, PortType)]) -> Result<Graph, GraphError> {
        let g = Self::structure(spec)?;
        g.check_types(ports)?;
        Ok(g)
    }

    /// Validates everything but the port types (for a process that builds only its own
    /// task; the launcher checked the types).
    pub fn structure(spec: GraphSpec) -> Result<Graph, GraphError> {
        if spec.tick_ns == 0 {
            return Err(GraphError::ZeroTick);
        }
        if spec.tasks.is_empty() {
            return Err(GraphError::Empty);
        }
        let mut names = BTreeSet::new();
        let mut producer: BTreeMap<&str, usize> = BTreeMap::new();
        for (i, t) in spec.tasks.iter().enumerate() {
            if !name_ok(&t.name) {
                return Err(GraphError::BadName(t.name.clone()));
            }
            if !names.insert(t.name.as_str()) {
                return Err(GraphError::DuplicateName(t.name.clone()));
            }
            if t.period_ns == 0 || !t.period_ns.is_multiple_of(spec.tick_ns) {
                return Err(GraphError::Period {
                    task: t.name.clone(),
                    period_ns: t.period_ns,
                    tick_ns: spec.tick_ns,
                });
            }
            if t.phase_ns >= t.period_ns {
                return Err(GraphError::Phase {
                    task: t.name.clone(),
                    phase_ns: t.phase_ns,
                    period_ns: t.period_ns,
                });
            }
            if t.deadline_ns > t.period_ns {
                return Err(GraphError::Deadline {
                    task: t.name.clone(),
                    deadline_ns: t.deadline_ns,
                    period_ns: t.period_ns,
                });
            }
            if let Some(p) = t.priority {
                if !(1..=99).contains(&p) {
                    return Err(GraphError::Priority {
                        task: t.name.clone(),
                        priority: p,
                    });
                }
            }
            if !topic_ok(&t.output) {
                return Err(GraphError::BadName(format!(
                    "{} (output {:?})",
                    t.name, t.output
                )));
            }
            if let Some(&first) = producer.get(t.output.as_str()) {
                return Err(GraphError::TwoProducers {
                    topic: t.output.clone(),
                    first: spec.tasks[first].name.clone(),
                    second: t.name.clone(),
                });
            }
            producer.insert(&t.output, i);
        }
        let mut inputs = Vec::with_capacity(spec.tasks.len());
        for t in &spec.tasks {
            let mut v = Vec::with_capacity(t.inputs.len());
            for e in &t.inputs {
                let p = *producer
                    .get(e.topic.as_str())
                    .ok_or_else(|| GraphError::NoProducer {
                        task: t.name.clone(),
                        topic: e.topic.clone(),
                    })?;
                v.push(Input {
                    producer: p,
                    delay: e.delay,
                });
            }
            inputs.push(v);
        }
        let period_ticks = spec
            .tasks
            .iter()
            .map(|t| t.period_ns / spec.tick_ns)
            .collect();
        for (c, t) in spec.tasks.iter().enumerate() {
            let why = if !t.drain {
                None
            } else if t.inputs.is_empty() {
                Some("needs at least one input".to_string())
            } else {
                t.inputs.iter().find(|e| e.delay).map(|e| {
                    format!(
                        "reads every sample: its input {:?} cannot be a delay edge",
                        e.topic
                    )
                })
            };
            let why = why.or_else(|| {
                let reader = inputs
                    .iter()
                    .position(|v: &Vec<Input>| v.iter().any(|inp| inp.producer == c))?;
                t.drain.then(|| {
                    format!(
                        "runs off the real-time path, so no task may read its output, but {:?} reads {:?}",
                        spec.tasks[reader].name, t.output
                    )
                })
            });
            if let Some(why) = why {
                return Err(GraphError::Drain {
                    task: t.name.clone(),
                    why,
                });
            }
        }
        let mut g = Graph {
            spec,
            inputs,
            period_ticks,
            order: Vec::new(),
            acks: Vec::new(),
        };
        g.order = g.topological()?;
        g.acks = g.derive_acks();
        Ok(g)
    }

    fn check_types(&self, ports: &[(Vec<PortType>, PortType)]) -> Result<(), GraphError> {
        for (i, t) in self.spec.tasks.iter().enumerate() {
            let (ins, _) = &ports[i];
            if ins.len() != t.inputs.len() {
                return Err(GraphError::InputCount {
                    task: t.name.clone(),
                    kind: t.kind.clone(),
                    declared: ins.len(),
                    given: t.inputs.len(),
                });
            }
            for (j, inp) in self.inputs[i].iter().enumerate() {
                let found = ports[inp.producer].1;
                if found != ins[j] {
                    return Err(GraphError::TypeMismatch {
                        task: t.name.clone(),
                        topic: t.inputs[j].topic.clone(),
                        expected: ins[j].name,
                        found: found.name,
                    });
                }
            }
        }
        Ok(())
    }

    /// Kahn's algorithm over plain edges (producer before consumer) and reversed delay
    /// edges (consumer before producer), ties broken by start order.
    fn topological(&self) -> Result<Vec<usize>, GraphError> {
        let n = self.spec.tasks.len();
        let mut after: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut indeg = vec![0usize; n];
        for (c, ins) in self.inputs.iter().enumerate() {
            for inp in ins {
                let (a, b) = if inp.delay {
                    (c, inp.producer)
                } else {
                    (inp.producer, c)
                };
                if a == b {
                    // A task keeps its own state; reading its own output is refused.
                    return Err(GraphError::Cycle {
                        task: self.spec.tasks[c].name.clone(),
                        path: format!("{0} -> {0}", self.spec.tasks[c].name),
                    });
                }
                after[a].push(b);
                indeg[b] += 1;
            }
        }
        let mut ready: BTreeSet<usize> = (0..n).filter(|&i| indeg[i] == 0).collect();
        let mut order = Vec::with_capacity(n);
        while let Some(&i) = ready.iter().next() {
            ready.remove(&i);
            order.push(i);
            for &j in &after[i] {
                indeg[j] -= 1;
                if indeg[j] == 0 {
                    ready.insert(j);
                }
            }
        }
        if order.len() == n {
            return Ok(order);
        }
        // What is left holds a cycle: of plain edges alone, or one that a delay edge's
        // ordering closes.
        let left: Vec<usize> = (0..n).filter(|i| !order.contains(i)).collect();
        if let Some(path) = self.plain_cycle(&left) {
            return Err(GraphError::Cycle {
                task: self.spec.tasks[path[0]].name.clone(),
                path: path
                    .iter()
                    .chain(std::iter::once(&path[0]))
                    .map(|&i| self.spec.tasks[i].name.as_str())
                    .collect::<Vec<_>>()
                    .join(" -> "),
            });
        }
        for &c in &left {
            for (j, inp) in self.inputs[c].iter().enumerate() {
                if inp.delay && left.contains(&inp.producer) {
                    return Err(GraphError::DelayOrder {
                        task: self.spec.tasks[c].name.clone(),
                        topic: self.spec.tasks[c].inputs[j].topic.clone(),
                    });
                }
            }
        }
        unreachable!("a remainder without a cycle")
    }

    /// A cycle of plain edges among `among`, as producer -> consumer order.
    fn plain_cycle(&self, among: &[usize]) -> Option<Vec<usize>> {
        // Depth-first search on consumer -> producer links, restricted to `among`.
        fn dfs(
            g: &Graph,
            v: usize,
            among: &[usize],
            state: &mut [u8],
            stack: &mut Vec<usize>,
        ) -> Option<Vec<usize>> {
            state[v] = 1;
            stack.push(v);
            for inp in &g.inputs[v] {
                let p = inp.producer;
                if inp.delay || !among.contains(&p) {
                    continue;
                }
                if state[p] == 1 {
                    let at = stack.iter().position(|&x| x == p).expect("on the stack");
                    let mut cyc: Vec<usize> = stack[at..].to_vec();
                    cyc.reverse();
                    return Some(cyc);
                }
                if state[p] == 0 {
                    if let Some(c) = dfs(g, p, among, state, stack) {
                        return Some(c);
                    }
                }
            }
            stack.pop();
            state[v] = 2;
            None
        }
        let mut state = vec![0u8; self.spec.tasks.len()];
        for &v in among {
            if state[v] == 0 {
                let mut stack = Vec::new();
                if let Some(c) = dfs(self, v, among, &mut state, &mut stack) {
                    return Some(c);
                }
            }
        }
        None
    }

    /// The base tick in seconds.
    pub fn tick_s(&self) -> f64 {
        self.spec.tick_ns as f64 * 1e-9
    }

    /// Number of tasks.
    pub fn len(&self) -> usize {
        self.spec.tasks.len()
    }

    /// Whether the graph is empty (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.spec.tasks.is_empty()
    }

    /// The index of the task named `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.spec.tasks.iter().position(|t| t.name == name)
    }

    /// Whether task `i` is released at `tick`.
    #[inline]
    pub fn released(&self, i: usize, tick: u64) -> bool {
        tick.is_multiple_of(self.period_ticks[i])
    }

    /// The newest release tick of task `i` at or before `tick`.
    #[inline]
    pub fn last_release(&self, i: usize, tick: u64) -> u64 {
        tick - tick % self.period_ticks[i]
    }

    /// The tick of the sample task `c` reads on its input `j` when released at `tick`
    /// (lockstep waits for exactly this one); `None` for a delay edge at tick 0.
    #[inline]
    pub fn wanted(&self, c: usize, j: usize, tick: u64) -> Option<u64> {
        let inp = self.inputs[c][j];
        if inp.delay {
            tick.checked_sub(1)
                .map(|t| self.last_release(inp.producer, t))
        } else {
            Some(self.last_release(inp.producer, tick))
        }
    }

    /// Ticks of a run of `duration_s` seconds: releases at ticks `0..ticks`.
    pub fn ticks(&self, duration_s: f64) -> u64 {
        (duration_s / self.tick_s()).round().max(0.0) as u64
    }

    /// The consumers of task `p`'s output: (consumer, input index).
    pub fn consumers(&self, p: usize) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for (c, ins) in self.inputs.iter().enumerate() {
            for (j, inp) in ins.iter().enumerate() {
                if inp.producer == p {
                    v.push((c, j));
                }
            }
        }
        v
    }

    /// Whether `a` depends on `b` at the same tick through plain edges.
    fn downstream_of(&self, a: usize, b: usize) -> bool {
        let mut seen = vec![false; self.len()];
        let mut stack = vec![a];
        while let Some(v) = stack.pop() {
            for inp in &self.inputs[v] {
                if inp.delay || seen[inp.producer] {
                    continue;
                }
                if inp.producer == b {
                    return true;
                }
                seen[inp.producer] = true;
                stack.push(inp.producer);
            }
        }
        false
    }

    /// Lockstep: the tasks whose publication may make task `c` ready, i.e. whom `c`
    /// listens to. A producer `p` of `c` is left out when another producer of `c` depends
    /// on `p` within the tick: that one publishes later and wakes `c` (waking `c` before
    /// would be a futile context switch). Tasks that `c` waits for as acks are included.
    pub fn wakers(&self, c: usize) -> Vec<usize> {
        if self.spec.tasks[c].drain {
            // A drain task polls its rings once per period: nobody wakes it.
            return Vec::new();
        }
        let prods: Vec<Input> = self.inputs[c].clone();
        let mut v: Vec<usize> = Vec::new();
        for inp in &prods {
            let p = inp.producer;
            if p == c {
                continue;
            }
            let later = prods
                .iter()
                .any(|q| !q.delay && q.producer != p && self.downstream_of(q.producer, p));
            if (inp.delay || !later) && !v.contains(&p) {
                v.push(p);
            }
        }
        for &a in &self.acks[c] {
            if !v.contains(&a) {
                v.push(a);
            }
        }
        v
    }

    /// The (task, tick) completions that task `x` released at `r` waits for in lockstep,
    /// transitively: per task, the newest such tick.
    fn closure(&self, x: usize, r: u64, acks: &[Vec<usize>], out: &mut [Option<u64>]) {
        let mut stack = vec![(x, r)];
        while let Some((v, t)) = stack.pop() {
            let mut deps: Vec<(usize, u64)> = Vec::new();
            for j in 0..self.inputs[v].len() {
                if let Some(w) = self.wanted(v, j, t) {
                    deps.push((self.inputs[v][j].producer, w));
                }
            }
            for &a in &acks[v] {
                if let Some(w) = self.ack_wanted(v, a, t) {
                    deps.push((a, w));
                }
            }
            for (q, w) in deps {
                if out[q].is_none_or(|o| o < w) {
                    out[q] = Some(w);
                    stack.push((q, w));
                }
            }
        }
    }

    /// The release of consumer `c` that producer `p`, released at `r`, must see completed
    /// before it publishes: the last one that reads `p`'s previous sample. `None` when
    /// there is none.
    pub fn ack_wanted(&self, p: usize, c: usize, r: u64) -> Option<u64> {
        let prev = r.checked_sub(self.period_ticks[p])?;
        let mut best: Option<u64> = None;
        for inp in &self.inputs[c] {
            if inp.producer != p {
                continue;
            }
            // Plain edge: c's releases in [prev, r - 1] read the sample of `prev`; delay
            // edge: those in [prev + 1, r].
            let (lo, hi) = if inp.delay {
                (prev + 1, r)
            } else {
                (prev, r - 1)
            };
            let last = self.last_release(c, hi);
            if last >= lo {
                best = best.max(Some(last));
            }
        }
        best
    }

    /// For every task, the consumers it must wait for before overwriting its output in
    /// lockstep (latest-value topics hold one sample): those whose completion its own
    /// inputs do not already imply. Decided in topological order, so that one task's
    /// acks also cover the tasks downstream of it.
    fn derive_acks(&self) -> Vec<Vec<usize>> {
        let n = self.len();
        let mut acks: Vec<Vec<usize>> = vec![Vec::new(); n];
        let hyper = self
            .period_ticks
            .iter()
            .fold(1u64, |a, &b| lcm(a, b))
            .min(1 << 12);
        let horizon = 3 * hyper + self.period_ticks.iter().max().copied().unwrap_or(1);
        for &p in &self.order {
            let consumers: BTreeSet<usize> =
                self.consumers(p).into_iter().map(|(c, _)| c).collect();
            for c in consumers {
                if c == p || self.spec.tasks[c].drain {
                    continue;
                }
                let mut needed = false;
                let mut r = self.period_ticks[p];
                while r < horizon && !needed {
                    if let Some(w) = self.ack_wanted(p, c, r) {
                        let mut req = vec![None; n];
                        self.closure(p, r, &acks, &mut req);
                        needed = req[c].is_none_or(|got| got < w);
                    }
                    r += self.period_ticks[p];
                }
                if needed {
                    acks[p].push(c);
                }
            }
        }
        acks
    }

    /// Lockstep SCHED_FIFO priorities in data-flow order below `top`: the topological
    /// order, with the tasks whose inputs are all delay edges (the heads of the graph's
    /// cycles, e.g. a plant) last. On one CPU a notify preempts the notifier only for a
    /// higher priority, so every task then runs once per tick, when its inputs are
    /// complete, and a head finds all of its inputs without sleeping.
    /// Drain tasks get 0 (they stay SCHED_OTHER, off the data-flow chain).
    pub fn lockstep_priorities(&self, top: i32) -> Vec<i32> {
        let drain = |i: usize| self.spec.tasks[i].drain;
        let head =
            |i: usize| !self.inputs[i].is_empty() && self.inputs[i].iter().all(|inp| inp.delay);
        let mut ranked: Vec<usize> = self
            .order
            .iter()
            .copied()
            .filter(|&i| !head(i) && !drain(i))
            .collect();
        ranked.extend(self.order.iter().copied().filter(|&i| head(i) && !drain(i)));
        let mut prio = vec![0; self.len()];
        for (rank, &i) in ranked.iter().enumerate() {
            prio[i] = (top - rank as i32).max(1);
        }
        // Tasks of one kind share a level (they never feed each other in the graphs this
        // serves; if they do, the order above still holds between kinds).
        let mut by_kind: BTreeMap<&str, i32> = BTreeMap::new();
        for &i in &ranked {
            let k = self.spec.tasks[i].kind.as_str();
            let p = *by_kind.entry(k).or_insert(prio[i]);
            prio[i] = p;
        }
        // Re-number the levels densely, keeping their order.
        let mut levels: Vec<i32> = prio.clone();
        levels.sort_unstable_by(|a, b| b.cmp(a));
        levels.dedup();
        levels.retain(|&l| l != 0);
        prio.iter()
            .enumerate()
            .map(|(i, p)| {
                if drain(i) {
                    0
                } else {
                    (top - levels.iter().position(|l| l == p).expect("a level") as i32).max(1)
                }
            })
            .collect()
    }

    /// The drain tasks that read task `p`'s output, with the input index: `p` publishes
    /// each sample into one ring per such edge ([`Graph::ring_name`]).
    pub fn drain_consumers(&self, p: usize) -> Vec<(usize, usize)> {
        self.consumers(p)
            .into_iter()
            .filter(|&(c, _)| self.spec.tasks[c].drain)
            .collect()
    }

    /// The ring service of drain task `c`'s input `j`.
    pub fn ring_name(&self, c: usize, j: usize) -> String {
        format!("ring/{}/{j}", self.spec.tasks[c].name)
    }

    /// Samples in the ring of drain task `c`'s input `j`: [`RING_S`] seconds of its
    /// producer's rate, within 64..=8192.
    pub fn ring_depth(&self, c: usize, j: usize) -> usize {
        let p = self.inputs[c][j].producer;
        let per_s = 1e9 / self.spec.tasks[p].period_ns as f64;
        ((RING_S * per_s).ceil() as usize).clamp(64, 8192)
    }

    /// Lockstep: producer `p` released at `r` waits until drain task `c` has taken every
    /// tick up to `r - lag` (half a ring of `p`'s samples), so that the ring never
    /// overflows; the drain task runs freely otherwise.
    pub fn drain_lag(&self, p: usize, c: usize) -> u64 {
        let j = self.inputs[c]
            .iter()
            .position(|i| i.producer == p)
            .expect("p feeds c");
        (self.ring_depth(c, j) as u64 / 2) * self.period_ticks[p]
    }

    /// The wake-up word task `i` listens on in lockstep: with `shared`, tasks of one kind
    /// share one (a single notify wakes them all); otherwise its own.
    pub fn wake_name(&self, i: usize, shared: bool) -> String {
        let t = &self.spec.tasks[i];
        if shared {
            format!("kind.{}", t.kind)
        } else {
            t.name.clone()
        }
    }
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn lcm(a: u64, b: u64) -> u64 {
    a / gcd(a, b) * b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str, period: u64, inputs: &[Edge]) -> TaskSpec {
        TaskSpec {
            name: name.into(),
            kind: name.split('.').next().unwrap().into(),
            index: 0,
            period_ns: period,
            phase_ns: 0,
            deadline_ns: 0,
            policy: MissPolicy::Continue,
            cpu: None,
            priority: None,
            inputs: inputs.to_vec(),
            output: name.into(),
            drain: false,
        }
    }

    /// The paper's shape: plant -> sensor -> observer -> controller -> (delay) plant, and a
    /// recorder reading everything.
    fn loop_graph() -> GraphSpec {
        GraphSpec {
            tick_ns: 1000,
            tasks: vec![
                task("plant", 1000, &[Edge::delayed("controller")]),
                task("sensor", 1000, &[Edge::on("plant")]),
                task("observer", 1000, &[Edge::on("sensor"), Edge::on("plant")]),
                task(
                    "controller",
                    1000,
                    &[Edge::on("sensor"), Edge::on("observer")],
                ),
                task(
                    "recorder",
                    1000,
                    &[
                        Edge::on("plant"),
                        Edge::on("sensor"),
                        Edge::on("observer"),
                        Edge::on("controller"),
                    ],
                ),
            ],
        }
    }

    #[test]
    fn order_wakers_acks_and_priorities_follow_the_edges() {
        let g = Graph::structure(loop_graph()).unwrap();
        let names = |v: &[usize]| -> Vec<&str> {
            v.iter().map(|&i| g.spec.tasks[i].name.as_str()).collect()
        };
        assert_eq!(
            names(&g.order),
            ["plant", "sensor", "observer", "controller", "recorder"]
        );
        // The observer is woken by the sensor only, the controller by the observer only,
        // the plant by the controller (delay) and the recorder by the controller.
        assert_eq!(names(&g.wakers(2)), ["sensor"]);
        assert_eq!(names(&g.wakers(3)), ["observer"]);
        assert_eq!(names(&g.wakers(4)), ["controller"]);
        // Only the plant must wait for the recorder before overwriting its block; the
        // others are covered by the plant's wait.
        assert_eq!(names(&g.acks[0]), ["recorder"]);
        assert!(g.acks[1..].iter().all(|a| a.is_empty()), "{:?}", g.acks);
        assert_eq!(names(&g.wakers(0)), ["controller", "recorder"]);
        let p = g.lockstep_priorities(80);
        assert_eq!(p, vec![76, 80, 79, 78, 77]);
    }

    #[test]
    fn a_drain_recorder_leaves_the_lockstep_chain_and_is_refused_when_read_or_delayed() {
        let mut s = loop_graph();
        s.tasks[4].drain = true;
        s.tasks[4].period_ns = 10_000;
        let g = Graph::structure(s.clone()).unwrap();
        let names = |v: &[usize]| -> Vec<&str> {
            v.iter().map(|&i| g.spec.tasks[i].name.as_str()).collect()
        };
        // Nobody waits for it tick by tick, nobody wakes it, it keeps SCHED_OTHER.
        assert!(g.acks.iter().all(|a| a.is_empty()), "{:?}", g.acks);
        assert!(g.wakers(4).is_empty());
        assert_eq!(names(&g.wakers(0)), ["controller"]);
        assert_eq!(g.lockstep_priorities(80), vec![77, 80, 79, 78, 0]);
        // Each producer feeds it through a ring of 2 s of its samples (here a 1-us tick:
        // the cap of 8192), and waits in lockstep only half a ring behind.
        assert_eq!(g.drain_consumers(0), vec![(4, 0)]);
        assert_eq!(g.ring_depth(4, 0), 8192);
        assert_eq!(g.drain_lag(0, 4), 4096);
        let mut read = s.clone();
        read.tasks[3].inputs.push(Edge::on("recorder"));
        let e = Graph::structure(read).unwrap_err().to_string();
        assert!(
            e.contains("\"recorder\"")
                && e.contains("`drain`")
                && e.contains("\"controller\" reads"),
            "{e}"
        );
        let mut delayed = s.clone();
        delayed.tasks[4].inputs[0].delay = true;
        let e = Graph::structure(delayed).unwrap_err().to_string();
        assert!(e.contains("cannot be a delay edge"), "{e}");
        let mut empty = s;
        empty.tasks[4].inputs.clear();
        let e = Graph::structure(empty).unwrap_err().to_string();
        assert!(e.contains("needs at least one input"), "{e}");
    }

    #[test]
    fn multi_rate_reads_the_newest_release_at_or_before_the_tick() {
        let mut s = loop_graph();
        s.tasks[3].period_ns = 4000; // the controller at a quarter of the rate
        let g = Graph::structure(s).unwrap();
        assert!(g.released(3, 8) && !g.released(3, 9));
        // The plant at tick 9 reads the controller's release of tick 8 (delay edge).
        assert_eq!(g.wanted(0, 0, 9), Some(8));
        assert_eq!(g.wanted(0, 0, 0), None);
        // The controller at tick 8 reads the sensor of tick 8.
        assert_eq!(g.wanted(3, 0, 8), Some(8));
        // The sensor, read by the slow controller, must see it done before overwriting.
        assert_eq!(g.ack_wanted(1, 3, 9), Some(8));
    }

    #[test]
    fn every_bad_graph_is_refused_naming_the_task_and_field() {
        type Case = (Box<dyn Fn(&mut GraphSpec)>, &'static str);
        let cases: Vec<Case> = vec![
            (
                Box::new(|s| s.tasks[1].inputs[0].topic = "nothing".into()),
                "task \"sensor\": `inputs` topic \"nothing\" has no producer",
            ),
            (
                Box::new(|s| s.tasks[2].output = "sensor".into()),
                "task \"observer\": `output` \"sensor\" is already published by task \"sensor\"",
            ),
            (
                Box::new(|s| s.tasks[0].inputs[0].delay = false),
                "close a cycle without a delay",
            ),
            (
                Box::new(|s| s.tasks[2].period_ns = 1500),
                "task \"observer\": `period_ns` = 1500 is not a positive multiple",
            ),
            (
                Box::new(|s| s.tasks[3].name = "sensor".into()),
                "task \"sensor\": `name` is used by two tasks",
            ),
            (
                Box::new(|s| s.tasks[1].phase_ns = 1000),
                "task \"sensor\": `phase_ns`",
            ),
            (
                Box::new(|s| s.tasks[1].deadline_ns = 2000),
                "task \"sensor\": `deadline_ns`",
            ),
            (
                Box::new(|s| s.tasks[1].priority = Some(0)),
                "task \"sensor\": `priority`",
            ),
            (Box::new(|s| s.tick_ns = 0), "`tick_ns`"),
        ];
        for (f, want) in cases {
            let mut s = loop_graph();
            f(&mut s);
            let e = Graph::structure(s).unwrap_err().to_string();
            assert!(e.contains(want), "{e} lacks {want}");
            assert!(!e.contains('\n'));
        }
    }
}
