//! Timing faults injected into a task's publications, the same model in every executor:
//! dropped outputs, a transport delay of whole releases, stalls (the task does not run
//! for a burst of releases) and, in real time, extra execution delays.

use serde::{Deserialize, Serialize};

/// A fault model for the tasks named in `tasks` (off by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Injection {
    /// Tasks it applies to: by name (`controller.2`), or by the prefix before an index
    /// (`controller` and `controller.*` both name every `controller.<i>`).
    pub tasks: Vec<String>,
    /// Probability of an extra delay before a release's publication (real time only).
    pub delay_prob: f64,
    /// That delay (us).
    pub delay_us: f64,
    /// Probability that an output is computed but never published.
    pub drop_prob: f64,
    /// Releases between computing an output and publishing it.
    pub transport_delay_cycles: u32,
    /// Probability per release that the task stalls.
    pub stall_prob: f64,
    /// Releases a stall lasts.
    pub stall_cycles: u32,
    /// A stall of `stall_cycles` beginning at this release of the task (0 = its first),
    /// deterministic, besides those of `stall_prob` (`None`: none). The timing budget's
    /// search places stalls with it at chosen onsets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_at: Option<u64>,
    /// Seed of the random choices.
    pub seed: u64,
    /// Faults of the links between hosts, applied by the bridges of a multi-host run to
    /// the blocks they receive (`[[inject.links]]`; none by default, and without effect
    /// on one host).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub links: Vec<crate::net::LinkFaults>,
}

impl Default for Injection {
    fn default() -> Self {
        Self {
            tasks: Vec::new(),
            delay_prob: 0.0,
            delay_us: 0.0,
            drop_prob: 0.0,
            transport_delay_cycles: 0,
            stall_prob: 0.0,
            stall_cycles: 0,
            stall_at: None,
            seed: 1,
            links: Vec::new(),
        }
    }
}

impl Injection {
    /// Whether the model applies to task `name`.
    pub fn applies_to(&self, name: &str) -> bool {
        self.tasks.iter().any(|t| {
            let kind = t.strip_suffix(".*").unwrap_or(t);
            t == name
                || name
                    .strip_prefix(kind)
                    .is_some_and(|rest| rest.starts_with('.'))
        })
    }

    /// Whether it does anything at all.
    pub fn is_active(&self) -> bool {
        !self.tasks.is_empty()
            && (self.delay_prob > 0.0
                || self.drop_prob > 0.0
                || self.transport_delay_cycles > 0
                || self.stall_prob > 0.0
                || (self.stall_at.is_some() && self.stall_cycles > 0))
    }

    /// The random stream of task `index` (each task its own, reproducible).
    pub fn rng(&self, index: usize) -> SplitMix64 {
        SplitMix64(self.seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5DEE_CE66)
    }
}

/// A small, fast, reproducible random stream.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform number in [0, 1).
    #[inline]
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// What the model decides for one release.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Decision {
    /// Logical time: the task does not run (a stall began or goes on).
    pub stalled: bool,
    /// Real time: a stall begins; the task freezes for this many periods after this
    /// release's publication.
    pub freeze_cycles: u32,
    /// The output computed now is not published.
    pub dropped: bool,
    /// Sleep this long before publishing (real time).
    pub delay_ns: u64,
}

/// The model's state for one task.
#[derive(Debug, Clone)]
pub struct Injector {
    model: Injection,
    rng: SplitMix64,
    stalled_left: u32,
    realtime: bool,
    /// Releases decided so far (the index of the next one).
    released: u64,
    /// Releases that were stalled or whose output was dropped.
    pub hits: u64,
}

impl Injector {
    /// The injector of task `index` under `model`.
    pub fn new(model: &Injection, index: usize, realtime: bool) -> Injector {
        Injector {
            rng: model.rng(index),
            model: model.clone(),
            stalled_left: 0,
            realtime,
            released: 0,
            hits: 0,
        }
    }

    /// Releases between computing and publishing.
    pub fn transport_delay(&self) -> usize {
        self.model.transport_delay_cycles as usize
    }

    /// Decides one release.
    #[inline]
    pub fn decide(&mut self) -> Decision {
        let mut d = Decision::default();
        let release = self.released;
        self.released += 1;
        let scheduled = self.model.stall_at == Some(release) && self.model.stall_cycles > 0;
        if self.stalled_left > 0 {
            self.stalled_left -= 1;
            d.stalled = true;
        } else if scheduled
            || (self.model.stall_prob > 0.0 && self.rng.unit() < self.model.stall_prob)
        {
            if self.realtime {
                d.freeze_cycles = self.model.stall_cycles;
            } else {
                self.stalled_left = self.model.stall_cycles.saturating_sub(1);
                d.stalled = true;
            }
        }
        if !d.stalled {
            if self.model.delay_prob > 0.0 && self.rng.unit() < self.model.delay_prob {
                d.delay_ns = (self.model.delay_us * 1e3) as u64;
            }
            d.dropped = self.model.drop_prob > 0.0 && self.rng.unit() < self.model.drop_prob;
        }
        self.hits += (d.stalled || d.dropped || d.freeze_cycles > 0) as u64;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kind_names_its_instances_and_a_name_only_itself() {
        let m = |t: &[&str]| Injection {
            tasks: t.iter().map(|s| s.to_string()).collect(),
            ..Injection::default()
        };
        assert!(m(&["controller"]).applies_to("controller.3"));
        assert!(m(&["controller.*"]).applies_to("controller.3"));
        assert!(m(&["controller.2"]).applies_to("controller.2"));
        assert!(!m(&["controller.2"]).applies_to("controller.3"));
        assert!(!m(&["controller"]).applies_to("controllers.1"));
        assert!(!m(&["controller"]).applies_to("observer.1"));
        assert!(!m(&[]).applies_to("controller.0"));
    }

    #[test]
    fn a_scheduled_stall_begins_at_its_release_and_lasts_its_cycles() {
        let m = Injection {
            tasks: vec!["controller".into()],
            stall_cycles: 3,
            stall_at: Some(2),
            ..Injection::default()
        };
        assert!(m.is_active());
        let mut inj = Injector::new(&m, 0, false);
        let stalled: Vec<bool> = (0..8).map(|_| inj.decide().stalled).collect();
        assert_eq!(
            stalled,
            [false, false, true, true, true, false, false, false]
        );
        let mut rt = Injector::new(&m, 0, true);
        let freeze: Vec<u32> = (0..4).map(|_| rt.decide().freeze_cycles).collect();
        assert_eq!(freeze, [0, 0, 3, 0]);
    }
}
