//! `[budget]`: how a launch's timing is held against what the control tolerates
//! ([`crate::budget`]), and the smallest margin `flotilla soak` accepts.

use serde::{Deserialize, Serialize};

use super::{Config, ConfigError};

/// The timing budget (docs/report-format.md, "Timing margins").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BudgetParams {
    /// Search the tolerances in-process when a launch's report is written (else the
    /// report has no `margins`).
    pub search: bool,
    /// Stall onsets (s) the stall tolerance is the minimum over; those not before the
    /// end of the run are skipped.
    pub stall_onsets_s: Vec<f64>,
    /// The longest stall (s) the search tries: a configuration that rides out this much
    /// is reported as tolerating at least this.
    pub max_stall_s: f64,
    /// The smallest margin (tolerance / measured) `flotilla soak` accepts, for each of
    /// stall, lateness and miss rate.
    pub min_margin: f64,
}

impl Default for BudgetParams {
    fn default() -> Self {
        Self {
            search: true,
            stall_onsets_s: vec![0.1, 1.0, 5.0],
            max_stall_s: 2.0,
            min_margin: 2.0,
        }
    }
}

impl BudgetParams {
    /// The defaults (not written into a resolved configuration, so its hash is unchanged).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl Config {
    /// Checks `[budget]`; the first problem found is returned, naming the field.
    pub(super) fn validate_budget(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            path: name.to_string(),
            field: field.to_string(),
            value: flotilla_runtime::app::cut(&value),
            allowed: allowed.to_string(),
        };
        let b = &self.budget;
        if b.stall_onsets_s.is_empty() || b.stall_onsets_s.len() > 8 {
            return Err(bad(
                "budget.stall_onsets_s",
                format!("{} onsets", b.stall_onsets_s.len()),
                "must list between 1 and 8 onsets (s)",
            ));
        }
        for (i, &t) in b.stall_onsets_s.iter().enumerate() {
            if !(t.is_finite() && (0.0..=super::MAX_DURATION_S).contains(&t)) {
                return Err(bad(
                    &format!("budget.stall_onsets_s[{i}]"),
                    t.to_string(),
                    "must be a finite time >= 0 s and at most 86400 s",
                ));
            }
        }
        if !(b.max_stall_s.is_finite()
            && b.max_stall_s >= 10.0 * self.step
            && b.max_stall_s <= 60.0)
        {
            return Err(bad(
                "budget.max_stall_s",
                b.max_stall_s.to_string(),
                &format!(
                    "must be a finite number of seconds in [10 steps = {} s, 60]",
                    10.0 * self.step
                ),
            ));
        }
        if !(b.min_margin.is_finite() && b.min_margin >= 0.0 && b.min_margin <= 1e9) {
            return Err(bad(
                "budget.min_margin",
                b.min_margin.to_string(),
                "must be a finite factor >= 0 and at most 1e9 (0: soak checks no margin)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::config::tests::{err, minimal_fleet};

    #[test]
    fn bad_budget_values_are_refused_naming_the_field() {
        let base = minimal_fleet();
        let e = err(&format!("{base}[budget]\nmin_margin = -1\n"));
        assert!(e.contains("`budget.min_margin`") && e.contains("-1"), "{e}");
        let e = err(&format!("{base}[budget]\nstall_onsets_s = []\n"));
        assert!(e.contains("`budget.stall_onsets_s`"), "{e}");
        let e = err(&format!("{base}[budget]\nstall_onsets_s = [1.0, nan]\n"));
        assert!(e.contains("`budget.stall_onsets_s[1]`"), "{e}");
        let e = err(&format!("{base}[budget]\nmax_stall_s = 0.001\n"));
        assert!(e.contains("`budget.max_stall_s`"), "{e}");
        let e = err(&format!("{base}[budget]\nfactor = 2\n"));
        assert!(e.contains("unknown field `factor`"), "{e}");
    }
}
