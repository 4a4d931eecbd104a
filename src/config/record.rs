//! `[record]`: the recorder's MCAP output (`record.mcap`) and the live view
//! (`flotilla launch --live`), both outputs of the one streaming recorder (the drain task,
//! off the real-time path; docs/architecture.md, "Recording to MCAP").

use serde::{Deserialize, Serialize};

use super::{Config, ConfigError};

/// What the recorder writes besides `trajectory.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordParams {
    /// Write `record.mcap`: true in every run, false in none; absent: in a launch and a
    /// soak (where it costs under 1 % of the run's wall time), not in `sim` (where it
    /// costs about half again of a 0.5-s run; `flotilla sim --mcap` asks for it).
    /// docs/BENCHMARKS.md, "Recording to MCAP".
    pub mcap: Option<bool>,
    /// Keep every N-th step in `record.mcap`, and one `/timing/<task>` message per N
    /// cycles (absent: `record_every`, the rows of trajectory.csv; 1: full rate).
    pub mcap_every: Option<u64>,
    /// Serve the Foxglove WebSocket protocol on this `host:port` during a launch
    /// (`flotilla launch --live`; absent: no live view).
    pub live: Option<String>,
    /// The live view's rate (Hz): every step whose index is a multiple of
    /// `round(1 / (live_hz * step))` is sent.
    pub live_hz: f64,
}

impl Default for RecordParams {
    fn default() -> Self {
        Self {
            mcap: None,
            mcap_every: None,
            live: None,
            live_hz: 50.0,
        }
    }
}

impl RecordParams {
    /// The defaults (not written into a resolved configuration, so its hash is unchanged).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl Config {
    /// Whether a run writes `record.mcap`: `graph` for a launch or soak, else `sim`.
    pub fn mcap_on(&self, graph: bool) -> bool {
        self.record.mcap.unwrap_or(graph)
    }

    /// The MCAP decimation in steps (`record.mcap_every`, else `record_every`).
    pub fn mcap_every(&self) -> u64 {
        self.record.mcap_every.unwrap_or(self.record_every).max(1)
    }

    /// The live view's decimation in steps (`record.live_hz`).
    pub fn live_every(&self) -> u64 {
        ((1.0 / (self.record.live_hz * self.step)).round() as u64).max(1)
    }

    /// Checks `[record]`; the first problem found is returned, naming the field.
    pub(super) fn validate_record(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            path: name.to_string(),
            field: field.to_string(),
            value: flotilla_runtime::app::cut(&value),
            allowed: allowed.to_string(),
        };
        let r = &self.record;
        if let Some(e) = r.mcap_every {
            if e == 0 || e > super::MAX_STEPS {
                return Err(bad(
                    "record.mcap_every",
                    e.to_string(),
                    "must be an integer in 1..=100000000 (1: every step)",
                ));
            }
        }
        let max_hz = 1.0 / self.step;
        if !(r.live_hz.is_finite() && r.live_hz > 0.0 && r.live_hz <= max_hz) {
            return Err(bad(
                "record.live_hz",
                r.live_hz.to_string(),
                &format!("must be a rate in (0, 1/step = {max_hz}] Hz"),
            ));
        }
        if let Some(a) = &r.live {
            let ok = a
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
            if !ok {
                return Err(bad(
                    "record.live",
                    a.clone(),
                    "must be host:port, e.g. 127.0.0.1:8765 (port 0: any free port)",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::Config;

    #[test]
    fn old_files_load_and_bad_values_name_the_field() {
        let c = Config::paper();
        assert!(c.record.is_default());
        assert_eq!(c.mcap_every(), c.record_every);
        assert_eq!(c.live_every(), 20);
        let with = |extra: &str| {
            Config::parse(
                &format!("{}\n[record]\n{extra}\n", super::super::PAPER_TOML),
                "t.toml",
            )
        };
        assert_eq!(with("mcap_every = 1").unwrap().mcap_every(), 1);
        let e = with("mcap_every = 0").unwrap_err().to_string();
        assert!(e.contains("record.mcap_every") && e.contains('0'), "{e}");
        let e = with("live_hz = 5000.0").unwrap_err().to_string();
        assert!(e.contains("record.live_hz") && e.contains("1000"), "{e}");
        let e = with("live = \"nowhere\"").unwrap_err().to_string();
        assert!(e.contains("record.live") && e.contains("host:port"), "{e}");
        let e = with("mcap = 3").unwrap_err().to_string();
        assert!(e.contains("mcap"), "{e}");
        assert!(c.mcap_on(true) && !c.mcap_on(false));
        let off = with("mcap = false").unwrap();
        assert!(!off.mcap_on(true) && !off.mcap_on(false));
        assert!(with("mcap = true").unwrap().mcap_on(false));
    }
}
