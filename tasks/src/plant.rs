//! The plant: N vessels of eq 4 under a disturbance, integrated with classic RK4 with the
//! command held over each step (zero-order hold).

use crate::disturbance::Disturbance;
use crate::vessel::VesselModel;
use crate::V3;

/// Full state of one vessel: pose eta (psi unwrapped) and body velocity nu.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VesselState {
    /// [x, y, psi].
    pub eta: V3,
    /// [u, v, r].
    pub nu: V3,
}

/// Time derivative of a vessel's state (eq 4).
#[inline]
pub fn derivative(model: &VesselModel, s: &VesselState, tau: &V3, tau_d: &V3) -> VesselState {
    let (sn, cs) = s.eta.z.sin_cos();
    derivative_sc(model, s, sn, cs, tau, tau_d)
}

/// [`derivative`] with sin and cos of the heading already known.
#[inline]
fn derivative_sc(
    model: &VesselModel,
    s: &VesselState,
    sn: f64,
    cs: f64,
    tau: &V3,
    tau_d: &V3,
) -> VesselState {
    VesselState {
        eta: crate::math::body_to_world(sn, cs, &s.nu),
        nu: model.accel(&s.nu, tau, tau_d),
    }
}

#[inline]
fn axpy(s: &VesselState, a: f64, d: &VesselState) -> VesselState {
    VesselState {
        eta: s.eta + d.eta * a,
        nu: s.nu + d.nu * a,
    }
}

/// One classic RK4 step of length `h` from time `t`, with `tau` held and tau_d(t) evaluated
/// at each stage.
#[inline]
pub fn rk4_step(
    model: &VesselModel,
    dist: &Disturbance,
    s: &VesselState,
    tau: &V3,
    t: f64,
    h: f64,
) -> VesselState {
    let d = [dist.at(t), dist.at(t + 0.5 * h), dist.at(t + h)];
    rk4_step_with(model, &d, s, tau, h)
}

/// [`rk4_step`] with the disturbance already evaluated at the step's start, middle and end
/// (the same for every vessel, so the fleet evaluates it once per step).
///
/// The stage headings differ from the step's by delta = (stage psi) - psi, a few h r, so
/// sin and cos are computed once and rotated by delta ([`crate::math::rotate_small`]); the
/// result equals sin_cos of the stage heading to a few ulp.
#[inline]
pub fn rk4_step_with(
    model: &VesselModel,
    d: &[V3; 3],
    s: &VesselState,
    tau: &V3,
    h: f64,
) -> VesselState {
    use crate::math::rotate_small;
    let [d0, dm, d1] = d;
    let psi = s.eta.z;
    let (s0, c0) = crate::math::sin_cos(psi);
    let k1 = derivative_sc(model, s, s0, c0, tau, d0);
    let s2 = axpy(s, 0.5 * h, &k1);
    let (sn, cs) = rotate_small(s0, c0, psi, s2.eta.z);
    let k2 = derivative_sc(model, &s2, sn, cs, tau, dm);
    let s3 = axpy(s, 0.5 * h, &k2);
    let (sn, cs) = rotate_small(s0, c0, psi, s3.eta.z);
    let k3 = derivative_sc(model, &s3, sn, cs, tau, dm);
    let s4 = axpy(s, h, &k3);
    let (sn, cs) = rotate_small(s0, c0, psi, s4.eta.z);
    let k4 = derivative_sc(model, &s4, sn, cs, tau, d1);
    VesselState {
        eta: s.eta + (k1.eta + (k2.eta + k3.eta) * 2.0 + k4.eta) * (h / 6.0),
        nu: s.nu + (k1.nu + (k2.nu + k3.nu) * 2.0 + k4.nu) * (h / 6.0),
    }
}

/// N vessels under one disturbance field, each with its own (true) model.
#[derive(Debug, Clone)]
pub struct Plant {
    /// The true model of each vessel (`[plant]` on `[vessel]`, [`crate::truth`]).
    pub models: Vec<VesselModel>,
    /// The disturbance acting on every vessel.
    pub disturbance: Disturbance,
    /// State of each vessel.
    pub states: Vec<VesselState>,
    /// Current time (s).
    pub t: f64,
    /// The last disturbance evaluated, (t, tau_d(t)): the end of one logical step is the
    /// published time and the start of the next, so it is evaluated once for all three.
    last_d: Option<(f64, V3)>,
}

impl Plant {
    /// A plant at t = 0 with the given initial poses and zero velocity, every vessel of
    /// the same model.
    pub fn new(model: VesselModel, disturbance: Disturbance, initial: &[[f64; 3]]) -> Self {
        Self::with_models(vec![model; initial.len()], disturbance, initial)
    }

    /// A plant at t = 0 whose vessel i has model `models[i]` (one per initial pose).
    pub fn with_models(
        models: Vec<VesselModel>,
        disturbance: Disturbance,
        initial: &[[f64; 3]],
    ) -> Self {
        assert_eq!(models.len(), initial.len(), "one model per vessel");
        Self {
            models,
            disturbance,
            states: initial
                .iter()
                .map(|p| VesselState {
                    eta: V3::from(*p),
                    nu: V3::zeros(),
                })
                .collect(),
            t: 0.0,
            last_d: None,
        }
    }

    /// tau_d(t), reusing the last evaluation when t is bitwise the same time (the
    /// disturbance is a pure function of t, so the value is the same either way).
    #[inline]
    pub fn disturbance_at(&mut self, t: f64) -> V3 {
        match self.last_d {
            Some((t0, d)) if t0.to_bits() == t.to_bits() => d,
            _ => {
                let d = self.disturbance.at(t);
                self.last_d = Some((t, d));
                d
            }
        }
    }

    /// Advances vessel `i` alone from time `t0` by `dt` holding `tau`, in sub-steps no
    /// longer than `max_step` (vessels do not interact, so each may be integrated on its
    /// own time grid). Does not change [`Plant::t`].
    pub fn advance_one(&mut self, i: usize, tau: &V3, t0: f64, dt: f64, max_step: f64) {
        // Sub-steps no longer than max_step; a span longer by rounding only (a period
        // computed from nanosecond times) is one step, not two.
        let (n, h) = crate::math::substeps(dt, max_step);
        for j in 0..n {
            let t = t0 + j as f64 * h;
            let d = [
                self.disturbance_at(t),
                self.disturbance_at(t + 0.5 * h),
                self.disturbance_at(t + h),
            ];
            self.states[i] = rk4_step_with(&self.models[i], &d, &self.states[i], tau, h);
        }
    }

    /// Advances by exactly one step `h` at logical step k, from t_k = k h to
    /// t_(k+1) = (k + 1) h, so that the time of every step is computed the same way by
    /// every executor. The end stage's disturbance is the one at t_(k+1), the time the
    /// next block is published at and the next step starts from (evaluated once).
    pub fn step_logical(&mut self, taus: &[V3], k: u64, h: f64) {
        let t0 = k as f64 * h;
        let t1 = (k + 1) as f64 * h;
        let d = [
            self.disturbance_at(t0),
            self.disturbance_at(t0 + 0.5 * h),
            self.disturbance_at(t1),
        ];
        for ((s, tau), m) in self.states.iter_mut().zip(taus).zip(&self.models) {
            *s = rk4_step_with(m, &d, s, tau, h);
        }
        self.t = t1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::{DisturbanceKind, DisturbanceParams};
    use crate::params::VesselParams;

    fn none() -> Disturbance {
        Disturbance::new(&DisturbanceParams {
            kind: DisturbanceKind::None,
            ..Default::default()
        })
    }

    fn linear_surge_model(d: f64) -> VesselModel {
        VesselModel::new(&VesselParams {
            d11: [d, 0.0, 0.0],
            ..VesselParams::default()
        })
    }

    #[test]
    fn surge_free_decay_matches_the_closed_form() {
        // v = r = 0, linear damping: m11 u' = -d u  =>  u(t) = u0 exp(-d t / m11),
        // x(t) = u0 m11 / d (1 - exp(-d t / m11)).
        let d = 2.0;
        let model = linear_surge_model(d);
        let m11 = model.m.x;
        let mut p = Plant::new(model, none(), &[[0.0, 0.0, 0.0]]);
        p.states[0].nu.x = 1.5;
        let h = 0.01;
        for k in 0..500 {
            p.step_logical(&[V3::zeros()], k, h);
        }
        let t = 5.0;
        let u = 1.5 * (-d * t / m11).exp();
        let x = 1.5 * m11 / d * (1.0 - (-d * t / m11).exp());
        assert!((p.states[0].nu.x - u).abs() < 1e-10);
        assert!((p.states[0].eta.x - x).abs() < 1e-9);
        assert_eq!(p.states[0].nu.y, 0.0);
        assert_eq!(p.states[0].eta.y, 0.0);
    }

    #[test]
    fn steady_surge_speed_under_constant_thrust() {
        // Quadratic damping: at steady state tau = (a + b u + c u^2) u.
        let model = VesselModel::new(&VesselParams::default());
        let [a, b, c] = VesselParams::default().d11;
        let tau = 10.0;
        let mut p = Plant::new(model, none(), &[[0.0, 0.0, 0.0]]);
        for k in 0..60_000 {
            p.step_logical(&[V3::new(tau, 0.0, 0.0)], k, 0.001);
        }
        let u = p.states[0].nu.x;
        let residual = (a + b * u + c * u * u) * u - tau;
        assert!(residual.abs() < 1e-6, "u = {u}, residual {residual}");
        assert!(u > 0.0);
    }

    #[test]
    fn energy_balance_kinetic_energy_change_equals_work() {
        // d/dt (1/2 nu^T M nu) = nu^T (tau + tau_d) - nu^T D nu (C does no work).
        let model = VesselModel::new(&VesselParams::default());
        let dist = Disturbance::new(&DisturbanceParams::default());
        let ke = |m: &VesselModel, nu: &V3| 0.5 * nu.dot(&m.m.component_mul(nu));
        let mut s = VesselState {
            eta: V3::new(0.0, 0.0, 0.3),
            nu: V3::new(0.5, 0.1, -0.2),
        };
        let tau = V3::new(4.0, 1.0, 0.5);
        let h = 1e-3;
        let e0 = ke(&model, &s.nu);
        let mut work = 0.0;
        for k in 0..5000 {
            let t = k as f64 * h;
            // Power integrated with Simpson's rule over the step.
            let power = |st: &VesselState, tt: f64| {
                st.nu.dot(&(tau + dist.at(tt))) - st.nu.dot(&model.damping_times(&st.nu, &st.nu))
            };
            let p0 = power(&s, t);
            let mid = rk4_step(&model, &dist, &s, &tau, t, 0.5 * h);
            let pm = power(&mid, t + 0.5 * h);
            s = rk4_step(&model, &dist, &s, &tau, t, h);
            let p1 = power(&s, t + h);
            work += h / 6.0 * (p0 + 4.0 * pm + p1);
        }
        let e1 = ke(&model, &s.nu);
        assert!(
            ((e1 - e0) - work).abs() < 1e-6 * (1.0 + work.abs()),
            "dE = {}, work = {work}",
            e1 - e0
        );
    }

    #[test]
    fn rk4_converges_at_fourth_order() {
        let model = VesselModel::new(&VesselParams::default());
        let dist = Disturbance::new(&DisturbanceParams::default());
        let run = |h: f64| {
            let mut s = VesselState {
                eta: V3::new(1.0, -2.0, 0.5),
                nu: V3::new(0.8, -0.3, 0.6),
            };
            let n = (2.0 / h).round() as u64;
            for k in 0..n {
                s = rk4_step(&model, &dist, &s, &V3::new(5.0, 2.0, -1.0), k as f64 * h, h);
            }
            s
        };
        let reference = run(0.0005);
        let err = |h| {
            let s = run(h);
            (s.eta - reference.eta).norm() + (s.nu - reference.nu).norm()
        };
        let (e1, e2) = (err(0.04), err(0.02));
        let order = (e1 / e2).log2();
        assert!((3.6..4.4).contains(&order), "observed order {order}");
    }
}
