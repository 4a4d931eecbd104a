//! Typed latest-value publish/subscribe and wake-up events over iceoryx2 shared memory.
//!
//! A [`Transport`] is one iceoryx2 `ipc` node per process, built with an explicit `Config`
//! (prefix and root path of the [`RunId`], iceoryx2's own signal handling disabled so the
//! process's stop handler keeps working). On it:
//!
//! * [`Publisher`] / [`Subscriber`]: one fixed-size `#[repr(C)]` block per service with
//!   latest-value semantics (safe overflow, subscriber buffer 1, history 1). Publishing loans
//!   a sample from shared memory and writes it in place; [`Subscriber::latest`] drains the
//!   queue and keeps the newest sample *inside* the subscriber, handing out a reference to
//!   it, so nothing is copied on either side.
//! * [`Notifier`] / [`Listener`]: a wake-up to sleep on until a producer says that new data
//!   is there (a subscriber has no file descriptor of its own), of one of three kinds
//!   ([`Wake`]): an iceoryx2 event service of the `ipc` service (unix datagrams, the
//!   default), an iceoryx2 event service over iceoryx2's semaphore events
//!   ([`crate::sem_ipc`]), or a futex word in a small shared-memory file
//!   `/dev/shm/<prefix>wake.<name>` of the run (removed with the run's other files by
//!   [`RunId::cleanup`]). A futex notify is one atomic increment, plus one
//!   `futex(FUTEX_WAKE)` only when a listener sleeps (one call wakes them all); a wait is
//!   one `futex(FUTEX_WAIT_BITSET)` without a timeout. A semaphore notify is a `sem_post`
//!   per listener (a `FUTEX_WAKE` each, when it sleeps), a wait one `sem_wait`. The waits
//!   of both are bounded by a ticker thread of the listening process ([`crate::ticker`]).
//!   iceoryx2's unix-datagram events cost a `sendto` per notify and
//!   listener and a `poll` and one or two `recvfrom` per wake-up.
//!
//! After setup the hot-path calls (`publish*`, `latest`, `notify`, `wait`) neither allocate
//! nor take locks (the `ipc` service uses iceoryx2's single-threaded policy) nor log.
//!
//! Port creation uses `open_or_create` and retries transient states (a service being created
//! or torn down by another process) for [`TransportOptions::open_timeout`], so processes can
//! start in any order.
//!
//! The module holds one concept per file: the [`Transport`] node and its service builders
//! here, [`TransportOptions`] and [`Wake`] (`options.rs`), opening and retrying
//! (`open.rs`), [`TransportError`] (`error.rs`), [`Publisher`] (`publisher.rs`),
//! [`Subscriber`] (`subscriber.rs`), [`Probe`] (`probe.rs`), and the wake-ups
//! [`Notifier`] / [`Listener`] with one file per mechanism (`wake/`).

use core::fmt::Debug;

use iceoryx2::prelude::*;

use crate::run::RunId;

mod error;
mod open;
mod options;
mod probe;
mod publisher;
mod subscriber;
pub(crate) mod wake;

pub use error::TransportError;
pub use open::{iceoryx2_config, quiet_iceoryx2_logs};
use open::{is_transient_pubsub, new_node, open_event, retry_transient};
pub use options::{TransportOptions, Wake};
pub use probe::Probe;
pub use publisher::Publisher;
pub use subscriber::Subscriber;
use wake::sem::SemIpc;
pub use wake::{Listener, Notifier};

/// Connections a subscriber keeps after their publisher left, while it still borrows
/// their samples (iceoryx2's `subscriber_expired_connection_buffer`, 128 by default). A
/// service has one publisher and a subscriber borrows at most two samples, so a few
/// replacements of a restarted producer fit.
pub const EXPIRED_CONNECTIONS: usize = 4;

/// Payload types the transport can carry: plain, fixed-size, shared-memory-safe data.
pub trait Block: ZeroCopySend + Copy + Debug + 'static {}
impl<T: ZeroCopySend + Copy + Debug + 'static> Block for T {}

/// One iceoryx2 node of a process, from which all ports of that process are made.
pub struct Transport {
    node: Node<ipc::Service>,
    /// The node of the semaphore-event services, with [`Wake::Semaphore`] only.
    sem_node: Option<Node<SemIpc>>,
    /// The iceoryx2 configuration of the nodes (a ticker opens its own from it).
    config: Config,
    options: TransportOptions,
    name: String,
    prefix: String,
}

impl Debug for Transport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Transport")
            .field("name", &self.name)
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

impl Transport {
    /// Opens the node `node_name` of run `run` with [`TransportOptions::default`].
    pub fn open(run: &RunId, node_name: &str) -> Result<Transport, TransportError> {
        Self::open_with(run, node_name, TransportOptions::default())
    }

    /// Opens the node `node_name` of run `run` with explicit limits.
    ///
    /// Creates the run's root folder if needed, silences iceoryx2's logger (unless
    /// `IOX2_LOG_LEVEL` is set) and disables iceoryx2's signal handling.
    pub fn open_with(
        run: &RunId,
        node_name: &str,
        options: TransportOptions,
    ) -> Result<Transport, TransportError> {
        quiet_iceoryx2_logs();
        std::fs::create_dir_all(&run.root).map_err(|source| TransportError::RootFolder {
            path: run.root.clone(),
            source,
        })?;
        let mut config = iceoryx2_config(run)?;
        // Used when this node creates a service, never checked when it opens one (the
        // builder's max_subscribers would be).
        config.defaults.publish_subscribe.max_subscribers = options.max_subscribers;
        // Every subscriber preallocates (and writes) a slot per connection it may still
        // hold samples of after its publisher left: iceoryx2's 128 cost 460 KB per
        // subscriber, 10 MB in a launcher that watches 23 blocks.
        config
            .defaults
            .publish_subscribe
            .subscriber_expired_connection_buffer = EXPIRED_CONNECTIONS;
        let name = NodeName::new(node_name).map_err(|_| TransportError::InvalidName {
            what: "node name",
            name: node_name.to_owned(),
        })?;
        let node = new_node::<ipc::Service>(&name, &config, node_name)?;
        let sem_node = match options.wake {
            Wake::Semaphore => Some(new_node::<SemIpc>(&name, &config, node_name)?),
            Wake::Iceoryx2 | Wake::Futex => None,
        };
        Ok(Transport {
            node,
            sem_node,
            config,
            options,
            name: node_name.to_owned(),
            prefix: run.prefix.clone(),
        })
    }

    /// Name of this node.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The limits this transport opens services with.
    pub fn options(&self) -> &TransportOptions {
        &self.options
    }

    fn service_name(name: &str) -> Result<ServiceName, TransportError> {
        ServiceName::new(name).map_err(|_| TransportError::InvalidName {
            what: "service name",
            name: name.to_owned(),
        })
    }

    fn pubsub<T: Block>(
        &self,
        name: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        TransportError,
    > {
        let service_name = Self::service_name(name)?;
        let o = &self.options;
        retry_transient(o.open_timeout, is_transient_pubsub, || {
            self.node
                .service_builder(&service_name)
                .publish_subscribe::<T>()
                .enable_safe_overflow(true)
                .subscriber_max_buffer_size(1)
                .history_size(1)
                .subscriber_max_borrowed_samples(2)
                .max_publishers(o.max_publishers)
                .max_nodes(o.max_nodes)
                .open_or_create()
        })
        .map_err(|source| TransportError::PubSubService {
            service: name.to_owned(),
            source,
        })
    }

    fn event(
        &self,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, TransportError>
    {
        open_event(&self.node, name, &self.options, 0)
    }

    fn sem_node(&self) -> &Node<SemIpc> {
        self.sem_node
            .as_ref()
            .expect("a transport of Wake::Semaphore has its semaphore node")
    }

    fn ring_service<T: Block>(
        &self,
        name: &str,
        depth: usize,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        TransportError,
    > {
        let service_name = Self::service_name(name)?;
        let o = &self.options;
        retry_transient(o.open_timeout, is_transient_pubsub, || {
            self.node
                .service_builder(&service_name)
                .publish_subscribe::<T>()
                .enable_safe_overflow(true)
                .subscriber_max_buffer_size(depth)
                .history_size(0)
                .subscriber_max_borrowed_samples(1)
                .max_subscribers(2)
                .max_publishers(o.max_publishers)
                .max_nodes(o.max_nodes)
                .open_or_create()
        })
        .map_err(|source| TransportError::PubSubService {
            service: name.to_owned(),
            source,
        })
    }
}
