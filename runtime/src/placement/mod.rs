//! Automatic placement of a real-time graph: SCHED_FIFO priorities, cpus, and a
//! schedulability check before anything starts. Generic: it sees tasks with periods,
//! deadlines, edges and execution-time estimates, nothing of an application.
//!
//! - **Priorities** ([`priorities`]): deadline-monotonic (a shorter relative deadline, the
//!   period when none is set, runs first), ties broken first along the trigger edges of
//!   event-chained releases ([`trigger_heights`]: a task released by another's publication
//!   outranks that producer, so it runs as soon as the block is out, not after the
//!   producer's own bookkeeping), then by data-flow depth (the longest chain of plain
//!   edges from a source), so that among time-triggered tasks a producer outranks its
//!   consumers; tasks of one (deadline, height, depth) share a level. Levels count down
//!   from [`PlacementOptions::priority_top`]. With every deadline equal to its period and
//!   no trigger this is rate-monotonic. A task with its own priority keeps it.
//! - **Cpus** ([`cpus`]): worst-fit decreasing by utilization C/T over the launcher's
//!   allowed cpus, after the tasks pinned by hand. A task whose output only one real-time
//!   task reads is packed with that consumer (a chain stays on one cpu, where a wake-up
//!   costs about 5-9 us against about 45 us across cores here); a chain that fits on no
//!   cpu is split into its tasks.
//! - **The check** ([`Plan::new`]): per cpu, the utilization sum C_i/T_i against the
//!   Liu-Layland bound n(2^(1/n) - 1) and the exact response-time analysis ([`rta`]) of the
//!   SCHED_FIFO tasks pinned there, and their utilization against the share of a cpu the
//!   kernel lets them use ([`rt_capacity`]). Above the bound with every response within
//!   its deadline: a warning. A response past a deadline: refused (exit 2 from the launcher,
//!   one line with the cpu, its tasks, utilization and bound) unless
//!   [`Schedulability::Warn`] or [`Schedulability::Off`].
//!
//! C comes from [`estimate`]: a task's step timed in-process (90th percentile of a short
//! calibration) plus the runtime's per-cycle cost, or a previous run's measured CPU per
//! cycle (`loop_cpu_ns / cycles` of its `report.json`).

mod choice;
pub mod estimate;
pub mod lockstep;
pub mod rta;

use serde::{Deserialize, Serialize};

use crate::graph::Graph;
use rta::RtaTask;

pub use choice::Choice;
pub use estimate::Estimate;

/// What the launcher does with the schedulability check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedulability {
    /// Refuse to start a graph whose response-time analysis fails (the default).
    #[default]
    Refuse,
    /// Start it anyway, with the figures on stderr and in the report.
    Warn,
    /// Do not check (the placement is still chosen and recorded).
    Off,
}

/// The placement's settings (an application derives them from its configuration).
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementOptions {
    /// What a failed check does.
    pub schedulability: Schedulability,
    /// The highest automatic SCHED_FIFO priority; levels count down from it (at least 1).
    pub priority_top: i32,
    /// The runtime's CPU cost per cycle beside the step (ns): timer wake-up, ports,
    /// status, bookkeeping, kernel paths.
    pub cycle_overhead_ns: u64,
    /// The runtime's further CPU cost per cycle per input the task reads (ns).
    pub input_overhead_ns: u64,
    /// In-process ticks of the calibration that times every task's step.
    pub calibrate_ticks: u64,
    /// The share of each cpu SCHED_FIFO tasks may use before the kernel throttles them
    /// (`sched_rt_runtime_us / sched_rt_period_us`, 0.95 by default; 1 when unlimited).
    /// `None`: read from the kernel by [`plan_for`] (and 1 in [`Plan::new`]).
    pub capacity: Option<f64>,
}

impl Default for PlacementOptions {
    /// Refuse, priorities from 80, 28 us per cycle and 1 us per input (measured here:
    /// docs/architecture.md, "Placement"), 200 calibration ticks.
    fn default() -> Self {
        PlacementOptions {
            schedulability: Schedulability::Refuse,
            priority_top: 80,
            cycle_overhead_ns: 28_000,
            input_overhead_ns: 1_000,
            calibrate_ticks: 200,
            capacity: None,
        }
    }
}

/// One task's placement, as the report records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacedTask {
    /// Task name.
    pub name: String,
    /// The cpu it is pinned to (`None`: not pinned).
    pub cpu: Option<usize>,
    /// Its SCHED_FIFO priority (`None`: SCHED_OTHER).
    pub priority: Option<i32>,
    /// The cpu was chosen by the placement (not set by hand).
    pub cpu_auto: bool,
    /// The priority was chosen by the placement.
    pub priority_auto: bool,
    /// Estimated execution time per cycle C (ns).
    pub c_ns: u64,
    /// Where C comes from: `"calibration"` or `"report"`.
    pub c_from: String,
    /// Period T (ns).
    pub period_ns: u64,
    /// Relative deadline D (ns).
    pub deadline_ns: u64,
    /// Worst-case response time from the analysis (ns); `None` when past the deadline or
    /// not analysed (not pinned, or SCHED_OTHER).
    pub response_ns: Option<u64>,
}

/// One cpu's load under the placement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CpuLoad {
    /// The cpu.
    pub cpu: usize,
    /// The SCHED_FIFO tasks pinned there.
    pub tasks: usize,
    /// Their utilization sum C_i / T_i.
    pub utilization: f64,
    /// The Liu-Layland bound for that many tasks.
    pub bound: f64,
    /// The share of the cpu SCHED_FIFO tasks may use ([`PlacementOptions::capacity`]).
    pub capacity: f64,
    /// Every one of them meets its deadline in the response-time analysis, and their
    /// utilization is within the capacity (above it the kernel throttles them for the
    /// rest of its period, 50 ms of every second by default).
    pub schedulable: bool,
    /// The task with the largest response time relative to its deadline, its response
    /// (ns; `None` when past the deadline) and its deadline (ns).
    pub worst: Option<(String, Option<u64>, u64)>,
}

/// The verdict of the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every cpu is under the Liu-Layland bound (and so passes the analysis).
    Schedulable,
    /// Some cpu is above the bound, but every response meets its deadline.
    AboveBound,
    /// Some response is past its deadline.
    Unschedulable,
}

/// The placement of the tasks `local` of `graph` as a real-time launch makes it: each
/// task's step calibrated in-process on `tasks` (the graph's tasks, built for it; their
/// state is advanced), C from `wcet` where it names the task, the cpus this process may
/// use, and the check.
pub fn plan_for(
    graph: &Graph,
    tasks: &mut [Box<dyn crate::task::AnyTask>],
    local: &[usize],
    wcet: &std::collections::BTreeMap<String, u64>,
    o: &PlacementOptions,
) -> Plan {
    let steps = estimate::calibrate(graph, tasks, o.calibrate_ticks);
    let est = estimate::estimates(graph, &steps, wcet, o);
    let o = PlacementOptions {
        capacity: Some(o.capacity.unwrap_or_else(rt_capacity)),
        ..o.clone()
    };
    Plan::new(graph, local, &est, &crate::rt::allowed_cpus(), &o)
}

/// The share of a cpu the kernel lets SCHED_FIFO tasks use:
/// `/proc/sys/kernel/sched_rt_runtime_us` over `sched_rt_period_us` (1 when unlimited,
/// -1, or unreadable).
pub fn rt_capacity() -> f64 {
    let read = |f: &str| -> Option<i64> {
        std::fs::read_to_string(format!("/proc/sys/kernel/{f}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    match (read("sched_rt_runtime_us"), read("sched_rt_period_us")) {
        (Some(r), Some(p)) if r >= 0 && p > 0 => (r as f64 / p as f64).min(1.0),
        _ => 1.0,
    }
}

/// [`plan_for`] an application's configuration, every task local: what `launch` would
/// choose and check in real time, without starting anything (for a benchmark's or a
/// tool's preflight).
pub fn plan_app<A: crate::app::App>(
    cfg: &A::Config,
    wcet: &std::collections::BTreeMap<String, u64>,
) -> Result<Plan, crate::app::AppError> {
    let (graph, mut tasks) = crate::app::build::<A>(cfg, &crate::app::BuildEnv::default())?;
    let local: Vec<usize> = (0..graph.len()).collect();
    let o = A::run_options(cfg).placement;
    Ok(plan_for(&graph, &mut tasks, &local, wcet, &o))
}

impl Schedulability {
    /// As a configuration writes it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Schedulability::Refuse => "refuse",
            Schedulability::Warn => "warn",
            Schedulability::Off => "off",
        }
    }
}

impl Verdict {
    /// As the report writes it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Schedulable => "schedulable",
            Verdict::AboveBound => "above_bound",
            Verdict::Unschedulable => "unschedulable",
        }
    }
}

/// A graph's placement and its check: what the launcher applies and records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Every real-time task (drain tasks are off the real-time path and left out).
    pub tasks: Vec<PlacedTask>,
    /// Per cpu with a SCHED_FIFO task pinned.
    pub cpus: Vec<CpuLoad>,
    /// The check's verdict.
    pub verdict: Verdict,
    /// What was done with it.
    pub check: Schedulability,
    /// SCHED_FIFO tasks not pinned to a cpu: the per-cpu analysis cannot hold them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unpinned: Vec<String>,
    /// Where C came from, in words.
    pub c_source: String,
}

/// Longest chain of plain edges from a source to each task (sources 0; delay edges do
/// not count, so the head of a cycle is a source).
pub fn depths(graph: &Graph) -> Vec<usize> {
    let mut d = vec![0usize; graph.len()];
    for &i in &graph.order {
        for inp in &graph.inputs[i] {
            if !inp.delay {
                d[i] = d[i].max(d[inp.producer] + 1);
            }
        }
    }
    d
}

/// How far down the trigger edges each task's publications release other tasks: 0 for a
/// task that releases none (every time-triggered graph is all 0), else 1 + the largest
/// height of the tasks its block releases. The paper's chained graph: controllers 0,
/// observers 1, sensor 2, plant 3.
///
/// Why a consumer outranks its trigger's producer: it can be released only by that
/// producer's publication, so it never delays the producer's block, only the producer's
/// bookkeeping after it (the rings, the state, the timing log, the wait), which costs
/// about 5-20 us per hop here and would otherwise sit on the sensor-to-actuator path.
pub fn trigger_heights(graph: &Graph) -> Vec<usize> {
    let mut h = vec![0usize; graph.len()];
    // Consumers before their producers: a consumer's height is final when it is used.
    for &c in graph.order.iter().rev() {
        if let Some(chain) = graph.chain(c) {
            let p = graph.inputs[c][chain.trigger].producer;
            h[p] = h[p].max(h[c] + 1);
        }
    }
    h
}

/// The relative deadline of task `i` (ns): its own, or its period.
pub fn deadline_ns(graph: &Graph, i: usize) -> u64 {
    let t = &graph.spec.tasks[i];
    if t.deadline_ns == 0 {
        t.period_ns
    } else {
        t.deadline_ns
    }
}

/// Deadline-monotonic priorities for the tasks of `tasks` that want one (`auto_priority`,
/// not a drain task), per graph task (`None`: not chosen here). Levels of (deadline,
/// trigger height, depth) count down from `top`, never below 1.
pub fn priorities(graph: &Graph, tasks: &[usize], top: i32) -> Vec<Option<i32>> {
    let depth = depths(graph);
    let height = trigger_heights(graph);
    let wants = |i: usize| {
        let t = &graph.spec.tasks[i];
        t.auto_priority && !t.drain
    };
    let mut keys: Vec<(u64, usize, usize)> = tasks
        .iter()
        .copied()
        .filter(|&i| wants(i))
        .map(|i| (deadline_ns(graph, i), height[i], depth[i]))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    let mut out = vec![None; graph.len()];
    for &i in tasks.iter().filter(|&&i| wants(i)) {
        let level = keys
            .binary_search(&(deadline_ns(graph, i), height[i], depth[i]))
            .expect("a key");
        out[i] = Some((top - level as i32).max(1));
    }
    out
}

/// Union-find root.
fn root(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Cpus for the tasks of `tasks` that want one (`auto_cpu`, not a drain task), per graph
/// task (`None`: not chosen here), from `cpus` (at least one), given each task's
/// utilization `u[i]` = C/T. Tasks pinned by hand count on their cpu first. Chains (a
/// producer with exactly one real-time consumer, both placed here) go together where the
/// chain fits within `capacity` (a utilization); the rest worst-fit decreasing.
pub fn cpus(
    graph: &Graph,
    tasks: &[usize],
    u: &[f64],
    cpus: &[usize],
    capacity: f64,
) -> Vec<Option<usize>> {
    let mut out = vec![None; graph.len()];
    if cpus.is_empty() {
        return out;
    }
    let spec = &graph.spec.tasks;
    let rt = |i: usize| !spec[i].drain;
    let wants = |i: usize| rt(i) && spec[i].auto_cpu && spec[i].cpu.is_none();
    let mut load = vec![0.0f64; cpus.len()];
    for &i in tasks.iter().filter(|&&i| rt(i) && !wants(i)) {
        if let Some(k) = spec[i].cpu.and_then(|c| cpus.iter().position(|&x| x == c)) {
            load[k] += u[i];
        }
    }
    let mine: Vec<bool> = (0..graph.len())
        .map(|i| tasks.contains(&i) && wants(i))
        .collect();
    let mut parent: Vec<usize> = (0..graph.len()).collect();
    for p in 0..graph.len() {
        if !mine[p] {
            continue;
        }
        let readers: Vec<usize> = graph
            .consumers(p)
            .into_iter()
            .filter(|&(c, j)| rt(c) && !graph.inputs[c][j].delay)
            .map(|(c, _)| c)
            .collect();
        if let [c] = readers[..] {
            if mine[c] && spec[c].period_ns == spec[p].period_ns {
                let (a, b) = (root(&mut parent, p), root(&mut parent, c));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    // Groups in graph order of their first task, then by utilization, largest first
    // (a stable sort keeps equal groups in graph order).
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut at: Vec<Option<usize>> = vec![None; graph.len()];
    for i in (0..graph.len()).filter(|&i| mine[i]) {
        let r = root(&mut parent, i);
        match at[r] {
            Some(g) => groups[g].push(i),
            None => {
                at[r] = Some(groups.len());
                groups.push(vec![i]);
            }
        }
    }
    let sum = |g: &[usize]| g.iter().map(|&i| u[i]).sum::<f64>();
    groups.sort_by(|a, b| sum(b).total_cmp(&sum(a)));
    let least = |load: &[f64]| {
        (0..load.len())
            .min_by(|&a, &b| load[a].total_cmp(&load[b]))
            .expect("a cpu")
    };
    let mut singles: Vec<usize> = Vec::new();
    for g in groups {
        let k = least(&load);
        if g.len() == 1 || load[k] + sum(&g) <= capacity {
            for &i in &g {
                out[i] = Some(cpus[k]);
            }
            load[k] += sum(&g);
        } else {
            singles.extend(g);
        }
    }
    singles.sort_by(|&a, &b| u[b].total_cmp(&u[a]));
    for i in singles {
        let k = least(&load);
        out[i] = Some(cpus[k]);
        load[k] += u[i];
    }
    out
}

impl Plan {
    /// Places the tasks `local` of `graph` (the ones this launcher starts) with execution
    /// estimates `est` (per graph task) on `allowed` cpus, and checks the result. The
    /// graph's own cpus and priorities stand where set; the chosen ones are in the plan.
    pub fn new(
        graph: &Graph,
        local: &[usize],
        est: &[Estimate],
        allowed: &[usize],
        o: &PlacementOptions,
    ) -> Plan {
        let spec = &graph.spec.tasks;
        let u: Vec<f64> = (0..graph.len())
            .map(|i| est[i].c_ns as f64 / spec[i].period_ns.max(1) as f64)
            .collect();
        let capacity = o.capacity.unwrap_or(1.0);
        let prio = priorities(graph, local, o.priority_top);
        let cpu = cpus(graph, local, &u, allowed, capacity);
        let mut tasks: Vec<PlacedTask> = local
            .iter()
            .filter(|&&i| !spec[i].drain)
            .map(|&i| PlacedTask {
                name: spec[i].name.clone(),
                cpu: cpu[i].or(spec[i].cpu),
                priority: prio[i].or(spec[i].priority),
                cpu_auto: cpu[i].is_some(),
                priority_auto: prio[i].is_some(),
                c_ns: est[i].c_ns,
                c_from: est[i].from.to_string(),
                period_ns: spec[i].period_ns,
                deadline_ns: deadline_ns(graph, i),
                response_ns: None,
            })
            .collect();
        let mut used: Vec<usize> = tasks
            .iter()
            .filter(|t| t.priority.is_some())
            .filter_map(|t| t.cpu)
            .collect();
        used.sort_unstable();
        used.dedup();
        let mut loads = Vec::new();
        for c in used {
            let on: Vec<usize> = (0..tasks.len())
                .filter(|&k| tasks[k].cpu == Some(c) && tasks[k].priority.is_some())
                .collect();
            let set: Vec<RtaTask> = on
                .iter()
                .map(|&k| RtaTask {
                    c_ns: tasks[k].c_ns,
                    t_ns: tasks[k].period_ns,
                    d_ns: tasks[k].deadline_ns,
                    priority: tasks[k].priority.unwrap_or(0),
                })
                .collect();
            let r = rta::response_times(&set);
            let mut worst: Option<(usize, f64)> = None;
            for (n, &k) in on.iter().enumerate() {
                tasks[k].response_ns = r[n];
                let rel = r[n].map_or(f64::INFINITY, |r| r as f64 / set[n].d_ns.max(1) as f64);
                if worst.is_none_or(|(_, w)| rel > w) {
                    worst = Some((k, rel));
                }
            }
            let utilization = rta::utilization(&set);
            loads.push(CpuLoad {
                cpu: c,
                tasks: set.len(),
                utilization,
                bound: rta::liu_layland_bound(set.len()),
                capacity,
                schedulable: r.iter().all(Option::is_some) && utilization <= capacity,
                worst: worst.map(|(k, _)| {
                    (
                        tasks[k].name.clone(),
                        tasks[k].response_ns,
                        tasks[k].deadline_ns,
                    )
                }),
            });
        }
        let verdict = if loads.iter().any(|l| !l.schedulable) {
            Verdict::Unschedulable
        } else if loads.iter().any(|l| l.utilization > l.bound) {
            Verdict::AboveBound
        } else {
            Verdict::Schedulable
        };
        let unpinned = tasks
            .iter()
            .filter(|t| t.priority.is_some() && t.cpu.is_none())
            .map(|t| t.name.clone())
            .collect();
        let c_source = estimate::describe(est, local, o);
        Plan {
            tasks,
            cpus: loads,
            verdict,
            check: o.schedulability,
            unpinned,
            c_source,
        }
    }

    /// The placement of task `name`: (cpu, priority) where the plan chose them.
    pub fn chosen(&self, name: &str) -> (Option<usize>, Option<i32>) {
        self.tasks
            .iter()
            .find(|t| t.name == name)
            .map_or((None, None), |t| {
                (
                    t.cpu.filter(|_| t.cpu_auto),
                    t.priority.filter(|_| t.priority_auto),
                )
            })
    }

    /// One line: each cpu's tasks, utilization against the bound, and the analysis.
    pub fn summary(&self) -> String {
        let cpus: Vec<String> = self
            .cpus
            .iter()
            .map(|l| {
                let over = if l.utilization > l.capacity {
                    format!(
                        ", above the {:.2} the kernel lets SCHED_FIFO use (sched_rt_runtime_us)",
                        l.capacity
                    )
                } else {
                    String::new()
                };
                let worst = match &l.worst {
                    Some((n, Some(r), d)) => format!(
                        "worst response {:.0} us of {:.0} ({n})",
                        *r as f64 / 1e3,
                        *d as f64 / 1e3
                    ),
                    Some((n, None, d)) => {
                        format!("task {n:?} misses its {:.0}-us deadline", *d as f64 / 1e3)
                    }
                    None => String::new(),
                };
                let rta_ok = l.worst.as_ref().is_none_or(|w| w.1.is_some());
                format!(
                    "cpu {}: {} tasks, utilization {:.3}{over}, Liu-Layland bound {:.3}, response-time analysis {} ({worst})",
                    l.cpu,
                    l.tasks,
                    l.utilization,
                    l.bound,
                    if rta_ok { "passes" } else { "fails" },
                )
            })
            .collect();
        let mut s = cpus.join("; ");
        if !self.unpinned.is_empty() {
            s.push_str(&format!(
                "; not analysed (SCHED_FIFO, not pinned): {}",
                self.unpinned.join(", ")
            ));
        }
        format!("{s}; C: {}", self.c_source)
    }

    /// The one-line refusal when the check refuses this plan.
    pub fn refusal(&self) -> Option<String> {
        (self.verdict == Verdict::Unschedulable && self.check == Schedulability::Refuse).then(|| {
            format!(
                "schedulability: the graph is not schedulable on the cpus it may use: {}; allowed: fewer tasks, a longer period, more cpus, or the check set to \"warn\" or \"off\"",
                self.summary()
            )
        })
    }

    /// The warning to print when the plan starts although it is above the bound or
    /// unschedulable.
    pub fn warning(&self) -> Option<String> {
        match (self.verdict, self.check) {
            (_, Schedulability::Off) | (Verdict::Schedulable, _) => None,
            (Verdict::AboveBound, _) => Some(format!(
                "schedulability: above the Liu-Layland bound, but the response-time analysis passes: {}",
                self.summary()
            )),
            (Verdict::Unschedulable, _) => Some(format!(
                "schedulability: not schedulable, started anyway: {}",
                self.summary()
            )),
        }
    }
}

#[cfg(test)]
mod tests;
