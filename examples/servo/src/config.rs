//! The servo's configuration (`servo.toml`): the run, the model parameters and the graph
//! as data (`[[tasks]]`). Unknown fields are refused; a bad value is named by its path.

use std::path::Path;

use flotilla_runtime::cycle::MissPolicy;
use flotilla_runtime::graph::{Edge, GraphSpec, TaskSpec};
use flotilla_runtime::placement::Choice;
use serde::{Deserialize, Serialize};

/// The compiled-in default (`examples/servo/servo.toml`).
pub const DEFAULT_TOML: &str = include_str!("../servo.toml");

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Length of the run (s).
    pub duration_s: f64,
    /// Base tick (us): every period is a multiple of it.
    pub tick_us: u64,
    /// Run-wide options.
    #[serde(default)]
    pub run: RunCfg,
    /// The motor.
    pub motor: Motor,
    /// The encoder.
    pub encoder: EncoderCfg,
    /// The Kalman filter.
    pub kalman: KalmanCfg,
    /// The controller.
    pub pid: PidCfg,
    /// The setpoint profile.
    pub setpoint: SetpointCfg,
    /// The graph: one entry per task.
    pub tasks: Vec<TaskEntry>,
    /// The hosts the tasks may name besides `local` (none: one machine).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<String>,
}

/// Run-wide options.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunCfg {
    /// Real time: seconds of timing log per task, for `servo replay` (0: off).
    #[serde(default)]
    pub timing_log_s: f64,
    /// mlockall in every task process.
    #[serde(default)]
    pub mlockall: bool,
}

/// DC motor parameters (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motor {
    /// Rotor inertia (kg m^2).
    pub inertia: f64,
    /// Viscous friction (N m s/rad).
    pub viscous: f64,
    /// Coulomb friction (N m).
    pub coulomb: f64,
    /// Torque constant = back-emf constant (N m/A).
    pub kt: f64,
    /// Armature resistance (ohm).
    pub resistance: f64,
    /// Supply limit (V).
    pub v_max: f64,
    /// Euler sub-steps per period.
    pub substeps: u32,
}

/// Encoder parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderCfg {
    /// Counts per revolution.
    pub counts_per_rev: u32,
}

/// Kalman filter parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanCfg {
    /// Standard deviation of the white acceleration noise (rad/s^2).
    pub accel_std: f64,
}

/// PID gains and limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidCfg {
    /// Proportional gain (V/rad).
    pub kp: f64,
    /// Integral gain (V/(rad s)).
    pub ki: f64,
    /// Derivative (speed) gain (V s/rad).
    pub kd: f64,
    /// Speed feed-forward (V s/rad): the voltage that holds the reference speed.
    pub kff: f64,
    /// Output limit (V).
    pub v_limit: f64,
}

/// The setpoint profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetpointCfg {
    /// Ramp speed (rad/s).
    pub max_speed: f64,
    /// `[t, angle]` pairs, by increasing `t`.
    pub waypoints: Vec<[f64; 2]>,
}

/// One task of the graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskEntry {
    /// Unique name.
    pub name: String,
    /// `plant`, `encoder`, `kalman`, `pid` or `setpoint`.
    pub kind: String,
    /// Period (us).
    pub period_us: u64,
    /// Real time: release offset within the period (us).
    #[serde(default)]
    pub phase_us: u64,
    /// Relative deadline (us, 0: the period).
    #[serde(default)]
    pub deadline_us: u64,
    /// Deadline-miss policy: `continue`, `skip` or `abort`.
    #[serde(default)]
    pub policy: MissPolicy,
    /// Real time: the cpu to pin the process to, `"auto"` (the default: the launcher's
    /// placement by estimated execution time) or `"none"` (not pinned).
    #[serde(default)]
    pub cpu: Choice<usize>,
    /// Real time: SCHED_FIFO priority 1..=99, `"auto"` (the default: deadline-monotonic,
    /// here rate-monotonic, producers above consumers) or `"none"` (SCHED_OTHER).
    #[serde(default)]
    pub priority: Choice<i32>,
    /// Inputs: `{ topic = "...", delay = false }`.
    #[serde(default)]
    pub inputs: Vec<Edge>,
    /// The topic it publishes.
    pub output: String,
    /// The host it runs on (`local` by default; any other must be in `hosts`).
    #[serde(default = "local_host", skip_serializing_if = "is_local")]
    pub host: String,
    /// Real time: released by the arrival of this input instead of its timer (the
    /// runtime's `TaskSpec::trigger`; the period must equal the trigger's producer's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trigger: Option<String>,
}

fn local_host() -> String {
    flotilla_runtime::graph::LOCAL_HOST.to_owned()
}

fn is_local(h: &str) -> bool {
    h == flotilla_runtime::graph::LOCAL_HOST
}

impl Config {
    /// Parses TOML; the error is one line (`line N: ...`).
    pub fn from_toml(text: &str) -> Result<Config, String> {
        let cfg: Config = toml::from_str(text).map_err(|e| {
            let at = e.span().map(|s| {
                let line = text[..s.start].matches('\n').count() + 1;
                let src = text.lines().nth(line - 1).unwrap_or("").trim();
                format!("line {line} (`{src}`): ")
            });
            format!("{}{}", at.unwrap_or_default(), e.message().trim())
        })?;
        cfg.check()?;
        Ok(cfg)
    }

    /// Reads and checks a file.
    pub fn load(path: &Path) -> Result<Config, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read: {e}"))?;
        Config::from_toml(&text)
    }

    /// Checks values the types cannot; each error names its field.
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("duration_s", self.duration_s),
            ("motor.inertia", self.motor.inertia),
            ("motor.kt", self.motor.kt),
            ("motor.resistance", self.motor.resistance),
            ("motor.v_max", self.motor.v_max),
            ("kalman.accel_std", self.kalman.accel_std),
            ("pid.v_limit", self.pid.v_limit),
            ("setpoint.max_speed", self.setpoint.max_speed),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("`{field}` = {v}: must be a positive number"));
            }
        }
        let non_negative = [
            ("motor.viscous", self.motor.viscous),
            ("motor.coulomb", self.motor.coulomb),
            ("run.timing_log_s", self.run.timing_log_s),
            ("pid.kp", self.pid.kp),
            ("pid.ki", self.pid.ki),
            ("pid.kd", self.pid.kd),
            ("pid.kff", self.pid.kff),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("`{field}` = {v}: must be a number >= 0"));
            }
        }
        if self.tick_us == 0 {
            return Err("`tick_us` = 0: must be above 0".into());
        }
        if self.motor.substeps == 0 {
            return Err("`motor.substeps` = 0: must be at least 1".into());
        }
        if self.encoder.counts_per_rev == 0 {
            return Err("`encoder.counts_per_rev` = 0: must be at least 1".into());
        }
        if self
            .setpoint
            .waypoints
            .windows(2)
            .any(|w| w[1][0] < w[0][0])
        {
            return Err("`setpoint.waypoints`: times must not decrease".into());
        }
        for t in &self.tasks {
            if t.period_us == 0 || t.period_us % self.tick_us != 0 {
                return Err(format!(
                    "graph: task {:?}: `period_us` = {} is not a positive multiple of `tick_us` = {}",
                    t.name, t.period_us, self.tick_us
                ));
            }
            if t.phase_us >= t.period_us {
                return Err(format!(
                    "graph: task {:?}: `phase_us` = {} must be below its period ({} us)",
                    t.name, t.phase_us, t.period_us
                ));
            }
        }
        Ok(())
    }

    /// The graph as the runtime reads it.
    pub fn graph(&self) -> GraphSpec {
        GraphSpec {
            tick_ns: self.tick_us * 1000,
            tasks: self
                .tasks
                .iter()
                .map(|t| TaskSpec {
                    name: t.name.clone(),
                    kind: t.kind.clone(),
                    index: 0,
                    period_ns: t.period_us * 1000,
                    phase_ns: t.phase_us * 1000,
                    deadline_ns: t.deadline_us * 1000,
                    policy: t.policy,
                    cpu: t.cpu.fixed(),
                    priority: t.priority.fixed(),
                    auto_cpu: t.cpu.is_auto(),
                    auto_priority: t.priority.is_auto(),
                    inputs: t.inputs.clone(),
                    output: t.output.clone(),
                    drain: false,
                    host: t.host.clone(),
                    trigger: t.trigger.clone(),
                })
                .collect(),
            hosts: self.hosts.clone(),
        }
    }
}
