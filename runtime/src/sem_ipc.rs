//! iceoryx2 event services over iceoryx2's own semaphore event concept: the service
//! variant [`SemIpc`] and the event id [`TICK_EVENT`] of a ticker's notification, kept at
//! this path. They live with the semaphore wake-up that uses them,
//! `runtime/src/transport/wake/sem.rs`, whose module text explains them.

pub use crate::transport::wake::sem::{SemIpc, TICK_EVENT};
