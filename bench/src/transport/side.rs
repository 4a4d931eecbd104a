//! One side's endpoint set: every combination's endpoint, opened once by each process.

use anyhow::{anyhow, Result};
use flotilla_runtime::transport::{iceoryx2_config, quiet_iceoryx2_logs};
use flotilla_runtime::{RunId, Transport};
use iceoryx2::prelude::{ipc, Node, NodeBuilder, NodeName, SignalHandlingMode};

use super::endpoint::Batch;
use super::fds::Fds;
use super::pipe::PipeEnd;
use super::raw::raw_end;
use super::sock::SockEnd;
use super::typed::typed_end;
use super::{Combo, Kind, Mode};

#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Role {
    Ping,
    Pong,
}

/// Everything one side opened; dropped before the run's files are removed.
pub(super) struct Side {
    // Field order is drop order: ports before the nodes they were made from.
    pub(super) ends: Vec<Box<dyn Batch>>,
    _raw_node: Option<Node<ipc::Service>>,
    _typed: Option<Transport>,
    _fds: Fds,
}

pub(super) fn open_side(run: &RunId, role: Role, combos: &[Combo], fds: Fds) -> Result<Side> {
    quiet_iceoryx2_logs();
    let (me, out, inp) = match role {
        Role::Ping => ("ping", "ping", "pong"),
        Role::Pong => ("pong", "pong", "ping"),
    };
    let typed = if combos.iter().any(|c| c.kind == Kind::Typed) {
        Some(Transport::open(run, &format!("bench-{me}"))?)
    } else {
        None
    };
    let raw_node = if combos.iter().any(|c| c.kind == Kind::Raw) {
        let config = iceoryx2_config(run)?;
        let name =
            NodeName::new(&format!("bench-raw-{me}")).map_err(|e| anyhow!("node name: {e:?}"))?;
        Some(
            NodeBuilder::new()
                .name(&name)
                .config(&config)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .map_err(|e| anyhow!("raw iceoryx2 node: {e:?}"))?,
        )
    } else {
        None
    };
    let [uds, udp, pipe_r, pipe_w] = fds.raw();
    let mut ends: Vec<Box<dyn Batch>> = Vec::with_capacity(combos.len());
    for c in combos {
        let blocking = c.mode == Mode::Blocking;
        let busy = !blocking;
        let base = format!("{}/{}/{}", c.kind.arg(), c.size, c.mode.name());
        let end: Box<dyn Batch> = match c.kind {
            Kind::Typed => {
                let t = typed.as_ref().expect("typed transport opened");
                typed_end(t, c.size, &base, out, inp, blocking)?
            }
            Kind::Raw => {
                let node = raw_node.as_ref().expect("raw node created");
                raw_end(node, c.size, &base, out, inp, blocking)?
            }
            Kind::Uds => Box::new(SockEnd::new(uds, c.size, busy, "uds")),
            Kind::Udp => Box::new(SockEnd::new(udp, c.size, busy, "udp")),
            Kind::Pipe => Box::new(PipeEnd::new(pipe_r, pipe_w, c.size, busy)),
        };
        ends.push(end);
    }
    Ok(Side {
        ends,
        _raw_node: raw_node,
        _typed: typed,
        _fds: fds,
    })
}
