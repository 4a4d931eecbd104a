//! Which edges cross hosts: derived from the tasks' `host`, never written by hand.

use super::Graph;
use crate::block::PortType;

/// A topic read on a host other than its producer's: the two hosts' bridges carry it
/// over Zenoh ([`crate::net::bridge`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Crossing {
    /// The topic (the producer's `output`).
    pub topic: String,
    /// The producing task.
    pub producer: usize,
    /// Its host.
    pub from: String,
    /// The other hosts with a task that reads the topic (sorted, each once).
    pub to: Vec<String>,
}

impl Graph {
    /// The hosts with at least one task, in order of their first task.
    pub fn used_hosts(&self) -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        for t in &self.spec.tasks {
            if !v.contains(&t.host) {
                v.push(t.host.clone());
            }
        }
        v
    }

    /// The indices of the tasks on `host`, in graph order.
    pub fn tasks_on(&self, host: &str) -> Vec<usize> {
        (0..self.len())
            .filter(|&i| self.spec.tasks[i].host == host)
            .collect()
    }

    /// Every topic that crosses hosts, in the order of its producer.
    pub fn crossing(&self) -> Vec<Crossing> {
        let mut out = Vec::new();
        for (p, t) in self.spec.tasks.iter().enumerate() {
            let mut to: Vec<String> = self
                .inputs
                .iter()
                .enumerate()
                .filter(|(_, ins)| ins.iter().any(|i| i.producer == p))
                .map(|(c, _)| self.spec.tasks[c].host.clone())
                .filter(|h| *h != t.host)
                .collect();
            to.sort();
            to.dedup();
            if !to.is_empty() {
                out.push(Crossing {
                    topic: t.output.clone(),
                    producer: p,
                    from: t.host.clone(),
                    to,
                });
            }
        }
        out
    }

    /// What the bridge of `host` forwards, with each topic's block type (from
    /// `output_types`, every task's output type in graph order): the topics it sends
    /// (produced here, read elsewhere) and those it receives (read here, produced
    /// elsewhere).
    pub fn bridge_plan(&self, host: &str, output_types: &[PortType]) -> BridgePlan {
        let mut plan = BridgePlan::default();
        for c in self.crossing() {
            let port = output_types[c.producer];
            if c.from == host {
                plan.send.push((c.topic.clone(), port));
            } else if c.to.iter().any(|h| h == host) {
                plan.receive.push((c.topic.clone(), port));
            }
        }
        plan
    }
}

/// The topics one host's bridge forwards ([`Graph::bridge_plan`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BridgePlan {
    /// Taken from this host's iceoryx2 and sent over Zenoh.
    pub send: Vec<(String, PortType)>,
    /// Received over Zenoh and published on this host's iceoryx2.
    pub receive: Vec<(String, PortType)>,
}

impl BridgePlan {
    /// Whether there is nothing to forward.
    pub fn is_empty(&self) -> bool {
        self.send.is_empty() && self.receive.is_empty()
    }
}
