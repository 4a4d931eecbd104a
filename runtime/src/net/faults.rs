//! Link faults injected by a bridge into the blocks it receives over Zenoh (the kernel
//! here has no `netem` qdisc): a one-way delay with jitter, independent losses, and
//! bursts of consecutive losses. Part of `[inject]` (`Injection::links`).
//!
//! The model is applied per received block, in arrival order, with its own seeded
//! generator (xorshift64*), so that a run's losses are reproducible for one arrival
//! sequence. A block is, in this order: lost in a burst (while one lasts), lost by
//! `loss`, or the start of a burst (`burst_prob`, the block itself is the burst's first
//! loss); a block kept is held for `delay_us` plus a uniform jitter in
//! `[-jitter_us, jitter_us]` (never below 0) after its arrival, and then published,
//! blocks keeping their order (a block is never published before an older one).

use serde::{Deserialize, Serialize};

/// A fault model of the link carrying some crossing edges into a host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkFaults {
    /// Topics it applies to (exact names, or a prefix ending in `*`: `command/*`); empty:
    /// every crossing edge.
    pub topics: Vec<String>,
    /// Hosts whose bridge applies it (to the edges it receives); empty: every host.
    pub hosts: Vec<String>,
    /// One-way delay added to every block kept (us).
    pub delay_us: f64,
    /// Uniform jitter around the delay (us), at most `delay_us` + anything (the held time
    /// never goes below 0).
    pub jitter_us: f64,
    /// Probability that a block is lost, independently.
    pub loss: f64,
    /// Probability per block that a burst of losses starts with it.
    pub burst_prob: f64,
    /// Blocks a burst loses.
    pub burst_len: u32,
    /// Seed of the random choices.
    pub seed: u64,
}

impl Default for LinkFaults {
    fn default() -> Self {
        LinkFaults {
            topics: Vec::new(),
            hosts: Vec::new(),
            delay_us: 0.0,
            jitter_us: 0.0,
            loss: 0.0,
            burst_prob: 0.0,
            burst_len: 0,
            seed: 1,
        }
    }
}

/// A link fault model that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("inject.links[{index}].{field} = {value}: {allowed}")]
pub struct LinkFaultsError {
    /// Which model.
    pub index: usize,
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What is allowed.
    pub allowed: &'static str,
}

impl LinkFaults {
    /// Checks the model (`index`: its place in `inject.links`, for the message).
    pub fn validate(&self, index: usize) -> Result<(), LinkFaultsError> {
        let err = |field, value: f64, allowed| LinkFaultsError {
            index,
            field,
            value: value.to_string(),
            allowed,
        };
        for (field, v) in [("delay_us", self.delay_us), ("jitter_us", self.jitter_us)] {
            if !(v.is_finite() && (0.0..=10e6).contains(&v)) {
                return Err(err(field, v, "a time from 0 to 10 000 000 us"));
            }
        }
        for (field, v) in [("loss", self.loss), ("burst_prob", self.burst_prob)] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(err(field, v, "a probability from 0 to 1"));
            }
        }
        if self.burst_prob > 0.0 && self.burst_len == 0 {
            return Err(err(
                "burst_len",
                0.0,
                "at least 1 when burst_prob is above 0",
            ));
        }
        if let Some(t) = self.topics.iter().find(|t| t.is_empty()) {
            return Err(LinkFaultsError {
                index,
                field: "topics",
                value: format!("{t:?}"),
                allowed: "topic names, or prefixes ending in `*`",
            });
        }
        Ok(())
    }

    /// Whether the model applies to `topic` received by the bridge of `host`.
    pub fn applies_to(&self, host: &str, topic: &str) -> bool {
        let host_ok = self.hosts.is_empty() || self.hosts.iter().any(|h| h == host);
        let topic_ok = self.topics.is_empty()
            || self.topics.iter().any(|t| match t.strip_suffix('*') {
                Some(prefix) => topic.starts_with(prefix),
                None => t == topic,
            });
        host_ok && topic_ok
    }

    /// Whether it does anything.
    pub fn is_active(&self) -> bool {
        self.delay_us > 0.0 || self.jitter_us > 0.0 || self.loss > 0.0 || self.burst_prob > 0.0
    }
}

/// What the model decided for one block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fate {
    /// Lost (independently, or in a burst).
    Lost {
        /// In a burst.
        burst: bool,
    },
    /// Kept, to be published this long after its arrival (ns).
    Hold(u64),
}

/// The state of one model applied to one edge.
#[derive(Debug, Clone)]
pub struct LinkState {
    model: LinkFaults,
    rng: u64,
    burst_left: u32,
}

impl LinkState {
    /// A fresh state of `model` (the seed mixed with `salt`, e.g. the edge's index).
    pub fn new(model: &LinkFaults, salt: u64) -> LinkState {
        let rng = (model.seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15)).max(1);
        LinkState {
            model: model.clone(),
            rng,
            burst_left: 0,
        }
    }

    fn uniform(&mut self) -> f64 {
        // xorshift64*
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The fate of the next block.
    pub fn next(&mut self) -> Fate {
        if self.burst_left > 0 {
            self.burst_left -= 1;
            return Fate::Lost { burst: true };
        }
        let m = &self.model;
        let (loss, burst_prob, burst_len) = (m.loss, m.burst_prob, m.burst_len);
        if loss > 0.0 && self.uniform() < loss {
            return Fate::Lost { burst: false };
        }
        if burst_prob > 0.0 && self.uniform() < burst_prob {
            self.burst_left = burst_len.saturating_sub(1);
            return Fate::Lost { burst: true };
        }
        let jitter = if self.model.jitter_us > 0.0 {
            (2.0 * self.uniform() - 1.0) * self.model.jitter_us
        } else {
            0.0
        };
        Fate::Hold(((self.model.delay_us + jitter).max(0.0) * 1e3) as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_rate_is_near_the_probability_and_bursts_are_whole() {
        let m = LinkFaults {
            loss: 0.2,
            ..LinkFaults::default()
        };
        let mut s = LinkState::new(&m, 3);
        let n = 20_000;
        let lost = (0..n)
            .filter(|_| matches!(s.next(), Fate::Lost { .. }))
            .count();
        let rate = lost as f64 / n as f64;
        assert!((0.18..0.22).contains(&rate), "loss rate {rate}");

        let b = LinkFaults {
            burst_prob: 0.01,
            burst_len: 5,
            ..LinkFaults::default()
        };
        let mut s = LinkState::new(&b, 0);
        let fates: Vec<Fate> = (0..50_000).map(|_| s.next()).collect();
        // Every run of burst losses is a multiple of 5 long (bursts may follow each other).
        let mut run = 0;
        for f in fates.iter().chain([Fate::Hold(0)].iter()) {
            match f {
                Fate::Lost { burst: true } => run += 1,
                _ => {
                    assert_eq!(run % 5, 0, "a burst of {run}");
                    run = 0;
                }
            }
        }
        assert!(fates
            .iter()
            .any(|f| matches!(f, Fate::Lost { burst: true })));
    }

    #[test]
    fn delay_and_jitter_bound_the_hold() {
        let m = LinkFaults {
            delay_us: 1000.0,
            jitter_us: 300.0,
            ..LinkFaults::default()
        };
        let mut s = LinkState::new(&m, 1);
        for _ in 0..1000 {
            match s.next() {
                Fate::Hold(ns) => assert!((700_000..=1_300_000).contains(&ns), "{ns}"),
                f => panic!("nothing is lost without loss: {f:?}"),
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let m = LinkFaults {
            loss: 1.5,
            ..LinkFaults::default()
        };
        let e = m.validate(2).unwrap_err().to_string();
        assert!(e.contains("inject.links[2].loss = 1.5"), "{e}");
        let m = LinkFaults {
            burst_prob: 0.1,
            ..LinkFaults::default()
        };
        assert!(m.validate(0).unwrap_err().to_string().contains("burst_len"));
        assert!(LinkFaults::default().validate(0).is_ok());
        assert!(!LinkFaults::default().is_active());
    }

    #[test]
    fn applies_by_topic_prefix_and_host() {
        let m = LinkFaults {
            topics: vec!["command/*".into(), "plant".into()],
            hosts: vec!["sea".into()],
            ..LinkFaults::default()
        };
        assert!(m.applies_to("sea", "command/3"));
        assert!(m.applies_to("sea", "plant"));
        assert!(!m.applies_to("sea", "sensor"));
        assert!(!m.applies_to("vessel.1", "plant"));
    }
}
