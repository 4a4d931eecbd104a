//! The process graph's sections (`[graph]`, `[graph.tasks.<kind>]`): the real-time and
//! lockstep executors' settings, each task kind's timing, and how a CPU index or `"none"`
//! is read and written.

use flotilla_runtime::placement::{Choice, Schedulability};
use serde::{Deserialize, Serialize};

use super::MissPolicy;

/// What the plant applies to a vessel whose commands went stale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FailSafe {
    /// Zero thrust.
    Zero,
    /// Hold the last command.
    Hold,
}

/// Timing of one task kind in the process graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskTiming {
    /// Period (us); every task runs at the control step, so this must equal `step`.
    pub period_us: Option<f64>,
    /// Release offset within the period (us), below the period.
    pub phase_us: f64,
    /// Extra offset per vessel index (us) for observers and controllers: vessel i is
    /// released at phase_us + i * stagger_us, so that they do not queue at one instant.
    pub stagger_us: f64,
    /// Relative deadline (us), at most the period.
    pub deadline_us: Option<f64>,
    /// CPU to pin to in real time: `"auto"` (the default: the launcher's placement,
    /// from each task's estimated execution time, docs/architecture.md "Placement"), an
    /// index, or `"none"` (not pinned).
    pub cpu: Choice<usize>,
    /// SCHED_FIFO priority 1..99 in real time: `"auto"` (the default:
    /// deadline-monotonic, producers above consumers), a number, or `"none"`
    /// (SCHED_OTHER).
    pub priority: Choice<i32>,
    /// Deadline-miss policy.
    pub policy: MissPolicy,
    /// Real time: `"timer"` (at `phase_us + i * stagger_us` every period) or `"chained"`
    /// (released by the arrival of its chain input: the sensor by the plant's block, an
    /// observer by the sensor's, controller i by observer i's; the phase is then unused,
    /// and the deadline counts from the release of the chain's first timer-released task:
    /// docs/architecture.md 5, "Event-chained release"). The plant and the recorder are
    /// always timer-released. Lockstep and `sim` are unchanged by it. Not written when
    /// `"timer"`, so the resolved configuration (and its `config_hash`) of a schedule
    /// without chains is what it was before this field.
    #[serde(skip_serializing_if = "Release::is_timer")]
    pub release: Release,
    /// Observers and controllers: vessel i's SCHED_FIFO priority is `priority - i *
    /// priority_step` (0: every vessel the kind's `priority`). With observer 78 and
    /// controller 77, both with step 2, a chained schedule on one cpu runs observer 0,
    /// controller 0, observer 1, ... instead of every observer before any controller.
    /// Not written when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub priority_step: i32,
}

fn is_zero(v: &i32) -> bool {
    *v == 0
}

/// How a task kind is released in real time ([`TaskTiming::release`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Release {
    /// At `epoch + phase + k * period`.
    #[default]
    Timer,
    /// By the arrival of the kind's chain input (runtime `TaskSpec::trigger`).
    Chained,
}

impl Release {
    fn is_timer(&self) -> bool {
        *self == Release::Timer
    }
}

impl Default for TaskTiming {
    fn default() -> Self {
        Self {
            period_us: None,
            phase_us: 0.0,
            stagger_us: 0.0,
            deadline_us: None,
            cpu: Choice::Auto,
            priority: Choice::Auto,
            policy: MissPolicy::Continue,
            release: Release::Timer,
            priority_step: 0,
        }
    }
}

/// The task kinds of the graph; controller and observer settings apply to every vessel's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphTasks {
    /// The plant.
    pub plant: TaskTiming,
    /// The sensor/HGO.
    pub sensor: TaskTiming,
    /// Each disturbance observer.
    pub observer: TaskTiming,
    /// Each controller.
    pub controller: TaskTiming,
    /// The recorder (trajectory.csv and the control metrics): a drain task, fed every
    /// sample off the real-time path, every 10 ms in real time.
    pub recorder: TaskTiming,
}

impl Default for GraphTasks {
    fn default() -> Self {
        // Cpus and priorities are the launcher's placement ("auto"); the placement before
        // it (plant and sensor on cpu 0 at 80 and 79, observers and controllers on cpu 1
        // at 78 and 77) is `cpu = 0`/`1` and `priority = 80`..`77` per kind.
        let t = |phase_us: f64, stagger_us: f64| TaskTiming {
            phase_us,
            stagger_us,
            ..TaskTiming::default()
        };
        // Observers and controllers skip a release that passed entirely instead of running
        // the backlog on the same inputs (docs/architecture.md 5, "Overload").
        let skip = |t: TaskTiming| TaskTiming {
            policy: MissPolicy::Skip,
            ..t
        };
        Self {
            plant: t(0.0, 0.0),
            sensor: t(100.0, 0.0),
            observer: skip(t(200.0, 40.0)),
            controller: skip(t(450.0, 60.0)),
            // The recorder drains its rings off the real-time path: SCHED_OTHER, not pinned.
            recorder: TaskTiming {
                cpu: Choice::Off,
                priority: Choice::Off,
                ..TaskTiming::default()
            },
        }
    }
}

impl GraphTasks {
    /// The placement by hand that the automatic one replaced as the default: plant and
    /// sensor on cpu 0 at SCHED_FIFO 80 and 79, every observer and controller on cpu 1
    /// at 78 and 77 (in a file: `cpu = 0`/`1`, `priority = 80`..`77` per kind).
    pub fn pin_by_hand(&mut self) {
        for (t, cpu, prio) in [
            (&mut self.plant, 0, 80),
            (&mut self.sensor, 0, 79),
            (&mut self.observer, 1, 78),
            (&mut self.controller, 1, 77),
        ] {
            t.cpu = Choice::Fixed(cpu);
            t.priority = Choice::Fixed(prio);
        }
    }
}

/// Writes what [`de_cpu_or_none`] reads: the index, or `"none"` (a TOML file cannot hold
/// a null, and an omitted key would mean the default CPU).
fn ser_cpu_or_none<S: serde::Serializer>(v: &Option<usize>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(c) => s.serialize_u64(*c as u64),
        None => s.serialize_str("none"),
    }
}

/// A CPU index, or `"none"` (or JSON's null) for no CPU.
fn de_cpu_or_none<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
    use serde::de::{Error, Unexpected, Visitor};
    struct CpuOrNone;
    impl<'de> Visitor<'de> for CpuOrNone {
        type Value = Option<usize>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a CPU index (an integer >= 0) or \"none\"")
        }
        fn visit_u64<E: Error>(self, v: u64) -> Result<Self::Value, E> {
            usize::try_from(v)
                .map(Some)
                .map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
        }
        fn visit_i64<E: Error>(self, v: i64) -> Result<Self::Value, E> {
            u64::try_from(v)
                .map_err(|_| E::invalid_value(Unexpected::Signed(v), &self))
                .and_then(|v| self.visit_u64(v))
        }
        fn visit_str<E: Error>(self, v: &str) -> Result<Self::Value, E> {
            match v {
                "none" => Ok(None),
                _ => Err(E::invalid_value(Unexpected::Str(v), &self)),
            }
        }
        fn visit_none<E: Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E: Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D2: serde::Deserializer<'de>>(self, d: D2) -> Result<Self::Value, D2::Error> {
            d.deserialize_any(self)
        }
    }
    d.deserialize_any(CpuOrNone)
}

/// The process graph of the real-time and lockstep executors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphConfig {
    /// Lock all memory (mlockall) in every process where permitted.
    pub mlockall: bool,
    /// Timer slack of every process (ns); 1 removes the default 50 us of SCHED_OTHER.
    pub timer_slack_ns: u64,
    /// Cycles without a fresh command after which the plant applies the fail-safe.
    pub stale_after: u32,
    /// The fail-safe.
    pub failsafe: FailSafe,
    /// A task that has not published for this long (ms) is reported as stopped (raised
    /// to two status intervals of the slowest task when it is shorter: a 5-Hz task
    /// reports its status every 2 s).
    pub watchdog_ms: u64,
    /// Real time: a task silent for this many of its own cycles is an outage of the
    /// report (frozen or stalled), long before the watchdog (0: off).
    pub outage_after_cycles: u64,
    /// Real time: how long (s) the launcher waits for every task to be ready (ports
    /// open) before it gives up; T0 is fixed once they all are (the start gate).
    pub startup_timeout_s: f64,
    /// Restart a controller or observer that dies (the plant and sensor are never restarted:
    /// their death stops the run).
    pub restart: bool,
    /// Most restarts per task.
    pub max_restarts: u32,
    /// Wait before the first restart (ms), doubled for each further one (at most 2 s).
    pub restart_backoff_ms: u64,
    /// Lockstep runs pin every task to this CPU; `"none"` (TOML has no null; JSON's null
    /// reads the same, and "none" is what is written back) leaves each task its own `cpu`,
    /// as in real time.
    #[serde(
        deserialize_with = "de_cpu_or_none",
        serialize_with = "ser_cpu_or_none"
    )]
    pub lockstep_cpu: Option<usize>,
    /// Real time: seconds of every task's timing (release, wake-up, completion, inputs
    /// used) logged from the start of the run for `flotilla replay`; 0 turns the log off.
    pub timing_log_s: f64,
    /// Real time: every task reads its thread's CPU counters around one cycle in this many
    /// (the report's `cpu_cycle_ns`, `cpu_overhead_ns`, `run_delay_ns`): one system call of
    /// about 2 us before the wait and one after the cycle's end, outside its timed part; 0
    /// turns the sampling off.
    pub cpu_sample_every: u64,
    /// Lockstep runs give the tasks SCHED_FIFO priorities in data-flow order: the sensor
    /// this, the observers one less, the controllers two less, the plant three less, so
    /// that on one CPU a producer notifies all its consumers before any of them runs
    /// (0: each task's own `priority`, as in real time).
    pub lockstep_priority: i32,
    /// Lockstep wake-ups: futex words in the run's shared memory (the default, the
    /// cheapest), or iceoryx2 event services over unix datagrams or over semaphores
    /// (docs/architecture.md 3.2, docs/BENCHMARKS.md).
    pub lockstep_wake: LockstepWake,
    /// Real time, superseded by the automatic placement (`cpu = "auto"`, the default):
    /// with a kind's `cpu` set by hand, pin vessel i's observer and controller to (that
    /// cpu + i) mod the CPU count (false: every observer and controller on its kind's
    /// `cpu`). Ignored for a kind whose `cpu` is `"auto"` or `"none"`.
    pub spread_vessels: bool,
    /// Real time: the schedulability check before start (docs/architecture.md,
    /// "Placement"): `"refuse"` (exit 2 with the figures when the response-time analysis
    /// of some cpu fails), `"warn"` (start anyway, with the figures), `"off"`.
    pub schedulability: Schedulability,
    /// Real time: the runtime's CPU cost per cycle beside a task's step (us), added to
    /// each task's calibrated step for the placement and the check.
    pub cycle_overhead_us: f64,
    /// Real time: the runtime's further CPU cost per cycle per input a task reads (us).
    pub input_overhead_us: f64,
    /// Real time: the launcher records the context of every deadline miss (the task, its
    /// lateness, the steal, irq and softirq time and the interrupt counts of its cpu
    /// around it) for the report's `misses` section (runtime/src/miss). On by default:
    /// kept-open `/proc` files read with one `pread` each, `/proc/interrupts` (the costly
    /// one) only every `miss_irq_ms` and after a miss, the recorder off the real-time cpus
    /// where there is room (docs/BENCHMARKS.md, "miss context"); `false` turns it off.
    pub miss_context: bool,
    /// With `miss_context`: also trace the scheduler (`sched_switch`, a private ftrace
    /// instance) where tracefs is there and permitted, for what ran instead. Off by
    /// default: reading the text trace costs the tasks' jitter (docs/BENCHMARKS.md,
    /// "miss context"). A file that sets `miss_context = true` and says nothing of
    /// `miss_trace` gets the trace, as that line meant before the trace was opt-in.
    pub miss_trace: bool,
    /// With `miss_context`: the period (ms) of the launcher's samples of `/proc/stat`
    /// and `/proc/softirqs` (1..=1000; `/proc/stat` counts in 10-ms ticks).
    pub miss_sample_ms: f64,
    /// With `miss_context`: the period (ms) of the launcher's reads of `/proc/interrupts`
    /// (10..=10000), besides one at the end of each window cut around a miss.
    pub miss_irq_ms: f64,
    /// Per-kind timing.
    pub tasks: GraphTasks,
}

fn default_cpu_sample_every() -> u64 {
    16
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            mlockall: true,
            timer_slack_ns: 1,
            stale_after: 20,
            failsafe: FailSafe::Zero,
            watchdog_ms: 1000,
            outage_after_cycles: 60,
            startup_timeout_s: 30.0,
            restart: true,
            max_restarts: 5,
            restart_backoff_ms: 100,
            lockstep_cpu: Some(0),
            timing_log_s: 60.0,
            cpu_sample_every: default_cpu_sample_every(),
            lockstep_priority: 80,
            spread_vessels: false,
            schedulability: Schedulability::Refuse,
            cycle_overhead_us: 28.0,
            input_overhead_us: 1.0,
            lockstep_wake: LockstepWake::Futex,
            miss_context: true,
            miss_trace: false,
            miss_sample_ms: 10.0,
            miss_irq_ms: 1000.0,
            tasks: GraphTasks::default(),
        }
    }
}

/// How lockstep tasks wake each other (`runtime::transport::Wake`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LockstepWake {
    /// iceoryx2 event services of the `ipc` service (unix datagrams).
    Iceoryx2,
    /// Futex words in a shared-memory file of the run.
    Futex,
    /// iceoryx2 event services over iceoryx2's semaphore events.
    Semaphore,
}

#[cfg(test)]
mod tests {
    use crate::config::tests::minimal_fleet;
    use crate::config::Config;

    #[test]
    fn lockstep_cpu_takes_an_index_or_none_and_survives_the_resolved_json() {
        let base = minimal_fleet();
        let at = |v: &str| {
            Config::parse(&format!("{base}[graph]\nlockstep_cpu = {v}\n"), "x")
                .map(|c| c.graph.lockstep_cpu)
        };
        assert_eq!(
            Config::parse(&base, "x").unwrap().graph.lockstep_cpu,
            Some(0)
        );
        assert_eq!(at("1").unwrap(), Some(1));
        assert_eq!(at("\"none\"").unwrap(), None);
        for bad in ["\"x\"", "-1", "1.5"] {
            let e = at(bad).unwrap_err().to_string();
            assert!(
                e.contains("lockstep_cpu") && e.contains(bad) && e.contains("\"none\""),
                "{bad}: {e}"
            );
        }
        let e = at("4096").unwrap_err().to_string();
        assert!(
            e.contains("graph.lockstep_cpu") && e.contains("4096"),
            "{e}"
        );
        // The tasks read the launcher's resolved configuration back from JSON; the sweep
        // writes TOML. JSON's null reads as none too.
        for v in ["\"none\"", "1"] {
            let c = Config::parse(&format!("{base}[graph]\nlockstep_cpu = {v}\n"), "x").unwrap();
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(serde_json::from_str::<Config>(&json).unwrap(), c, "{v}");
            let toml_text = toml::to_string(&c).unwrap();
            assert_eq!(Config::parse(&toml_text, "x").unwrap(), c, "{v}");
            let null = json.replace("\"lockstep_cpu\":\"none\"", "\"lockstep_cpu\":null");
            if v == "\"none\"" {
                assert_ne!(null, json);
                assert_eq!(serde_json::from_str::<Config>(&null).unwrap(), c);
            }
        }
    }

    #[test]
    fn the_chained_schedule_is_the_paper_but_for_its_releases_and_the_plant_cannot_be_chained() {
        use super::Release;
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let paper = Config::load(&root.join("paper.toml")).unwrap();
        let chained = Config::load(&root.join("paper-chained.toml")).unwrap();
        let t = &chained.graph.tasks;
        assert_eq!(t.plant.release, Release::Timer);
        for k in [&t.sensor, &t.observer, &t.controller] {
            assert_eq!(k.release, Release::Chained);
        }
        // Everything but the per-kind timing is paper.toml's.
        let mut same = chained.clone();
        same.graph.tasks = paper.graph.tasks.clone();
        assert_eq!(same, paper);
        // In the graph: the triggers, each chain's source the plant.
        let spec = chained.graph_spec();
        let g = flotilla_runtime::graph::Graph::structure(spec.clone()).unwrap();
        for (i, task) in spec.tasks.iter().enumerate() {
            let want = match task.kind.as_str() {
                "sensor" => Some("plant".to_string()),
                "observer" => Some("sensor".to_string()),
                "controller" => Some(format!("disturbance/{}", task.index)),
                _ => None,
            };
            assert_eq!(task.trigger, want, "{}", task.name);
            if want.is_some() {
                assert_eq!(g.chain(i).unwrap().source, 0, "{}", task.name);
            }
        }
        assert!(paper.graph_spec().tasks.iter().all(|t| t.trigger.is_none()));
        let base = minimal_fleet();
        for kind in ["plant", "recorder"] {
            let e = Config::parse(
                &format!("{base}[graph.tasks.{kind}]\nrelease = \"chained\"\n"),
                "x",
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains(&format!("graph.tasks.{kind}.release")) && e.contains("\"timer\""),
                "{e}"
            );
        }
        // Per-vessel priorities: within 1..=99 for every vessel, observers and
        // controllers only.
        let step = |kind: &str, prio: i32, step: i32| {
            Config::parse(
                &format!("{base}[graph.tasks.{kind}]\npriority = {prio}\npriority_step = {step}\n"),
                "x",
            )
        };
        let c = step("observer", 78, 2).unwrap();
        let prios: Vec<Option<i32>> = c
            .graph_spec()
            .tasks
            .iter()
            .filter(|t| t.kind == "observer")
            .map(|t| t.priority)
            .collect();
        let n = c.vessels.len() as i32;
        assert_eq!(prios, (0..n).map(|i| Some(78 - 2 * i)).collect::<Vec<_>>());
        for (kind, prio, s) in [("observer", 5, 2), ("observer", 98, -1), ("sensor", 79, 1)] {
            let e = step(kind, prio, s).unwrap_err().to_string();
            assert!(
                e.contains(&format!("graph.tasks.{kind}.priority_step")),
                "{e}"
            );
        }
        let e = Config::parse(
            &format!("{base}[graph.tasks.sensor]\nrelease = \"event\"\n"),
            "x",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("release") && e.contains("event"), "{e}");
    }
}

#[cfg(test)]
mod miss_tests {
    use crate::config::tests::minimal_fleet;
    use crate::config::Config;

    #[test]
    fn miss_context_defaults_on_and_its_sample_period_is_validated() {
        let base = minimal_fleet();
        let c = Config::parse(&base, "x").unwrap();
        // On by default, without the trace; `false` and `true` both still load.
        assert!(c.graph.miss_context && !c.graph.miss_trace);
        assert_eq!(
            (c.graph.miss_sample_ms, c.graph.miss_irq_ms),
            (10.0, 1000.0)
        );
        let on = Config::parse(&format!("{base}[graph]\nmiss_context = true\n"), "x").unwrap();
        assert!(on.graph.miss_context);
        // A file of the format before `miss_trace`: `miss_context = true` meant the trace
        // too, and keeps meaning it; a file that says `miss_trace` gets what it says.
        assert!(on.graph.miss_trace);
        let said = Config::parse(
            &format!("{base}[graph]\nmiss_context = true\nmiss_trace = false\n"),
            "x",
        )
        .unwrap();
        assert!(said.graph.miss_context && !said.graph.miss_trace);
        let off = Config::parse(&format!("{base}[graph]\nmiss_context = false\n"), "x").unwrap();
        assert!(!off.graph.miss_context);
        let t = Config::parse(
            &format!("{base}[graph]\nmiss_trace = true\nmiss_irq_ms = 250\n"),
            "x",
        )
        .unwrap();
        assert!(t.graph.miss_context && t.graph.miss_trace);
        assert_eq!(t.graph.miss_irq_ms, 250.0);
        // A bad value is refused naming the field and what is allowed.
        let refused = |field: &str, values: &[&str], allowed: &str| {
            for bad in values {
                let e = Config::parse(&format!("{base}[graph]\n{field} = {bad}\n"), "x")
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains(&format!("graph.{field}")) && e.contains(allowed),
                    "{bad}: {e}"
                );
            }
        };
        refused("miss_irq_ms", &["5.0", "20000.0", "nan"], "10..=10000");
        let e = Config::parse(&format!("{base}[graph]\nmiss_irq = 1\n"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("miss_irq"), "{e}");
        refused("miss_sample_ms", &["0.5", "2000.0", "nan"], "1..=1000");
    }
}
