//! Type-erased subscribers: a process's inputs of many block types behind one interface,
//! opened through the [`crate::block::PortType`] of each edge.

use core::any::Any;

use crate::block::{Header, Message};
use crate::transport::{Subscriber, Transport, TransportError};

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
}

struct Typed<T: Message>(Subscriber<T>);

// SAFETY-free: iceoryx2 samples are only used from the thread that owns the subscriber;
// the process loop is single-threaded. `Send` is needed to keep tasks and their ports in
// one boxed value.
unsafe impl<T: Message> Send for Typed<T> {}

impl<T: Message> ErasedSubscriber for Typed<T> {
    #[inline]
    fn latest(&mut self) -> Result<bool, TransportError> {
        Ok(self.0.latest_fresh()?.1)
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
}

/// Opens a subscriber of `T` on `topic`.
pub fn open_subscriber<T: Message>(
    tr: &Transport,
    topic: &str,
) -> Result<Box<dyn ErasedSubscriber>, TransportError> {
    Ok(Box::new(Typed(tr.subscriber::<T>(topic)?)))
}
