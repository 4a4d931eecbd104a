//! The paper on the runtime's executors: the in-process run and studies
//! ([`inprocess`]) and the process graph as the launcher sees it ([`graph`]). The loops
//! themselves are the runtime's (`flotilla_runtime::exec`).

pub mod graph;
pub mod inprocess;
