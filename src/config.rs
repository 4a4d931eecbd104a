//! The TOML configuration: the control problem (the paper's section 5 by default) and the
//! process graph. Every value is validated at load; an error names the field, the value
//! and what is allowed.

use std::path::Path;

use flotilla_ipc_types::MAX_VESSELS;
use flotilla_tasks::controller::Features;
use flotilla_tasks::disturbance::DisturbanceParams;
use flotilla_tasks::params::{
    BoundParams, ControllerParams, HgoParams, MetricParams, ObserverParams, ReferenceParams,
    VesselParams, VesselSetup,
};
use flotilla_tasks::reference::Leader;
use flotilla_tasks::roles::Setup;
use serde::{Deserialize, Serialize};

/// The built-in default: `configs/paper.toml`, compiled into the binary.
pub const PAPER_TOML: &str = include_str!("../configs/paper.toml");

/// A configuration that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read configuration {path}")]
    Read {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("configuration {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// A value is out of range.
    #[error("configuration {path}: `{field}` = {value}: {allowed}")]
    Invalid {
        /// File.
        path: String,
        /// Dotted field name.
        field: String,
        /// The offending value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

pub use flotilla_runtime::cycle::MissPolicy;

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
    /// CPU to pin to (none: not pinned).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority 1..99 (none: SCHED_OTHER).
    pub priority: Option<i32>,
    /// Deadline-miss policy.
    pub policy: MissPolicy,
}

impl Default for TaskTiming {
    fn default() -> Self {
        Self {
            period_us: None,
            phase_us: 0.0,
            stagger_us: 0.0,
            deadline_us: None,
            cpu: None,
            priority: None,
            policy: MissPolicy::Continue,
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
        let t = |phase_us: f64, stagger_us: f64, cpu: usize, priority: i32| TaskTiming {
            phase_us,
            stagger_us,
            cpu: Some(cpu),
            priority: Some(priority),
            ..TaskTiming::default()
        };
        // Observers and controllers skip a release that passed entirely instead of running
        // the backlog on the same inputs (docs/architecture.md 5, "Overload").
        let skip = |t: TaskTiming| TaskTiming {
            policy: MissPolicy::Skip,
            ..t
        };
        Self {
            plant: t(0.0, 0.0, 0, 80),
            sensor: t(100.0, 0.0, 0, 79),
            observer: skip(t(200.0, 40.0, 1, 78)),
            controller: skip(t(450.0, 60.0, 1, 77)),
            // The recorder drains its rings off the real-time path: SCHED_OTHER, not pinned.
            recorder: TaskTiming::default(),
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
    /// A task that has not published for this long (ms) is reported as stopped.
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
    /// Lockstep runs give the tasks SCHED_FIFO priorities in data-flow order: the sensor
    /// this, the observers one less, the controllers two less, the plant three less, so
    /// that on one CPU a producer notifies all its consumers before any of them runs
    /// (0: each task's own `priority`, as in real time).
    pub lockstep_priority: i32,
    /// Lockstep wake-ups: futex words in the run's shared memory (the default, the
    /// cheapest), or iceoryx2 event services over unix datagrams or over semaphores
    /// (docs/architecture.md 3.2, docs/BENCHMARKS.md).
    pub lockstep_wake: LockstepWake,
    /// Real time: pin vessel i's observer and controller to (their kind's `cpu` + i) mod
    /// the CPU count, spreading large fleets over every CPU instead of one (false: every
    /// observer and controller on its kind's `cpu`, as in paper.toml).
    pub spread_vessels: bool,
    /// Per-kind timing.
    pub tasks: GraphTasks,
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
            lockstep_priority: 80,
            spread_vessels: false,
            lockstep_wake: LockstepWake::Futex,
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

/// Fault injection for tests and studies (off by default).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// A controller (e.g. `controller.1`) that receives one non-finite measurement.
    pub nan_task: Option<String>,
    /// When (s) it does.
    pub nan_at_s: f64,
    /// Real time: a task (any of the graph: `plant`, `sensor`, `observer.<i>`,
    /// `controller.<i>`) that is this much slower to get ready, as on a loaded machine.
    pub slow_start_task: Option<String>,
    /// How much slower (ms).
    pub slow_start_ms: u64,
}

/// Timing injection in the real-time executor (`[inject]`): the runtime's fault model,
/// for the tasks it names (`controller` names every controller).
pub type InjectConfig = flotilla_runtime::exec::inject::Injection;

/// A number for a message: short (scientific beyond 1e9 or below 1e-6).
fn num(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-6..1e9).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        x.to_string()
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The paper's scenario 1..4 (section 5.1).
    #[serde(default = "d_scenario")]
    pub scenario: u8,
    /// Simulated duration (s).
    #[serde(default = "d_duration")]
    pub duration: f64,
    /// Control step h (s).
    #[serde(default = "d_step")]
    pub step: f64,
    /// Keep every N-th step in trajectory.csv.
    #[serde(default = "d_record_every")]
    pub record_every: u64,
    /// Vessel model shared by the fleet.
    #[serde(default)]
    pub vessel: VesselParams,
    /// The fleet.
    pub vessels: Vec<VesselSetup>,
    /// Leader trajectory.
    #[serde(default)]
    pub reference: ReferenceParams,
    /// Disturbance.
    #[serde(default)]
    pub disturbance: DisturbanceParams,
    /// Error bounds.
    #[serde(default)]
    pub bounds: BoundParams,
    /// Controller.
    #[serde(default)]
    pub controller: ControllerParams,
    /// High-gain observer.
    #[serde(default)]
    pub hgo: HgoParams,
    /// Disturbance observer.
    #[serde(default)]
    pub observer: ObserverParams,
    /// Metric definitions.
    #[serde(default)]
    pub metrics: MetricParams,
    /// Process graph.
    #[serde(default)]
    pub graph: GraphConfig,
    /// Fault injection.
    #[serde(default)]
    pub faults: FaultConfig,
    /// Timing injection (real-time executor).
    #[serde(default)]
    pub inject: InjectConfig,
    /// In-process studies only (never in a file): graph variants and timing faults.
    #[serde(skip)]
    pub study: Study,
}

/// A study's variant of the paper graph (`flotilla sweep`), in-process only.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Study {
    /// Put a link task (`link.<i>`, a relay) between each controller and the plant, where
    /// drops and transport delays are injected.
    pub links: bool,
    /// Each observer integrates its controller's computed command instead of the one the
    /// plant applied (what a naive design would feed it).
    pub observer_computed: bool,
    /// Timing faults of the study.
    pub inject: Vec<flotilla_runtime::exec::inject::Injection>,
}

fn d_scenario() -> u8 {
    4
}
fn d_duration() -> f64 {
    20.0
}
fn d_step() -> f64 {
    0.001
}
fn d_record_every() -> u64 {
    10
}

/// The number of cpus a cpu set holds (glibc's `CPU_SETSIZE`): cpu indices are below it.
const MAX_CPU_INDEX: usize = 1024;

/// The largest magnitude of any physical value of the configuration (masses, damping,
/// gains, bounds, positions, amplitudes, `tau_max`, ...): values beyond it overflow the
/// loop's arithmetic (1e308 gives NaN states at the first step) and are refused. 1e9 holds
/// any ship (the largest weigh about 5e8 kg); a value below it may still make the loop
/// diverge, which the run's verdict then reports (`numeric_fault`).
pub const MAX_MAGNITUDE: f64 = 1e9;

/// The shortest control step (s): 0.1 us (a launch also refuses a step shorter than its
/// tasks' measured execution time, and `duration` / `step` is bounded by [`MAX_STEPS`]).
pub const MIN_STEP_S: f64 = 1e-7;

/// The longest run (s): one day. Every task keeps a timeline of 0.1-s buckets (12 bytes
/// each) for the run's length, about 10 MB per task at this limit.
pub const MAX_DURATION_S: f64 = 86_400.0;

/// The most control steps of a run (duration / step), which bounds its time.
pub const MAX_STEPS: u64 = 100_000_000;

/// The memory budget of a run's preallocated buffers, summed over its processes (bytes):
/// 2 GiB. Each task preallocates its timeline (12 bytes per 0.1 s of the run) and its
/// timing log (8 bytes per word, 7 + inputs words per cycle, for `graph.timing_log_s`).
pub const MEMORY_BUDGET_BYTES: u64 = 2 << 30;

/// The largest configuration file read: 1 MiB.
pub const MAX_CONFIG_BYTES: u64 = flotilla_runtime::app::MAX_CONFIG_BYTES;

/// The most entries of `[[disturbance.sines]]` plus `[[disturbance.steps]]` (each is
/// evaluated by the plant at every step).
pub const MAX_DISTURBANCE_TERMS: usize = 64;

/// A configuration file's name (for messages) and bytes, at most [`MAX_CONFIG_BYTES`].
fn read_bounded(path: &Path) -> Result<(String, Vec<u8>), ConfigError> {
    let name = path.display().to_string();
    match flotilla_runtime::app::read_at_most(path, MAX_CONFIG_BYTES) {
        Ok(bytes) => Ok((name, bytes)),
        Err(source) => Err(ConfigError::Read { path: name, source }),
    }
}

impl Config {
    /// The built-in default (the paper's setup).
    pub fn paper() -> Self {
        Self::parse(PAPER_TOML, "<built-in configs/paper.toml>")
            .expect("the built-in configuration is valid")
    }

    /// Loads and validates a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let (name, bytes) = read_bounded(path)?;
        let text = String::from_utf8(bytes).map_err(|e| ConfigError::Parse {
            path: name.clone(),
            message: format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        })?;
        Self::parse(&text, &name)
    }

    /// Loads and validates a run folder's `config.resolved.json` (JSON, at most
    /// [`MAX_CONFIG_BYTES`]) exactly as a user's file: a crafted folder is refused with the
    /// same one-line errors.
    pub fn load_resolved(path: &Path) -> Result<Self, ConfigError> {
        let (name, bytes) = read_bounded(path)?;
        let c: Config = serde_json::from_slice(&bytes).map_err(|e| ConfigError::Parse {
            path: name.clone(),
            message: format!(
                "not a configuration of this build: {}",
                flotilla_runtime::app::cut(&e.to_string())
            ),
        })?;
        c.validate(&name)?;
        Ok(c)
    }

    /// Parses and validates TOML text; `name` is used in messages.
    pub fn parse(text: &str, name: &str) -> Result<Self, ConfigError> {
        let c: Config = toml::from_str(text).map_err(|e| {
            // One line: where, the offending text, and the parser's message.
            let at = e.span().map(|s| {
                let line = text[..s.start].matches('\n').count() + 1;
                let col = s.start - text[..s.start].rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
                let start = text[..s.start].rfind('\n').map(|i| i + 1).unwrap_or(0);
                let snippet =
                    flotilla_runtime::app::cut(text[start..].lines().next().unwrap_or("").trim());
                format!("line {line}, column {col} (`{snippet}`): ")
            });
            ConfigError::Parse {
                path: name.to_string(),
                message: format!(
                    "{}{}",
                    at.unwrap_or_default(),
                    flotilla_runtime::app::cut(&e.message().trim_end().replace('\n', " "))
                ),
            }
        })?;
        c.validate(name)?;
        Ok(c)
    }

    /// The scenario's features.
    pub fn features(&self) -> Features {
        Features::scenario(self.scenario).expect("validated")
    }

    /// Number of control steps in the run.
    pub fn steps(&self) -> u64 {
        (self.duration / self.step).round() as u64
    }

    /// The roles' setup.
    pub fn setup(&self) -> Setup {
        Setup {
            step: self.step,
            features: self.features(),
            vessel: self.vessel.clone(),
            vessels: self.vessels.clone(),
            reference: self.reference.clone(),
            disturbance: self.disturbance.clone(),
            bounds: self.bounds.clone(),
            controller: self.controller.clone(),
            hgo: self.hgo.clone(),
            observer: self.observer.clone(),
            stale_after: self.graph.stale_after as u64,
            failsafe_zero: self.graph.failsafe == FailSafe::Zero,
        }
    }

    /// A stable hash (SHA-256, hex) of the resolved configuration.
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let json = serde_json::to_string(self).expect("serialisable");
        let d = Sha256::digest(json.as_bytes());
        d.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Checks every value; the first problem found is returned.
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            path: name.to_string(),
            field: field.to_string(),
            value: flotilla_runtime::app::cut(&value),
            allowed: allowed.to_string(),
        };
        let pos = |field: &str, x: f64| {
            if x.is_finite() && x > 0.0 && x <= MAX_MAGNITUDE {
                Ok(())
            } else {
                Err(bad(
                    field,
                    num(x),
                    "must be a finite number > 0 and at most 1e9",
                ))
            }
        };
        let nonneg = |field: &str, x: f64| {
            if x.is_finite() && (0.0..=MAX_MAGNITUDE).contains(&x) {
                Ok(())
            } else {
                Err(bad(
                    field,
                    num(x),
                    "must be a finite number >= 0 and at most 1e9",
                ))
            }
        };
        let fin = |field: &str, x: f64| {
            if x.is_finite() && x.abs() <= MAX_MAGNITUDE {
                Ok(())
            } else {
                Err(bad(field, num(x), "must be a finite number in [-1e9, 1e9]"))
            }
        };
        let each = |field: &str, v: &[f64], f: &dyn Fn(&str, f64) -> Result<(), ConfigError>| {
            v.iter()
                .enumerate()
                .try_for_each(|(i, &x)| f(&format!("{field}[{i}]"), x))
        };

        if !(1..=4).contains(&self.scenario) {
            return Err(bad(
                "scenario",
                self.scenario.to_string(),
                "must be 1, 2, 3 or 4",
            ));
        }
        if !(self.step.is_finite() && self.step >= MIN_STEP_S && self.step <= 0.1) {
            return Err(bad(
                "step",
                num(self.step),
                "must be a finite number of seconds > 0, in [1e-7, 0.1]",
            ));
        }
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= MAX_DURATION_S) {
            return Err(bad(
                "duration",
                num(self.duration),
                "must be a finite number of seconds > 0 and at most 86400 (one day)",
            ));
        }
        let steps = self.duration / self.step;
        if steps.round() < 1.0 {
            return Err(bad(
                "duration",
                num(self.duration),
                &format!(
                    "gives {} steps of step = {} s: must be at least one step (duration >= {} s)",
                    steps.round(),
                    self.step,
                    self.step / 2.0
                ),
            ));
        }
        if steps.round() > MAX_STEPS as f64 {
            return Err(bad(
                "duration",
                num(self.duration),
                &format!(
                    "gives {:.0} steps of step = {} s: at most {MAX_STEPS} steps are allowed",
                    steps.round(),
                    self.step
                ),
            ));
        }
        if self.record_every == 0 || self.record_every > MAX_STEPS {
            return Err(bad(
                "record_every",
                self.record_every.to_string(),
                "must be an integer in 1..=100000000",
            ));
        }
        if self.vessels.is_empty() || self.vessels.len() > MAX_VESSELS {
            return Err(bad(
                "vessels",
                format!("{} vessels", self.vessels.len()),
                &format!("must list between 1 and {MAX_VESSELS} [[vessels]]"),
            ));
        }
        each("vessel.m", &self.vessel.m, &pos)?;
        each("vessel.d11", &self.vessel.d11, &fin)?;
        each("vessel.d22", &self.vessel.d22, &fin)?;
        each("vessel.d33", &self.vessel.d33, &fin)?;
        for (i, v) in self.vessels.iter().enumerate() {
            each(&format!("vessels[{i}].initial"), &v.initial, &fin)?;
            each(&format!("vessels[{i}].offset"), &v.offset, &fin)?;
        }
        let r = &self.reference;
        pos("reference.radius", r.radius)?;
        nonneg("reference.speed", r.speed)?;
        each("reference.start", &r.start, &fin)?;
        if let Some(c) = &r.centre {
            each("reference.centre", c, &fin)?;
        }
        fin("reference.start_angle", r.start_angle)?;
        let terms = self.disturbance.sines.len() + self.disturbance.steps.len();
        if terms > MAX_DISTURBANCE_TERMS {
            return Err(bad(
                "disturbance.sines",
                format!("{terms} sines and steps"),
                "at most 64 [[disturbance.sines]] and [[disturbance.steps]] together",
            ));
        }
        for (i, s) in self.disturbance.sines.iter().enumerate() {
            fin(&format!("disturbance.sines[{i}].amplitude"), s.amplitude)?;
            fin(&format!("disturbance.sines[{i}].omega"), s.omega)?;
            fin(&format!("disturbance.sines[{i}].phase"), s.phase)?;
        }
        for (i, s) in self.disturbance.steps.iter().enumerate() {
            fin(&format!("disturbance.steps[{i}].time"), s.time)?;
            fin(&format!("disturbance.steps[{i}].amplitude"), s.amplitude)?;
        }
        let b = &self.bounds;
        for j in 0..3 {
            pos(&format!("bounds.hi_inf[{j}]"), b.hi_inf[j])?;
            if b.hi0[j].partial_cmp(&b.hi_inf[j]).is_none_or(|o| o.is_lt())
                || !b.hi0[j].is_finite()
                || b.hi0[j] > MAX_MAGNITUDE
            {
                return Err(bad(
                    &format!("bounds.hi0[{j}]"),
                    num(b.hi0[j]),
                    &format!(
                        "must be finite, >= bounds.hi_inf[{j}] = {} and at most 1e9",
                        b.hi_inf[j]
                    ),
                ));
            }
            if !b.lo_inf[j].is_finite() || b.lo_inf[j] >= 0.0 || b.lo_inf[j] < -MAX_MAGNITUDE {
                return Err(bad(
                    &format!("bounds.lo_inf[{j}]"),
                    num(b.lo_inf[j]),
                    "must be a finite number < 0 and at least -1e9",
                ));
            }
            if !b.lo0[j].is_finite() || b.lo0[j] > b.lo_inf[j] || b.lo0[j] < -MAX_MAGNITUDE {
                return Err(bad(
                    &format!("bounds.lo0[{j}]"),
                    num(b.lo0[j]),
                    &format!(
                        "must be finite, <= bounds.lo_inf[{j}] = {} and at least -1e9",
                        b.lo_inf[j]
                    ),
                ));
            }
        }
        nonneg("bounds.rate", b.rate)?;
        // Every initial error strictly inside the initial bound (eq 34's ||z(0)|| < beta).
        let leader = Leader::new(&self.reference);
        for (i, v) in self.vessels.iter().enumerate() {
            let d = leader.desired(0.0, &v.offset);
            for (j, axis) in ["x", "y", "psi"].iter().enumerate() {
                let mut z = v.initial[j] - d.eta[j];
                if j == 2 {
                    z = flotilla_tasks::math::wrap_angle(z);
                }
                if !(z > b.lo0[j] && z < b.hi0[j]) {
                    return Err(bad(
                        &format!("vessels[{i}].initial[{j}]"),
                        v.initial[j].to_string(),
                        &format!(
                            "the initial {axis} error {z:.4} (desired {:.4}) must lie strictly inside the initial bound ({}, {}); move the vessel, change vessels[{i}].offset or widen bounds.lo0/hi0",
                            d.eta[j], b.lo0[j], b.hi0[j]
                        ),
                    ));
                }
            }
        }
        let c = &self.controller;
        each("controller.c1", &c.c1, &pos)?;
        each("controller.c2", &c.c2, &nonneg)?;
        each("controller.c3", &c.c3, &pos)?;
        each("controller.c4", &c.c4, &nonneg)?;
        if !(c.alpha > 0.5 && c.alpha < 1.0) {
            return Err(bad(
                "controller.alpha",
                num(c.alpha),
                "must lie in (0.5, 1)",
            ));
        }
        pos("controller.filter_tau", c.filter_tau)?;
        nonneg("controller.coupling_gain", c.coupling_gain)?;
        each("controller.tau_max", &c.tau_max, &pos)?;
        let n = &c.rbf;
        for (field, v) in [
            ("controller.rbf.centres_u", &n.centres_u),
            ("controller.rbf.centres_v", &n.centres_v),
            ("controller.rbf.centres_r", &n.centres_r),
        ] {
            if v.is_empty() || v.len() > 8 {
                return Err(bad(
                    field,
                    format!("{} centres", v.len()),
                    "must list between 1 and 8 centres (at most 512 nodes fit a state block)",
                ));
            }
            each(field, v, &fin)?;
        }
        pos("controller.rbf.width", n.width)?;
        each("controller.rbf.gamma", &n.gamma, &nonneg)?;
        nonneg("controller.rbf.sigma", n.sigma)?;
        each("controller.rbf.theta0", &n.theta0, &fin)?;
        let h = &self.hgo;
        pos("hgo.m", h.m)?;
        pos("hgo.m1", h.m1)?;
        if h.m <= self.step {
            return Err(bad(
                "hgo.m",
                num(h.m),
                &format!(
                    "must exceed step = {} (the explicit Euler update needs step well below 2 m)",
                    self.step
                ),
            ));
        }
        each("hgo.bound", &h.bound, &pos)?;
        each("hgo.noise_std", &h.noise_std, &nonneg)?;
        let o = &self.observer;
        each("observer.k1", &o.k1, &pos)?;
        each("observer.k2", &o.k2, &nonneg)?;
        each("observer.k3", &o.k3, &nonneg)?;
        pos("observer.q", o.q)?;
        if !(o.p > 0.0 && o.p < o.q) {
            return Err(bad(
                "observer.p",
                num(o.p),
                &format!("must lie in (0, observer.q = {})", o.q),
            ));
        }
        pos("observer.epsilon", o.epsilon)?;
        for j in 0..3 {
            let rate = (o.k1[j] + o.k2[j] / o.epsilon) / self.vessel.m[j];
            if rate * self.step >= 1.0 {
                return Err(bad(&format!("observer.k1[{j}]"), num(o.k1[j]), &format!("(k1 + k2 / epsilon) / m = {rate:.1} 1/s is too fast for step {} s: must be below 1 / step", self.step)));
            }
        }
        if let Some(t) = &self.faults.nan_task {
            let ok = t
                .strip_prefix("controller.")
                .and_then(|i| i.parse::<usize>().ok())
                .is_some_and(|i| i < self.vessels.len());
            if !ok {
                return Err(bad(
                    "faults.nan_task",
                    format!("{t:?}"),
                    &format!(
                        "must name a controller of this fleet: controller.0 ..= controller.{}",
                        self.vessels.len() - 1
                    ),
                ));
            }
            fin("faults.nan_at_s", self.faults.nan_at_s)?;
        }
        if self.faults.slow_start_ms > 3_600_000 {
            return Err(bad(
                "faults.slow_start_ms",
                self.faults.slow_start_ms.to_string(),
                "must be an integer number of ms in 0..=3600000",
            ));
        }
        if let Some(t) = &self.faults.slow_start_task {
            let n = self.vessels.len();
            let vessel = |kind: &str| {
                t.strip_prefix(kind)
                    .and_then(|i| i.parse::<usize>().ok())
                    .is_some_and(|i| i < n)
            };
            if !(t == "plant" || t == "sensor" || vessel("observer.") || vessel("controller.")) {
                return Err(bad(
                    "faults.slow_start_task",
                    format!("{t:?}"),
                    &format!(
                        "must name a task of this graph: plant, sensor, observer.0 ..= observer.{m}, controller.0 ..= controller.{m}",
                        m = n - 1
                    ),
                ));
            }
        }
        let inj = &self.inject;
        if inj.tasks.len() > MAX_VESSELS + 1 {
            return Err(bad(
                "inject.tasks",
                format!("{} names", inj.tasks.len()),
                &format!("must list at most {} names", MAX_VESSELS + 1),
            ));
        }
        for (i, t) in inj.tasks.iter().enumerate() {
            let ok = t == "controller"
                || t.strip_prefix("controller.")
                    .and_then(|i| i.parse::<usize>().ok())
                    .is_some_and(|i| i < self.vessels.len());
            if !ok {
                return Err(bad(&format!("inject.tasks[{i}]"), format!("{t:?}"), &format!("must be \"controller\" or a controller of this fleet: controller.0 ..= controller.{}", self.vessels.len() - 1)));
            }
        }
        for (field, p) in [
            ("inject.delay_prob", inj.delay_prob),
            ("inject.drop_prob", inj.drop_prob),
            ("inject.stall_prob", inj.stall_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad(field, num(p), "must be a probability in [0, 1]"));
            }
        }
        if !(inj.delay_us.is_finite() && (0.0..=1e6).contains(&inj.delay_us)) {
            return Err(bad(
                "inject.delay_us",
                num(inj.delay_us),
                "must be a finite number of us in [0, 1e6] (at most 1 s)",
            ));
        }
        if inj.stall_cycles > 100_000 {
            return Err(bad(
                "inject.stall_cycles",
                inj.stall_cycles.to_string(),
                "must be at most 100000",
            ));
        }
        if inj.transport_delay_cycles > 1000 {
            return Err(bad(
                "inject.transport_delay_cycles",
                inj.transport_delay_cycles.to_string(),
                "must be at most 1000",
            ));
        }
        pos("metrics.settle_band", self.metrics.settle_band)?;
        pos("metrics.hgo_tolerance", self.metrics.hgo_tolerance)?;
        pos("metrics.do_tolerance", self.metrics.do_tolerance)?;
        self.validate_graph(name)
    }

    fn validate_graph(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: String, value: String, allowed: String| ConfigError::Invalid {
            path: name.to_string(),
            field,
            value,
            allowed,
        };
        let g = &self.graph;
        if !(1..=100_000).contains(&g.stale_after) {
            return Err(bad(
                "graph.stale_after".into(),
                g.stale_after.to_string(),
                "must be an integer number of cycles in 1..=100000".into(),
            ));
        }
        for (field, v, max, what) in [
            (
                "graph.timer_slack_ns",
                g.timer_slack_ns,
                1_000_000_000,
                "ns",
            ),
            ("graph.watchdog_ms", g.watchdog_ms, 3_600_000, "ms"),
            (
                "graph.max_restarts",
                g.max_restarts as u64,
                1000,
                "restarts",
            ),
            (
                "graph.restart_backoff_ms",
                g.restart_backoff_ms,
                60_000,
                "ms",
            ),
        ] {
            if v > max {
                return Err(bad(
                    field.into(),
                    v.to_string(),
                    format!("must be an integer number of {what} in 0..={max}"),
                ));
            }
        }
        if !(g.timing_log_s.is_finite() && (0.0..=3600.0).contains(&g.timing_log_s)) {
            return Err(bad(
                "graph.timing_log_s".into(),
                g.timing_log_s.to_string(),
                "must be a number of seconds in 0..=3600 (0 turns the log off)".into(),
            ));
        }
        if g.spread_vessels && (g.tasks.observer.cpu.is_none() || g.tasks.controller.cpu.is_none())
        {
            return Err(bad(
                "graph.spread_vessels".into(),
                "true".into(),
                "needs graph.tasks.observer.cpu and graph.tasks.controller.cpu: vessels are spread from their kind's cpu".into(),
            ));
        }
        if g.outage_after_cycles > 1_000_000 {
            return Err(bad(
                "graph.outage_after_cycles".into(),
                g.outage_after_cycles.to_string(),
                "must be an integer number of cycles in 0..=1000000 (0: off)".into(),
            ));
        }
        if g.watchdog_ms == 0 {
            return Err(bad(
                "graph.watchdog_ms".into(),
                "0".into(),
                "must be an integer >= 1 (ms)".into(),
            ));
        }
        if !(g.startup_timeout_s.is_finite()
            && g.startup_timeout_s > 0.0
            && g.startup_timeout_s <= 3600.0)
        {
            return Err(bad(
                "graph.startup_timeout_s".into(),
                g.startup_timeout_s.to_string(),
                "must be a number of seconds in (0, 3600]".into(),
            ));
        }
        let period_us = self.step * 1e6;
        // CPU indices (graph.lockstep_cpu, graph.tasks.<kind>.cpu) are checked against the
        // range a cpu set can hold, not against this machine: a configuration is valid or
        // not whatever runs it (the built-in one too, on a 1-cpu machine or under
        // `taskset`). A task asked for a cpu the machine lacks runs unpinned, with a
        // warning in its report (`rt::apply`).
        let cpu_ok = |field: String, c: usize| {
            if c < MAX_CPU_INDEX {
                Ok(())
            } else {
                Err(bad(
                    field,
                    c.to_string(),
                    format!("must be a cpu index 0..={} (a cpu this machine lacks leaves the task unpinned, with a warning)", MAX_CPU_INDEX - 1),
                ))
            }
        };
        if let Some(c) = g.lockstep_cpu {
            cpu_ok("graph.lockstep_cpu".into(), c)?;
        }
        let p = g.lockstep_priority;
        if p != 0 && !(4..=99).contains(&p) {
            return Err(bad(
                "graph.lockstep_priority".into(),
                p.to_string(),
                "must be a SCHED_FIFO priority 4..=99 (data-flow order below it, the plant last), or 0 for the per-task priorities".into(),
            ));
        }
        for (kind, t) in [
            ("plant", &g.tasks.plant),
            ("sensor", &g.tasks.sensor),
            ("observer", &g.tasks.observer),
            ("controller", &g.tasks.controller),
            ("recorder", &g.tasks.recorder),
        ] {
            let f = |x: &str| format!("graph.tasks.{kind}.{x}");
            if let Some(p) = t.period_us {
                if !(p.is_finite() && p > 0.0) {
                    return Err(bad(
                        f("period_us"),
                        p.to_string(),
                        "must be a finite number > 0".into(),
                    ));
                }
                if (p - period_us).abs() > 1e-6 {
                    return Err(bad(f("period_us"), p.to_string(), format!("must equal the control step ({period_us} us): every task integrates with h = step")));
                }
            }
            if !(t.phase_us.is_finite() && t.phase_us >= 0.0 && t.phase_us < period_us) {
                return Err(bad(
                    f("phase_us"),
                    t.phase_us.to_string(),
                    format!("must satisfy 0 <= phase_us < period ({period_us} us)"),
                ));
            }
            let per_vessel = kind == "observer" || kind == "controller";
            let last = t.phase_us
                + if per_vessel {
                    t.stagger_us * (self.vessels.len() - 1) as f64
                } else {
                    0.0
                };
            if !(t.stagger_us.is_finite() && t.stagger_us >= 0.0) || last >= period_us {
                return Err(bad(
                    f("stagger_us"),
                    t.stagger_us.to_string(),
                    format!("must be >= 0 with phase_us + (vessels - 1) * stagger_us = {last} below the period ({period_us} us)"),
                ));
            }
            if let Some(d) = t.deadline_us {
                if !(d.is_finite() && d > 0.0 && d <= period_us) {
                    return Err(bad(
                        f("deadline_us"),
                        d.to_string(),
                        format!("must satisfy 0 < deadline_us <= period ({period_us} us)"),
                    ));
                }
            }
            if let Some(c) = t.cpu {
                cpu_ok(f("cpu"), c)?;
            }
            if let Some(p) = t.priority {
                if !(1..=99).contains(&p) {
                    return Err(bad(
                        f("priority"),
                        p.to_string(),
                        "must be a SCHED_FIFO priority 1..=99 (omit it for SCHED_OTHER)".into(),
                    ));
                }
            }
        }
        let need = self.preallocated_bytes();
        if need > MEMORY_BUDGET_BYTES {
            return Err(bad(
                "graph.timing_log_s".into(),
                g.timing_log_s.to_string(),
                format!(
                    "with duration = {} s and step = {} s the run's processes would preallocate {:.0} MiB (timelines and timing logs), above the budget of {} MiB: shorten the log, the run or lengthen the step",
                    self.duration,
                    self.step,
                    need as f64 / (1u64 << 20) as f64,
                    MEMORY_BUDGET_BYTES >> 20
                ),
            ));
        }
        Ok(())
    }

    /// What the run's processes preallocate together (bytes): every task's timeline
    /// (12 bytes per 0.1-s bucket) and its timing log for `graph.timing_log_s` (8 bytes a
    /// word, 7 + inputs words per cycle), held against [`MEMORY_BUDGET_BYTES`].
    pub fn preallocated_bytes(&self) -> u64 {
        let n = self.vessels.len() as u64;
        let tasks = 2 * n + 3;
        let timeline = ((self.duration / 0.1).ceil() as u64 + 2) * 12;
        let log_s = self.graph.timing_log_s.min(self.duration);
        let cycles = (log_s / self.step).ceil() as u64;
        // Inputs: plant n, sensor 1, observers 2 each, controllers 2 each, recorder 2n + 2.
        let inputs = n + 1 + 4 * n + 2 * n + 2;
        let log_words = cycles * (7 * tasks + inputs);
        tasks * timeline + log_words * 8
    }
}

impl Config {
    /// This configuration with a fleet of `n` vessels: the configured vessels first, then
    /// more echelon rows behind them, each starting at a small deterministic error from its
    /// desired pose (well inside the initial bound). Used by the scaling benchmarks.
    pub fn with_fleet(&self, n: usize) -> Config {
        let mut c = self.clone();
        let leader = Leader::new(&c.reference);
        c.vessels.truncate(n);
        for i in c.vessels.len()..n {
            let offset = [
                1.6 * (i % 5) as f64 - 3.0 * (i / 5) as f64,
                1.6 * (i % 5) as f64 - 1.2,
            ];
            let d = leader.desired(0.0, &offset).eta;
            let a = i as f64;
            c.vessels.push(VesselSetup {
                initial: [
                    d.x + 0.3 * a.cos(),
                    d.y + 0.3 * a.sin(),
                    d.z + if i % 2 == 0 { 0.4 } else { -0.4 },
                ],
                offset,
            });
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_default_is_the_paper_file_and_valid() {
        let c = Config::paper();
        assert_eq!(c.vessels.len(), 5);
        assert_eq!(c.scenario, 4);
        assert_eq!(c.steps(), 20_000);
        // The struct defaults agree with the file, so a partial file means "paper + changes".
        let minimal = Config::parse(&minimal_fleet(), "x").unwrap();
        assert_eq!(minimal.controller, c.controller);
        assert_eq!(minimal.observer, c.observer);
        assert_eq!(minimal.hgo, c.hgo);
        assert_eq!(minimal.graph, c.graph);
        assert_eq!(minimal.hash() == c.hash(), minimal == c);
    }

    fn minimal_fleet() -> String {
        let c = Config::paper();
        let mut s = String::new();
        for v in &c.vessels {
            s += &format!(
                "[[vessels]]\ninitial = {:?}\noffset = {:?}\n",
                v.initial, v.offset
            );
        }
        s
    }

    fn err(text: &str) -> String {
        Config::parse(text, "bad.toml").unwrap_err().to_string()
    }

    #[test]
    fn bad_values_name_the_field_the_value_and_what_is_allowed() {
        let base = minimal_fleet();
        let e = err(&format!("step = -0.001\n{base}"));
        assert!(
            e.contains("`step`") && e.contains("-0.001") && e.contains("> 0"),
            "{e}"
        );
        let e = err(&format!("scenario = 7\n{base}"));
        assert!(
            e.contains("`scenario`") && e.contains("7") && e.contains("1, 2, 3 or 4"),
            "{e}"
        );
        let e = err("vessels = []\n");
        assert!(e.contains("`vessels`") && e.contains("0 vessels"), "{e}");
        let e = err(&format!("{base}[controller]\nalpha = 1.5\n"));
        assert!(e.contains("controller.alpha") && e.contains("1.5"), "{e}");
        let e = err(&format!("{base}[graph.tasks.sensor]\nphase_us = 1000\n"));
        assert!(
            e.contains("graph.tasks.sensor.phase_us") && e.contains("1000"),
            "{e}"
        );
        let e = err(&format!("{base}[graph.tasks.plant]\ncpu = 4096\n"));
        assert!(
            e.contains("graph.tasks.plant.cpu") && e.contains("4096"),
            "{e}"
        );
        // A cpu index is not checked against this machine (the task falls back, unpinned).
        let far = Config::parse(&format!("{base}[graph.tasks.plant]\ncpu = 64\n"), "x");
        assert_eq!(far.unwrap().graph.tasks.plant.cpu, Some(64));
        let e = err(&format!("{base}[graph.tasks.plant]\nperiod_us = 0\n"));
        assert!(
            e.contains("graph.tasks.plant.period_us") && e.contains("> 0"),
            "{e}"
        );
        let e = err(&format!("{base}[graph]\nlockstep_priority = 3\n"));
        assert!(
            e.contains("graph.lockstep_priority") && e.contains("3") && e.contains("4..=99"),
            "{e}"
        );
        for v in ["0", "-1", "4000"] {
            let e = err(&format!("{base}[graph]\nstartup_timeout_s = {v}\n"));
            assert!(
                e.contains("graph.startup_timeout_s") && e.contains(v) && e.contains("(0, 3600]"),
                "{e}"
            );
        }
        let e = err(&format!(
            "{base}[faults]\nslow_start_task = \"controller.9\"\nslow_start_ms = 10\n"
        ));
        assert!(
            e.contains("faults.slow_start_task")
                && e.contains("controller.9")
                && e.contains("plant, sensor"),
            "{e}"
        );
        for t in ["plant", "sensor", "observer.0", "controller.0"] {
            let c = Config::parse(&format!("{base}[faults]\nslow_start_task = \"{t}\"\n"), "x");
            assert_eq!(c.unwrap().faults.slow_start_task.as_deref(), Some(t));
        }
    }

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
    fn unknown_keys_and_wrong_types_are_refused_with_the_key() {
        let base = minimal_fleet();
        let e = err(&format!("{base}[controller]\nc9 = 1\n"));
        assert!(e.contains("unknown field `c9`"), "{e}");
        let e = err(&format!("duration = \"long\"\n{base}"));
        assert!(e.contains("duration") && e.contains("invalid type"), "{e}");
        let e = err(&format!("{base}[graph.tasks.planet]\ncpu = 0\n"));
        assert!(
            e.contains("unknown field `planet`") && e.contains("plant"),
            "{e}"
        );
    }

    #[test]
    fn an_initial_error_outside_the_initial_bound_is_refused() {
        let text = minimal_fleet().replacen(
            "initial = [1.0, -8.0, -1.0]",
            "initial = [4.0, -8.0, -1.0]",
            1,
        );
        let e = err(&text);
        assert!(
            e.contains("vessels[0].initial[0]") && e.contains("initial bound"),
            "{e}"
        );
    }
}
