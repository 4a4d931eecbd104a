//! Wake-ups: [`Notifier`] and [`Listener`], what a consumer sleeps on until a producer
//! says that new data is there, and the [`Transport`] methods that open them.
//!
//! Each mechanism ([`Wake`]) is one file behind two small traits, [`Notify`] (the sending
//! side) and [`Wait`] (the sleeping side): `ice.rs` (an iceoryx2 event service of the `ipc`
//! service, unix datagrams), `sem.rs` (an iceoryx2 event service over iceoryx2's semaphore
//! events) and `futex.rs` (a futex word in a shared-memory file of the run).

use core::fmt::Debug;
use core::time::Duration;

use super::{Transport, TransportError, Wake};

mod futex;
mod ice;
pub(crate) mod sem;

/// The sending side of one wake-up mechanism.
trait Notify {
    /// Wakes every listener; returns how many listeners exist (as the mechanism counts
    /// them).
    fn notify(&self) -> Result<usize, TransportError>;
}

/// The sleeping side of one wake-up mechanism.
trait Wait {
    /// Blocks until a notification arrives or `timeout` passes and takes all pending
    /// notifications; whether there was at least one (see [`Listener::wait`]).
    fn wait(&self, timeout: Duration) -> Result<bool, TransportError>;

    /// Blocks until a notification arrives or CLOCK_MONOTONIC reaches `deadline_ns`
    /// (see [`Listener::wait_until`]).
    fn wait_until(&self, deadline_ns: u64) -> Result<bool, TransportError> {
        let now = crate::clock::now_ns();
        if now >= deadline_ns {
            return Ok(self.drain()? > 0);
        }
        self.wait(Duration::from_nanos(deadline_ns - now))
    }

    /// Takes pending notifications without blocking; how many there were.
    fn drain(&self) -> Result<u64, TransportError>;
}

/// The mechanism of a [`Notifier`]. Dispatch is a `match` that only forwards to the
/// variant's [`Notify`]: static calls the compiler can inline, where a `Box<dyn Notify>`
/// would add a virtual call (and a pointer chase) to every notify on the hot path.
enum NotifierKind {
    Iceoryx2(ice::IceNotifier),
    Futex(futex::FutexNotifier),
    Semaphore(sem::SemNotifier),
}

impl Notify for NotifierKind {
    #[inline]
    fn notify(&self) -> Result<usize, TransportError> {
        match self {
            NotifierKind::Iceoryx2(n) => n.notify(),
            NotifierKind::Futex(n) => n.notify(),
            NotifierKind::Semaphore(n) => n.notify(),
        }
    }
}

/// The mechanism of a [`Listener`]; a forwarding `match` for the reason given at
/// [`NotifierKind`].
enum ListenerKind {
    Iceoryx2(ice::IceListener),
    Futex(futex::FutexListener),
    Semaphore(sem::SemListener),
}

impl Wait for ListenerKind {
    #[inline]
    fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        match self {
            ListenerKind::Iceoryx2(l) => l.wait(timeout),
            ListenerKind::Futex(l) => l.wait(timeout),
            ListenerKind::Semaphore(l) => l.wait(timeout),
        }
    }

    #[inline]
    fn wait_until(&self, deadline_ns: u64) -> Result<bool, TransportError> {
        match self {
            ListenerKind::Iceoryx2(l) => l.wait_until(deadline_ns),
            ListenerKind::Futex(l) => l.wait_until(deadline_ns),
            ListenerKind::Semaphore(l) => l.wait_until(deadline_ns),
        }
    }

    #[inline]
    fn drain(&self) -> Result<u64, TransportError> {
        match self {
            ListenerKind::Iceoryx2(l) => l.drain(),
            ListenerKind::Futex(l) => l.drain(),
            ListenerKind::Semaphore(l) => l.drain(),
        }
    }
}

impl Transport {
    /// A notifier on wake-up `name` (opened or created), of the kind of
    /// [`TransportOptions::wake`](super::TransportOptions::wake).
    pub fn notifier(&self, name: &str) -> Result<Notifier, TransportError> {
        let inner = match self.options.wake {
            Wake::Futex => NotifierKind::Futex(futex::FutexNotifier::open(self, name)?),
            Wake::Semaphore => NotifierKind::Semaphore(sem::SemNotifier::open(self, name)?),
            Wake::Iceoryx2 => NotifierKind::Iceoryx2(ice::IceNotifier::open(self, name)?),
        };
        Ok(Notifier {
            inner,
            name: name.to_owned(),
        })
    }

    /// A listener on wake-up word `name` (opened or created). Notifications sent before
    /// it exists are not seen.
    pub fn listener(&self, name: &str) -> Result<Listener, TransportError> {
        let inner = match self.options.wake {
            Wake::Futex => ListenerKind::Futex(futex::FutexListener::open(self, name)?),
            Wake::Semaphore => ListenerKind::Semaphore(sem::SemListener::open(self, name)?),
            Wake::Iceoryx2 => ListenerKind::Iceoryx2(ice::IceListener::open(self, name)?),
        };
        Ok(Listener {
            inner,
            name: name.to_owned(),
        })
    }
}

/// Sends wake-up notifications on one wake-up (an iceoryx2 event service or a futex word,
/// [`Wake`]).
pub struct Notifier {
    inner: NotifierKind,
    name: String,
}

impl Debug for Notifier {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Notifier")
            .field("service", &self.name)
            .finish_non_exhaustive()
    }
}

impl Notifier {
    /// Service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Wakes every listener of the word; returns how many listeners exist.
    ///
    /// One atomic increment; the `FUTEX_WAKE` system call only when a listener sleeps. (A
    /// listener that is awake, e.g. preempted by this notifier, sees the new count when it
    /// next waits.)
    #[inline]
    pub fn notify(&self) -> Result<usize, TransportError> {
        self.inner.notify()
    }
}

/// Sleeps until a notification arrives on one wake-up ([`Wake`]).
pub struct Listener {
    inner: ListenerKind,
    name: String,
}

impl Debug for Listener {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Listener")
            .field("service", &self.name)
            .finish_non_exhaustive()
    }
}

impl Listener {
    /// Service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Blocks (no spinning) until a notification arrives or `timeout` passes, and takes all
    /// pending notifications. Returns whether there was at least one. An interrupting
    /// signal returns `Ok(false)` so the caller can check its stop flag.
    ///
    /// Notifications already pending return at once, without a system call. Otherwise a
    /// futex listener sleeps in `futex(FUTEX_WAIT_BITSET)` without a timeout; its ticker
    /// wakes it every [`TICK`](crate::ticker::TICK), and only then is the clock read: it
    /// returns once `timeout` has passed, to within a tick (a semaphore listener likewise).
    pub fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        self.inner.wait(timeout)
    }

    /// Blocks (no spinning) until a notification arrives or `CLOCK_MONOTONIC` reaches
    /// `deadline_ns` (absolute), and takes all pending notifications; whether there was
    /// at least one. The bounded wait of an event-chained release in real time
    /// ([`crate::graph::Chain`]): a futex listener sleeps in one `FUTEX_WAIT_BITSET` with
    /// that absolute timeout (the kernel's hrtimer, exact to the timer slack); the
    /// iceoryx2 kinds fall back to [`Listener::wait`] with the time left, which with
    /// semaphore events returns only at the next ticker tick (up to 25 ms late).
    #[inline]
    pub fn wait_until(&self, deadline_ns: u64) -> Result<bool, TransportError> {
        self.inner.wait_until(deadline_ns)
    }

    /// Takes pending notifications without blocking; returns how many there were.
    #[inline]
    pub fn drain(&self) -> Result<u64, TransportError> {
        self.inner.drain()
    }
}
