//! Generic real-time machinery of Flotilla: clock, run isolation, iceoryx2 transport, cycle
//! timer, metrics and histograms, real-time setup and process supervision.
//!
//! Nothing here knows about vessels, control or the paper; the application composes these
//! pieces into its executors.

#![warn(missing_docs)]

pub mod clock;
pub mod cycle;
pub mod gate;
pub mod metrics;
pub mod rt;
pub mod run;
pub mod sem_ipc;
pub mod supervisor;
pub mod ticker;
pub mod transport;

pub use clock::{now_ns, sleep_until_ns};
pub use cycle::{Completion, CycleSpec, CycleTimer, MissPolicy, Release};
pub use metrics::{CycleBatch, LatencyRecorder, Percentiles, TaskMetrics, TaskTimingSummary};
pub use rt::{apply as apply_rt, machine_info, MachineInfo, RtOutcome, RtRequest};
pub use run::{cleanup_stale, RunId};
pub use supervisor::{
    install_stop_handler, ChildEvent, ChildSpec, SpawnOptions, Supervisor, SupervisorError,
};
pub use transport::{
    Listener, Notifier, Publisher, Subscriber, Transport, TransportError, TransportOptions,
};
