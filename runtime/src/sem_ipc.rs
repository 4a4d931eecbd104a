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

use core::fmt::Debug;

use iceoryx2::prelude::EventId;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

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
