//! A configuration resized to a fleet of n vessels, for the scaling benchmarks.

use flotilla_tasks::params::VesselSetup;
use flotilla_tasks::reference::Leader;

use super::Config;

impl Config {
    /// This configuration with a fleet of `n` vessels: the configured vessels first, then
    /// more echelon rows behind them, each starting at a small deterministic error from its
    /// desired pose (well inside the initial bound). Used by the scaling benchmarks.
    pub fn with_fleet(&self, n: usize) -> Config {
        let mut c = self.clone();
        let leader = Leader::new(&c.reference);
        c.vessels.truncate(n);
        for i in c.vessels.len()..n {
            let offset = [
                1.6 * (i % 5) as f64 - 3.0 * (i / 5) as f64,
                1.6 * (i % 5) as f64 - 1.2,
            ];
            let d = leader.desired(0.0, &offset).eta;
            let a = i as f64;
            c.vessels.push(VesselSetup {
                initial: [
                    d.x + 0.3 * a.cos(),
                    d.y + 0.3 * a.sin(),
                    d.z + if i % 2 == 0 { 0.4 } else { -0.4 },
                ],
                offset,
            });
        }
        c
    }
}
