//! The checks of the convergence metrics' bands, dwell and stall threshold (`[metrics]`,
//! docs/paper-interpretation.md 11a), after the older `[metrics]` checks of
//! `validate.rs`.

use super::{Config, ConfigError, MAX_MAGNITUDE};

impl Config {
    /// Checks `metrics.do_band`, `hgo_band`, `do_band_relative`, `dwell_s` and `stall_s`.
    pub(super) fn validate_metrics(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: String, value: f64, allowed: &str| ConfigError::Invalid {
            path: name.to_string(),
            field,
            value: value.to_string(),
            allowed: allowed.to_string(),
        };
        let m = &self.metrics;
        for (field, v) in [
            ("metrics.do_band", m.do_band),
            ("metrics.hgo_band", m.hgo_band),
        ] {
            for (i, &x) in v.iter().enumerate() {
                if !(x.is_finite() && x > 0.0 && x <= MAX_MAGNITUDE) {
                    return Err(bad(
                        format!("{field}[{i}]"),
                        x,
                        "must be a finite number > 0 and at most 1e9 (the band of that axis, in its own unit)",
                    ));
                }
            }
        }
        if !(m.do_band_relative.is_finite() && (0.0..=10.0).contains(&m.do_band_relative)) {
            return Err(bad(
                "metrics.do_band_relative".into(),
                m.do_band_relative,
                "must be a fraction of the disturbance bound in [0, 10] (0: off)",
            ));
        }
        // A dwell longer than the run is allowed: nothing converges then (a short run).
        if !(m.dwell_s.is_finite() && (0.0..=MAX_MAGNITUDE).contains(&m.dwell_s)) {
            return Err(bad(
                "metrics.dwell_s".into(),
                m.dwell_s,
                "must be a finite number of seconds >= 0 and at most 1e9",
            ));
        }
        // Below 1.5 steps the recorder uses 1.5 steps (a gap of one step is no stall), so a
        // configuration with a long step loads with the default.
        if !(m.stall_s.is_finite() && m.stall_s > 0.0 && m.stall_s <= MAX_MAGNITUDE) {
            return Err(bad(
                "metrics.stall_s".into(),
                m.stall_s,
                "must be a finite number of seconds > 0 and at most 1e9",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::config::tests::{err, minimal_fleet};

    #[test]
    fn bad_bands_dwell_and_stall_name_the_field_and_the_value() {
        let base = minimal_fleet();
        let e = err(&format!("{base}[metrics]\ndo_band = [5.2, 0.0, 0.56]\n"));
        assert!(e.contains("metrics.do_band[1]") && e.contains("> 0"), "{e}");
        let e = err(&format!("{base}[metrics]\nhgo_band = [0.02, 0.02, -1.0]\n"));
        assert!(e.contains("metrics.hgo_band[2]") && e.contains("-1"), "{e}");
        let e = err(&format!("{base}[metrics]\ndo_band_relative = -0.1\n"));
        assert!(
            e.contains("metrics.do_band_relative") && e.contains("-0.1"),
            "{e}"
        );
        let e = err(&format!("{base}[metrics]\ndwell_s = -0.05\n"));
        assert!(e.contains("metrics.dwell_s") && e.contains(">= 0"), "{e}");
        let e = err(&format!("{base}[metrics]\nstall_s = 0.0\n"));
        assert!(e.contains("metrics.stall_s") && e.contains("> 0"), "{e}");
        // The paper's configurations, which predate these keys, still load.
        crate::config::Config::parse(&base, "ok.toml").unwrap();
    }
}
