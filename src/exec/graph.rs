//! The process graph of a configuration: one task instance per process (plant, sensor,
//! one observer and one controller per vessel), each with its cycle and real-time request.

use flotilla_runtime::cycle::CycleSpec;
use flotilla_runtime::rt::RtRequest;
use serde::{Deserialize, Serialize};

use crate::config::{Config, TaskTiming};

/// What a process does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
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
}

/// One process of the graph.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskInstance {
    /// Unique name: `plant`, `sensor`, `observer.<i>`, `controller.<i>`.
    pub name: String,
    /// Role.
    pub role: Role,
    /// Vessel index (0 for plant and sensor).
    pub index: usize,
    /// Cycle timing.
    pub cycle: CycleSpec,
    /// Real-time treatment asked for.
    pub rt: RtRequest,
}

/// The task name of a role and vessel index.
pub fn task_name(role: Role, index: usize) -> String {
    match role {
        Role::Plant => "plant".into(),
        Role::Sensor => "sensor".into(),
        Role::Observer => format!("observer.{index}"),
        Role::Controller => format!("controller.{index}"),
    }
}

fn timing(cfg: &Config, role: Role) -> &TaskTiming {
    let t = &cfg.graph.tasks;
    match role {
        Role::Plant => &t.plant,
        Role::Sensor => &t.sensor,
        Role::Observer => &t.observer,
        Role::Controller => &t.controller,
    }
}

/// Cycle period of every task (the control step) in ns.
pub fn period_ns(cfg: &Config) -> u64 {
    (cfg.step * 1e9).round() as u64
}

/// The task instances of a lockstep run: those of [`instances`], all pinned to
/// `graph.lockstep_cpu` when it is set (a lockstep step is a chain of wake-ups, and a
/// wake-up on the same core costs a fraction of one across cores), with the priorities of
/// [`lockstep_priority`] unless `graph.lockstep_priority` is 0.
pub fn lockstep_instances(cfg: &Config) -> Vec<TaskInstance> {
    let mut v = instances(cfg);
    for t in &mut v {
        if let Some(cpu) = cfg.graph.lockstep_cpu {
            t.rt.cpu = Some(cpu);
        }
        if cfg.graph.lockstep_priority != 0 {
            t.rt.priority = Some(lockstep_priority(cfg.graph.lockstep_priority, t.role));
        }
    }
    v
}

/// A lockstep task's SCHED_FIFO priority: data-flow order below `top`, the plant last.
///
/// On one CPU a notify preempts the notifier only if the woken task has a higher priority.
/// With sensor > observers > controllers > plant, the sensor notifies all observers before
/// the first runs, each observer and controller runs once its inputs are complete, and the
/// plant, preempted by the sensor right after publishing, resumes only when every
/// controller has published: it finds all N commands without sleeping. One switch per task
/// and step, none futile. (The real-time order, plant highest, would wake the plant after
/// each of the N commands.)
pub fn lockstep_priority(top: i32, role: Role) -> i32 {
    match role {
        Role::Sensor => top,
        Role::Observer => top - 1,
        Role::Controller => top - 2,
        Role::Plant => top - 3,
    }
}

/// The 2N + 2 task instances of a configuration, in start order.
pub fn instances(cfg: &Config) -> Vec<TaskInstance> {
    let mut v = Vec::with_capacity(2 * cfg.vessels.len() + 2);
    // Online cpus, not this process's affinity mask (a launcher under `taskset` still
    // spreads its tasks over the machine).
    let cpus = flotilla_runtime::rt::cpu_count();
    let mut add = |role: Role, index: usize| {
        let t = timing(cfg, role);
        let phase_us = t.phase_us + t.stagger_us * index as f64;
        let per_vessel = matches!(role, Role::Observer | Role::Controller);
        let cpu = match t.cpu {
            Some(c) if cfg.graph.spread_vessels && per_vessel => Some((c + index) % cpus),
            c => c,
        };
        v.push(TaskInstance {
            name: task_name(role, index),
            role,
            index,
            cycle: CycleSpec {
                period_ns: period_ns(cfg),
                phase_ns: (phase_us * 1e3).round() as u64,
                deadline_ns: t.deadline_us.map(|d| (d * 1e3).round() as u64).unwrap_or(0),
                policy: t.policy,
            },
            rt: RtRequest {
                cpu,
                priority: t.priority,
                mlockall: cfg.graph.mlockall,
                timer_slack_ns: Some(cfg.graph.timer_slack_ns),
            },
        });
    };
    add(Role::Plant, 0);
    add(Role::Sensor, 0);
    for i in 0..cfg.vessels.len() {
        add(Role::Observer, i);
    }
    for i in 0..cfg.vessels.len() {
        add(Role::Controller, i);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_graph_has_twelve_processes_with_staggered_phases() {
        let c = Config::paper();
        let g = instances(&c);
        assert_eq!(g.len(), 12);
        let names: std::collections::BTreeSet<_> = g.iter().map(|t| t.name.clone()).collect();
        assert_eq!(names.len(), 12);
        let c3 = g.iter().find(|t| t.name == "controller.3").unwrap();
        assert_eq!(c3.cycle.phase_ns, 450_000 + 3 * 60_000);
        assert!(g
            .iter()
            .all(|t| t.cycle.period_ns == 1_000_000 && t.cycle.phase_ns < t.cycle.period_ns));
    }

    #[test]
    fn lockstep_runs_in_data_flow_order_on_one_cpu_and_real_time_keeps_its_priorities() {
        let c = Config::paper();
        let prio = |g: &[TaskInstance], name: &str| {
            let t = g.iter().find(|t| t.name == name).unwrap();
            (t.rt.cpu, t.rt.priority)
        };
        let ls = lockstep_instances(&c);
        assert_eq!(prio(&ls, "sensor"), (Some(0), Some(80)));
        assert_eq!(prio(&ls, "observer.4"), (Some(0), Some(79)));
        assert_eq!(prio(&ls, "controller.0"), (Some(0), Some(78)));
        assert_eq!(prio(&ls, "plant"), (Some(0), Some(77)));
        let rt = instances(&c);
        assert_eq!(prio(&rt, "plant"), (Some(0), Some(80)));
        assert_eq!(prio(&rt, "sensor"), (Some(0), Some(79)));
        assert_eq!(prio(&rt, "observer.4"), (Some(1), Some(78)));
        assert_eq!(prio(&rt, "controller.0"), (Some(1), Some(77)));
        let mut c = c;
        c.graph.lockstep_priority = 0;
        assert_eq!(prio(&lockstep_instances(&c), "plant"), (Some(0), Some(80)));
    }

    #[test]
    fn spread_vessels_alternates_the_per_vessel_tasks_over_the_cpus() {
        let cpus = flotilla_runtime::rt::cpu_count();
        let mut c = Config::paper();
        c.graph.spread_vessels = true;
        let g = instances(&c);
        let cpu = |name: &str| g.iter().find(|t| t.name == name).unwrap().rt.cpu;
        for i in 0..5 {
            assert_eq!(cpu(&format!("observer.{i}")), Some((1 + i) % cpus));
            assert_eq!(cpu(&format!("controller.{i}")), Some((1 + i) % cpus));
        }
        assert_eq!((cpu("plant"), cpu("sensor")), (Some(0), Some(0)));
        // Lockstep still pins everything to its one cpu.
        assert!(lockstep_instances(&c).iter().all(|t| t.rt.cpu == Some(0)));
        c.graph.tasks.observer.cpu = None;
        let e = c.validate("t").unwrap_err().to_string();
        assert!(e.contains("graph.spread_vessels"), "{e}");
    }
}
