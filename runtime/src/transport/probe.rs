//! [`Probe`]: a generic block for transport tests and benchmarks.

use iceoryx2::prelude::*;

/// A generic probe block for transport tests and benchmarks: a sequence number, a
/// timestamp and a filler of `N` bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("flotilla_runtime::Probe::v1")]
pub struct Probe<const N: usize> {
    /// Sequence number set by the sender.
    pub seq: u64,
    /// A timestamp (CLOCK_MONOTONIC ns) set by the sender.
    pub stamp_ns: u64,
    /// Filler bringing the block to its size; the sender may put a pattern in it.
    pub fill: [u8; N],
}

impl<const N: usize> Default for Probe<N> {
    fn default() -> Self {
        Probe {
            seq: 0,
            stamp_ns: 0,
            fill: [0; N],
        }
    }
}
