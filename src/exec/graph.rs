//! The paper's process graph as the launcher sees it: one instance per task of the graph
//! description ([`crate::paper`]), with its role, cycle and real-time request in a mode.

use flotilla_runtime::app::{rt_requests, App};
use flotilla_runtime::cycle::CycleSpec;
use flotilla_runtime::exec::process::Mode;
use flotilla_runtime::graph::Graph;
use flotilla_runtime::rt::RtRequest;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::paper::Paper;

/// What a process does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The fleet's dynamics.
    Plant,
    /// Position sampling and the HGO.
    Sensor,
    /// A vessel's disturbance observer.
    Observer,
    /// A vessel's controller.
    Controller,
    /// The recorder (trajectory and metrics).
    Recorder,
    /// A link between a controller and the plant (studies).
    Link,
}

impl Role {
    /// The role of a task kind.
    pub fn of_kind(kind: &str) -> Role {
        match kind {
            "plant" => Role::Plant,
            "sensor" => Role::Sensor,
            "observer" => Role::Observer,
            "controller" => Role::Controller,
            "link" => Role::Link,
            _ => Role::Recorder,
        }
    }
}

/// One process of the graph.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskInstance {
    /// Unique name: `plant`, `sensor`, `observer.<i>`, `controller.<i>`, `recorder`.
    pub name: String,
    /// Role.
    pub role: Role,
    /// Vessel index (0 for plant, sensor and recorder).
    pub index: usize,
    /// Cycle timing.
    pub cycle: CycleSpec,
    /// Real-time treatment asked for in this mode.
    pub rt: RtRequest,
}

/// Cycle period of the control step in ns.
pub fn period_ns(cfg: &Config) -> u64 {
    (cfg.step * 1e9).round() as u64
}

/// The validated structure of a configuration's graph.
pub fn graph(cfg: &Config) -> Result<Graph, flotilla_runtime::graph::GraphError> {
    Graph::structure(cfg.graph_spec())
}

/// The task instances of a configuration in `mode`, in start order.
pub fn instances(cfg: &Config, mode: Mode) -> Vec<TaskInstance> {
    let g = graph(cfg).expect("the paper's graph template is valid");
    let rts = rt_requests(&g, &Paper::run_options(cfg), mode);
    g.spec
        .tasks
        .iter()
        .zip(rts)
        .map(|(t, rt)| TaskInstance {
            name: t.name.clone(),
            role: Role::of_kind(&t.kind),
            index: t.index,
            cycle: t.cycle(),
            rt,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_graph_has_thirteen_processes_with_staggered_phases() {
        let c = Config::paper();
        let g = instances(&c, Mode::Realtime);
        assert_eq!(g.len(), 13);
        let names: std::collections::BTreeSet<_> = g.iter().map(|t| t.name.clone()).collect();
        assert_eq!(names.len(), 13);
        let c3 = g.iter().find(|t| t.name == "controller.3").unwrap();
        assert_eq!(c3.cycle.phase_ns, 450_000 + 3 * 60_000);
        // Every task at the control step, but the recorder: a drain task whose 10-ms
        // period only paces its pulls from the rings.
        assert!(g
            .iter()
            .filter(|t| t.name != "recorder")
            .all(|t| t.cycle.period_ns == 1_000_000 && t.cycle.phase_ns < t.cycle.period_ns));
        let rec = g.iter().find(|t| t.name == "recorder").unwrap();
        assert_eq!(rec.cycle.period_ns, 10_000_000);
        assert!(graph(&c)
            .unwrap()
            .spec
            .tasks
            .iter()
            .any(|t| t.name == "recorder" && t.drain));
    }

    #[test]
    fn lockstep_runs_in_data_flow_order_on_one_cpu_and_real_time_keeps_its_priorities() {
        let c = Config::paper();
        let prio = |g: &[TaskInstance], name: &str| {
            let t = g.iter().find(|t| t.name == name).unwrap();
            (t.rt.cpu, t.rt.priority)
        };
        let ls = instances(&c, Mode::Lockstep);
        assert_eq!(prio(&ls, "sensor"), (Some(0), Some(80)));
        assert_eq!(prio(&ls, "observer.4"), (Some(0), Some(79)));
        assert_eq!(prio(&ls, "controller.0"), (Some(0), Some(78)));
        assert_eq!(prio(&ls, "plant"), (Some(0), Some(77)));
        // The recorder is a drain task: off the real-time path in every mode (it pulls
        // from its rings). In lockstep it is pinned off the chain's cpu, to the first
        // other one allowed, at the lowest SCHED_FIFO priority so that nothing else on
        // that cpu starves it while the chain waits for it (with a one-cpu mask: neither).
        let side = flotilla_runtime::placement::lockstep::drain_cpu(Some(0));
        assert_eq!(
            prio(&ls, "recorder"),
            (
                side,
                side.map(|_| flotilla_runtime::app::LOCKSTEP_DRAIN_PRIORITY)
            )
        );
        assert_eq!(
            prio(&instances(&c, Mode::Realtime), "recorder"),
            (None, None)
        );
        // Real time: the launcher's placement chooses (none here); pinned by hand, the
        // graph holds them.
        let rt = instances(&c, Mode::Realtime);
        assert_eq!(prio(&rt, "plant"), (None, None));
        let mut c = c;
        c.graph.tasks.pin_by_hand();
        let rt = instances(&c, Mode::Realtime);
        assert_eq!(prio(&rt, "plant"), (Some(0), Some(80)));
        assert_eq!(prio(&rt, "sensor"), (Some(0), Some(79)));
        assert_eq!(prio(&rt, "observer.4"), (Some(1), Some(78)));
        assert_eq!(prio(&rt, "controller.0"), (Some(1), Some(77)));
        c.graph.lockstep_priority = 0;
        assert_eq!(
            prio(&instances(&c, Mode::Lockstep), "plant"),
            (Some(0), Some(80))
        );
    }

    #[test]
    fn spread_vessels_alternates_the_per_vessel_tasks_over_the_cpus() {
        let cpus = flotilla_runtime::rt::cpu_count();
        let mut c = Config::paper();
        c.graph.tasks.pin_by_hand();
        c.graph.spread_vessels = true;
        let g = instances(&c, Mode::Realtime);
        let cpu = |name: &str| g.iter().find(|t| t.name == name).unwrap().rt.cpu;
        for i in 0..5 {
            assert_eq!(cpu(&format!("observer.{i}")), Some((1 + i) % cpus));
            assert_eq!(cpu(&format!("controller.{i}")), Some((1 + i) % cpus));
        }
        assert_eq!((cpu("plant"), cpu("sensor")), (Some(0), Some(0)));
        // Lockstep still pins every task on the real-time path to its one cpu.
        assert!(instances(&c, Mode::Lockstep)
            .iter()
            .filter(|t| t.name != "recorder")
            .all(|t| t.rt.cpu == Some(0)));
        c.graph.tasks.observer.cpu = flotilla_runtime::placement::Choice::Auto;
        let e = c.validate("t").unwrap_err().to_string();
        assert!(e.contains("graph.spread_vessels"), "{e}");
    }
}
