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
        self.carried(false)
    }

    /// The topics the bridges carry: those that cross hosts ([`Graph::crossing`]) and,
    /// in lockstep, also the outputs of the consumers a producer on another host waits
    /// for as acks ([`Graph::acks`]: the producer reads their headers on its own host).
    pub fn carried(&self, lockstep: bool) -> Vec<Crossing> {
        let mut out = Vec::new();
        for (p, t) in self.spec.tasks.iter().enumerate() {
            let mut to: Vec<String> = (0..self.len())
                .filter(|&c| self.reads(c, p, lockstep))
                .map(|c| self.spec.tasks[c].host.clone())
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

    /// Whether task `c` reads task `p`'s output: as an input, or (in lockstep) as an ack.
    fn reads(&self, c: usize, p: usize, lockstep: bool) -> bool {
        self.inputs[c].iter().any(|i| i.producer == p) || (lockstep && self.acks()[c].contains(&p))
    }

    /// What the bridge of `host` forwards, with each topic's block type (from
    /// `output_types`, every task's output type in graph order): the topics it sends
    /// (produced here, read elsewhere) and those it receives (read here, produced
    /// elsewhere). In `lockstep` also the acks' topics ([`Graph::carried`]), and the
    /// wake-up words (`wake/<word>`, [`Graph::wake_name`] with `shared_wake`) of the
    /// tasks here that read each received topic.
    pub fn bridge_plan_for(
        &self,
        host: &str,
        output_types: &[PortType],
        lockstep: bool,
        shared_wake: bool,
    ) -> BridgePlan {
        let mut plan = BridgePlan::default();
        for c in self.carried(lockstep) {
            let port = output_types[c.producer];
            if c.from == host {
                plan.send.push((c.topic.clone(), port));
                plan.send_to.push(c.to.clone());
                plan.send_depth.push(self.bridge_ring_depth(c.producer));
            } else if c.to.iter().any(|h| h == host) {
                plan.receive.push((c.topic.clone(), port));
                let mut words: Vec<String> = Vec::new();
                for r in self.tasks_on(host) {
                    let w = self.wake_name(r, shared_wake);
                    if self.reads(r, c.producer, lockstep) && !words.contains(&w) {
                        words.push(w);
                    }
                }
                plan.wake.push(words);
                // Real time: a task here released by this topic's arrival (`trigger`)
                // listens on its chain word; the bridge's publication stands in for the
                // producer's, so the bridge notifies it.
                let chained = !lockstep
                    && self
                        .tasks_on(host)
                        .iter()
                        .any(|&r| self.spec.tasks[r].trigger.as_deref() == Some(c.topic.as_str()));
                plan.chain.push(chained.then(|| self.chain_word(&c.topic)));
            }
        }
        plan
    }

    /// The real-time bridge plan of `host`: [`Graph::bridge_plan_for`] without lockstep.
    pub fn bridge_plan(&self, host: &str, output_types: &[PortType]) -> BridgePlan {
        self.bridge_plan_for(host, output_types, false, false)
    }
}

/// Seconds of a producer's samples the ring to its host's bridge holds
/// ([`Graph::bridge_ring_depth`]): a few of the bridge's cycles (200 us by default), how
/// late a cycle may be before samples are overwritten unsent (`missed`). Not more: in
/// real time a bridge that fell further behind must send fresh blocks, not a backlog
/// (on a saturated machine a half-second ring delayed the vessels' state by 0.2 s).
pub const BRIDGE_RING_S: f64 = 0.005;

impl Graph {
    /// The ring into which the producer of `topic`, a topic its host's bridge sends,
    /// also publishes every sample, so that the bridge sends each one (not only the
    /// newest of its cycle). `:` is in no topic name.
    pub fn bridge_ring_name(topic: &str) -> String {
        format!("ring:bridge/{topic}")
    }

    /// Samples in the bridge's ring of task `p`'s output: [`BRIDGE_RING_S`] seconds of
    /// its rate, within 4..=64.
    pub fn bridge_ring_depth(&self, p: usize) -> usize {
        let per_s = 1e9 / self.spec.tasks[p].period_ns.max(1) as f64;
        ((BRIDGE_RING_S * per_s).ceil() as usize).clamp(4, 64)
    }
}

/// The topics one host's bridge forwards ([`Graph::bridge_plan`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BridgePlan {
    /// Taken from this host's iceoryx2 and sent over Zenoh.
    pub send: Vec<(String, PortType)>,
    /// Received over Zenoh and published on this host's iceoryx2.
    pub receive: Vec<(String, PortType)>,
    /// Per sent topic: the hosts that receive it.
    pub send_to: Vec<Vec<String>>,
    /// Per sent topic: the depth of the ring its producer feeds the bridge through
    /// ([`Graph::bridge_ring_depth`]; 4 when not given).
    pub send_depth: Vec<usize>,
    /// Lockstep, per received topic: the wake-up words of the tasks here that read it,
    /// notified after each publication (empty in real time).
    pub wake: Vec<Vec<String>>,
    /// Real time, per received topic: the chain word ([`Graph::chain_word`]) when a task
    /// of this host is released by the topic's arrival (`release = "chained"`), notified
    /// after each publication; `None` otherwise (and in lockstep).
    pub chain: Vec<Option<String>>,
}

impl BridgePlan {
    /// Whether there is nothing to forward.
    pub fn is_empty(&self) -> bool {
        self.send.is_empty() && self.receive.is_empty()
    }
}
