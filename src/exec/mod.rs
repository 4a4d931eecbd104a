//! The executors that run the roles of `flotilla-tasks`: in-process (the oracle), and the
//! process-graph executors built on `flotilla-runtime`.

pub mod inprocess;
