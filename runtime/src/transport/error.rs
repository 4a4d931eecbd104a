//! [`TransportError`]: the one error type of the transport layer (nodes, services, ports,
//! wake-ups).

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use crate::ticker::TickerError;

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
    /// A ticker thread (see [`Wake::Semaphore`](super::Wake::Semaphore)) could not be
    /// started.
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

impl From<TickerError> for TransportError {
    fn from(e: TickerError) -> Self {
        match e {
            TickerError::Thread(source) => TransportError::Thread(source),
        }
    }
}
