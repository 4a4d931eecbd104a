//! What a [`super::Transport`] opens its services with: [`TransportOptions`] (capacity
//! limits and timing) and [`Wake`] (the mechanism behind notifiers and listeners).

use core::time::Duration;

/// Capacity limits and timing of the services a [`Transport`](super::Transport) opens.
///
/// All processes of a run must use the same values, except `max_subscribers`: iceoryx2
/// refuses to open a service whose limits are below what the opener asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransportOptions {
    /// Publishers per publish-subscribe service: 1 by default, so that a topic has its
    /// one producer and a second publisher (another graph, a task started by hand, a
    /// stray `iox2` tool) is refused by iceoryx2 itself
    /// (`ExceedsMaxSupportedPublishers`). A replacement of a dead task gets the slot
    /// because iceoryx2 removes a dead node's ports when a new node is created.
    pub max_publishers: usize,
    /// Subscribers per publish-subscribe service that this transport *creates* (e.g. one
    /// plant block read by 100 tasks). Opening an existing service accepts its capacity
    /// (a subscriber beyond it fails with iceoryx2's error), so processes of a run may
    /// differ here. A publisher scans every subscriber slot on each loan and send, so a
    /// graph that knows its size asks for no more than it needs.
    pub max_subscribers: usize,
    /// Nodes (processes) per service.
    pub max_nodes: usize,
    /// Notifiers per iceoryx2 event service ([`Wake::Iceoryx2`]; futex words have no limit).
    pub max_notifiers: usize,
    /// Listeners per iceoryx2 event service (one wake-up may be shared by many listeners,
    /// e.g. every observer).
    pub max_listeners: usize,
    /// What [`Notifier`](super::Notifier) and [`Listener`](super::Listener) are.
    pub wake: Wake,
    /// How long port creation retries transient states of a service before giving up.
    pub open_timeout: Duration,
}

impl Default for TransportOptions {
    fn default() -> Self {
        TransportOptions {
            max_publishers: 1,
            max_subscribers: 128,
            max_nodes: 136,
            max_notifiers: 136,
            max_listeners: 136,
            wake: Wake::Iceoryx2,
            open_timeout: Duration::from_secs(5),
        }
    }
}

/// The mechanism behind [`Notifier`](super::Notifier) and [`Listener`](super::Listener);
/// every process of a run must use the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wake {
    /// An iceoryx2 event service (unix datagram): a `sendto` per notify and listener; a
    /// wait is a `poll` and one or two `recvfrom`.
    #[default]
    Iceoryx2,
    /// A futex word in a shared-memory file of the run, `/dev/shm/<prefix>wake.<name>`: a
    /// notify is an atomic increment plus one `FUTEX_WAKE` only when a listener sleeps; a
    /// wait is one `FUTEX_WAIT_BITSET` without a timeout (a timed wait arms and cancels a
    /// kernel timer each time), bounded by a ticker thread of the listening process that
    /// wakes this listener alone (its bit) every [`crate::ticker::TICK`]: timeouts are kept
    /// to that granularity.
    Futex,
    /// An iceoryx2 event service over iceoryx2's semaphore event concept
    /// ([`crate::sem_ipc::SemIpc`]): a notify is a `sem_post` per listener (a `FUTEX_WAKE`
    /// only when it sleeps), a wait one `sem_wait` (`FUTEX_WAIT`). iceoryx2's timed wait
    /// on a semaphore polls, so a listener blocks without a timeout and a ticker thread
    /// of its process notifies it every [`crate::ticker::TICK`]: timeouts are kept to
    /// that granularity.
    Semaphore,
}
