//! The executors over the [`crate::task::Task`] trait: in-process (the oracle), one process
//! of the graph (lockstep and real time), and replay of a real-time run's timing.

pub mod inject;
pub mod inprocess;
pub mod ports;
pub mod process;
pub mod replay;
pub mod timing_log;
