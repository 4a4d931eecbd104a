//! Type-erased subscribers: a process's inputs of many block types behind one interface,
//! opened through the [`crate::block::PortType`] of each edge.

use core::any::Any;

use crate::block::{Header, Message};
use crate::task::Slot;
use crate::transport::{Publisher, Subscriber, Transport, TransportError};

/// How a [`crate::block::PortType`] opens the reading end of a ring of its block type.
pub type OpenStage = fn(&Transport, &str, usize) -> Result<Box<dyn ErasedStage>, TransportError>;

/// How a [`crate::block::PortType`] opens a publisher of its block type fed with bytes.
pub type OpenBytesPublisher =
    fn(&Transport, &str) -> Result<Box<dyn ErasedPublisher>, TransportError>;

/// How a [`crate::block::PortType`] opens the reading end of a ring of its block type,
/// handing out its blocks as bytes.
pub type OpenRingBytes = fn(&Transport, &str, usize) -> Result<Box<dyn ErasedRing>, TransportError>;

/// The reading end of a ring whose block type is known only to itself: every sample in
/// order, as its bytes (what a bridge forwards).
pub trait ErasedRing: Send {
    /// Hands every sample that arrived, oldest first, to `f` as its bytes; returns how
    /// many were taken.
    fn take_each_bytes(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<u64, TransportError>;
}

struct RingBytes<T: Message>(Subscriber<T>);

// As for `Typed`: used from the one thread that owns it.
unsafe impl<T: Message> Send for RingBytes<T> {}

impl<T: Message> ErasedRing for RingBytes<T> {
    fn take_each_bytes(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<u64, TransportError> {
        self.0.take_each(|b| {
            f(bytes_of(b));
            true
        })
    }
}

/// Opens the reading end of the ring `name` of `depth` samples of `T`, fed as bytes.
pub fn open_ring_bytes<T: Message>(
    tr: &Transport,
    name: &str,
    depth: usize,
) -> Result<Box<dyn ErasedRing>, TransportError> {
    Ok(Box::new(RingBytes(tr.ring_subscriber::<T>(name, depth)?)))
}

/// How a [`crate::block::PortType`] opens a subscriber of its block type.
pub type OpenSubscriber = fn(&Transport, &str) -> Result<Box<dyn ErasedSubscriber>, TransportError>;

/// A subscriber whose block type is known only to itself.
pub trait ErasedSubscriber: Send {
    /// Takes the newest sample (draining the queue); whether it is new.
    fn latest(&mut self) -> Result<bool, TransportError>;
    /// Takes at most one sample (lockstep: one publisher, a queue of one).
    fn latest_once(&mut self) -> Result<bool, TransportError>;
    /// The held sample, if any.
    fn held(&self) -> Option<&dyn Any>;
    /// The held sample's header.
    fn held_header(&self) -> Option<&Header>;
    /// The held sample as a step's input (absent before the first one; not fresh).
    fn slot(&self) -> Slot<'_>;
    /// The held sample as its bytes (a bridge forwards them over Zenoh). Padding bytes,
    /// where a block has any, carry whatever the producer left there.
    fn held_bytes(&self) -> Option<&[u8]>;
}

/// The bytes of a block (its whole size, padding included).
fn bytes_of<T: Message>(b: &T) -> &[u8] {
    // SAFETY: `T` is a plain `#[repr(C)]` block of `size_of::<T>()` bytes, alive for the
    // borrow; its padding is read as it lies in memory (the producer's sample), which is
    // what iceoryx2 itself copies for a sample.
    unsafe { core::slice::from_raw_parts(b as *const T as *const u8, core::mem::size_of::<T>()) }
}

struct Typed<T: Message>(Subscriber<T>);

// SAFETY-free: iceoryx2 samples are only used from the thread that owns the subscriber;
// the process loop is single-threaded. `Send` is needed to keep tasks and their ports in
// one boxed value.
unsafe impl<T: Message> Send for Typed<T> {}

impl<T: Message> ErasedSubscriber for Typed<T> {
    #[inline]
    fn latest(&mut self) -> Result<bool, TransportError> {
        // The producer's next publication (sequence numbers count its publications).
        self.0
            .latest_until_next(|held, new| new.header().seq == held.header().seq.wrapping_add(1))
    }
    #[inline]
    fn latest_once(&mut self) -> Result<bool, TransportError> {
        self.0.latest_once()?;
        Ok(self.0.is_fresh())
    }
    #[inline]
    fn held(&self) -> Option<&dyn Any> {
        self.0.held().map(|b| b as &dyn Any)
    }
    #[inline]
    fn held_header(&self) -> Option<&Header> {
        self.0.held().map(|b| b.header())
    }
    #[inline]
    fn slot(&self) -> Slot<'_> {
        Slot::new(self.0.held(), false)
    }
    #[inline]
    fn held_bytes(&self) -> Option<&[u8]> {
        self.0.held().map(bytes_of)
    }
}

/// A publisher whose block type is known only to itself, fed with a block's bytes.
pub trait ErasedPublisher: Send {
    /// Publishes `bytes` as one block; false (nothing sent) when they are not one block
    /// of the type (another size).
    fn publish_bytes(&mut self, bytes: &[u8]) -> Result<bool, TransportError>;
    /// Samples sent so far.
    fn published(&self) -> u64;
    /// Connects subscribers that came since the last send (a late one then gets the
    /// history sample without waiting for the next send).
    fn update_connections(&self) -> Result<(), TransportError>;
}

struct TypedPub<T: Message>(Publisher<T>);

// As for `Typed`: used from the one thread that owns it.
unsafe impl<T: Message> Send for TypedPub<T> {}

impl<T: Message> ErasedPublisher for TypedPub<T> {
    fn publish_bytes(&mut self, bytes: &[u8]) -> Result<bool, TransportError> {
        if bytes.len() != core::mem::size_of::<T>() {
            return Ok(false);
        }
        // SAFETY: every byte of the sample is written from `bytes`, which hold one block
        // of `T` as its producer (a build of the same layout: the edge's key carries the
        // type name and layout version) published it.
        unsafe {
            self.0.publish_uninit(|m| {
                core::ptr::copy_nonoverlapping(
                    bytes.as_ptr(),
                    m.as_mut_ptr() as *mut u8,
                    bytes.len(),
                )
            })?;
        }
        Ok(true)
    }
    fn published(&self) -> u64 {
        self.0.published()
    }
    fn update_connections(&self) -> Result<(), TransportError> {
        self.0.update_connections()
    }
}

/// Opens a publisher of `T` on `topic`, fed with bytes.
pub fn open_bytes_publisher<T: Message>(
    tr: &Transport,
    topic: &str,
) -> Result<Box<dyn ErasedPublisher>, TransportError> {
    Ok(Box::new(TypedPub(tr.publisher::<T>(topic)?)))
}

/// Opens a subscriber of `T` on `topic`.
pub fn open_subscriber<T: Message>(
    tr: &Transport,
    topic: &str,
) -> Result<Box<dyn ErasedSubscriber>, TransportError> {
    Ok(Box::new(Typed(tr.subscriber::<T>(topic)?)))
}

/// A drain task's input: the reading end of a ring, and the samples taken from it that
/// the task has not yet been stepped on (oldest first), behind one interface whatever
/// the block type.
pub trait ErasedStage: Send {
    /// Moves what arrived in the ring into the stage, up to its capacity; returns how
    /// many samples were taken.
    fn pull(&mut self) -> Result<u64, TransportError>;
    /// The tick (`header.step`) of the oldest staged sample.
    fn front_step(&self) -> Option<u64>;
    /// The newest tick taken from the ring so far.
    fn newest_step(&self) -> Option<u64>;
    /// Staged samples.
    fn len(&self) -> usize;
    /// Whether nothing is staged.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Samples the stage holds at most.
    fn capacity(&self) -> usize;
    /// Makes the oldest staged sample the current one.
    fn advance(&mut self);
    /// The current sample, if any.
    fn current(&self) -> Option<&dyn Any>;
    /// The current sample's header.
    fn current_header(&self) -> Option<&Header>;
    /// The current sample as a step's input (absent before the first one; not fresh).
    fn slot(&self) -> Slot<'_>;
    /// Samples the ring overwrote before they were taken (gaps in the sequence numbers).
    fn lost(&self) -> u64;
}

struct Stage<T: Message> {
    sub: Subscriber<T>,
    /// Boxed so that a sample is copied once, and only its used prefix: into a spare box
    /// when taken, and swapped with `current` when stepped on.
    queue: std::collections::VecDeque<Box<T>>,
    /// Boxes to take samples into (grown as a backlog needs, off the real-time path).
    spare: Vec<Box<T>>,
    cap: usize,
    current: Box<T>,
    has_current: bool,
    newest: Option<u64>,
    last_seq: Option<u64>,
    lost: u64,
}

// As for `Typed`: used from the one thread of the process loop.
unsafe impl<T: Message> Send for Stage<T> {}

impl<T: Message> ErasedStage for Stage<T> {
    fn pull(&mut self) -> Result<u64, TransportError> {
        if self.queue.len() >= self.cap {
            return Ok(0);
        }
        let (queue, spare, cap) = (&mut self.queue, &mut self.spare, self.cap);
        let (newest, last_seq, lost) = (&mut self.newest, &mut self.last_seq, &mut self.lost);
        self.sub.take_each(|b| {
            let h = b.header();
            if let Some(l) = *last_seq {
                *lost += h.seq.saturating_sub(l + 1);
            }
            *last_seq = Some(h.seq);
            *newest = Some(newest.map_or(h.step, |n| n.max(h.step)));
            let mut slot = spare.pop().unwrap_or_default();
            crate::block::copy_used(b, &mut slot);
            queue.push_back(slot);
            queue.len() < cap
        })
    }
    fn front_step(&self) -> Option<u64> {
        self.queue.front().map(|b| b.header().step)
    }
    fn newest_step(&self) -> Option<u64> {
        self.newest
    }
    fn len(&self) -> usize {
        self.queue.len()
    }
    fn capacity(&self) -> usize {
        self.cap
    }
    fn advance(&mut self) {
        if let Some(b) = self.queue.pop_front() {
            let old = std::mem::replace(&mut self.current, b);
            self.spare.push(old);
            self.has_current = true;
        }
    }
    fn current(&self) -> Option<&dyn Any> {
        self.has_current.then_some(&*self.current as &dyn Any)
    }
    fn current_header(&self) -> Option<&Header> {
        self.has_current.then(|| self.current.header())
    }
    fn slot(&self) -> Slot<'_> {
        Slot::new(self.has_current.then_some(&*self.current), false)
    }
    fn lost(&self) -> u64 {
        self.lost
    }
}

/// Opens the reading end of ring `name` of `depth` samples of `T`, with a stage of as
/// many (grown as a backlog needs, off the real-time path).
pub fn open_stage<T: Message>(
    tr: &Transport,
    name: &str,
    depth: usize,
) -> Result<Box<dyn ErasedStage>, TransportError> {
    Ok(Box::new(Stage {
        sub: tr.ring_subscriber::<T>(name, depth)?,
        // Grown as a backlog needs (off the real-time path), up to `depth`.
        queue: std::collections::VecDeque::with_capacity(depth.min(16)),
        spare: Vec::new(),
        cap: depth,
        current: Box::default(),
        has_current: false,
        newest: None,
        last_seq: None,
        lost: 0,
    }))
}
