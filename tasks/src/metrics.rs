//! Control metrics: ISE, IAE and ITAE per error component (eq 72), overshoot, settling
//! time, the constraint ratio max |z| / bound, the HGO and disturbance-observer convergence
//! times, accumulated online without storing the run.
//!
//! Definitions (also in docs/paper-interpretation.md):
//! - integrals use the rectangle rule over each sample's interval [t, t + dt);
//! - overshoot of a component is the largest excursion past zero on the side opposite to its
//!   initial error (absolute, in m or rad; for a zero initial error, the largest |z|);
//! - settling time is the start of the first interval after which every |z_j| stays within
//!   `settle_band`, `None` when the last sample is still outside; the *last entry* of an
//!   observer is the same for |nu_hat - nu| (HGO) and |tau_d_hat - tau_d| (DO) against
//!   their single tolerances (`do_last_entry_s`, `hgo_last_entry_s`);
//! - a convergence time (`do_convergence_s`, `hgo_convergence_s`) is the first dwell-long
//!   entry into the per-axis bands, with events and re-convergence
//!   ([`crate::convergence`], docs/paper-interpretation.md 11a).

use serde::{Deserialize, Serialize};

use crate::controller::BoundsAt;
use crate::convergence::{ConvergenceMetrics, EventKind, Tracker};
use crate::params::MetricParams;
use crate::V3;

/// Per-component triple [x, y, psi] as it appears in summaries.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Xyz {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// heading component.
    pub psi: f64,
}

impl From<V3> for Xyz {
    fn from(v: V3) -> Self {
        Self {
            x: v.x,
            y: v.y,
            psi: v.z,
        }
    }
}

/// Per-body-axis triple [u, v, r] (surge, sway, yaw) as it appears in summaries.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Uvr {
    /// Surge.
    pub u: f64,
    /// Sway.
    pub v: f64,
    /// Yaw.
    pub r: f64,
}

impl From<V3> for Uvr {
    fn from(v: V3) -> Self {
        Self {
            u: v.x,
            v: v.y,
            r: v.z,
        }
    }
}

/// The metrics of one vessel (or their fleet aggregate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlMetrics {
    /// Integral of z^2.
    pub ise: Xyz,
    /// Integral of |z|.
    pub iae: Xyz,
    /// Integral of t |z|.
    pub itae: Xyz,
    /// Overshoot per component (m, m, rad).
    pub overshoot: Xyz,
    /// Settling time (s) into `settle_band`.
    pub settling_time_s: Option<f64>,
    /// max over the run of |z_j| / bound_j (>= 1 means the constraint was violated);
    /// infinite (JSON `null`) when a sample's error or state was not finite: a NaN never
    /// passes for a held constraint.
    #[serde(deserialize_with = "de_ratio")]
    pub constraint_ratio: f64,
    /// HGO convergence time (s): the first dwell-long entry into `metrics.hgo_band`.
    pub hgo_convergence_s: Option<f64>,
    /// Disturbance-observer convergence time (s): the first dwell-long entry into
    /// `metrics.do_band`.
    pub do_convergence_s: Option<f64>,
    /// max over the run of |z_j| / bound_j of the true pose against the desired one (the
    /// recorded `constraint_ratio` uses the controllers' z, from measurements); infinite
    /// (JSON `null`) when a sample was not finite.
    #[serde(default, deserialize_with = "de_ratio")]
    pub true_constraint_ratio: f64,
    /// Per-axis convergence, in-band fractions, events, t_ix per axis (flattened).
    #[serde(flatten)]
    pub convergence: ConvergenceMetrics,
    /// Finite-time bound t_ix of Lemma 3.3 / eq 62 (s), `None` without a K3 term.
    pub t_ix_s: Option<f64>,
    /// Samples whose error was not finite. Each counts against the constraint ratio:
    /// measured from the true state instead when the recorder has it, else as an
    /// infinite ratio.
    #[serde(default)]
    pub invalid_samples: u64,
    /// Samples at which the vessel's true state (pose or velocity) was not finite (each
    /// makes the constraint ratio infinite): a numeric fault.
    #[serde(default)]
    pub nonfinite_state_samples: u64,
    /// Time (s) each command of eq 46 spent at its limit abs(tau_j) = tau_max_j, per body
    /// axis, summed over the samples' intervals (set by the recorder; the fleet's is the
    /// worst vessel's per axis).
    #[serde(default)]
    pub saturated_s: Uvr,
}

/// A ratio, or JSON's `null` (what serde_json writes for infinity or NaN) read as
/// infinity.
fn de_ratio<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// One sample fed to the accumulator.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// Time of the sample (s).
    pub t: f64,
    /// Length of the interval the sample stands for (s).
    pub dt: f64,
    /// Tracking error.
    pub z: &'a V3,
    /// Bounds at t.
    pub bounds: &'a BoundsAt,
    /// True body velocity.
    pub nu: &'a V3,
    /// HGO estimate.
    pub nu_hat: &'a V3,
    /// True disturbance.
    pub tau_d: &'a V3,
    /// Disturbance estimate.
    pub tau_d_hat: &'a V3,
}

/// Online accumulator for one vessel.
#[derive(Debug, Clone)]
pub struct Accumulator {
    p: MetricParams,
    ise: V3,
    iae: V3,
    itae: V3,
    overshoot: V3,
    z0: Option<V3>,
    ratio: f64,
    /// End of the last interval whose sample was outside the band (settling).
    unsettled_until: f64,
    hgo_bad_until: f64,
    do_bad_until: f64,
    last_settled: bool,
    last_hgo_ok: bool,
    last_do_ok: bool,
    /// First convergence, per axis, events.
    conv: Tracker,
    true_ratio: f64,
    /// The sample at t = 0 counts as "outside" only if it is.
    samples: u64,
    invalid: u64,
    nonfinite_state: u64,
}

impl Accumulator {
    /// A fresh accumulator.
    pub fn new(p: &MetricParams) -> Self {
        Self {
            p: p.clone(),
            ise: V3::zeros(),
            iae: V3::zeros(),
            itae: V3::zeros(),
            overshoot: V3::zeros(),
            z0: None,
            ratio: 0.0,
            unsettled_until: 0.0,
            hgo_bad_until: 0.0,
            do_bad_until: 0.0,
            last_settled: true,
            last_hgo_ok: true,
            last_do_ok: true,
            conv: Tracker::new(V3::from(p.do_band), V3::from(p.hgo_band), p.dwell_s),
            true_ratio: 0.0,
            samples: 0,
            invalid: 0,
            nonfinite_state: 0,
        }
    }

    /// Counts a sample whose true state was not finite: `invalid_samples` and
    /// `nonfinite_state_samples` grow and the constraint ratio becomes infinite.
    pub fn push_nonfinite_state(&mut self) {
        self.invalid += 1;
        self.nonfinite_state += 1;
        self.ratio = f64::INFINITY;
        self.true_ratio = f64::INFINITY;
    }

    /// Adds the true error of a sample (the true pose against the desired one) to
    /// `true_constraint_ratio`; a non-finite one makes it infinite.
    #[inline]
    pub fn push_true(&mut self, z: &V3, bounds: &BoundsAt) {
        if !crate::math::finite3(z) {
            self.true_ratio = f64::INFINITY;
            return;
        }
        let r = crate::controller::Bounds::ratio(bounds, z);
        self.true_ratio = if r.is_nan() {
            f64::INFINITY
        } else {
            self.true_ratio.max(r)
        };
    }

    /// Notes an event over [start_s, end_s] (its re-convergence follows from the samples
    /// after it).
    pub fn event(&mut self, kind: EventKind, start_s: f64, end_s: f64) {
        self.conv.event(kind, start_s, end_s);
    }

    /// Adds a sample whose reported error was not finite, measured instead from the true
    /// state (`s.z`): counted in `invalid_samples`, and like any other sample otherwise.
    pub fn push_substituted(&mut self, s: &Sample) {
        self.invalid += 1;
        if crate::math::finite3(s.z) {
            self.push(s);
        } else {
            self.ratio = f64::INFINITY;
        }
    }

    /// Adds one sample; a sample with a non-finite error (a faulty task's output) is
    /// counted in `invalid_samples` and makes the constraint ratio infinite (a NaN never
    /// passes for a held constraint); it is otherwise left out of the integrals.
    ///
    /// Inlined into the recorder (a call per vessel and step), so that the sample's
    /// vectors need not be built in memory.
    #[inline]
    pub fn push(&mut self, s: &Sample) {
        let z = s.z;
        if !crate::math::finite3(z) {
            self.invalid += 1;
            self.ratio = f64::INFINITY;
            return;
        }
        let a = z.abs();
        self.ise += z.component_mul(z) * s.dt;
        self.iae += a * s.dt;
        self.itae += a * (s.t * s.dt);
        let z0 = *self.z0.get_or_insert(*z);
        for j in 0..3 {
            let past = if z0[j].abs() > 1e-12 {
                -z0[j].signum() * z[j]
            } else {
                a[j]
            };
            self.overshoot[j] = self.overshoot[j].max(past);
        }
        // max(ratio, Bounds::ratio(bounds, z)), dividing only for a component that may raise
        // it (|z_j| > ratio beta_j; rare after the transient).
        for j in 0..3 {
            let beta = if z[j] >= 0.0 {
                s.bounds.hi[j]
            } else {
                -s.bounds.lo[j]
            };
            if a[j] > self.ratio * beta {
                self.ratio = self.ratio.max(a[j] / beta);
            }
        }
        let end = s.t + s.dt;
        self.last_settled = a.max() <= self.p.settle_band;
        if !self.last_settled {
            self.unsettled_until = end;
        }
        self.last_hgo_ok = (s.nu_hat - s.nu).amax() <= self.p.hgo_tolerance;
        if !self.last_hgo_ok {
            self.hgo_bad_until = end;
        }
        self.last_do_ok = (s.tau_d_hat - s.tau_d).amax() <= self.p.do_tolerance;
        if !self.last_do_ok {
            self.do_bad_until = end;
        }
        self.conv
            .push(s.t, s.dt, &(s.tau_d_hat - s.tau_d), &(s.nu_hat - s.nu));
        self.samples += 1;
    }

    /// The metrics so far; `t_ix_s` is supplied by the caller (it depends on observer gains).
    pub fn finish(&self, t_ix_s: Option<f64>) -> ControlMetrics {
        let when = |ok: bool, until: f64| {
            if ok && self.samples > 0 {
                Some(until)
            } else {
                None
            }
        };
        let (do_first, hgo_first) = self.conv.first();
        ControlMetrics {
            ise: self.ise.into(),
            iae: self.iae.into(),
            itae: self.itae.into(),
            overshoot: self.overshoot.into(),
            settling_time_s: when(self.last_settled, self.unsettled_until),
            constraint_ratio: self.ratio,
            hgo_convergence_s: hgo_first,
            do_convergence_s: do_first,
            true_constraint_ratio: self.true_ratio,
            convergence: ConvergenceMetrics {
                hgo_last_entry_s: when(self.last_hgo_ok, self.hgo_bad_until),
                do_last_entry_s: when(self.last_do_ok, self.do_bad_until),
                ..self.conv.finish()
            },
            t_ix_s,
            invalid_samples: self.invalid,
            nonfinite_state_samples: self.nonfinite_state,
            saturated_s: Uvr::default(),
        }
    }
}

/// Fleet aggregate: integrals and overshoot averaged over vessels; the constraint ratio,
/// settling and convergence times are the worst vessel's (the fleet has converged when its
/// last vessel has; `None` if any vessel never did).
pub fn aggregate(v: &[ControlMetrics]) -> ControlMetrics {
    let n = v.len().max(1) as f64;
    let avg = |f: &dyn Fn(&ControlMetrics) -> Xyz| {
        let mut s = Xyz::default();
        for m in v {
            let x = f(m);
            s.x += x.x / n;
            s.y += x.y / n;
            s.psi += x.psi / n;
        }
        s
    };
    let worst = |f: &dyn Fn(&ControlMetrics) -> Option<f64>| {
        v.iter().try_fold(0.0f64, |acc, m| f(m).map(|x| acc.max(x)))
    };
    ControlMetrics {
        ise: avg(&|m| m.ise),
        iae: avg(&|m| m.iae),
        itae: avg(&|m| m.itae),
        overshoot: avg(&|m| m.overshoot),
        settling_time_s: worst(&|m| m.settling_time_s),
        constraint_ratio: v.iter().map(|m| m.constraint_ratio).fold(0.0, f64::max),
        hgo_convergence_s: worst(&|m| m.hgo_convergence_s),
        do_convergence_s: worst(&|m| m.do_convergence_s),
        true_constraint_ratio: v
            .iter()
            .map(|m| m.true_constraint_ratio)
            .fold(0.0, f64::max),
        convergence: crate::convergence::aggregate(
            &v.iter().map(|m| &m.convergence).collect::<Vec<_>>(),
        ),
        t_ix_s: worst(&|m| m.t_ix_s),
        invalid_samples: v.iter().map(|m| m.invalid_samples).sum(),
        nonfinite_state_samples: v.iter().map(|m| m.nonfinite_state_samples).sum(),
        saturated_s: Uvr {
            u: v.iter().map(|m| m.saturated_s.u).fold(0.0, f64::max),
            v: v.iter().map(|m| m.saturated_s.v).fold(0.0, f64::max),
            r: v.iter().map(|m| m.saturated_s.r).fold(0.0, f64::max),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrals_and_times_of_a_known_signal() {
        let b = crate::controller::Bounds::new(&Default::default());
        let mut acc = Accumulator::new(&MetricParams::default());
        let h = 0.001;
        // z = 0.5 exp(-3t) on x: IAE = 0.5/3 (1 - e^-15), settles into 0.05 at ln(10)/3.
        for k in 0..5000 {
            let t = k as f64 * h;
            let z = V3::new(0.5 * (-3.0 * t).exp(), 0.0, 0.0);
            let zero = V3::zeros();
            acc.push(&Sample {
                t,
                dt: h,
                z: &z,
                bounds: &b.at(t),
                nu: &zero,
                nu_hat: &zero,
                tau_d: &zero,
                tau_d_hat: &zero,
            });
        }
        let m = acc.finish(None);
        assert!((m.iae.x - 0.5 / 3.0 * (1.0 - (-15.0f64).exp())).abs() < 1e-3);
        assert!((m.settling_time_s.unwrap() - 10f64.ln() / 3.0).abs() < 2e-3);
        assert_eq!(m.hgo_convergence_s, Some(0.0));
        assert_eq!(m.convergence.hgo_last_entry_s, Some(0.0));
        assert_eq!(m.overshoot.x, 0.0);
        assert!((m.constraint_ratio - 0.5).abs() < 1e-3);
    }

    #[test]
    fn a_non_finite_sample_never_passes_for_a_held_constraint() {
        let b = crate::controller::Bounds::new(&Default::default());
        let zero = V3::zeros();
        let small = V3::new(0.01, 0.0, 0.0);
        let nan = V3::new(f64::NAN, 0.0, 0.0);
        let sample = |t: f64, z: &V3| {
            let bt = b.at(t);
            (bt, *z)
        };
        // A NaN error among finite ones: counted, and the ratio is infinite.
        let mut acc = Accumulator::new(&MetricParams::default());
        for (k, z) in [small, nan, small].iter().enumerate() {
            let (bt, z) = sample(k as f64 * 1e-3, z);
            acc.push(&Sample {
                t: k as f64 * 1e-3,
                dt: 1e-3,
                z: &z,
                bounds: &bt,
                nu: &zero,
                nu_hat: &zero,
                tau_d: &zero,
                tau_d_hat: &zero,
            });
        }
        let m = acc.finish(None);
        assert_eq!(m.invalid_samples, 1);
        assert_eq!(m.nonfinite_state_samples, 0);
        assert!(m.constraint_ratio.is_infinite(), "{}", m.constraint_ratio);
        // Its JSON is `null`, read back as infinity (never as 0).
        let text = serde_json::to_string(&m).unwrap();
        let back: ControlMetrics = serde_json::from_str(&text).unwrap();
        assert!(back.constraint_ratio.is_infinite());
        // A substituted sample (the error measured from the true state) counts like any
        // other; a non-finite true state is a numeric fault.
        let mut acc = Accumulator::new(&MetricParams::default());
        let (bt, z) = sample(0.0, &small);
        acc.push_substituted(&Sample {
            t: 0.0,
            dt: 1e-3,
            z: &z,
            bounds: &bt,
            nu: &zero,
            nu_hat: &zero,
            tau_d: &zero,
            tau_d_hat: &zero,
        });
        let m = acc.finish(None);
        assert_eq!(m.invalid_samples, 1);
        assert!(m.constraint_ratio > 0.0 && m.constraint_ratio < 1.0);
        acc.push_nonfinite_state();
        let m = acc.finish(None);
        assert_eq!((m.invalid_samples, m.nonfinite_state_samples), (2, 1));
        assert!(m.constraint_ratio.is_infinite());
    }

    #[test]
    fn constraint_ratio_is_the_running_max_of_bounds_ratio() {
        let b = crate::controller::Bounds::new(&Default::default());
        let mut acc = Accumulator::new(&MetricParams::default());
        let mut rng = crate::math::SplitMix64(11);
        let mut want = 0.0f64;
        let zero = V3::zeros();
        for k in 0..20_000 {
            let t = k as f64 * 1e-3;
            let bt = b.at(t);
            // Mostly inside the bounds, now and then a new maximum, both signs.
            let scale = if k % 997 == 0 { 1.5 } else { 0.9 };
            let z = V3::new(
                scale * (2.0 * rng.unit() - 1.0),
                scale * (2.0 * rng.unit() - 1.0),
                scale * (2.0 * rng.unit() - 1.0),
            )
            .component_mul(&bt.hi);
            want = want.max(crate::controller::Bounds::ratio(&bt, &z));
            acc.push(&Sample {
                t,
                dt: 1e-3,
                z: &z,
                bounds: &bt,
                nu: &zero,
                nu_hat: &zero,
                tau_d: &zero,
                tau_d_hat: &zero,
            });
        }
        let got = acc.finish(None).constraint_ratio;
        assert!(
            want > 1.0 && ((got - want) / want).abs() < 1e-15,
            "{got} vs {want}"
        );
    }
}
