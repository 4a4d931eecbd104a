//! The TOML configuration: the control problem (the paper's section 5 by default) and the
//! process graph. Every value is validated at load; an error names the field, the value
//! and what is allowed.
//!
//! This file holds the whole configuration (`Config`) and its entry points: the built-in
//! default, loading a TOML file or a run folder's resolved JSON, and what the executors
//! derive from it (steps, the roles' setup, the hash). The sections, the value checks and
//! their limits live in the submodules and are re-exported here.

mod budget;
mod deployment;
mod error;
mod faults;
mod fleet;
mod graph;
mod limits;
mod plant;
mod read;
mod record;
mod validate;
mod validate_graph;
mod validate_metrics;

use std::path::Path;

use flotilla_tasks::controller::Features;
use flotilla_tasks::disturbance::DisturbanceParams;
use flotilla_tasks::params::{
    BoundParams, ControllerParams, HgoParams, MetricParams, ObserverParams, RecoveryParams,
    ReferenceParams, VesselParams, VesselSetup,
};
use flotilla_tasks::roles::Setup;
pub use flotilla_tasks::truth::{Ablation, PlantParams, PlantVessel};
use serde::{Deserialize, Serialize};

pub use budget::BudgetParams;
pub use deployment::{Between, Deployment, Shape};
pub use error::ConfigError;
pub use faults::{FaultConfig, InjectConfig};
pub use graph::{FailSafe, GraphConfig, GraphTasks, LockstepWake, Release, TaskTiming};
pub use limits::{
    MAX_CONFIG_BYTES, MAX_DISTURBANCE_TERMS, MAX_DURATION_S, MAX_MAGNITUDE, MAX_STEPS,
    MEMORY_BUDGET_BYTES, MIN_STEP_S,
};
use read::read_bounded;
pub use record::RecordParams;

/// The built-in default: `configs/paper.toml`, compiled into the binary.
pub const PAPER_TOML: &str = include_str!("../../configs/paper.toml");

pub use flotilla_runtime::cycle::MissPolicy;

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
    /// Recovery of the controllers and observers after a gap in their inputs.
    #[serde(default)]
    pub recovery: RecoveryParams,
    /// Process graph.
    #[serde(default)]
    pub graph: GraphConfig,
    /// Fault injection.
    #[serde(default)]
    pub faults: FaultConfig,
    /// Timing injection (real-time executor).
    #[serde(default)]
    pub inject: InjectConfig,
    /// The true vessels the plant integrates, as factors on the nominal `[vessel]`
    /// (absent: the true vessel is the nominal one; not written then, so the hash of an
    /// existing configuration is unchanged).
    #[serde(default, skip_serializing_if = "PlantParams::is_nominal")]
    pub plant: PlantParams,
    /// Parts of the control law switched off for a study (absent: every part on).
    #[serde(default, skip_serializing_if = "Ablation::is_full")]
    pub ablation: Ablation,
    /// The timing budget: how a launch's timing is held against what the control
    /// tolerates (`report.json` `margins`), and the factor `flotilla soak` requires.
    #[serde(default, skip_serializing_if = "BudgetParams::is_default")]
    pub budget: BudgetParams,
    /// The recorder's MCAP output and the live view (absent: the defaults, `record.mcap` in
    /// launches and soaks; not written then, so the hash of an existing configuration is
    /// unchanged).
    #[serde(default, skip_serializing_if = "RecordParams::is_default")]
    pub record: RecordParams,
    /// The graph's shape: the paper's (absent) or the fleet's deployment shape over
    /// separate computers (`shape = "vessels"`; not written when default, so the hash of
    /// an existing configuration is unchanged).
    #[serde(default, skip_serializing_if = "Deployment::is_default")]
    pub deployment: Deployment,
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
    /// The logical plant applies the real-time fail-safe (`graph.stale_after`,
    /// `graph.failsafe`) to a vessel whose commands stop (the timing budget's stalls).
    pub failsafe: bool,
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
        let mut c = c;
        if explicit_miss_context_without_trace(text) {
            // Written before the scheduler trace became opt-in: `miss_context = true` then
            // turned the trace on too, and such a file keeps what it asked for.
            c.graph.miss_trace = true;
        }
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
            plant: self.plant.clone(),
            ablation: self.ablation,
            logical_failsafe: self.study.failsafe,
            recovery: self.recovery.clone(),
        }
    }

    /// A stable hash (SHA-256, hex) of the resolved configuration, `[record]` left out.
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        // `[record]` says what is written and served, not what runs: it is left out, so
        // a run with `--live` or `--mcap` has the hash of the same run without.
        let json = if self.record.is_default() {
            serde_json::to_string(self)
        } else {
            let mut c = self.clone();
            c.record = RecordParams::default();
            serde_json::to_string(&c)
        }
        .expect("serialisable");
        let d = Sha256::digest(json.as_bytes());
        d.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Whether `text` sets `graph.miss_context = true` and says nothing of `graph.miss_trace`
/// (a file of the format before `miss_trace`, when `miss_context = true` meant the
/// `/proc` samples and the scheduler trace).
fn explicit_miss_context_without_trace(text: &str) -> bool {
    let Ok(t) = toml::from_str::<toml::Table>(text) else {
        return false;
    };
    let Some(g) = t.get("graph").and_then(|g| g.as_table()) else {
        return false;
    };
    g.get("miss_context").and_then(|v| v.as_bool()) == Some(true) && !g.contains_key("miss_trace")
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

    pub(super) fn minimal_fleet() -> String {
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

    pub(super) fn err(text: &str) -> String {
        Config::parse(text, "bad.toml").unwrap_err().to_string()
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
}
