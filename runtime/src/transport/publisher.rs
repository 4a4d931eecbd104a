//! [`Publisher`]: the sending end of a latest-value service or of a ring, and the
//! [`Transport`] methods that open one.

use core::fmt::Debug;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::SendError;
use iceoryx2::prelude::*;

use super::{Block, Notifier, Transport, TransportError};

/// A publisher (one loan at a time) on an opened service `name`.
fn publisher_on<T: Block>(
    service: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    name: &str,
) -> Result<Publisher<T>, TransportError> {
    let port = service
        .publisher_builder()
        .max_loaned_samples(1)
        .create()
        .map_err(|source| TransportError::PublisherCreate {
            service: name.to_owned(),
            source,
        })?;
    Ok(Publisher {
        port,
        wakes: Vec::new(),
        published: 0,
        name: name.to_owned(),
        prefix_high: 0,
    })
}

impl Transport {
    /// A latest-value publisher of `T` on service `name` (opened or created).
    pub fn publisher<T: Block>(&self, name: &str) -> Result<Publisher<T>, TransportError> {
        publisher_on(&self.pubsub::<T>(name)?, name)
    }

    /// The producing end of a ring of `depth` samples (a drain task's input): every
    /// sample is queued for the one reader; when the ring is full the oldest is
    /// overwritten (never blocks). Both ends must give the same `depth`.
    pub fn ring_publisher<T: Block>(
        &self,
        name: &str,
        depth: usize,
    ) -> Result<Publisher<T>, TransportError> {
        publisher_on(&self.ring_service::<T>(name, depth)?, name)
    }
}

/// Latest-value publisher of one block type on one service.
pub struct Publisher<T: Block> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    wakes: Vec<Notifier>,
    published: u64,
    name: String,
    /// The longest prefix [`Publisher::publish_prefix`] copied so far.
    prefix_high: usize,
}

impl<T: Block> Debug for Publisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher")
            .field("service", &self.name)
            .field("published", &self.published)
            .field("wakes", &self.wakes.len())
            .finish_non_exhaustive()
    }
}

impl<T: Block> Publisher<T> {
    /// Service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of samples sent so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Attaches a notifier that every publish triggers after sending (the wake event of a
    /// consumer). Call during setup: it may allocate.
    pub fn add_wake(&mut self, notifier: Notifier) {
        self.wakes.push(notifier);
    }

    /// Number of attached wake notifiers.
    pub fn wake_count(&self) -> usize {
        self.wakes.len()
    }

    /// Copies `value` straight into a loaned shared-memory sample and sends it; then
    /// notifies the attached wakes.
    pub fn publish(&mut self, value: &T) -> Result<(), TransportError> {
        let mut sample = self.port.loan_uninit()?;
        sample.payload_mut().write(*value);
        // SAFETY: the payload was fully written just above.
        let sample = unsafe { sample.assume_init() };
        sample.send()?;
        self.after_send()
    }

    /// Like [`Publisher::publish`], copying only the first `used` bytes of `value`, and at
    /// least as many as any earlier publication of this publisher copied (so that a
    /// sample never keeps bytes of a longer earlier value past the new one's end). The
    /// rest of the sample keeps what its shared memory holds: zero, or the zero tail of
    /// an earlier value. Readers must not read past `used`.
    pub fn publish_prefix(
        &mut self,
        value: &T,
        used: crate::block::UsedPrefix<T>,
    ) -> Result<(), TransportError> {
        let n = used.len().max(self.prefix_high);
        self.prefix_high = n;
        let mut sample = self.port.loan_uninit()?;
        // SAFETY: n is at most size_of::<T>() (UsedPrefix clamps it), and a byte copy
        // may carry padding. The payload's other bytes are shared memory the OS zeroed
        // or an earlier sample of this publisher wrote: initialised bytes, and a valid
        // `T` whatever they are, since `UsedPrefix<T>` exists only for plain-data `T`
        // (every bit pattern of its fields is a value).
        let sample = unsafe {
            core::ptr::copy_nonoverlapping(
                value as *const T as *const u8,
                sample.payload_mut().as_mut_ptr() as *mut u8,
                n,
            );
            sample.assume_init()
        };
        sample.send()?;
        self.after_send()
    }

    /// Loans a sample, initialises it with `T::default()` in place, lets `fill` write the
    /// block directly in shared memory, sends it and notifies the attached wakes.
    pub fn publish_with(&mut self, fill: impl FnOnce(&mut T)) -> Result<(), TransportError>
    where
        T: Default,
    {
        let mut sample = self.port.loan_uninit()?;
        let slot = sample.payload_mut().write(T::default());
        fill(slot);
        // SAFETY: the payload was initialised by the `write` above.
        let sample = unsafe { sample.assume_init() };
        sample.send()?;
        self.after_send()
    }

    /// Loans a sample and lets `fill` initialise it in place without any prior write, then
    /// sends it and notifies the attached wakes: the zero-copy path for large blocks.
    ///
    /// # Safety
    ///
    /// `fill` must initialise every byte of the `T` (all fields, including padding-free
    /// arrays) before returning: the sample is sent as an initialised `T`.
    pub unsafe fn publish_uninit(
        &mut self,
        fill: impl FnOnce(&mut core::mem::MaybeUninit<T>),
    ) -> Result<(), TransportError> {
        let mut sample = self.port.loan_uninit()?;
        fill(sample.payload_mut());
        // SAFETY: the caller guarantees `fill` initialised the payload.
        let sample = unsafe { sample.assume_init() };
        sample.send()?;
        self.after_send()
    }

    /// Loans a sample and lets `fill` write the block in place over what the sample's
    /// memory holds: zero (shared memory is zeroed when created) or an earlier block of
    /// this publisher (each publisher has its own data segment), a valid `T` either way
    /// since `T` is plain data. The zero-copy path for a large block written field by
    /// field, such as a task's saved state. Sends the sample and notifies the attached
    /// wakes only if `fill` returns true; otherwise the loan goes back unsent. `Ok(sent)`.
    pub fn publish_in_place(
        &mut self,
        fill: impl FnOnce(&mut T) -> bool,
    ) -> Result<bool, TransportError>
    where
        T: crate::block::PlainData,
    {
        let mut sample = self.port.loan_uninit()?;
        // SAFETY: the payload's bytes are initialised (see above), and every bit pattern
        // of a plain-data `T` is a valid `T`.
        let slot = unsafe { sample.payload_mut().assume_init_mut() };
        if !fill(slot) {
            return Ok(false);
        }
        // SAFETY: as above: the payload holds a valid `T`.
        let sample = unsafe { sample.assume_init() };
        sample.send()?;
        self.after_send()?;
        Ok(true)
    }

    /// Connects to subscribers that appeared since the last send (and hands them the
    /// history sample). Sending does this too.
    pub fn update_connections(&self) -> Result<(), TransportError> {
        self.port
            .update_connections()
            .map_err(|e| TransportError::Send(SendError::ConnectionError(e)))
    }

    #[inline]
    fn after_send(&mut self) -> Result<(), TransportError> {
        self.published += 1;
        for w in &self.wakes {
            w.notify()?;
        }
        Ok(())
    }
}
