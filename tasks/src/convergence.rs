//! Convergence figures that survive events (docs/paper-interpretation.md 11a): the first
//! time an observer's error enters its per-axis band and stays there for a dwell, per axis
//! and over all axes; the share of the time after that spent in band; and after each
//! event (a disturbance step, a stall, a fail-safe episode) the time the observers took to
//! re-converge. Accumulated online, one sample at a time, without storing the run: the
//! events are kept in a list preallocated for [`MAX_EVENTS`].

use serde::{Deserialize, Serialize};

use crate::V3;

/// Events kept per vessel; later ones are counted in `events_dropped`.
pub const MAX_EVENTS: usize = 32;

/// A figure per body axis [u, v, r] that may be absent.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Uvr {
    /// Surge.
    pub u: Option<f64>,
    /// Sway.
    pub v: Option<f64>,
    /// Yaw.
    pub r: Option<f64>,
}

impl Uvr {
    /// From three values.
    pub fn new(a: [Option<f64>; 3]) -> Self {
        Self {
            u: a[0],
            v: a[1],
            r: a[2],
        }
    }

    /// The three values.
    pub fn get(&self) -> [Option<f64>; 3] {
        [self.u, self.v, self.r]
    }
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A step of the disturbance (eq 74's switches, `[[disturbance.steps]]`) after t = 0.
    DisturbanceStep,
    /// The plant published more than `metrics.stall_s` after its release (real time: a
    /// frozen machine or plant, from the first late release for the longest lateness),
    /// or its time advanced by more than that between two samples.
    Stall,
    /// The plant applied the fail-safe to the vessel (its `FAIL_SAFE` flag).
    Failsafe,
}

/// One event and how long the observers took to re-converge after it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConvergenceEvent {
    /// What happened.
    pub kind: EventKind,
    /// When it began (s).
    pub start_s: f64,
    /// When it ended (s; a step: its time).
    pub end_s: f64,
    /// DO re-convergence: r - end_s, r the first time at or after the end from which the
    /// error stays in band for the dwell (0 if it never left); `None`: not before the end
    /// of the run.
    pub do_reconverged_s: Option<f64>,
    /// The same for the HGO.
    pub hgo_reconverged_s: Option<f64>,
}

/// The convergence figures of one vessel (or the fleet), flattened into
/// [`crate::metrics::ControlMetrics`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ConvergenceMetrics {
    /// The last entry into the DO's single `metrics.do_tolerance` (the definition of
    /// `do_convergence_s` before issue 15), s.
    #[serde(default)]
    pub do_last_entry_s: Option<f64>,
    /// The same for the HGO against `metrics.hgo_tolerance`, s.
    #[serde(default)]
    pub hgo_last_entry_s: Option<f64>,
    /// First dwell-long entry of each DO axis into its band (s).
    #[serde(default)]
    pub do_convergence_axis_s: Uvr,
    /// The same for the HGO.
    #[serde(default)]
    pub hgo_convergence_axis_s: Uvr,
    /// Share of the time after the DO's first convergence spent in band (`None`: never
    /// converged).
    #[serde(default)]
    pub do_in_band_fraction: Option<f64>,
    /// The same for the HGO.
    #[serde(default)]
    pub hgo_in_band_fraction: Option<f64>,
    /// The finite-time bound of Lemma 3.3 per axis (s, `tsmdo::finite_time_bound_axes`).
    #[serde(default)]
    pub t_ix_axis_s: Uvr,
    /// K2_j / Sigma_j, the lemma's assumption K2 >= Sigma per axis (eq 61's second line);
    /// below 1 it does not hold. `None` for an axis without disturbance.
    #[serde(default)]
    pub t_ix_k2_over_sigma: Uvr,
    /// The events, in order (at most [`MAX_EVENTS`]).
    #[serde(default)]
    pub events: Vec<ConvergenceEvent>,
    /// Events beyond [`MAX_EVENTS`], not listed.
    #[serde(default)]
    pub events_dropped: u64,
}

/// First dwell-long entry into a band, per axis and over all axes (channel 3), with the
/// time in band after the first convergence.
#[derive(Debug, Clone)]
struct Dwell {
    band: V3,
    dwell: f64,
    /// Start of the current in-band run, per channel.
    run_start: [Option<f64>; 4],
    first: [Option<f64>; 4],
    in_band_s: f64,
    after_first_s: f64,
}

impl Dwell {
    fn new(band: V3, dwell: f64) -> Self {
        Self {
            band,
            dwell,
            run_start: [None; 4],
            first: [None; 4],
            in_band_s: 0.0,
            after_first_s: 0.0,
        }
    }

    /// Whether a run that started at `from` covers the dwell by `end`.
    #[inline]
    fn held(&self, from: f64, end: f64) -> bool {
        end - from >= self.dwell * (1.0 - 1e-9)
    }

    #[inline]
    fn push(&mut self, t: f64, dt: f64, err: &V3) {
        let end = t + dt;
        let mut all = true;
        for c in 0..4 {
            let ok = if c < 3 {
                let ok = err[c].abs() <= self.band[c];
                all &= ok;
                ok
            } else {
                all
            };
            if ok {
                let from = *self.run_start[c].get_or_insert(t);
                if self.first[c].is_none() && self.held(from, end) {
                    self.first[c] = Some(from);
                    if c == 3 {
                        // The dwell that proved it was in band throughout.
                        self.in_band_s += end - from - dt;
                        self.after_first_s += end - from - dt;
                    }
                }
            } else {
                self.run_start[c] = None;
            }
        }
        if self.first[3].is_some() {
            self.after_first_s += dt;
            if all {
                self.in_band_s += dt;
            }
        }
    }

    /// The re-convergence after an event that ended at `end_s`, given the sample that
    /// ends at `end`: `Some` once the observer has been in band over the dwell from
    /// max(run start, end_s).
    #[inline]
    fn reconverged(&self, end_s: f64, end: f64) -> Option<f64> {
        let from = self.run_start[3]?.max(end_s);
        self.held(from, end).then_some(from - end_s)
    }

    fn fraction(&self) -> Option<f64> {
        self.first[3].map(|_| {
            if self.after_first_s > 0.0 {
                (self.in_band_s / self.after_first_s).min(1.0)
            } else {
                1.0
            }
        })
    }
}

/// The online tracker of one vessel's observers.
#[derive(Debug, Clone)]
pub struct Tracker {
    dov: Dwell,
    hgo: Dwell,
    events: Vec<ConvergenceEvent>,
    dropped: u64,
}

impl Tracker {
    /// A tracker with the DO and HGO bands (per axis, in their units) and the dwell (s).
    pub fn new(do_band: V3, hgo_band: V3, dwell_s: f64) -> Self {
        Self {
            dov: Dwell::new(do_band, dwell_s),
            hgo: Dwell::new(hgo_band, dwell_s),
            events: Vec::with_capacity(MAX_EVENTS),
            dropped: 0,
        }
    }

    /// Notes an event over [start_s, end_s]; its re-convergence is judged from the samples
    /// that follow. No allocation (the list is preallocated; a full list counts it).
    pub fn event(&mut self, kind: EventKind, start_s: f64, end_s: f64) {
        if self.events.len() < MAX_EVENTS {
            self.events.push(ConvergenceEvent {
                kind,
                start_s,
                end_s,
                do_reconverged_s: None,
                hgo_reconverged_s: None,
            });
        } else {
            self.dropped += 1;
        }
    }

    /// One sample over [t, t + dt): the DO error tau_d_hat - tau_d and the HGO error
    /// nu_hat - nu. A non-finite error is out of band.
    #[inline]
    pub fn push(&mut self, t: f64, dt: f64, do_err: &V3, hgo_err: &V3) {
        self.dov.push(t, dt, do_err);
        self.hgo.push(t, dt, hgo_err);
        let end = t + dt;
        for e in self.events.iter_mut() {
            // A stall is noted once the plant has caught up, possibly before its end and
            // after a later-noted event: every open one is looked at (at most MAX_EVENTS).
            if (e.do_reconverged_s.is_some() && e.hgo_reconverged_s.is_some()) || e.end_s > t {
                continue;
            }
            if e.do_reconverged_s.is_none() {
                e.do_reconverged_s = self.dov.reconverged(e.end_s, end);
            }
            if e.hgo_reconverged_s.is_none() {
                e.hgo_reconverged_s = self.hgo.reconverged(e.end_s, end);
            }
        }
    }

    /// First convergence of the DO and the HGO over all axes (s).
    pub fn first(&self) -> (Option<f64>, Option<f64>) {
        (self.dov.first[3], self.hgo.first[3])
    }

    /// The figures so far (without the last entries and t_ix, which the caller adds).
    pub fn finish(&self) -> ConvergenceMetrics {
        ConvergenceMetrics {
            do_convergence_axis_s: Uvr::new([
                self.dov.first[0],
                self.dov.first[1],
                self.dov.first[2],
            ]),
            hgo_convergence_axis_s: Uvr::new([
                self.hgo.first[0],
                self.hgo.first[1],
                self.hgo.first[2],
            ]),
            do_in_band_fraction: self.dov.fraction(),
            hgo_in_band_fraction: self.hgo.fraction(),
            events: self.events.clone(),
            events_dropped: self.dropped,
            ..Default::default()
        }
    }
}

/// The worst of some optional times: `None` if any is `None` (or there are none).
fn worst(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let mut any = false;
    let mut w = 0.0f64;
    for x in v {
        w = w.max(x?);
        any = true;
    }
    any.then_some(w)
}

/// The fleet's figures: times are the worst vessel's (`None` if any vessel's is), the
/// in-band fractions and K2/Sigma the smallest; an event that every vessel saw alike
/// (same kind, start and end: steps and stalls) is listed once with the worst
/// re-convergence, another (a vessel's fail-safe episode) as it is.
pub fn aggregate(v: &[&ConvergenceMetrics]) -> ConvergenceMetrics {
    let axes = |f: &dyn Fn(&ConvergenceMetrics) -> Uvr| {
        let mut out = [None; 3];
        for (j, o) in out.iter_mut().enumerate() {
            *o = worst(v.iter().map(|m| f(m).get()[j]));
        }
        Uvr::new(out)
    };
    let least = |f: &dyn Fn(&ConvergenceMetrics) -> Option<f64>| {
        v.iter()
            .map(|m| f(m))
            .try_fold(f64::INFINITY, |a, x| x.map(|x| a.min(x)))
            .filter(|x| x.is_finite())
    };
    let mut k2 = [None; 3];
    for (j, o) in k2.iter_mut().enumerate() {
        *o = v
            .iter()
            .filter_map(|m| m.t_ix_k2_over_sigma.get()[j])
            .reduce(f64::min);
    }
    let mut events: Vec<ConvergenceEvent> = Vec::new();
    for m in v {
        for e in &m.events {
            match events
                .iter_mut()
                .find(|x| x.kind == e.kind && x.start_s == e.start_s && x.end_s == e.end_s)
            {
                Some(x) => {
                    x.do_reconverged_s =
                        worst([x.do_reconverged_s, e.do_reconverged_s].into_iter());
                    x.hgo_reconverged_s =
                        worst([x.hgo_reconverged_s, e.hgo_reconverged_s].into_iter());
                }
                None => events.push(*e),
            }
        }
    }
    events.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    ConvergenceMetrics {
        do_last_entry_s: worst(v.iter().map(|m| m.do_last_entry_s)),
        hgo_last_entry_s: worst(v.iter().map(|m| m.hgo_last_entry_s)),
        do_convergence_axis_s: axes(&|m| m.do_convergence_axis_s),
        hgo_convergence_axis_s: axes(&|m| m.hgo_convergence_axis_s),
        do_in_band_fraction: least(&|m| m.do_in_band_fraction),
        hgo_in_band_fraction: least(&|m| m.hgo_in_band_fraction),
        t_ix_axis_s: axes(&|m| m.t_ix_axis_s),
        t_ix_k2_over_sigma: Uvr::new(k2),
        events,
        events_dropped: v.iter().map(|m| m.events_dropped).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 0.001;

    /// Feeds `err(t)` as the DO error (the HGO's is 0) from `t0` to `t1`.
    fn feed(tr: &mut Tracker, t0: f64, t1: f64, err: impl Fn(f64) -> V3) {
        let n = ((t1 - t0) / H).round() as u64;
        for k in 0..n {
            let t = t0 + k as f64 * H;
            tr.push(t, H, &err(t), &V3::zeros());
        }
    }

    fn tracker() -> Tracker {
        Tracker::new(V3::new(5.2, 6.8, 0.56), V3::repeat(0.02), 0.05)
    }

    #[test]
    fn a_short_pass_through_the_band_is_no_convergence_and_a_dwell_is() {
        let mut tr = tracker();
        // Out, 20 ms in (shorter than the dwell), out, then in for good from 0.3 s.
        feed(&mut tr, 0.0, 1.0, |t| {
            let inside = (0.1..0.12).contains(&t) || t >= 0.3;
            V3::new(if inside { 1.0 } else { 9.0 }, 0.0, 0.0)
        });
        let (d, h) = tr.first();
        assert!((d.unwrap() - 0.3).abs() < 1e-9, "{d:?}");
        assert_eq!(h, Some(0.0));
        let m = tr.finish();
        assert!((m.do_in_band_fraction.unwrap() - 1.0).abs() < 1e-9);
        // Yaw and sway were in band from the start: their own first convergence is 0.
        assert_eq!(m.do_convergence_axis_s.r, Some(0.0));
        assert!((m.do_convergence_axis_s.u.unwrap() - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_step_after_convergence_leaves_the_first_convergence_and_is_timed_as_an_event() {
        let mut tr = tracker();
        feed(&mut tr, 0.0, 6.0, |_| V3::zeros());
        tr.event(EventKind::DisturbanceStep, 6.0, 6.0);
        // The yaw estimate lags a 2.5 N m step by exp(-43 t).
        feed(&mut tr, 6.0, 8.0, |t| {
            V3::new(0.0, 0.0, 2.5 * (-43.0 * (t - 6.0)).exp())
        });
        let m = tr.finish();
        assert_eq!(tr.first().0, Some(0.0));
        let e = m.events[0];
        let want = (2.5f64 / 0.56).ln() / 43.0;
        let got = e.do_reconverged_s.unwrap();
        assert!((got - want).abs() < 2e-3, "{got} vs {want}");
        assert_eq!(
            e.hgo_reconverged_s,
            Some(0.0),
            "the HGO never left its band"
        );
        // Out of band for `want` of the 8 s after the first convergence.
        let f = m.do_in_band_fraction.unwrap();
        assert!((f - (1.0 - want / 8.0)).abs() < 1e-3, "{f}");
    }

    #[test]
    fn an_event_never_followed_by_a_dwell_in_band_has_no_reconvergence() {
        let mut tr = tracker();
        feed(&mut tr, 0.0, 1.0, |_| V3::zeros());
        tr.event(EventKind::Stall, 1.0, 1.2);
        // Back in band only for the last 30 ms, shorter than the dwell.
        feed(&mut tr, 1.2, 2.0, |t| {
            V3::new(if t < 1.97 { 9.0 } else { 0.0 }, 0.0, 0.0)
        });
        let m = tr.finish();
        assert_eq!(m.events[0].do_reconverged_s, None);
        let nan = V3::new(f64::NAN, 0.0, 0.0);
        let mut tr = tracker();
        feed(&mut tr, 0.0, 1.0, |_| nan);
        assert_eq!(tr.first().0, None, "a NaN error is never in band");
        assert_eq!(tr.finish().do_in_band_fraction, None);
    }

    #[test]
    fn the_event_list_is_bounded_and_the_fleet_merges_shared_events() {
        let mut tr = tracker();
        for k in 0..(MAX_EVENTS + 3) {
            tr.event(EventKind::Failsafe, k as f64, k as f64 + 0.5);
        }
        let m = tr.finish();
        assert_eq!((m.events.len(), m.events_dropped), (MAX_EVENTS, 3));
        let ev = |d: Option<f64>| ConvergenceEvent {
            kind: EventKind::DisturbanceStep,
            start_s: 6.0,
            end_s: 6.0,
            do_reconverged_s: d,
            hgo_reconverged_s: Some(0.0),
        };
        let a = ConvergenceMetrics {
            events: vec![ev(Some(0.03))],
            ..Default::default()
        };
        let b = ConvergenceMetrics {
            events: vec![ev(Some(0.05))],
            ..Default::default()
        };
        let f = aggregate(&[&a, &b]);
        assert_eq!(f.events, vec![ev(Some(0.05))]);
        let c = ConvergenceMetrics {
            events: vec![ev(None)],
            ..Default::default()
        };
        assert_eq!(aggregate(&[&a, &c]).events, vec![ev(None)]);
    }
}
