//! iceoryx2 event services over iceoryx2's own semaphore event concept.
//!
//! iceoryx2's `ipc` service signals events through unix datagram sockets: a `sendto` per
//! notify and listener, and a `poll` plus one or two `recvfrom` per wake-up. The same
//! library also ships an event concept over a process-shared POSIX semaphore in the
//! event's shared memory (`iceoryx2_cal::event::SemaphoreShmCountingBitSet`): a notify is a
//! `sem_post` (an atomic increment, and a `futex(FUTEX_WAKE)` only when the listener
//! sleeps) and a wait is a `sem_wait` (one `futex(FUTEX_WAIT)`). [`SemIpc`] is the `ipc`
//! service with only that building block exchanged; every other one (storage, shared
//! memory, connections, monitoring) is the `ipc` service's own.
//!
//! iceoryx2's *timed* wait on a semaphore polls (its `AdaptiveWait` yields, then sleeps), so
//! a listener only ever blocks without a timeout, and a [`crate::ticker::Ticker`] thread of
//! the listening process notifies the same service every [`crate::ticker::TICK`] (with
//! [`TICK_EVENT`]) to bound the wait: between
//! two real notifications a listener wakes up at most once per tick. On a core whose
//! real-time tasks hand it on without idling (a lockstep chain) the ticker, a normal
//! thread, runs only when that chain stalls, i.e. when a timeout matters.
//!
//! This file holds that wake-up ([`Wake::Semaphore`](crate::transport::Wake::Semaphore)):
//! the service variant [`SemIpc`] (also at its old path, [`crate::sem_ipc`]), its notifier
//! and its listener with the tick-bounded wait.

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::prelude::*;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

use super::{Notify, Wait};
use crate::ticker::{Ticker, TICK};
use crate::transport::{new_node, open_event, Transport, TransportError};

/// The event id of a [`crate::ticker::Ticker`]'s notification; real notifications carry
/// id 0.
pub const TICK_EVENT: EventId = EventId::new(1);

/// The iceoryx2 `ipc` service with semaphore events (see the module text).
#[derive(Debug, Clone)]
pub struct SemIpc {}

impl iceoryx2::service::Service for SemIpc {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    /// The one difference from `ipc::Service`.
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

// iceoryx2's service internals (stale-resource removal) with their default methods, as for
// its own service variants.
impl iceoryx2::service::internal::ServiceInternal<SemIpc> for SemIpc {}

/// The largest event id on a semaphore-event service: 0 for notifications,
/// [`TICK_EVENT`] for ticks.
const SEM_ID_MAX: usize = 1;

/// The notifying side: a notifier port of a [`SemIpc`] event service.
pub(super) struct SemNotifier(Box<iceoryx2::port::notifier::Notifier<SemIpc>>);

impl SemNotifier {
    /// A notifier on the semaphore-event service `name` of `t`'s semaphore node.
    pub(super) fn open(t: &Transport, name: &str) -> Result<SemNotifier, TransportError> {
        let service = open_event(t.sem_node(), name, &t.options, SEM_ID_MAX)?;
        Ok(SemNotifier(Box::new(
            service.notifier_builder().create().map_err(|source| {
                TransportError::NotifierCreate {
                    service: name.to_owned(),
                    source,
                }
            })?,
        )))
    }
}

impl Notify for SemNotifier {
    #[inline]
    fn notify(&self) -> Result<usize, TransportError> {
        Ok(self.0.notify()?)
    }
}

/// The sleeping side: a listener port of a [`SemIpc`] event service and the ticker that
/// bounds its waits.
pub(super) struct SemListener {
    port: Box<iceoryx2::port::listener::Listener<SemIpc>>,
    /// Bounds the wait (see [`Wake::Semaphore`](crate::transport::Wake::Semaphore)); stops
    /// when the listener drops.
    _ticker: Ticker,
}

impl SemListener {
    /// A listener on the semaphore-event service `name` of `t`'s semaphore node, with a
    /// ticker thread that notifies the same service with [`TICK_EVENT`].
    pub(super) fn open(t: &Transport, name: &str) -> Result<SemListener, TransportError> {
        let service = open_event(t.sem_node(), name, &t.options, SEM_ID_MAX)?;
        let port = service.listener_builder().create().map_err(|source| {
            TransportError::ListenerCreate {
                service: name.to_owned(),
                source,
            }
        })?;
        // The ticker's node: this node's name with a suffix, same configuration.
        let config = t.config.clone();
        let node_name = format!("{}.tick", t.name);
        let options = t.options.clone();
        let service_name = name.to_owned();
        let ticker = Ticker::start::<_, _, TransportError>(format!("tick {name}"), move || {
            let nn = NodeName::new(&node_name).map_err(|_| TransportError::InvalidName {
                what: "node name",
                name: node_name.clone(),
            })?;
            let node = new_node::<SemIpc>(&nn, &config, &node_name)?;
            let service = open_event(&node, &service_name, &options, SEM_ID_MAX)?;
            let notifier = service.notifier_builder().create().map_err(|source| {
                TransportError::NotifierCreate {
                    service: service_name.clone(),
                    source,
                }
            })?;
            // The node must outlive the notifier: a tuple drops its fields in order.
            let held = (notifier, node);
            Ok(move || {
                // A full buffer or a listener gone: nothing to do until the next tick.
                let _ = held.0.notify_with_custom_event_id(TICK_EVENT);
            })
        })?;
        Ok(SemListener {
            port: Box::new(port),
            _ticker: ticker,
        })
    }
}

impl Wait for SemListener {
    fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        sem_wait(&self.port, timeout)
    }

    #[inline]
    fn drain(&self) -> Result<u64, TransportError> {
        sem_drain(&self.port).map(|(n, _)| n)
    }
}

/// A semaphore-event listener's wait: pending notifications at once, else `sem_wait`s until
/// a real notification or, on ticks, until `timeout` has passed (the clock is read only on
/// a tick).
fn sem_wait(
    port: &iceoryx2::port::listener::Listener<SemIpc>,
    timeout: Duration,
) -> Result<bool, TransportError> {
    let (n, _) = sem_drain(port)?;
    if n > 0 {
        return Ok(true);
    }
    let mut start = None;
    loop {
        let mut real = 0u64;
        let mut ticks = 0u64;
        match port.blocking_wait(|a| count_event(a.id, &mut real, &mut ticks)) {
            Ok(_) => {}
            Err(ListenerWaitError::InterruptSignal) => return Ok(false),
            Err(e) => return Err(e.into()),
        }
        if real > 0 {
            return Ok(true);
        }
        if ticks > 0 {
            let now = std::time::Instant::now();
            if now - *start.get_or_insert(now) + TICK >= timeout {
                return Ok(false);
            }
        }
    }
}

/// Counts one semaphore event: a ticker's tick or a real notification.
#[inline]
fn count_event(id: EventId, real: &mut u64, ticks: &mut u64) {
    if id == TICK_EVENT {
        *ticks += 1;
    } else {
        *real += 1;
    }
}

/// Takes pending notifications without blocking: (real notifications, ticks).
fn sem_drain(
    port: &iceoryx2::port::listener::Listener<SemIpc>,
) -> Result<(u64, u64), TransportError> {
    let mut real = 0u64;
    let mut ticks = 0u64;
    match port.try_wait(|a| count_event(a.id, &mut real, &mut ticks)) {
        Ok(_) => Ok((real, ticks)),
        Err(ListenerWaitError::InterruptSignal) => Ok((0, 0)),
        Err(e) => Err(e.into()),
    }
}
