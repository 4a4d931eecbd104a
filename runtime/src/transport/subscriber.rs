//! [`Subscriber`]: the reading end of a latest-value service or of a ring, and the
//! [`Transport`] methods that open one.

use core::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use super::{Block, Transport, TransportError};

impl Transport {
    /// A latest-value subscriber of `T` on service `name` (opened or created).
    pub fn subscriber<T: Block>(&self, name: &str) -> Result<Subscriber<T>, TransportError> {
        let service = self.pubsub::<T>(name)?;
        let port = service.subscriber_builder().create().map_err(|source| {
            TransportError::SubscriberCreate {
                service: name.to_owned(),
                source,
            }
        })?;
        Ok(Subscriber {
            port,
            held: None,
            fresh: false,
            received: 0,
            one_deep: true,
            name: name.to_owned(),
        })
    }

    /// The reading end of a ring of `depth` samples: [`Subscriber::take_each`] drains it
    /// in publication order.
    pub fn ring_subscriber<T: Block>(
        &self,
        name: &str,
        depth: usize,
    ) -> Result<Subscriber<T>, TransportError> {
        let service = self.ring_service::<T>(name, depth)?;
        let port = service
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(|source| TransportError::SubscriberCreate {
                service: name.to_owned(),
                source,
            })?;
        Ok(Subscriber {
            port,
            held: None,
            fresh: false,
            received: 0,
            one_deep: false,
            name: name.to_owned(),
        })
    }
}

/// Latest-value subscriber: keeps the newest sample inside itself and lends it out.
pub struct Subscriber<T: Block> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    held: Option<Sample<ipc::Service, T, ()>>,
    fresh: bool,
    received: u64,
    /// A latest-value service: each publisher's queue to this subscriber holds one
    /// sample, the newest (a ring's holds `depth`).
    one_deep: bool,
    name: String,
}

impl<T: Block> Debug for Subscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.name)
            .field("received", &self.received)
            .field("fresh", &self.fresh)
            .finish_non_exhaustive()
    }
}

impl<T: Block> Subscriber<T> {
    /// Service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Drains everything that arrived, keeps the newest sample and returns a reference to
    /// it (in shared memory, not copied). Returns the previously held sample when nothing new
    /// arrived and `None` when nothing ever arrived. [`Subscriber::is_fresh`] tells whether
    /// this call took something new.
    pub fn latest(&mut self) -> Result<Option<&T>, TransportError> {
        self.drain()?;
        Ok(self.held.as_deref())
    }

    /// Like [`Subscriber::latest`], also returning whether the value is new since the
    /// previous call.
    pub fn latest_fresh(&mut self) -> Result<(Option<&T>, bool), TransportError> {
        self.drain()?;
        Ok((self.held.as_deref(), self.fresh))
    }

    /// Like [`Subscriber::latest`] with at most one `receive`: for a service with a single
    /// publisher this is the same (its queue to this subscriber holds one sample, the
    /// newest), and it saves the `receive` that finds the queue empty, about half the cost
    /// of `latest` when something new is there. With several publishers (a restart in
    /// real time) it may return an older sample while a newer one is still queued.
    #[inline]
    pub fn latest_once(&mut self) -> Result<Option<&T>, TransportError> {
        self.fresh = false;
        if let Some(sample) = self.port.receive()? {
            self.held = Some(sample);
            self.fresh = true;
            self.received += 1;
        }
        Ok(self.held.as_deref())
    }

    /// Like [`Subscriber::latest_fresh`] (returning only whether something new came),
    /// but on a latest-value service it stops after a sample for which
    /// `next(held, sample)` says it is the publisher's next one after the held sample:
    /// the publisher's queue (one deep) is then empty, and the `receive` that would find
    /// it so is saved. Anything else (the first sample, a gap, a second publisher after
    /// a restart) is drained as by `latest`.
    #[inline]
    pub fn latest_until_next(
        &mut self,
        next: impl Fn(&T, &T) -> bool,
    ) -> Result<bool, TransportError> {
        self.fresh = false;
        while let Some(sample) = self.port.receive()? {
            let done = self.one_deep && self.held.as_deref().is_some_and(|h| next(h, &sample));
            // Dropping the previous sample returns it to the publisher.
            self.held = Some(sample);
            self.fresh = true;
            self.received += 1;
            if done {
                break;
            }
        }
        Ok(self.fresh)
    }

    /// The sample held since the last [`Subscriber::latest`], without looking for news.
    pub fn held(&self) -> Option<&T> {
        self.held.as_deref()
    }

    /// Whether the last [`Subscriber::latest`] took a new sample.
    pub fn is_fresh(&self) -> bool {
        self.fresh
    }

    /// Samples taken from the queue so far (each counted once; overwritten ones not).
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Takes queued samples one by one, oldest first, handing each to `f`, while `f`
    /// returns true (a sample `f` refused is dropped: call only with room for one more);
    /// returns how many were taken. Nothing is held afterwards. For rings
    /// ([`Transport::ring_subscriber`]).
    pub fn take_each(&mut self, mut f: impl FnMut(&T) -> bool) -> Result<u64, TransportError> {
        self.held = None;
        self.fresh = false;
        let mut n = 0;
        while let Some(sample) = self.port.receive()? {
            n += 1;
            self.received += 1;
            if !f(&sample) {
                break;
            }
        }
        Ok(n)
    }

    /// Releases the held sample (so the publisher may reuse its memory).
    pub fn release(&mut self) {
        self.held = None;
    }

    #[inline]
    fn drain(&mut self) -> Result<(), TransportError> {
        self.latest_until_next(|_, _| false).map(|_| ())
    }
}
