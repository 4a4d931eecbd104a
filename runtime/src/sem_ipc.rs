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
//! a [`SemWaiter`] only ever blocks without a timeout, and a [`Ticker`] thread of the
//! listening process notifies the same service every [`TICK`] to bound the wait: between
//! two real notifications a listener wakes up at most once per tick. On a core whose
//! real-time tasks hand it on without idling (a lockstep chain) the ticker, a normal
//! thread, runs only when that chain stalls, i.e. when a timeout matters.

use core::fmt::Debug;
use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use iceoryx2::node::Node;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::EventId;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

use crate::transport::TransportError;

/// How often a [`Ticker`] notifies its listener's service: the longest a
/// [`crate::Listener`] of [`crate::transport::Wake::Semaphore`] sleeps without a real
/// notification, and so the granularity of its timeouts.
pub const TICK: Duration = Duration::from_millis(25);

/// The event id of a tick; real notifications carry id 0.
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

/// A thread that notifies one [`SemIpc`] event service every [`TICK`] until dropped, from a
/// node of its own (iceoryx2 ports of the single-threaded policy stay in their thread).
pub struct Ticker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Debug for Ticker {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ticker").finish_non_exhaustive()
    }
}

impl Ticker {
    /// Starts ticking on the event service whose notifier `open` makes (on a node of its
    /// own, in the new thread). Returns once that notifier exists, or with its error.
    pub fn start<F>(thread_name: String, open: F) -> Result<Ticker, TransportError>
    where
        F: FnOnce() -> Result<(Node<SemIpc>, Notifier<SemIpc>), TransportError> + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), TransportError>>();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name(thread_name)
            .spawn(move || {
                // A normal thread, whatever the spawning thread's policy: it must never
                // delay a real-time task (it runs when the core would idle).
                let param = libc::sched_param { sched_priority: 0 };
                // SAFETY: plain system call on the calling thread, valid parameter.
                unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
                let (_node, notifier) = match open() {
                    Ok(n) => {
                        let _ = ready_tx.send(Ok(()));
                        n
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                loop {
                    std::thread::park_timeout(TICK);
                    if flag.load(Ordering::Acquire) {
                        break;
                    }
                    // A full buffer or a listener gone: nothing to do until the next tick.
                    let _ = notifier.notify_with_custom_event_id(TICK_EVENT);
                }
            })
            .map_err(TransportError::Thread)?;
        let outcome = ready_rx.recv();
        let ticker = Ticker {
            stop,
            thread: Some(thread),
        };
        match outcome {
            Ok(Ok(())) => Ok(ticker),
            Ok(Err(e)) => Err(e),
            // The thread ended without a word: it panicked while opening.
            Err(_) => Err(TransportError::Thread(std::io::Error::other(
                "the ticker thread ended while opening its notifier",
            ))),
        }
    }
}

impl Drop for Ticker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}
