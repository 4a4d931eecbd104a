//! Where a task's execution time per cycle C comes from, for the placement and its check.
//!
//! - **Calibration** (the default, from a fresh clone with no argument): the launcher
//!   builds every task anyway to validate the graph; it then steps them in-process for
//!   [`PlacementOptions::calibrate_ticks`] ticks and takes each task's 90th-percentile step
//!   time (not the largest: the launcher runs at SCHED_OTHER, and a preemption during the
//!   calibration on a loaded machine lands in a few samples; at the 99th percentile one
//!   such sample refused a fleet that an earlier calibration accepted), and adds the runtime's per-cycle cost, which the in-process step does not
//!   have: [`PlacementOptions::cycle_overhead_ns`] plus
//!   [`PlacementOptions::input_overhead_ns`] per input. Those two are figures measured on
//!   this machine's real-time graph (loop CPU per cycle minus the step), not measured at
//!   each launch: an application may set its own.
//! - **A previous run** (`wcet` of the launch options; the paper's `launch --wcet-from
//!   FILE`): each task's `loop_cpu_ns / cycles` from that run's `report.json`, the CPU the
//!   scheduler counted for its loop, kernel paths and runtime included. A task the file
//!   does not name is calibrated.
//!
//! Either is a mean or a high percentile, not a proven worst case: the check says whether
//! the graph can be scheduled with these costs, and a margin is the user's to add.

use std::collections::BTreeMap;
use std::path::Path;

use super::PlacementOptions;
use crate::graph::Graph;

/// One task's execution time per cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Estimate {
    /// The step alone, timed in-process (ns; 0 when not timed).
    pub step_ns: u64,
    /// C: what the placement and the check use (ns).
    pub c_ns: u64,
    /// `"calibration"` or `"report"`.
    pub from: &'static str,
}

/// The 90th percentile of each task's step time over a short in-process run
/// ([`crate::exec::inprocess::step_times_ns`]), per graph task.
pub fn calibrate(
    graph: &Graph,
    tasks: &mut [Box<dyn crate::task::AnyTask>],
    ticks: u64,
) -> Vec<u64> {
    crate::exec::inprocess::step_times_ns(graph, tasks, ticks)
        .into_iter()
        .map(|mut v| {
            v.sort_unstable();
            if v.is_empty() {
                0
            } else {
                v[((v.len() - 1) * 90) / 100]
            }
        })
        .collect()
}

/// C per graph task: the measured figure of `measured` (by task name) where it has one,
/// else the calibrated step plus the runtime's per-cycle cost.
pub fn estimates(
    graph: &Graph,
    step_ns: &[u64],
    measured: &BTreeMap<String, u64>,
    o: &PlacementOptions,
) -> Vec<Estimate> {
    (0..graph.len())
        .map(|i| {
            let t = &graph.spec.tasks[i];
            let step = step_ns.get(i).copied().unwrap_or(0);
            match measured.get(&t.name) {
                Some(&c) => Estimate {
                    step_ns: step,
                    c_ns: c,
                    from: "report",
                },
                None => Estimate {
                    step_ns: step,
                    c_ns: step
                        + o.cycle_overhead_ns
                        + o.input_overhead_ns * graph.inputs[i].len() as u64,
                    from: "calibration",
                },
            }
        })
        .collect()
}

/// The estimates' source in words, for the plan.
pub fn describe(est: &[Estimate], local: &[usize], o: &PlacementOptions) -> String {
    let from_report = local.iter().filter(|&&i| est[i].from == "report").count();
    let calibrated = format!(
        "90th percentile of {} in-process steps + {:.1} us per cycle + {:.1} us per input",
        o.calibrate_ticks,
        o.cycle_overhead_ns as f64 / 1e3,
        o.input_overhead_ns as f64 / 1e3
    );
    match from_report {
        0 => calibrated,
        n if n == local.len() => "a previous run's loop_cpu_ns / cycles".into(),
        n => format!("a previous run's loop_cpu_ns / cycles for {n} tasks, else {calibrated}"),
    }
}

/// Each task's CPU per cycle (`loop_cpu_ns / cycles`, ns) from a run's `report.json`:
/// every object of its `tasks` array with a `name`, a `loop_cpu_ns` and `cycles` above 0.
/// The error is one line naming the file.
pub fn wcet_from_report(path: &Path) -> Result<BTreeMap<String, u64>, String> {
    let bytes = crate::app::read_at_most(path, 64 << 20)
        .map_err(|e| format!("--wcet-from {}: {e}", path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| format!("--wcet-from {}: not JSON: {e}", path.display()))?;
    let tasks = v
        .get("tasks")
        .and_then(|t| t.as_array())
        .ok_or_else(|| format!("--wcet-from {}: no `tasks` array", path.display()))?;
    let mut m = BTreeMap::new();
    for t in tasks {
        let name = t.get("name").and_then(|n| n.as_str());
        let cpu = t.get("loop_cpu_ns").and_then(|n| n.as_u64());
        let cycles = t.get("cycles").and_then(|n| n.as_u64()).filter(|&c| c > 0);
        if let (Some(n), Some(cpu), Some(c)) = (name, cpu, cycles) {
            m.insert(n.to_string(), cpu.div_ceil(c));
        }
    }
    if m.is_empty() {
        return Err(format!(
            "--wcet-from {}: no task with `loop_cpu_ns` and `cycles` (a real-time run's report.json has them)",
            path.display()
        ));
    }
    Ok(m)
}
