//! The `flotilla` application: configuration, the executors that run the roles of
//! `flotilla-tasks` (in-process here; the process-graph executors on `flotilla-runtime`),
//! recording and reports. The `flotilla` binary is a thin command line over this library.

pub mod budget;
pub mod config;
pub mod convergence_print;
pub mod exec;
pub mod export;
pub mod harness;
pub mod launch;
pub mod paper;
pub mod par;
pub mod plots;
pub mod record;
pub mod record_csv;
pub mod record_events;
pub mod record_mcap;
pub mod replay;
pub mod report;
pub mod report_md;
pub mod runs;
pub mod shape;
pub mod sim;
pub mod sweep;
pub mod sweep_leader;
pub mod sweep_noise;
pub mod uncertainty;
