//! Fault and timing injection (`[faults]`, `[inject]`): off by default, for tests and
//! studies.

use serde::{Deserialize, Serialize};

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
