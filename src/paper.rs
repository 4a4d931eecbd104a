//! The paper's application on the runtime: its task types, and its graph as a template
//! expanded per vessel from `[graph]` of the configuration (docs/architecture.md 2).
//!
//! Tasks (start order), their inputs and output topics:
//!
//! | task | kind | inputs | output |
//! |---|---|---|---|
//! | `plant` | plant | `command/<i>` for every i (delay edges: the cycle's close) | `plant` |
//! | `sensor` | sensor | `plant` | `sensor` |
//! | `observer.<i>` | observer | `sensor`, `plant` | `disturbance/<i>` |
//! | `controller.<i>` | controller | `sensor`, `disturbance/<i>` | `command/<i>` |
//! | `recorder` | recorder | `plant`, `sensor`, every `disturbance/<i>`, every `command/<i>` | `recorder` |

use flotilla_runtime::app::{App, BuildEnv, RunOptions};
use flotilla_runtime::exec::process::Mode;
use flotilla_runtime::graph::{Edge, GraphSpec, TaskSpec};
use flotilla_runtime::task::{boxed, AnyTask};
use flotilla_runtime::transport::Wake;
use flotilla_tasks::roles::{ControllerTask, ObserverTask, PlantProcess, SensorTask};

use crate::config::{Config, LockstepWake, Release, TaskTiming};
use crate::record::RecorderTask;

/// The paper's application.
pub struct Paper;

/// The output topic of a task kind and vessel.
pub fn topic(kind: &str, i: usize) -> String {
    match kind {
        "observer" => format!("disturbance/{i}"),
        "controller" => format!("command/{i}"),
        k => k.to_string(),
    }
}

/// The task name of a kind and vessel.
pub fn task_name(kind: &str, i: usize) -> String {
    match kind {
        "observer" | "controller" => format!("{kind}.{i}"),
        k => k.to_string(),
    }
}

impl Config {
    /// The process graph of this configuration, as data.
    pub fn graph_spec(&self) -> GraphSpec {
        if self.vessel_shape() {
            return self.shape_graph_spec();
        }
        let n = self.vessels.len();
        let tick_ns = (self.step * 1e9).round() as u64;
        let g = &self.graph;
        let task = |kind: &str, i: usize, t: &TaskTiming, inputs: Vec<Edge>| {
            self.task_spec(kind, i, t, inputs)
        };
        // Event-chained kinds: released by their chain input (the first plain input
        // below: the plant's block, the sensor's, the observer's, the controller's).
        let chained = |mut t: TaskSpec, timing: &TaskTiming, trigger: String| {
            if timing.release == Release::Chained {
                t.trigger = Some(trigger);
            }
            t
        };
        let tt = &g.tasks;
        let mut tasks = Vec::with_capacity(2 * n + 3);
        let to_plant = |i: usize| {
            if self.study.links {
                format!("link/{i}")
            } else {
                topic("controller", i)
            }
        };
        tasks.push(task(
            "plant",
            0,
            &tt.plant,
            (0..n).map(|i| Edge::delayed(to_plant(i))).collect(),
        ));
        tasks.push(chained(
            task("sensor", 0, &tt.sensor, vec![Edge::on("plant")]),
            &tt.sensor,
            "plant".into(),
        ));
        for i in 0..n {
            let mut inputs = vec![Edge::on("sensor"), Edge::on("plant")];
            if self.study.observer_computed {
                inputs.push(Edge::delayed(topic("controller", i)));
            }
            tasks.push(chained(
                task("observer", i, &tt.observer, inputs),
                &tt.observer,
                "sensor".into(),
            ));
        }
        for i in 0..n {
            tasks.push(chained(
                task(
                    "controller",
                    i,
                    &tt.controller,
                    vec![Edge::on("sensor"), Edge::on(topic("observer", i))],
                ),
                &tt.controller,
                topic("observer", i),
            ));
        }
        if self.study.links {
            for i in 0..n {
                let mut l = task(
                    "controller",
                    i,
                    &tt.controller,
                    vec![Edge::on(topic("controller", i))],
                );
                l.name = format!("link.{i}");
                l.kind = "link".into();
                l.output = format!("link/{i}");
                tasks.push(l);
            }
        }
        let mut rec = vec![Edge::on("plant"), Edge::on("sensor")];
        rec.extend((0..n).map(|i| Edge::on(topic("observer", i))));
        rec.extend((0..n).map(|i| Edge::on(topic("controller", i))));
        tasks.push(task("recorder", 0, &tt.recorder, rec));
        GraphSpec {
            tick_ns,
            tasks,
            hosts: Vec::new(),
        }
    }

    /// The task of `kind` (vessel `i`) with timing `t` and `inputs`, named and publishing
    /// as the paper's graph does ([`task_name`], [`topic`]).
    pub fn task_spec(&self, kind: &str, i: usize, t: &TaskTiming, inputs: Vec<Edge>) -> TaskSpec {
        let tick_ns = (self.step * 1e9).round() as u64;
        let cpus = flotilla_runtime::rt::cpu_count();
        let g = &self.graph;

        let per_vessel = matches!(kind, "observer" | "controller");
        let (cpu, auto_cpu) = t.cpu.split();
        let cpu = match cpu {
            Some(c) if g.spread_vessels && per_vessel => Some((c + i) % cpus),
            c => c,
        };
        let (priority, auto_priority) = t.priority.split();
        let period_ns = if kind == "recorder" {
            // The recorder's period is how often it drains its rings: 10 ms.
            tick_ns * (10_000_000 / tick_ns).max(1)
        } else {
            t.period_us
                .map(|p| (p * 1e3).round() as u64)
                .unwrap_or(tick_ns)
        };
        TaskSpec {
            name: task_name(kind, i),
            kind: kind.into(),
            index: i,
            period_ns,
            phase_ns: ((t.phase_us + t.stagger_us * i as f64) * 1e3).round() as u64,
            deadline_ns: t.deadline_us.map(|d| (d * 1e3).round() as u64).unwrap_or(0),
            policy: t.policy,
            cpu,
            priority: priority.map(|p| {
                if per_vessel {
                    p - t.priority_step * i as i32
                } else {
                    p
                }
            }),
            inputs,
            output: topic(kind, i),
            // The recorder takes every sample, off the real-time path.
            drain: kind == "recorder",
            host: flotilla_runtime::graph::LOCAL_HOST.into(),
            trigger: None,
            auto_cpu,
            auto_priority,
        }
    }
}

impl App for Paper {
    type Config = Config;

    fn graph(cfg: &Config) -> GraphSpec {
        cfg.graph_spec()
    }

    fn build(cfg: &Config, spec: &TaskSpec, env: &BuildEnv) -> Result<Box<dyn AnyTask>, String> {
        if cfg.vessel_shape() {
            if let Some(t) = crate::shape::build(cfg, spec)? {
                return Ok(t);
            }
        }
        let s = cfg.setup();
        let i = spec.index;
        Ok(match spec.kind.as_str() {
            "plant" => boxed(PlantProcess::new(&s)),
            "sensor" => boxed(SensorTask::new(&s)),
            "observer" => boxed(ObserverTask::new(&s, i).with_computed(cfg.study.observer_computed)),
            "link" => boxed(flotilla_runtime::task::Relay::<flotilla_ipc_types::CommandBlock>::default()),
            "controller" => {
                let nan = (cfg.faults.nan_task.as_deref() == Some(spec.name.as_str()))
                    .then_some(cfg.faults.nan_at_s);
                boxed(ControllerTask::new(&s, i).with_nan_at(nan))
            }
            "recorder" => boxed(RecorderTask::new(cfg, env).map_err(|e| format!("{e:#}"))?),
            k => {
                return Err(format!(
                    "`kind` {k:?} is not a task type of flotilla (known: plant, sensor, observer, controller, recorder, link; with `deployment.shape = \"vessels\"` also leader, port, telemetry, uplink)"
                ))
            }
        })
    }

    /// Every value in its documented range ([`Config::validate`]), for a run folder's
    /// `config.resolved.json` exactly as for a user's file.
    fn validate(cfg: &Config) -> Result<(), String> {
        cfg.validate("config.resolved.json")
            .map_err(|e| e.to_string())
    }

    /// The barrier's verdict ([`crate::launch::verdict`]): a run whose true constraint
    /// ratio reached 1, or whose state went non-finite, did not succeed.
    fn judge(
        cfg: &Config,
        names: &[String],
        results: &[Option<flotilla_runtime::app::TaskResult>],
    ) -> Option<flotilla_runtime::launch::Verdict> {
        crate::launch::verdict(cfg, names, results)
    }

    /// Each vessel's barrier on its own ([`crate::launch::vessel_verdicts`]): across hosts
    /// a lost vessel host loses its vessel, and the others are judged without it.
    fn judge_parts(
        _cfg: &Config,
        names: &[String],
        results: &[Option<flotilla_runtime::app::TaskResult>],
    ) -> Vec<flotilla_runtime::launch::PartVerdict> {
        crate::launch::vessel_verdicts(names, results)
    }

    fn run_options(cfg: &Config) -> RunOptions {
        let g = &cfg.graph;
        let mut o = RunOptions::new(cfg.duration);
        o.mlockall = g.mlockall;
        o.timer_slack_ns = Some(g.timer_slack_ns);
        o.timing_log_s = g.timing_log_s;
        o.cpu_sample_every = g.cpu_sample_every;
        o.lockstep_cpu = g.lockstep_cpu;
        o.outage_cycles = g.outage_after_cycles;
        o.lockstep_priority = g.lockstep_priority;
        o.placement.schedulability = g.schedulability;
        o.placement.cycle_overhead_ns = (g.cycle_overhead_us * 1e3).round() as u64;
        o.placement.input_overhead_ns = (g.input_overhead_us * 1e3).round() as u64;
        o.wake = match g.lockstep_wake {
            LockstepWake::Futex => Wake::Futex,
            LockstepWake::Semaphore => Wake::Semaphore,
            LockstepWake::Iceoryx2 => Wake::Iceoryx2,
        };
        o.inject = vec![cfg.inject.clone()];
        o.inject.extend(cfg.study.inject.iter().cloned());
        o.slow_start = cfg
            .faults
            .slow_start_task
            .clone()
            .map(|t| (t, cfg.faults.slow_start_ms));
        o
    }
}

/// The build environment of a run of `mode` writing into `out`.
pub fn env(out: Option<&std::path::Path>, mode: Option<Mode>) -> BuildEnv {
    BuildEnv {
        out: out.map(|p| p.to_path_buf()),
        mode,
    }
}

#[cfg(test)]
mod plant_tests {
    use flotilla_ipc_types::{CommandBlock, PlantBlock};
    use flotilla_runtime::task::{Clock, Inputs, Slot, StepContext, Task};
    use flotilla_tasks::roles::PlantProcess;

    #[test]
    fn the_plant_refuses_commands_it_cannot_apply() {
        let cfg = crate::config::Config::paper();
        let n = cfg.vessels.len();
        let mut plant = PlantProcess::new(&cfg.setup());
        let mut cmds: Vec<CommandBlock> = (0..n)
            .map(|i| CommandBlock {
                vessel: i as u32,
                tau: [1.0, 0.0, 0.0],
                ..Default::default()
            })
            .collect();
        cmds[0].tau = [f64::NAN, 0.0, 0.0];
        cmds[1].tau = [cfg.controller.tau_max[0] * 2.0, 0.0, 0.0];
        cmds[2].vessel = 3;
        let src: Vec<Slot<'_>> = cmds.iter().map(|c| Slot::new(Some(c), true)).collect();
        let mut out = PlantBlock::default();
        for k in 0..3 {
            let ctx = StepContext {
                tick: k,
                k,
                t: k as f64 * cfg.step,
                period_s: cfg.step,
                clock: Clock::Logical,
            };
            plant.step(&ctx, &Inputs::new(&src), &mut out);
        }
        let r = plant.report().unwrap();
        // Steps 1 and 2 apply the commands of the tick before: three bad ones each.
        assert_eq!(r["commands_refused"], 6, "{r}");
        assert!(out.vessels[..n]
            .iter()
            .all(|v| v.eta.iter().chain(&v.nu).all(|x| x.is_finite())));
    }
}

#[cfg(test)]
mod restore_tests {
    use flotilla_ipc_types::{ControllerStateBlock, ObserverStateBlock};
    use flotilla_tasks::roles::{ControllerTask, ObserverTask};

    #[test]
    fn a_forged_state_is_refused_and_a_saved_one_restores() {
        let cfg = crate::config::Config::paper();
        let s = cfg.setup();
        let mut c = ControllerTask::new(&s, 1);
        let mut good = ControllerStateBlock::default();
        c.save(&mut good);
        assert_eq!(c.restore(&good), Ok(()));
        let mut nan = good;
        nan.weights[0][1] = f64::NAN;
        let e = c.restore(&nan).unwrap_err();
        assert!(e.contains("weights[0]") && e.contains("not finite"), "{e}");
        let mut big = good;
        big.last_tau[0] = cfg.controller.tau_max[0] * 10.0;
        assert!(c.restore(&big).unwrap_err().contains("tau_max"));
        let mut other = good;
        other.vessel = 2;
        assert!(c.restore(&other).unwrap_err().contains("vessel 2"));
        let mut nodes = good;
        nodes.nodes += 1;
        assert!(c.restore(&nodes).unwrap_err().contains("RBF nodes"));
        let mut o = ObserverTask::new(&s, 0);
        let mut ob = ObserverStateBlock::default();
        o.save(&mut ob);
        assert_eq!(o.restore(&ob), Ok(()));
        ob.prev_est[2] = f64::INFINITY;
        assert!(o.restore(&ob).unwrap_err().contains("prev_est"));
    }
}
