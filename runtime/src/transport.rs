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

use core::fmt::Debug;
use core::time::Duration;

use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};

use crate::sem_ipc::{SemIpc, TICK_EVENT};
use crate::ticker::{Ticker, TICK};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

use crate::run::RunId;

/// Errors of the transport layer. Each names the operation and, where there is one, the
/// service, and carries iceoryx2's own error as its source.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A node, service or prefix name is not acceptable to iceoryx2.
    #[error("invalid {what} {name:?} for iceoryx2")]
    InvalidName {
        /// Which kind of name (node, service, prefix, root path).
        what: &'static str,
        /// The rejected name.
        name: String,
    },
    /// The run's root folder could not be created.
    #[error("cannot create run root folder {path:?}")]
    RootFolder {
        /// The folder.
        path: std::path::PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {node:?}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        #[source]
        source: NodeCreationFailure,
    },
    /// A publish-subscribe service could not be opened or created.
    #[error("cannot open or create publish-subscribe service {service:?}")]
    PubSubService {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// An event service could not be opened or created.
    #[error("cannot open or create event service {service:?}")]
    EventService {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// A notifier port could not be created.
    #[error("cannot create notifier on {service:?}")]
    NotifierCreate {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: NotifierCreateError,
    },
    /// A listener port could not be created.
    #[error("cannot create listener on {service:?}")]
    ListenerCreate {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: ListenerCreateError,
    },
    /// An iceoryx2 notification could not be delivered.
    #[error("cannot notify")]
    Notify(#[from] NotifierNotifyError),
    /// Waiting on an iceoryx2 listener failed.
    #[error("cannot wait on listener")]
    Wait(#[from] ListenerWaitError),
    /// A ticker thread (see [`Wake::Semaphore`]) could not be started.
    #[error("cannot start a ticker thread")]
    Thread(#[source] std::io::Error),
    /// The shared-memory file of a wake-up word could not be opened or mapped.
    #[error("cannot open wake-up word {service:?} ({path:?})")]
    Wake {
        /// Service name.
        service: String,
        /// The file in /dev/shm.
        path: std::path::PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A publisher port could not be created.
    #[error("cannot create publisher on {service:?}")]
    PublisherCreate {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: PublisherCreateError,
    },
    /// A subscriber port could not be created.
    #[error("cannot create subscriber on {service:?}")]
    SubscriberCreate {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: SubscriberCreateError,
    },
    /// No sample could be loaned from the publisher's data segment.
    #[error("cannot loan a sample")]
    Loan(#[from] LoanError),
    /// A sample could not be delivered.
    #[error("cannot send a sample")]
    Send(#[from] SendError),
    /// Receiving from a subscriber failed.
    #[error("cannot receive a sample")]
    Receive(#[from] ReceiveError),
    /// A futex wait or wake failed (other than by a timeout or a signal).
    #[error("futex {op} failed")]
    Futex {
        /// `wait` or `wake`.
        op: &'static str,
        /// The error of the system call.
        #[source]
        source: std::io::Error,
    },
}

/// Capacity limits and timing of the services a [`Transport`] opens.
///
/// All processes of a run must use the same values, except `max_subscribers`: iceoryx2
/// refuses to open a service whose limits are below what the opener asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransportOptions {
    /// Publishers per publish-subscribe service: 1 by default, so that a topic has its
    /// one producer and a second publisher (another graph, a task started by hand, a
    /// stray `iox2` tool) is refused by iceoryx2 itself
    /// (`ExceedsMaxSupportedPublishers`). A replacement of a dead task gets the slot
    /// because iceoryx2 removes a dead node's ports when a new node is created.
    pub max_publishers: usize,
    /// Subscribers per publish-subscribe service that this transport *creates* (e.g. one
    /// plant block read by 100 tasks). Opening an existing service accepts its capacity
    /// (a subscriber beyond it fails with iceoryx2's error), so processes of a run may
    /// differ here. A publisher scans every subscriber slot on each loan and send, so a
    /// graph that knows its size asks for no more than it needs.
    pub max_subscribers: usize,
    /// Nodes (processes) per service.
    pub max_nodes: usize,
    /// Notifiers per iceoryx2 event service ([`Wake::Iceoryx2`]; futex words have no limit).
    pub max_notifiers: usize,
    /// Listeners per iceoryx2 event service (one wake-up may be shared by many listeners,
    /// e.g. every observer).
    pub max_listeners: usize,
    /// What [`Notifier`] and [`Listener`] are.
    pub wake: Wake,
    /// How long port creation retries transient states of a service before giving up.
    pub open_timeout: Duration,
}

impl Default for TransportOptions {
    fn default() -> Self {
        TransportOptions {
            max_publishers: 1,
            max_subscribers: 128,
            max_nodes: 136,
            max_notifiers: 136,
            max_listeners: 136,
            wake: Wake::Iceoryx2,
            open_timeout: Duration::from_secs(5),
        }
    }
}

/// The mechanism behind [`Notifier`] and [`Listener`]; every process of a run must use
/// the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wake {
    /// An iceoryx2 event service (unix datagram): a `sendto` per notify and listener; a
    /// wait is a `poll` and one or two `recvfrom`.
    #[default]
    Iceoryx2,
    /// A futex word in a shared-memory file of the run, `/dev/shm/<prefix>wake.<name>`: a
    /// notify is an atomic increment plus one `FUTEX_WAKE` only when a listener sleeps; a
    /// wait is one `FUTEX_WAIT_BITSET` without a timeout (a timed wait arms and cancels a
    /// kernel timer each time), bounded by a ticker thread of the listening process that
    /// wakes this listener alone (its bit) every [`crate::ticker::TICK`]: timeouts are kept
    /// to that granularity.
    Futex,
    /// An iceoryx2 event service over iceoryx2's semaphore event concept
    /// ([`crate::sem_ipc::SemIpc`]): a notify is a `sem_post` per listener (a `FUTEX_WAKE`
    /// only when it sleeps), a wait one `sem_wait` (`FUTEX_WAIT`). iceoryx2's timed wait
    /// on a semaphore polls, so a listener blocks without a timeout and a ticker thread
    /// of its process notifies it every [`crate::ticker::TICK`]: timeouts are kept to
    /// that granularity.
    Semaphore,
}

/// Payload types the transport can carry: plain, fixed-size, shared-memory-safe data.
pub trait Block: ZeroCopySend + Copy + Debug + 'static {}
impl<T: ZeroCopySend + Copy + Debug + 'static> Block for T {}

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
    })
}

/// Builds the iceoryx2 `Config` of a run: its prefix and root path, defaults otherwise.
pub fn iceoryx2_config(run: &RunId) -> Result<Config, TransportError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(run.prefix.as_bytes()).map_err(|_| TransportError::InvalidName {
            what: "prefix",
            name: run.prefix.clone(),
        })?;
    let root = run.root.to_string_lossy().into_owned();
    let mut root_with_slash = root.clone();
    if !root_with_slash.ends_with('/') {
        root_with_slash.push('/');
    }
    let path = Path::new(root_with_slash.as_bytes()).map_err(|_| TransportError::InvalidName {
        what: "root path",
        name: root,
    })?;
    config.global.set_root_path(&path);
    Ok(config)
}

/// Silences iceoryx2's console logger unless `IOX2_LOG_LEVEL` asks for more.
pub fn quiet_iceoryx2_logs() {
    set_log_level_from_env_or(LogLevel::Fatal);
}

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

    /// A latest-value publisher of `T` on service `name` (opened or created).
    pub fn publisher<T: Block>(&self, name: &str) -> Result<Publisher<T>, TransportError> {
        publisher_on(&self.pubsub::<T>(name)?, name)
    }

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
            name: name.to_owned(),
        })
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
            name: name.to_owned(),
        })
    }

    /// A notifier on wake-up `name` (opened or created), of the kind of
    /// [`TransportOptions::wake`].
    pub fn notifier(&self, name: &str) -> Result<Notifier, TransportError> {
        let inner = match self.options.wake {
            Wake::Futex => NotifierKind::Futex(WakeWord::open(&self.prefix, name)?),
            Wake::Semaphore => {
                let service = open_event(self.sem_node(), name, &self.options, SEM_ID_MAX)?;
                NotifierKind::Semaphore(Box::new(service.notifier_builder().create().map_err(
                    |source| TransportError::NotifierCreate {
                        service: name.to_owned(),
                        source,
                    },
                )?))
            }
            Wake::Iceoryx2 => {
                let service = self.event(name)?;
                NotifierKind::Iceoryx2(Box::new(service.notifier_builder().create().map_err(
                    |source| TransportError::NotifierCreate {
                        service: name.to_owned(),
                        source,
                    },
                )?))
            }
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
            Wake::Futex => {
                let word = WakeWord::open(&self.prefix, name)?;
                let w = word.shared();
                // This listener's bit: its ticker wakes it and no other listener of the
                // word (unless more than 32 share it; an extra wake-up is harmless).
                let bit = 1u32 << (w.listeners.fetch_add(1, Ordering::SeqCst) % 32);
                let seen = Cell::new(w.seq.load(Ordering::SeqCst));
                // The ticker maps the word again, in its own thread.
                let (prefix, word_name) = (self.prefix.clone(), name.to_owned());
                let ticker = Ticker::start(format!("tick {name}"), move || {
                    let own = WakeWord::open(&prefix, &word_name)?;
                    Ok(move || own.wake_bits(bit))
                })?;
                ListenerKind::Futex {
                    _ticker: ticker,
                    word,
                    seen,
                    bit,
                }
            }
            Wake::Semaphore => {
                let service = open_event(self.sem_node(), name, &self.options, SEM_ID_MAX)?;
                let port = service.listener_builder().create().map_err(|source| {
                    TransportError::ListenerCreate {
                        service: name.to_owned(),
                        source,
                    }
                })?;
                // The ticker's node: this node's name with a suffix, same configuration.
                let config = self.config.clone();
                let node_name = format!("{}.tick", self.name);
                let options = self.options.clone();
                let service_name = name.to_owned();
                let ticker = Ticker::start(format!("tick {name}"), move || {
                    let nn =
                        NodeName::new(&node_name).map_err(|_| TransportError::InvalidName {
                            what: "node name",
                            name: node_name.clone(),
                        })?;
                    let node = new_node::<SemIpc>(&nn, &config, &node_name)?;
                    let service = open_event(&node, &service_name, &options, SEM_ID_MAX)?;
                    let notifier = service.notifier_builder().create().map_err(|source| {
                        TransportError::NotifierCreate {
                            service: service_name.clone(),
                            source,
                        }
                    })?;
                    // The node must outlive the notifier: a tuple drops its fields in order.
                    let held = (notifier, node);
                    Ok(move || {
                        // A full buffer or a listener gone: nothing to do until the next tick.
                        let _ = held.0.notify_with_custom_event_id(TICK_EVENT);
                    })
                })?;
                ListenerKind::Semaphore {
                    port: Box::new(port),
                    _ticker: ticker,
                }
            }
            Wake::Iceoryx2 => {
                let service = self.event(name)?;
                ListenerKind::Iceoryx2(Box::new(service.listener_builder().create().map_err(
                    |source| TransportError::ListenerCreate {
                        service: name.to_owned(),
                        source,
                    },
                )?))
            }
        };
        Ok(Listener {
            inner,
            name: name.to_owned(),
        })
    }
}

/// The largest event id on a semaphore-event service: 0 for notifications,
/// [`TICK_EVENT`] for ticks.
const SEM_ID_MAX: usize = 1;

fn new_node<S: iceoryx2::service::Service>(
    name: &NodeName,
    config: &Config,
    node_name: &str,
) -> Result<Node<S>, TransportError> {
    NodeBuilder::new()
        .name(name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|source| TransportError::Node {
            node: node_name.to_owned(),
            source,
        })
}

/// Opens or creates the event service `name` on `node`, with ids 0..=`id_max`.
fn open_event<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
    o: &TransportOptions,
    id_max: usize,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, TransportError> {
    let service_name = Transport::service_name(name)?;
    retry_transient(o.open_timeout, is_transient_event, || {
        node.service_builder(&service_name)
            .event()
            .max_notifiers(o.max_notifiers)
            .max_listeners(o.max_listeners)
            // A drain scans one counter per id.
            .event_id_max_value(id_max)
            .max_nodes(o.max_nodes)
            .open_or_create()
    })
    .map_err(|source| TransportError::EventService {
        service: name.to_owned(),
        source,
    })
}

fn is_transient_pubsub(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenError as O;
    match e {
        PublishSubscribeOpenOrCreateError::SystemInFlux => true,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => matches!(
            o,
            O::IsMarkedForDestruction
                | O::HangsInCreation
                | O::ServiceInCorruptedState
                | O::Interrupt
                // open_or_create races with another process creating the same service:
                // it can see the service vanish between "exists" and "open". Try again.
                | O::DoesNotExist
        ),
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(c) => {
            use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError as C;
            matches!(c, C::IsBeingCreatedByAnotherInstance | C::AlreadyExists)
        }
    }
}

fn is_transient_event(e: &EventOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::event::{EventCreateError as C, EventOpenError as O};
    match e {
        EventOpenOrCreateError::SystemInFlux => true,
        EventOpenOrCreateError::EventOpenError(o) => matches!(
            o,
            O::IsMarkedForDestruction
                | O::HangsInCreation
                | O::ServiceInCorruptedState
                | O::Interrupt
                // open_or_create races with another process creating the same service:
                // it can see the service vanish between "exists" and "open". Try again.
                | O::DoesNotExist
        ),
        EventOpenOrCreateError::EventCreateError(c) => {
            matches!(c, C::IsBeingCreatedByAnotherInstance | C::AlreadyExists)
        }
    }
}

fn retry_transient<R, E>(
    timeout: Duration,
    transient: impl Fn(&E) -> bool,
    mut attempt: impl FnMut() -> Result<R, E>,
) -> Result<R, E> {
    let deadline = crate::clock::now_ns().saturating_add(timeout.as_nanos() as u64);
    loop {
        match attempt() {
            Ok(r) => return Ok(r),
            Err(e) if transient(&e) && crate::clock::now_ns() < deadline => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => return Err(e),
        }
    }
}

/// Latest-value publisher of one block type on one service.
pub struct Publisher<T: Block> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    wakes: Vec<Notifier>,
    published: u64,
    name: String,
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

/// Latest-value subscriber: keeps the newest sample inside itself and lends it out.
pub struct Subscriber<T: Block> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    held: Option<Sample<ipc::Service, T, ()>>,
    fresh: bool,
    received: u64,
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
        self.fresh = false;
        while let Some(sample) = self.port.receive()? {
            // Dropping the previous sample returns it to the publisher.
            self.held = Some(sample);
            self.fresh = true;
            self.received += 1;
        }
        Ok(())
    }
}

/// The shared part of a wake-up word, at the start of its shared-memory file.
#[repr(C)]
struct WakeShared {
    /// Notification count (wrapping): the futex word.
    seq: AtomicU32,
    /// 1 when a listener may be inside a futex wait: a listener sets it before it sleeps,
    /// and the notify that finds it set clears it and calls `FUTEX_WAKE` (for all). So of
    /// several notifies while the woken listeners have not yet run (on one CPU, below the
    /// notifiers in priority) only the first makes a system call.
    sleepers: AtomicU32,
    /// Listeners that exist (what [`Notifier::notify`] reports).
    listeners: AtomicU32,
}

/// Size of a wake-up word's file and mapping: one page.
const WAKE_FILE_LEN: usize = 4096;

/// One mapping of a wake-up word's file `/dev/shm/<prefix>wake.<name>` ('/' in the name
/// as '+'). Every process opens it with `O_CREAT | O_NOFOLLOW` (a planted symlink is
/// refused), checks that it is a regular file of this user with mode 0600, and sizes it to
/// one page; the zeros of a new file are a valid initial state, so creation needs no
/// handshake. The names hold the run's prefix and its 64 random bits.
struct WakeWord {
    ptr: core::ptr::NonNull<WakeShared>,
}

impl WakeWord {
    fn path(prefix: &str, name: &str) -> std::path::PathBuf {
        std::path::Path::new(crate::run::SHM_DIR)
            .join(format!("{prefix}wake.{}", name.replace('/', "+")))
    }

    fn open(prefix: &str, name: &str) -> Result<WakeWord, TransportError> {
        use std::os::unix::fs::OpenOptionsExt;
        use std::os::unix::io::AsRawFd;
        if name.is_empty() || name.contains(['+', '\0']) || name.len() > 200 {
            return Err(TransportError::InvalidName {
                what: "wake-up word name",
                name: name.to_owned(),
            });
        }
        let path = Self::path(prefix, name);
        let err = |source| TransportError::Wake {
            service: name.to_owned(),
            path: path.clone(),
            source,
        };
        // Never through a symlink planted at the path (O_NOFOLLOW fails with ELOOP), and
        // only a regular file of this user that nobody else may open: a file that another
        // user created first is refused, not written into.
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
            .open(&path)
            .map_err(|e| {
                if e.raw_os_error() == Some(libc::ELOOP) {
                    err(std::io::Error::other(
                        "is a symbolic link; refusing to follow it (a run's files are never opened through links)",
                    ))
                } else {
                    err(e)
                }
            })?;
        {
            use std::os::unix::fs::MetadataExt;
            let m = file.metadata().map_err(err)?;
            // SAFETY: geteuid has no preconditions and cannot fail.
            let uid = unsafe { libc::geteuid() };
            if !m.file_type().is_file() || m.uid() != uid || m.mode() & 0o077 != 0 {
                return Err(err(std::io::Error::other(format!(
                    "is not a private regular file of this user (uid {}, mode {:04o}); refusing to use it",
                    m.uid(),
                    m.mode() & 0o7777
                ))));
            }
        }
        // Growing to the same length from several processes is harmless; never shrink.
        if file.metadata().map_err(err)?.len() < WAKE_FILE_LEN as u64 {
            file.set_len(WAKE_FILE_LEN as u64).map_err(err)?;
        }
        // SAFETY: maps a file of at least WAKE_FILE_LEN bytes, shared, read-write.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                WAKE_FILE_LEN,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(err(std::io::Error::last_os_error()));
        }
        // The mapping outlives the descriptor.
        Ok(WakeWord {
            ptr: core::ptr::NonNull::new(p.cast()).expect("mmap returned a mapping"),
        })
    }

    #[inline]
    fn shared(&self) -> &WakeShared {
        // SAFETY: the page stays mapped for the life of self; its fields are atomics, which
        // every process only accesses atomically.
        unsafe { self.ptr.as_ref() }
    }

    /// Wakes the listeners of this word that sleep with a bit of `bits` (a ticker's
    /// wake-up of its own listener), without counting a notification: the woken listener
    /// finds none, reads the clock and sleeps again or returns as timed out.
    fn wake_bits(&self, bits: u32) {
        // SAFETY: FUTEX_WAKE_BITSET on an aligned u32 of a shared mapping; the other
        // arguments are unused by this operation. Errors (none expected) change nothing:
        // the listener is woken by the next tick or notification.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                self.shared().seq.as_ptr(),
                libc::FUTEX_WAKE_BITSET,
                i32::MAX,
                core::ptr::null::<libc::timespec>(),
                core::ptr::null::<u32>(),
                bits,
            )
        };
    }
}

impl Drop for WakeWord {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping made in `open`; nothing refers to it any more.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), WAKE_FILE_LEN) };
    }
}

enum NotifierKind {
    // Boxed: the port is large, and it is made once, at setup.
    Iceoryx2(Box<iceoryx2::port::notifier::Notifier<ipc::Service>>),
    Futex(WakeWord),
    Semaphore(Box<iceoryx2::port::notifier::Notifier<SemIpc>>),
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
        let word = match &self.inner {
            NotifierKind::Iceoryx2(port) => return Ok(port.notify()?),
            NotifierKind::Semaphore(port) => return Ok(port.notify()?),
            NotifierKind::Futex(word) => word,
        };
        let w = word.shared();
        // SeqCst on both sides: either the listener sees this increment before it sleeps,
        // or this swap sees its flag (and FUTEX_WAIT rechecks the word in the kernel).
        w.seq.fetch_add(1, Ordering::SeqCst);
        if w.sleepers.swap(0, Ordering::SeqCst) != 0 {
            // SAFETY: FUTEX_WAKE on an aligned u32 of a shared mapping; no other pointer.
            let rc = unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    w.seq.as_ptr(),
                    libc::FUTEX_WAKE,
                    i32::MAX,
                    core::ptr::null::<libc::timespec>(),
                    core::ptr::null::<u32>(),
                    0u32,
                )
            };
            if rc < 0 {
                return Err(TransportError::Futex {
                    op: "wake",
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        Ok(w.listeners.load(Ordering::Relaxed) as usize)
    }
}

enum ListenerKind {
    Iceoryx2(Box<iceoryx2::port::listener::Listener<ipc::Service>>),
    Futex {
        /// Bounds the wait (see [`Wake::Futex`]); stops when the listener drops.
        _ticker: Ticker,
        word: WakeWord,
        /// The notification count up to which this listener has been woken.
        seen: Cell<u32>,
        /// This listener's bit of the word's `FUTEX_WAIT_BITSET` waiters.
        bit: u32,
    },
    Semaphore {
        port: Box<iceoryx2::port::listener::Listener<SemIpc>>,
        /// Bounds the wait (see [`Wake::Semaphore`]); stops when the listener drops.
        _ticker: Ticker,
    },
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

impl Drop for Listener {
    fn drop(&mut self) {
        if let ListenerKind::Futex { word, .. } = &self.inner {
            word.shared().listeners.fetch_sub(1, Ordering::SeqCst);
        }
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
    /// wakes it every [`TICK`], and only then is the clock read: it returns once `timeout`
    /// has passed, to within a tick (a semaphore listener likewise).
    pub fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        let (word, seen, bit) = match &self.inner {
            ListenerKind::Iceoryx2(port) => return ice_wait(port, timeout),
            ListenerKind::Semaphore { port, .. } => return sem_wait(port, timeout),
            ListenerKind::Futex {
                word, seen, bit, ..
            } => (word, seen, *bit),
        };
        let w = word.shared();
        if self.drain()? > 0 {
            return Ok(true);
        }
        let mut start = None;
        loop {
            w.sleepers.store(1, Ordering::SeqCst);
            let rc = if w.seq.load(Ordering::SeqCst) == seen.get() {
                // SAFETY: FUTEX_WAIT_BITSET on an aligned u32 of a shared mapping, no
                // timeout, a non-zero bit set.
                unsafe {
                    libc::syscall(
                        libc::SYS_futex,
                        w.seq.as_ptr(),
                        libc::FUTEX_WAIT_BITSET,
                        seen.get(),
                        core::ptr::null::<libc::timespec>(),
                        core::ptr::null::<u32>(),
                        bit,
                    )
                }
            } else {
                0
            };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                match e.raw_os_error() {
                    // The word changed before the kernel looked: see below.
                    Some(libc::EAGAIN) => {}
                    // A signal: let the caller look at its stop flag.
                    Some(libc::EINTR) => return Ok(self.drain()? > 0),
                    _ => {
                        return Err(TransportError::Futex {
                            op: "wait",
                            source: e,
                        })
                    }
                }
            }
            if self.drain()? > 0 {
                return Ok(true);
            }
            // A tick (or a spurious wake-up): only now is the clock read.
            let now = std::time::Instant::now();
            if now - *start.get_or_insert(now) + TICK >= timeout {
                return Ok(false);
            }
        }
    }

    /// Takes pending notifications without blocking; returns how many there were.
    #[inline]
    pub fn drain(&self) -> Result<u64, TransportError> {
        match &self.inner {
            ListenerKind::Iceoryx2(port) => ice_drain(port),
            ListenerKind::Semaphore { port, .. } => sem_drain(port).map(|(n, _)| n),
            ListenerKind::Futex { word, seen, .. } => {
                let now = word.shared().seq.load(Ordering::SeqCst);
                let n = now.wrapping_sub(seen.get());
                seen.set(now);
                Ok(n as u64)
            }
        }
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

/// A semaphore-event listener's wait: pending notifications at once, else `sem_wait`s until
/// a real notification or, on ticks, until `timeout` has passed (the clock is read only on
/// a tick).
fn sem_wait(
    port: &iceoryx2::port::listener::Listener<SemIpc>,
    timeout: Duration,
) -> Result<bool, TransportError> {
    let (n, _) = sem_drain(port)?;
    if n > 0 {
        return Ok(true);
    }
    let mut start = None;
    loop {
        let mut real = 0u64;
        let mut ticks = 0u64;
        match port.blocking_wait(|a| count_event(a.id, &mut real, &mut ticks)) {
            Ok(_) => {}
            Err(ListenerWaitError::InterruptSignal) => return Ok(false),
            Err(e) => return Err(e.into()),
        }
        if real > 0 {
            return Ok(true);
        }
        if ticks > 0 {
            let now = std::time::Instant::now();
            if now - *start.get_or_insert(now) + TICK >= timeout {
                return Ok(false);
            }
        }
    }
}

/// Counts one semaphore event: a ticker's tick or a real notification.
#[inline]
fn count_event(id: EventId, real: &mut u64, ticks: &mut u64) {
    if id == TICK_EVENT {
        *ticks += 1;
    } else {
        *real += 1;
    }
}

/// Takes pending notifications without blocking: (real notifications, ticks).
fn sem_drain(
    port: &iceoryx2::port::listener::Listener<SemIpc>,
) -> Result<(u64, u64), TransportError> {
    let mut real = 0u64;
    let mut ticks = 0u64;
    match port.try_wait(|a| count_event(a.id, &mut real, &mut ticks)) {
        Ok(_) => Ok((real, ticks)),
        Err(ListenerWaitError::InterruptSignal) => Ok((0, 0)),
        Err(e) => Err(e.into()),
    }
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

/// A generic probe block for transport tests and benchmarks: a sequence number, a
/// timestamp and a filler of `N` bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("flotilla_runtime::Probe::v1")]
pub struct Probe<const N: usize> {
    /// Sequence number set by the sender.
    pub seq: u64,
    /// A timestamp (CLOCK_MONOTONIC ns) set by the sender.
    pub stamp_ns: u64,
    /// Filler bringing the block to its size; the sender may put a pattern in it.
    pub fill: [u8; N],
}

impl<const N: usize> Default for Probe<N> {
    fn default() -> Self {
        Probe {
            seq: 0,
            stamp_ns: 0,
            fill: [0; N],
        }
    }
}
