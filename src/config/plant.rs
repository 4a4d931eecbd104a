//! The checks of `[plant]` (the true vessels, as factors on the nominal `[vessel]`):
//! every factor finite and in (0, 100], every per-vessel entry naming a vessel of the
//! fleet, once.

use super::{Config, ConfigError};

/// The largest factor on the nominal mass or damping.
pub const MAX_PLANT_SCALE: f64 = 100.0;

impl Config {
    /// Checks `[plant]`; the first problem found is returned, naming the field.
    pub(super) fn validate_plant(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            path: name.to_string(),
            field: field.to_string(),
            value: flotilla_runtime::app::cut(&value),
            allowed: allowed.to_string(),
        };
        let scale = |field: &str, x: f64| {
            if x.is_finite() && x > 0.0 && x <= MAX_PLANT_SCALE {
                Ok(())
            } else {
                Err(bad(
                    field,
                    x.to_string(),
                    "must be a finite factor on the nominal [vessel] value, > 0 and at most 100",
                ))
            }
        };
        let p = &self.plant;
        scale("plant.mass_scale", p.mass_scale)?;
        scale("plant.damping_scale", p.damping_scale)?;
        let n = self.vessels.len();
        for (k, v) in p.vessels.iter().enumerate() {
            if v.index >= n {
                return Err(bad(
                    &format!("plant.vessels[{k}].index"),
                    v.index.to_string(),
                    &format!(
                        "must name a vessel of the fleet: 0..={} ({n} [[vessels]])",
                        n - 1
                    ),
                ));
            }
            if p.vessels[..k].iter().any(|w| w.index == v.index) {
                return Err(bad(
                    &format!("plant.vessels[{k}].index"),
                    v.index.to_string(),
                    "names a vessel an earlier [[plant.vessels]] entry already set: one entry per vessel",
                ));
            }
            if let Some(x) = v.mass_scale {
                scale(&format!("plant.vessels[{k}].mass_scale"), x)?;
            }
            if let Some(x) = v.damping_scale {
                scale(&format!("plant.vessels[{k}].damping_scale"), x)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::config::tests::{err, minimal_fleet};
    use crate::config::Config;

    #[test]
    fn bad_plant_values_are_refused_naming_the_field() {
        let base = minimal_fleet();
        for v in ["0", "-1.3", "nan", "inf", "101"] {
            let e = err(&format!("{base}[plant]\nmass_scale = {v}\n"));
            assert!(
                e.contains("`plant.mass_scale`") && e.contains("> 0 and at most 100"),
                "{v}: {e}"
            );
        }
        let e = err(&format!("{base}[plant]\ndamping_scale = 0.0\n"));
        assert!(e.contains("`plant.damping_scale`"), "{e}");
        let e = err(&format!("{base}[plant]\nmass = 1.3\n"));
        assert!(e.contains("unknown field `mass`"), "{e}");
        let e = err(&format!(
            "{base}[[plant.vessels]]\nindex = 5\nmass_scale = 1.2\n"
        ));
        assert!(
            e.contains("`plant.vessels[0].index`") && e.contains("0..=4"),
            "{e}"
        );
        let e = err(&format!(
            "{base}[[plant.vessels]]\nindex = 1\n[[plant.vessels]]\nindex = 1\n"
        ));
        assert!(e.contains("`plant.vessels[1].index`"), "{e}");
        let e = err(&format!(
            "{base}[[plant.vessels]]\nindex = 2\ndamping_scale = -0.5\n"
        ));
        assert!(e.contains("`plant.vessels[0].damping_scale`"), "{e}");
        let e = err(&format!("{base}[[plant.vessels]]\nindex = 2\nmas = 1\n"));
        assert!(e.contains("unknown field `mas`"), "{e}");
        let e = err(&format!("{base}[ablation]\nrbf = 1\n"));
        assert!(e.contains("rbf") && e.contains("invalid type"), "{e}");
    }

    #[test]
    fn a_valid_plant_loads_and_an_absent_one_leaves_the_hash_unchanged() {
        let base = minimal_fleet();
        let c = Config::parse(
            &format!("{base}[plant]\nmass_scale = 1.3\n[[plant.vessels]]\nindex = 4\ndamping_scale = 0.7\n[ablation]\nrbf = false\n"),
            "x",
        )
        .unwrap();
        assert_eq!(c.plant.scales(0), (1.3, 1.0));
        assert_eq!(c.plant.scales(4), (1.3, 0.7));
        assert!(!c.ablation.rbf && c.ablation.disturbance_observer);
        // Written and read back (run folders, spot checks) it is the same.
        let back = Config::parse(&toml::to_string(&c).unwrap(), "round trip").unwrap();
        assert_eq!(back, c);
        // Absent, nothing is written: the hash of an existing configuration stays.
        let json = serde_json::to_value(Config::paper()).unwrap();
        let top = json.as_object().unwrap();
        assert!(top.contains_key("vessel") && top.contains_key("inject"));
        assert!(!top.contains_key("plant") && !top.contains_key("ablation"));
    }
}
