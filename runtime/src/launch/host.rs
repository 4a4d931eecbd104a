//! One host's share of a multi-host launch ([`super::LaunchOptions::host`]): which of
//! the graph's tasks it runs, and the hooks its node ([`crate::hosts::node`]) gives the
//! launcher.

use crate::run::RunId;

/// What a host of a multi-host launch does around its share of the run
/// ([`HostRole::hooks`]; the node of [`crate::hosts`] implements it).
pub trait HostHooks: Send + Sync {
    /// The run's identity is made (its root exists) and no task is started yet: the
    /// host's bridge starts on it.
    fn started(&self, run: &RunId);
    /// This host's tasks are ready: returns the common epoch (CLOCK_MONOTONIC ns) from
    /// the multi-host launcher, given this host's own proposal; an error fails the start.
    fn epoch(&self, proposal_ns: u64) -> Result<u64, String>;
    /// The tasks are gone and the run's shared memory is about to be removed: the bridge
    /// stops.
    fn stopping(&self);
}

/// One host's share of a multi-host launch ([`LaunchOptions::host`]).
#[derive(Clone)]
pub struct HostRole {
    /// The host.
    pub name: String,
    /// The tasks it runs (the others run elsewhere).
    pub tasks: Vec<String>,
    /// Those of its tasks whose output the host's bridge sends to other hosts: each also
    /// publishes every sample into the bridge's ring (`Graph::bridge_ring_name`) and
    /// notifies the bridge (in lockstep [`crate::net::lockstep::BRIDGE_WAKE`], in real
    /// time its doorbell [`crate::net::bridge::DOORBELL`]).
    pub bridged: Vec<String>,
    /// Its bridge and the common epoch.
    pub hooks: std::sync::Arc<dyn HostHooks>,
}

impl core::fmt::Debug for HostRole {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("HostRole")
            .field("name", &self.name)
            .field("tasks", &self.tasks)
            .finish_non_exhaustive()
    }
}
