//! Flotilla's runtime: the [`task::Task`] trait, the graph as data ([`graph`]), the
//! executors over them (in-process, lockstep, real time, replay; [`exec`]), and the
//! machinery beneath: clock, run isolation, iceoryx2 transport, cycle timer, metrics and
//! histograms, real-time setup and process supervision.
//!
//! Nothing here knows about vessels, control or the paper: an application registers its
//! task types ([`app::App`]) and gets the executors.

#![warn(missing_docs)]

pub mod app;
pub mod block;
pub mod cli;
pub mod clock;
pub mod cycle;
pub mod doctor;
pub mod exec;
pub mod files;
pub mod gate;
pub mod graph;
pub mod hosts;
pub mod launch;
pub mod mcap_sink;
pub mod metrics;
pub mod miss;
pub mod net;
pub mod placement;
pub mod procfs;
pub mod progress;
pub mod rt;
pub mod run;
pub mod run_folder;
pub mod sem_ipc;
pub mod supervisor;
pub mod task;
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
