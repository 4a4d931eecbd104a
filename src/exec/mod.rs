//! The executors that run the roles of `flotilla-tasks`: in-process (the oracle), and the
//! process graph (lockstep and real-time) built on `flotilla-runtime`.

pub mod graph;
pub mod inprocess;
pub mod sea;
pub mod task;
pub mod timing_log;
