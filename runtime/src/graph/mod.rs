//! The graph as data: tasks, their timing and placement, and their inputs and output by
//! topic name ([`GraphSpec`]); its validation and everything derived from its edges
//! ([`Graph`]): start order, the rate schedule, what a lockstep task waits for and whom it
//! wakes, and lockstep priorities. Nothing here is written per application.
//!
//! Here: the validated [`Graph`] and its schedule; the description is `spec.rs`, its
//! errors `error.rs`, the checks `check.rs`, the lockstep derivations (wake-ups, acks,
//! priorities, drain rings) `lockstep.rs`, the edges that cross hosts `hosts.rs`.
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
//!     inputs: vec![input], output: name.into(), drain: false, host: "local".into(), trigger: None, auto_cpu: false, auto_priority: false,
//! };
//! let ports = vec![(vec![PortType::of::<Tick>()], PortType::of::<Tick>()); 2];
//! let spec = |back: Edge| GraphSpec {
//!     tick_ns: 1_000_000,
//!     tasks: vec![task("a", back), task("b", Edge::on("a"))],
//!     hosts: vec![],
//! };
//! let err = Graph::new(spec(Edge::on("b")), &ports).unwrap_err();
//! assert!(err.to_string().contains("without a delay"), "{err}");
//! let g = Graph::new(spec(Edge::delayed("b")), &ports).unwrap();
//! assert_eq!(g.order, vec![0, 1]);
//! ```

mod chain;
mod check;
mod error;
mod hosts;
mod lockstep;
mod spec;

use std::sync::OnceLock;

pub use chain::Chain;
pub use error::GraphError;
pub use hosts::{BridgePlan, Crossing};
pub use spec::{Edge, GraphSpec, TaskSpec, LOCAL_HOST};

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
    /// Per task (lockstep), derived on first use: see [`Graph::acks`]. Only the lockstep
    /// executor needs them, so the in-process and real-time executors never pay for the
    /// derivation.
    pub(super) acks: OnceLock<Vec<Vec<usize>>>,
    /// Per task, its event-chained release ([`Graph::chain`]).
    pub(super) chains: Vec<Option<Chain>>,
}

impl Graph {
    /// Per task (lockstep): the tasks whose progress it must see before it overwrites its
    /// output, because they read its previous sample and nothing else makes it wait for
    /// them. Derived from the edges on the first call.
    pub fn acks(&self) -> &[Vec<usize>] {
        self.acks.get_or_init(|| self.derive_acks())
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cycle::MissPolicy;

    /// A plain task of `period` ns reading `inputs` (also the graph checks' tests').
    pub(super) fn task(name: &str, period: u64, inputs: &[Edge]) -> TaskSpec {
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
            host: LOCAL_HOST.into(),
            trigger: None,
            auto_cpu: false,
            auto_priority: false,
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
            hosts: Vec::new(),
        }
    }

    #[test]
    fn hosts_are_checked_and_crossing_edges_derived() {
        // Unknown host: one line naming the task and the field.
        let mut s = loop_graph();
        s.tasks[0].host = "sea".into();
        let e = Graph::structure(s.clone()).unwrap_err().to_string();
        assert!(e.contains("task \"plant\": `host` = \"sea\""), "{e}");
        // Listed: the plant's output and the controller's cross; the recorder (a drain
        // task) may not read across hosts.
        s.hosts = vec!["sea".into()];
        s.tasks[4].drain = true;
        let e = Graph::structure(s.clone()).unwrap_err().to_string();
        assert!(e.contains("recorder") && e.contains("host \"sea\""), "{e}");
        s.tasks[4].inputs.retain(|e| e.topic != "plant");
        let g = Graph::structure(s.clone()).unwrap();
        let c = g.crossing();
        let topics: Vec<(&str, &str, &[String])> = c
            .iter()
            .map(|c| (c.topic.as_str(), c.from.as_str(), c.to.as_slice()))
            .collect();
        assert_eq!(
            topics,
            vec![
                ("plant", "sea", &["local".to_string()][..]),
                ("controller", "local", &["sea".to_string()][..]),
            ]
        );
        assert_eq!(g.tasks_on("sea"), vec![0]);
        assert_eq!(g.used_hosts(), vec!["sea".to_string(), "local".to_string()]);
        // Bad host names are refused.
        s.hosts = vec!["a b".into()];
        assert!(matches!(Graph::structure(s), Err(GraphError::BadHost(_))));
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
        assert_eq!(names(&g.acks()[0]), ["recorder"]);
        assert!(g.acks()[1..].iter().all(|a| a.is_empty()), "{:?}", g.acks());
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
        assert!(g.acks().iter().all(|a| a.is_empty()), "{:?}", g.acks());
        assert!(g.wakers(4).is_empty());
        assert_eq!(names(&g.wakers(0)), ["controller"]);
        assert_eq!(g.lockstep_priorities(80), vec![77, 80, 79, 78, 0]);
        // Each producer feeds it through a ring of 2 s of its samples (here a 1-us tick:
        // the cap of 8192), and waits in lockstep only half a ring behind.
        assert_eq!(g.drain_consumers(0), vec![(4, 0)]);
        assert_eq!(g.ring_depth(4, 0), 8192);
        assert_eq!(g.drain_lag(0, 4), 4096);
        // Its backlog's bound: each input's ring in full, at its producer's block size.
        let inputs = g.inputs[4].len();
        let sizes = [100, 7, 7, 7, 0];
        let expect: usize = (0..inputs)
            .map(|j| (g.ring_depth(4, j) + 1) * sizes[g.inputs[4][j].producer])
            .sum();
        assert_eq!(g.drain_backlog_bytes(4, &sizes), expect);
        assert!(expect >= 8192 * 100, "{expect}");
        assert_eq!(g.drain_backlog_bytes(0, &sizes), 0);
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
