//! The iceoryx2 wake-up ([`Wake::Iceoryx2`](crate::transport::Wake::Iceoryx2), the
//! default): an event service of iceoryx2's `ipc` service, whose events are unix datagrams
//! (a `sendto` per notify and listener; a wait is a `poll` and one or two `recvfrom`).

use core::time::Duration;

use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::prelude::*;

use super::{Notify, Wait};
use crate::transport::{Transport, TransportError};

/// The notifying side: an iceoryx2 notifier port.
// Boxed: the port is large, and it is made once, at setup.
pub(super) struct IceNotifier(Box<iceoryx2::port::notifier::Notifier<ipc::Service>>);

impl IceNotifier {
    /// A notifier on the event service `name` of `t`'s node.
    pub(super) fn open(t: &Transport, name: &str) -> Result<IceNotifier, TransportError> {
        let service = t.event(name)?;
        Ok(IceNotifier(Box::new(
            service.notifier_builder().create().map_err(|source| {
                TransportError::NotifierCreate {
                    service: name.to_owned(),
                    source,
                }
            })?,
        )))
    }
}

impl Notify for IceNotifier {
    #[inline]
    fn notify(&self) -> Result<usize, TransportError> {
        Ok(self.0.notify()?)
    }
}

/// The sleeping side: an iceoryx2 listener port.
pub(super) struct IceListener(Box<iceoryx2::port::listener::Listener<ipc::Service>>);

impl IceListener {
    /// A listener on the event service `name` of `t`'s node.
    pub(super) fn open(t: &Transport, name: &str) -> Result<IceListener, TransportError> {
        let service = t.event(name)?;
        Ok(IceListener(Box::new(
            service.listener_builder().create().map_err(|source| {
                TransportError::ListenerCreate {
                    service: name.to_owned(),
                    source,
                }
            })?,
        )))
    }
}

impl Wait for IceListener {
    fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        ice_wait(&self.0, timeout)
    }

    #[inline]
    fn drain(&self) -> Result<u64, TransportError> {
        ice_drain(&self.0)
    }
}

/// An iceoryx2 listener's wait: it sleeps in `poll` on the listener's file descriptor and
/// then drains with `try_wait` (the pattern of iceoryx2's own `WaitSet`). iceoryx2's
/// `timed_wait` on the `ipc` service's unix-datagram event switches the socket to blocking
/// mode, sets `SO_RCVTIMEO`, receives, and switches back to drain: 7 system calls per
/// wake-up, against 2 or 3 here (`poll`, one or two `recvfrom`).
fn ice_wait(
    port: &iceoryx2::port::listener::Listener<ipc::Service>,
    timeout: Duration,
) -> Result<bool, TransportError> {
    let mut pfd = libc::pollfd {
        // SAFETY: only reads the descriptor's number; the listener keeps it open.
        fd: unsafe { port.file_descriptor().native_handle() },
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd, for the duration of the call.
    let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
    if rc < 0 {
        // EINTR (a signal): let the caller look at its stop flag. Anything else: fall back
        // to iceoryx2's own timed wait, which reports the error.
        if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
            return Ok(false);
        }
        return ice_timed_wait(port, timeout);
    }
    if rc == 0 {
        return Ok(false);
    }
    let n = ice_drain(port)?;
    if n == 0 && pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
        // A socket in error stays "ready": never let that turn into a spin.
        return ice_timed_wait(port, timeout);
    }
    Ok(n > 0)
}

fn ice_timed_wait(
    port: &iceoryx2::port::listener::Listener<ipc::Service>,
    timeout: Duration,
) -> Result<bool, TransportError> {
    match port.timed_wait(|_| {}, timeout) {
        Ok(n) => Ok(n > 0),
        Err(ListenerWaitError::InterruptSignal) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

fn ice_drain(
    port: &iceoryx2::port::listener::Listener<ipc::Service>,
) -> Result<u64, TransportError> {
    match port.try_wait(|_| {}) {
        Ok(n) => Ok(n),
        Err(ListenerWaitError::InterruptSignal) => Ok(0),
        Err(e) => Err(e.into()),
    }
}
