//! Edges between hosts (issue 18): one transport trait, [`EdgeSender`] /
//! [`EdgeReceiver`], behind which an edge is an iceoryx2 service of this host
//! ([`IceSender`], [`IceReceiver`]) or a Zenoh key expression between hosts
//! ([`ZenohSender`], [`ZenohReceiver`] on a [`ZenohNet`] session).
//!
//! Tasks never see the difference: every task reads and writes iceoryx2 services of its
//! own host, and an edge whose ends are on different hosts ([`crate::graph::Graph::crossing`])
//! is carried by the two hosts' bridges ([`bridge`]): the producer's bridge takes the
//! block from iceoryx2 and sends its bytes over Zenoh, the consumer's bridge receives them
//! and publishes the block on its own host's iceoryx2 service of the same topic. The same
//! task code runs either way.
//!
//! A block travels as its fixed-size bytes (`#[repr(C)]`, the layout of its build). The
//! key expression of an edge is `flotilla/<domain>/<topic>/<type>` ([`edge_key`]), where
//! `<type>` is the block's type name with its layout version (e.g.
//! `flotilla.PlantBlock.v1`): a build of another layout publishes on another key and is
//! never read as this one. Delivery is best effort with Flotilla's own sequence numbers
//! (`Header::seq`): a publication is dropped rather than queued when the link is congested
//! (`CongestionControl::Drop`, express, no batching), and a receiver counts the gaps in the
//! sequence as lost; nothing is ever retransmitted by Flotilla, a lost sample is only
//! stale.
//!
//! One concept per file: the trait, its errors and the key here; the Zenoh session and its
//! ports (`zenoh.rs`); the iceoryx2 ports as edges (`ice.rs`); the bridge's link faults
//! (`faults.rs`), the bridge's loop (`bridge.rs`) and its real-time treatment
//! (`bridge_rt.rs`).

pub mod bridge;
pub mod bridge_rt;
mod faults;
mod ice;
pub mod lockstep;
mod zenoh;

pub use faults::{LinkFaults, LinkFaultsError};
pub use ice::{IceReceiver, IceSender};
pub use zenoh::{
    set_runtime_env as set_zenoh_runtime_env, BufferPool, Token, ZenohForward, ZenohNet,
    ZenohOptions, ZenohReceiver, ZenohSender, RUNTIME_DEFAULT as ZENOH_RUNTIME_DEFAULT,
    RUNTIME_ENV as ZENOH_RUNTIME_ENV,
};

use crate::block::PortType;
use crate::transport::TransportError;

/// Errors of an edge between hosts.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// Zenoh refused an operation (its own error, as text).
    #[error("zenoh: {what}: {msg}")]
    Zenoh {
        /// What was done.
        what: String,
        /// Zenoh's error.
        msg: String,
    },
    /// The iceoryx2 end failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A received payload is not one block of the edge's type.
    #[error("edge {key}: a payload of {got} bytes for a block of {want}")]
    Size {
        /// The edge's key.
        key: String,
        /// The payload's size.
        got: usize,
        /// The block's size.
        want: usize,
    },
}

/// The sending end of one edge: a block goes as its bytes.
pub trait EdgeSender: Send {
    /// Sends one block given as its bytes (its whole size). Best effort: a publication the
    /// link cannot take now is dropped, not queued.
    fn send(&mut self, bytes: &[u8]) -> Result<(), NetError>;
    /// Blocks sent so far.
    fn sent(&self) -> u64;
}

/// The receiving end of one edge.
pub trait EdgeReceiver: Send {
    /// Hands the next block that arrived (as its bytes) to `f`; false when nothing new is
    /// there. A Zenoh receiver hands them oldest first from a bounded queue whose oldest
    /// entry is overwritten when full; an iceoryx2 receiver the newest one.
    fn recv(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, NetError>;
    /// Blocks taken so far.
    fn received(&self) -> u64;
}

/// The Zenoh key expression of the edge carrying `topic` (of block type `port`) in
/// `domain` (a run's identity, so that two runs never read each other's blocks):
/// `flotilla/<domain>/<topic>/<type>`.
pub fn edge_key(domain: &str, topic: &str, port: &PortType) -> String {
    format!("flotilla/{domain}/{topic}/{}", port.key_chunk())
}

/// Whether `s` may be a chunk (or several, with `/`) of a key expression: not empty,
/// no empty chunk, none of `* $ ? #`.
pub fn valid_key_part(s: &str) -> bool {
    !s.is_empty() && s.split('/').all(|c| !c.is_empty()) && !s.contains(['*', '$', '?', '#', ' '])
}
