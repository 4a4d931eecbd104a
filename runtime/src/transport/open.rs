//! Opening iceoryx2 things: a run's `Config`, nodes, event services, and the retry of
//! transient service states (a service being created or torn down by another process).

use core::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

use super::{Transport, TransportError, TransportOptions};
use crate::run::RunId;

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

pub(super) fn new_node<S: iceoryx2::service::Service>(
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
pub(super) fn open_event<S: iceoryx2::service::Service>(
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

pub(super) fn is_transient_pubsub(e: &PublishSubscribeOpenOrCreateError) -> bool {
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

pub(super) fn retry_transient<R, E>(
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
