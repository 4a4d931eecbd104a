//! The iceoryx2 side of an edge: a host's own service of a topic, opened through the
//! edge's [`PortType`] and carrying the block as its bytes (what the bridge forwards).

use super::{EdgeReceiver, EdgeSender, NetError};
use crate::block::PortType;
use crate::exec::ports::{ErasedPublisher, ErasedSubscriber};
use crate::transport::Transport;

/// A latest-value iceoryx2 publisher of a topic, fed with a block's bytes.
pub struct IceSender {
    port: Box<dyn ErasedPublisher>,
    topic: String,
    size: usize,
}

impl IceSender {
    /// Opens (or creates) the publisher of `topic` for blocks of `port` on `tr`.
    pub fn open(tr: &Transport, topic: &str, port: &PortType) -> Result<IceSender, NetError> {
        Ok(IceSender {
            port: (port.open_bytes)(tr, topic)?,
            topic: topic.to_owned(),
            size: port.size,
        })
    }

    /// Connects subscribers that came since the last send: a late one gets the newest
    /// block (the history sample) now, not at the next send.
    pub fn update_connections(&self) -> Result<(), NetError> {
        Ok(self.port.update_connections()?)
    }
}

impl EdgeSender for IceSender {
    fn send(&mut self, bytes: &[u8]) -> Result<(), NetError> {
        if !self.port.publish_bytes(bytes)? {
            return Err(NetError::Size {
                key: self.topic.clone(),
                got: bytes.len(),
                want: self.size,
            });
        }
        Ok(())
    }
    fn sent(&self) -> u64 {
        self.port.published()
    }
}

/// A latest-value iceoryx2 subscriber of a topic: hands out the newest block when a new
/// one arrived since the previous call.
pub struct IceReceiver {
    port: Box<dyn ErasedSubscriber>,
    received: u64,
}

impl IceReceiver {
    /// Opens (or creates) the subscriber of `topic` for blocks of `port` on `tr`.
    pub fn open(tr: &Transport, topic: &str, port: &PortType) -> Result<IceReceiver, NetError> {
        Ok(IceReceiver {
            port: (port.open)(tr, topic)?,
            received: 0,
        })
    }
}

impl EdgeReceiver for IceReceiver {
    fn recv(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, NetError> {
        if !self.port.latest()? {
            return Ok(false);
        }
        match self.port.held_bytes() {
            Some(b) => {
                self.received += 1;
                f(b);
                Ok(true)
            }
            None => Ok(false),
        }
    }
    fn received(&self) -> u64 {
        self.received
    }
}
