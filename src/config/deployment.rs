//! `[deployment]`: which shape of the paper's graph runs. The default is the paper's
//! graph (one sensor/HGO for the fleet, every controller computing the leader's state
//! eta_0 from time); `shape = "vessels"` is the fleet's deployment shape for separate
//! computers (issue 18, docs/multi-host.md): a leader task broadcasting eta_0 at
//! `leader_rate_hz`, a sea (the plant and per-vessel ports) and per vessel its own sensor,
//! observer and controller ([`flotilla_tasks::shape`]).

use serde::{Deserialize, Serialize};

pub use flotilla_tasks::shape::Between;

use super::{Config, ConfigError};

/// The graph's shape.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// The paper's graph (docs/architecture.md 2).
    #[default]
    Paper,
    /// The deployment shape: leader, sea, and one set of tasks per vessel.
    Vessels,
}

/// `[deployment]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Deployment {
    /// `paper` (the default) or `vessels`.
    pub shape: Shape,
    /// The leader's broadcast rate (Hz) in the `vessels` shape: its period
    /// `1 / leader_rate_hz` must be a whole number of steps (10-50 Hz over a radio link;
    /// from 1 Hz to 1 / step for studies).
    pub leader_rate_hz: f64,
    /// What a controller does between two broadcasts: `extrapolate` (second order from
    /// the last one, the default) or `hold` (the last one as it is).
    pub leader_between: Between,
}

impl Default for Deployment {
    fn default() -> Self {
        Self {
            shape: Shape::Paper,
            leader_rate_hz: 20.0,
            leader_between: Between::Extrapolate,
        }
    }
}

impl Deployment {
    /// Sets the broadcast rate (a study's: the caller keeps it a whole number of steps).
    pub fn rate_hz_set(&mut self, hz: f64) {
        self.leader_rate_hz = hz;
    }

    /// The defaults (not written into a resolved configuration, so its hash is unchanged).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl Config {
    /// The `vessels` deployment shape is selected.
    pub fn vessel_shape(&self) -> bool {
        self.deployment.shape == Shape::Vessels
    }

    /// The leader's broadcast period in steps.
    pub fn leader_period_steps(&self) -> u64 {
        (1.0 / (self.deployment.leader_rate_hz * self.step))
            .round()
            .max(1.0) as u64
    }

    /// Checks `[deployment]`, naming the field.
    pub(super) fn validate_deployment(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: String| ConfigError::Invalid {
            path: name.to_string(),
            field: field.to_string(),
            value: flotilla_runtime::app::cut(&value),
            allowed,
        };
        let r = self.deployment.leader_rate_hz;
        let max = 1.0 / self.step;
        if !(r.is_finite() && (1.0..=max).contains(&r)) {
            return Err(bad(
                "deployment.leader_rate_hz",
                r.to_string(),
                format!("must be a rate in [1, 1/step = {max}] Hz"),
            ));
        }
        let steps = 1.0 / (r * self.step);
        if (steps - steps.round()).abs() > 1e-6 * steps {
            return Err(bad(
                "deployment.leader_rate_hz",
                r.to_string(),
                format!(
                    "must make the period 1/rate a whole number of steps of {} s (it is {steps} steps), e.g. 10, 20, 25 or 50 Hz",
                    self.step
                ),
            ));
        }
        if self.vessel_shape() && self.faults.nan_task.as_deref() == Some("sensor") {
            return Err(bad(
                "faults.nan_task",
                "sensor".into(),
                "must name a task of the `vessels` shape (e.g. controller.0): it has no fleet sensor".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Config, PAPER_TOML};
    use super::*;

    #[test]
    fn the_paper_has_the_default_shape_and_bad_rates_name_the_field() {
        let c = Config::paper();
        assert!(c.deployment.is_default() && !c.vessel_shape());
        let with = |extra: &str| {
            Config::parse(&format!("{PAPER_TOML}\n[deployment]\n{extra}\n"), "t.toml")
        };
        let v =
            with("shape = \"vessels\"\nleader_rate_hz = 25.0\nleader_between = \"hold\"").unwrap();
        assert!(v.vessel_shape());
        assert_eq!(v.leader_period_steps(), 40);
        assert_eq!(v.deployment.leader_between, Between::Hold);
        assert_ne!(v.hash(), c.hash());
        for (bad, want) in [
            ("0.5", "[1, 1/step"),
            ("30.0", "whole number"),
            ("2000.0", "1000"),
        ] {
            let e = with(&format!("leader_rate_hz = {bad}"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("deployment.leader_rate_hz") && e.contains(want),
                "{bad}: {e}"
            );
        }
        let e = with("shape = \"ships\"").unwrap_err().to_string();
        assert!(e.contains("ships") && e.contains("vessels"), "{e}");
    }
}
