//! The fleet's deployment shape of the paper's graph (`[deployment] shape = "vessels"`,
//! issue 18; the tasks are [`flotilla_tasks::shape`]): as data, per vessel.
//!
//! | task | kind | inputs | output | host in `configs/paper-hosts.toml` |
//! |---|---|---|---|---|
//! | `leader` | leader | none (every `deployment.leader_rate_hz`) | `leader` | leader |
//! | `plant` | plant | `command/<i>` for every i (delay edges) | `plant` | sea |
//! | `port.<i>` | port | `plant` | `vessel/<i>` | sea |
//! | `sensor.<i>` | sensor | `vessel/<i>` | `sensor/<i>` | vessel i |
//! | `observer.<i>` | observer | `sensor/<i>`, `vessel/<i>` | `disturbance/<i>` | vessel i |
//! | `controller.<i>` | controller | `sensor/<i>`, `disturbance/<i>`, `leader` (delay edge) | `command/<i>` | vessel i |
//! | `telemetry.<i>` | telemetry | `sensor/<i>`, `disturbance/<i>`, `command/<i>` | `telemetry/<i>` | vessel i |
//! | `uplink.<i>` | uplink | `telemetry/<i>` | `uplink/<i>` | sea |
//! | `recorder` | recorder (drain) | `plant`, every `uplink/<i>` | `recorder` | sea |
//!
//! Why ports and uplinks: the plant integrates the fleet as one (one fleet block, as in
//! the paper's graph), and a task has one output. A port per vessel publishes that
//! vessel's state alone, so that what crosses to a vessel's host is one vessel's block,
//! never the fleet's; and the recorder, a drain task, may only read topics of its own
//! host: a telemetry task per vessel on the vessel's host puts its measurement, estimate
//! and command into one block (one crossing topic instead of three: the sea's bridge
//! receives 10 topics at 1 kHz, not 15), and an uplink per vessel on the sea republishes
//! it there. Ports, telemetry and uplinks are copies: in the logical executors they run
//! in the same tick as their inputs, so the recorder sees each step's measurement,
//! estimate and command as in the paper's graph.
//!
//! Real-time timing: the leader takes the sensor kind's CPU and priority at phase 0, the
//! ports the plant's 50 us after it, the telemetry tasks and uplinks the recorder's
//! (SCHED_OTHER, unpinned) at 900 and 950 us; sensors, observers and controllers their
//! own kinds'.

use flotilla_runtime::graph::{Edge, GraphSpec, TaskSpec};
use flotilla_runtime::placement::Choice;
use flotilla_runtime::task::{boxed, AnyTask};
use flotilla_tasks::shape::{
    LeaderTask, PortTask, UplinkTask, VesselControllerTask, VesselObserverTask, VesselSensorTask,
};

use crate::config::{Config, MissPolicy, Release, TaskTiming};

/// Phase of the ports after the plant (us).
const PORT_AFTER_US: f64 = 50.0;
/// Phase of the telemetry tasks (us): after the last controller of a small fleet.
const UPLINK_PHASE_US: f64 = 900.0;
/// Phase of the uplinks after the telemetry tasks (us).
const UPLINK_AFTER_US: f64 = 50.0;
/// SCHED_FIFO priority of the telemetry tasks and the uplinks (real time): below the
/// bridges' default 70 (`bridge_priority` of a hosts file), which carry the commands,
/// above every SCHED_OTHER process. With the recorder's timing (SCHED_OTHER, miss policy
/// `continue`) they starved behind the real-time bridges and other builds on a loaded
/// 2-CPU machine, ran up to a second late, and the supervisor reported them stopped;
/// above the bridges (76) they delayed the commands (p50 6-8 ms instead of 0.5-1.1 ms at
/// the sea, 114-130 fail-safe engagements instead of 15-18; docs/multi-host.md, "The
/// bridges' priority"). They also skip the releases that passed ([`MissPolicy::Skip`])
/// rather than run a backlog: what they carry is recorded, and a late copy is worth less
/// than the next fresh one.
const RELAY_PRIORITY: i32 = 60;

impl Config {
    /// The `vessels` deployment shape's graph (module docs), every task on the `local`
    /// host: a hosts file places them.
    pub fn shape_graph_spec(&self) -> GraphSpec {
        let n = self.vessels.len();
        let tick_ns = (self.step * 1e9).round() as u64;
        let tt = &self.graph.tasks;
        let per = |kind: &str, i: usize, t: &TaskTiming, inputs: Vec<Edge>, out: String| {
            let mut s = self.task_spec(kind, i, t, inputs);
            s.name = format!("{kind}.{i}");
            s.output = out;
            s
        };
        // Event-chained kinds (`release = "chained"`): released by the vessel's own chain,
        // the port's state, the sensor's block, the observer's. On a vessel's own host the
        // port's state arrives through the bridge, which notifies the sensor.
        let chained = |mut s: TaskSpec, t: &TaskTiming, trigger: &str| {
            if t.release == Release::Chained {
                s.trigger = Some(trigger.to_owned());
            }
            s
        };
        let mut tasks = Vec::with_capacity(6 * n + 3);
        let mut leader = self.task_spec(
            "leader",
            0,
            &TaskTiming {
                phase_us: 0.0,
                ..tt.sensor.clone()
            },
            Vec::new(),
        );
        leader.period_ns = tick_ns * self.leader_period_steps();
        tasks.push(leader);
        tasks.push(
            self.task_spec(
                "plant",
                0,
                &tt.plant,
                (0..n)
                    .map(|i| Edge::delayed(format!("command/{i}")))
                    .collect(),
            ),
        );
        let port = TaskTiming {
            phase_us: tt.plant.phase_us + PORT_AFTER_US,
            ..tt.plant.clone()
        };
        for i in 0..n {
            tasks.push(per(
                "port",
                i,
                &port,
                vec![Edge::on("plant")],
                format!("vessel/{i}"),
            ));
        }
        for i in 0..n {
            let v = format!("vessel/{i}");
            let (s, d) = (format!("sensor/{i}"), format!("disturbance/{i}"));
            tasks.push(chained(
                per("sensor", i, &tt.sensor, vec![Edge::on(&v)], s.clone()),
                &tt.sensor,
                &v,
            ));
            tasks.push(chained(
                per(
                    "observer",
                    i,
                    &tt.observer,
                    vec![Edge::on(&s), Edge::on(&v)],
                    d.clone(),
                ),
                &tt.observer,
                &s,
            ));
            tasks.push(chained(
                per(
                    "controller",
                    i,
                    &tt.controller,
                    // The broadcast over a delay edge: a step's command uses the broadcast of
                    // the step before (a radio's arrival), and it is no part of the chain's
                    // sample time (`sample_ns`: the oldest of the plain inputs), which the
                    // sea checks against `graph.stale_after`: a 50-ms-old broadcast is the
                    // reference's age, not the measurement's.
                    vec![Edge::on(&s), Edge::on(&d), Edge::delayed("leader")],
                    format!("command/{i}"),
                ),
                &tt.controller,
                &d,
            ));
        }
        let uplink = TaskTiming {
            phase_us: UPLINK_PHASE_US,
            priority: Choice::Fixed(RELAY_PRIORITY),
            policy: MissPolicy::Skip,
            ..tt.recorder.clone()
        };
        for i in 0..n {
            let inputs = ["sensor", "disturbance", "command"]
                .iter()
                .map(|t| Edge::on(format!("{t}/{i}")))
                .collect();
            tasks.push(per(
                "telemetry",
                i,
                &uplink,
                inputs,
                format!("telemetry/{i}"),
            ));
        }
        let relay = TaskTiming {
            phase_us: UPLINK_PHASE_US + UPLINK_AFTER_US,
            priority: Choice::Fixed(RELAY_PRIORITY),
            policy: MissPolicy::Skip,
            ..tt.recorder.clone()
        };
        for i in 0..n {
            let inputs = vec![Edge::on(format!("telemetry/{i}"))];
            tasks.push(per("uplink", i, &relay, inputs, format!("uplink/{i}")));
        }
        let mut rec = vec![Edge::on("plant")];
        rec.extend((0..n).map(|i| Edge::on(format!("uplink/{i}"))));
        tasks.push(self.task_spec("recorder", 0, &tt.recorder, rec));
        GraphSpec {
            tick_ns,
            tasks,
            hosts: Vec::new(),
        }
    }
}

/// The task of the shape's kinds that differ from the paper graph's (`None`: the paper's
/// own, the plant and the recorder).
pub fn build(cfg: &Config, spec: &TaskSpec) -> Result<Option<Box<dyn AnyTask>>, String> {
    let s = cfg.setup();
    let i = spec.index;
    Ok(Some(match spec.kind.as_str() {
        "leader" => boxed(LeaderTask::new(&s)),
        "port" => boxed(PortTask::new(i)),
        "sensor" => boxed(VesselSensorTask::new(&s, i)),
        "observer" => boxed(VesselObserverTask::new(&s, i)),
        "controller" => {
            let nan = (cfg.faults.nan_task.as_deref() == Some(spec.name.as_str()))
                .then_some(cfg.faults.nan_at_s);
            boxed(VesselControllerTask::new(&s, i, cfg.deployment.leader_between).with_nan_at(nan))
        }
        "telemetry" => boxed(UplinkTask::new(i)),
        "uplink" => boxed(flotilla_runtime::task::Relay::<
            flotilla_ipc_types::UplinkBlock,
        >::default()),
        _ => return Ok(None),
    }))
}

#[cfg(test)]
mod tests {
    use flotilla_ipc_types::LeaderBlock;
    use flotilla_tasks::shape::{Between, VesselControllerTask};

    use crate::config::Config;

    /// The paper with the `vessels` shape.
    pub(crate) fn shaped(extra: &str) -> Config {
        Config::parse(
            &format!(
                "{}\n[deployment]\nshape = \"vessels\"\n{extra}\n",
                crate::config::PAPER_TOML
            ),
            "shape.toml",
        )
        .unwrap()
    }

    #[test]
    fn chained_kinds_follow_each_vessels_own_chain_and_timed_ones_have_no_trigger() {
        let trig = |c: &Config| -> Vec<(String, Option<String>)> {
            c.graph_spec()
                .tasks
                .iter()
                .map(|t| (t.name.clone(), t.trigger.clone()))
                .collect()
        };
        assert!(trig(&shaped("")).iter().all(|(_, t)| t.is_none()));
        let toml = crate::config::PAPER_TOML.replace(
            "[graph.tasks.sensor]",
            "[graph.tasks.sensor]\nrelease = \"chained\"",
        );
        let toml = toml.replace(
            "[graph.tasks.observer]",
            "[graph.tasks.observer]\nrelease = \"chained\"",
        );
        let toml = toml.replace(
            "[graph.tasks.controller]",
            "[graph.tasks.controller]\nrelease = \"chained\"",
        );
        let c = Config::parse(
            &format!("{toml}\n[deployment]\nshape = \"vessels\"\n"),
            "chained.toml",
        )
        .unwrap();
        let t = trig(&c);
        let of = |name: &str| t.iter().find(|(n, _)| n == name).unwrap().1.clone();
        for i in 0..c.vessels.len() {
            assert_eq!(of(&format!("sensor.{i}")), Some(format!("vessel/{i}")));
            assert_eq!(of(&format!("observer.{i}")), Some(format!("sensor/{i}")));
            assert_eq!(
                of(&format!("controller.{i}")),
                Some(format!("disturbance/{i}"))
            );
            assert_eq!(of(&format!("port.{i}")), None);
        }
        flotilla_runtime::graph::Graph::structure(c.graph_spec()).expect("a valid chained graph");
    }

    #[test]
    fn the_shape_is_a_valid_graph_with_one_vessels_blocks_crossing() {
        let c = shaped("");
        let g = flotilla_runtime::graph::Graph::structure(c.graph_spec()).unwrap();
        let names: Vec<&str> = g.spec.tasks.iter().map(|t| t.name.as_str()).collect();
        let n = c.vessels.len();
        assert_eq!(names.len(), 6 * n + 3);
        for i in 0..n {
            for k in [
                "port",
                "sensor",
                "observer",
                "controller",
                "telemetry",
                "uplink",
            ] {
                assert!(names.contains(&format!("{k}.{i}").as_str()), "{k}.{i}");
            }
        }
        let leader = &g.spec.tasks[0];
        assert_eq!(leader.period_ns, 50 * g.spec.tick_ns, "20 Hz at 1 ms");
        // Nobody but the ports reads the fleet block: it stays on the sea.
        let fleet_readers: Vec<&str> = g
            .spec
            .tasks
            .iter()
            .filter(|t| t.inputs.iter().any(|e| e.topic == "plant"))
            .map(|t| t.kind.as_str())
            .collect();
        assert!(fleet_readers
            .iter()
            .all(|k| *k == "port" || *k == "recorder"));
    }

    #[test]
    fn staleness_counts_updates_stale_steps_and_sequence_gaps() {
        let setup = Config::paper().setup();
        let mut c = VesselControllerTask::new(&setup, 0, Between::Hold);
        let mut l = LeaderBlock::default();
        for (seq, fresh) in [(0, true), (0, false), (0, false), (3, true), (3, false)] {
            l.header.seq = seq;
            c.count(&l, fresh, 0.01 * (seq + 1) as f64);
        }
        let s = c.staleness();
        assert_eq!(
            (s.updates, s.stale_cycles, s.longest_stale_cycles, s.lost),
            (2, 3, 2, 2)
        );
        assert!((s.age_max_s - 0.04).abs() < 1e-12);
    }
}
