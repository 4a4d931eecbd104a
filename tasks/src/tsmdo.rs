//! The finite-time terminal sliding-mode disturbance observer of eqs 57-58 with the K3 term
//! of eq 61, and the finite-time bound t_ix of Lemma 3.3 with the constants of eq 62.
//!
//! Xi = nu - Phi; Phi' = M^-1 (tau_d_hat + tau - C(nu) nu - D(nu) nu) (eq 57 read as the
//! update law of Phi, as eq 60 uses it); tau_d_hat = K1 Xi + K2 Xi/(|Xi| + eps) +
//! K3 sig^(p/q)(Xi) (eq 58 plus the K3 term of eq 61, the sign smoothed per axis).
//! With the true velocity (nu_hat = nu) this gives M Xi' = tau_d - tau_d_hat, so the estimate
//! converges to what is added to the dynamics; fed the HGO's estimate, as here, C and D are
//! evaluated at nu_hat and the HGO's error enters the estimate.

use crate::math::SigPow;
use crate::params::ObserverParams;
use crate::vessel::VesselModel;
use crate::V3;

/// The observer for one vessel.
#[derive(Debug, Clone, PartialEq)]
pub struct Tsmdo {
    k1: V3,
    k2: V3,
    k3: V3,
    /// sig^(p/q) of the K3 term.
    expo: SigPow,
    eps: f64,
    phi: V3,
    prev_nu: V3,
    prev_est: V3,
    started: bool,
    faulted: bool,
}

impl Tsmdo {
    /// A new observer; Phi starts at the first velocity estimate it sees (Xi(0) = 0).
    pub fn new(p: &ObserverParams) -> Self {
        Self {
            k1: V3::from(p.k1),
            k2: V3::from(p.k2),
            k3: V3::from(p.k3),
            expo: SigPow::new(p.p / p.q),
            eps: p.epsilon,
            phi: V3::zeros(),
            prev_nu: V3::zeros(),
            prev_est: V3::zeros(),
            started: false,
            faulted: false,
        }
    }

    /// The estimate for the sliding variable Xi (eq 58 with the K3 term), the three
    /// sig^(p/q) together ([`SigPow`]).
    #[inline]
    fn estimate(&self, xi: &V3) -> V3 {
        let s = self.expo.sig3(xi);
        // K2 Xi / (|Xi| + eps) (the smoothed sign), the three divisions as one vector
        // operation.
        let k2_sign = self
            .k2
            .component_mul(xi)
            .component_div(&xi.abs().add_scalar(self.eps));
        let mut e = V3::zeros();
        for j in 0..3 {
            e[j] = self.k1[j] * xi[j] + k2_sign[j] + self.k3[j] * s[j];
        }
        e
    }

    /// One step: `nu` is the velocity estimate at this step, `tau_applied` the command the
    /// plant applied over the previous step. Returns tau_d_hat for this step.
    pub fn step(&mut self, model: &VesselModel, nu: &V3, tau_applied: &V3, h: f64) -> V3 {
        self.faulted = false;
        if self.started {
            let pn = self.prev_nu;
            let rhs =
                self.prev_est + tau_applied - model.coriolis(&pn) - model.damping_times(&pn, &pn);
            self.phi += rhs.component_mul(&model.m_inv) * h;
        } else {
            self.phi = *nu;
            self.started = true;
        }
        let xi = nu - self.phi;
        let est = self.estimate(&xi);
        if !crate::math::finite3(&est) {
            // Hold the last finite estimate (the caller flags the block); keep Phi finite.
            self.phi = self.prev_nu;
            self.faulted = true;
            return self.prev_est;
        }
        self.prev_nu = *nu;
        self.prev_est = est;
        est
    }

    /// The step over an interval of `n` sub-steps of `hs` (see [`crate::math::substeps`]):
    /// the velocity is interpolated linearly from the previous one to `nu`, the applied
    /// command (the interval's average) held. Linearised at Xi = 0, the Euler update of
    /// Phi is stable only for steps below about 2 m_jj / (K1_j + K2_j / eps) (46-50 ms
    /// with the working gains; the K3 term lowers it further near Xi = 0), so an interval
    /// that long (a stalled machine) must not be one step: it amplifies Xi (the unit test
    /// below: 8.4 N off after a 300-ms gap in one step, 0.44 N in sub-steps). With
    /// `n` = 1 this is exactly [`Tsmdo::step`] over `hs`.
    pub fn step_substeps(
        &mut self,
        model: &VesselModel,
        nu: &V3,
        tau_applied: &V3,
        n: u32,
        hs: f64,
    ) -> V3 {
        if n > 1 && self.started {
            let prev = self.prev_nu;
            for j in 1..n {
                let at = prev + (nu - prev) * (j as f64 / n as f64);
                self.step(model, &at, tau_applied, hs);
                if self.faulted {
                    return self.prev_est;
                }
            }
        }
        self.step(model, nu, tau_applied, hs)
    }

    /// Skips a gap in the inputs (recovery, [`crate::recovery`]): Phi moves by the change
    /// of the velocity estimate since the previous step, so the sliding variable
    /// Xi = nu - Phi, and the estimate of eq 58, resume where they were before the gap
    /// (the disturbance is taken as unchanged across it) instead of integrating eq 57
    /// across an interval without measurements. Before the first step it does nothing.
    pub fn skip_gap(&mut self, nu: &V3) {
        if self.started && crate::math::finite3(nu) {
            self.phi += nu - self.prev_nu;
            self.prev_nu = *nu;
        }
    }

    /// (Phi, previous velocity, previous estimate, started): what a resumed observer needs.
    pub fn state(&self) -> (V3, V3, V3, bool) {
        (self.phi, self.prev_nu, self.prev_est, self.started)
    }

    /// Restores what [`Tsmdo::state`] returned.
    pub fn restore(&mut self, phi: V3, prev_nu: V3, prev_est: V3, started: bool) {
        self.phi = phi;
        self.prev_nu = prev_nu;
        self.prev_est = prev_est;
        self.started = started;
    }

    /// Whether the last step produced a non-finite estimate (and held the previous one).
    pub fn faulted(&self) -> bool {
        self.faulted
    }
}

/// The finite-time bound t_ix (s) of Lemma 3.3 (eq 16) for Upsilon_3 = 1/2 Xi^T M Xi with the
/// constants of eq 62: C1 = 2 K1 / lambda_max(M), C2 = K3 (2 / lambda_max(M))^sigma,
/// sigma = (p + q) / (2 q); the per-axis gains enter through their smallest value.
/// `xi0` is the initial sliding variable. `None` when K3 = 0 (no finite-time term) or
/// sigma is not in (0, 1).
pub fn finite_time_bound(p: &ObserverParams, model: &VesselModel, xi0: &V3) -> Option<f64> {
    let lmax = model.m.max();
    let k1 = p.k1.iter().copied().fold(f64::INFINITY, f64::min);
    let k3 = p.k3.iter().copied().fold(f64::INFINITY, f64::min);
    let sigma = (p.p + p.q) / (2.0 * p.q);
    if k3 <= 0.0 || k1 <= 0.0 || !(sigma > 0.0 && sigma < 1.0) {
        return None;
    }
    let c1 = 2.0 * k1 / lmax;
    let c2 = k3 * (2.0 / lmax).powf(sigma);
    let v0 = 0.5 * xi0.dot(&model.m.component_mul(xi0));
    Some(1.0 / (c1 * (1.0 - sigma)) * ((c1 * v0.powf(1.0 - sigma) + c2) / c2).ln())
}

/// The bound of Lemma 3.3 per body axis j, each with its own gains and inertia:
/// Upsilon_3j = 1/2 m_jj Xi_j^2 obeys Upsilon' <= -C1_j Upsilon - C2_j Upsilon^sigma with
/// C1_j = 2 K1_j / m_jj and C2_j = K3_j (2 / m_jj)^sigma (eq 62 for one axis), so
/// t_ix,j = 1 / (C1_j (1 - sigma)) ln((C1_j Upsilon_3j(0)^(1 - sigma) + C2_j) / C2_j).
/// [`finite_time_bound`] pairs the smallest K1 (yaw) with the largest inertia (sway),
/// which no axis has. `None` for an axis without K3 or K1, or sigma not in (0, 1). The
/// bound holds only under the lemma's assumption K2_j >= Sigma_j ([`k2_over_sigma`]).
pub fn finite_time_bound_axes(
    p: &ObserverParams,
    model: &VesselModel,
    xi0: &V3,
) -> [Option<f64>; 3] {
    let sigma = (p.p + p.q) / (2.0 * p.q);
    let mut out = [None; 3];
    for (j, o) in out.iter_mut().enumerate() {
        let (k1, k3, m) = (p.k1[j], p.k3[j], model.m[j]);
        if k3 <= 0.0 || k1 <= 0.0 || m <= 0.0 || !(sigma > 0.0 && sigma < 1.0) {
            continue;
        }
        let c1 = 2.0 * k1 / m;
        let c2 = k3 * (2.0 / m).powf(sigma);
        let v0 = 0.5 * m * xi0[j] * xi0[j];
        *o = Some(1.0 / (c1 * (1.0 - sigma)) * ((c1 * v0.powf(1.0 - sigma) + c2) / c2).ln());
    }
    out
}

/// K2_j / Sigma_j per axis, Sigma_j the bound on |tau_d,j| (assumption 3): eq 61's second
/// line drops the Sigma |Xi| term by assuming K2 >= Sigma, so below 1 Lemma 3.3's bound
/// is the formula's value, not a guarantee. `None` for an axis without disturbance (the
/// assumption holds trivially).
pub fn k2_over_sigma(p: &ObserverParams, sigma_bound: &V3) -> [Option<f64>; 3] {
    let mut out = [None; 3];
    for (j, o) in out.iter_mut().enumerate() {
        if sigma_bound[j] > 0.0 {
            *o = Some(p.k2[j] / sigma_bound[j]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::{Axis, Disturbance, DisturbanceKind, DisturbanceParams, Step};
    use crate::params::VesselParams;
    use crate::plant::{rk4_step, VesselState};

    /// Runs a vessel under `dist` with a fixed command; the observer sees the true velocity.
    fn run(dist: &Disturbance, secs: f64) -> Vec<(f64, V3, V3)> {
        let model = VesselModel::new(&VesselParams::default());
        let mut o = Tsmdo::new(&ObserverParams::default());
        let mut s = VesselState::default();
        let tau = V3::new(3.0, 0.0, 0.2);
        let h = 0.001;
        let mut out = Vec::new();
        let mut applied = V3::zeros();
        for k in 0..(secs / h) as u64 {
            let t = k as f64 * h;
            let est = o.step(&model, &s.nu, &applied, h);
            out.push((t, est, dist.at(t)));
            s = rk4_step(&model, dist, &s, &tau, t, h);
            applied = tau;
        }
        out
    }

    #[test]
    fn recovers_a_constant_disturbance() {
        let d = Disturbance::new(&DisturbanceParams {
            kind: DisturbanceKind::Custom,
            steps: vec![
                Step {
                    axis: Axis::U,
                    time: 0.0,
                    amplitude: 4.0,
                },
                Step {
                    axis: Axis::V,
                    time: 0.0,
                    amplitude: -2.0,
                },
                Step {
                    axis: Axis::R,
                    time: 0.0,
                    amplitude: 1.0,
                },
            ],
            ..Default::default()
        });
        let out = run(&d, 3.0);
        let (_, est, truth) = out.last().unwrap();
        assert!((est - truth).amax() < 0.05, "{est} vs {truth}");
    }

    #[test]
    fn recovers_a_step_disturbance_within_its_bound() {
        let d = Disturbance::new(&DisturbanceParams {
            kind: DisturbanceKind::Eq74,
            ..Default::default()
        });
        let out = run(&d, 20.0);
        // After each switch (0, 6, 14 s) the error settles within 1 s to below 2 % of the bound.
        let bound = d.bound().amax();
        for (t, est, truth) in &out {
            let since = [0.0, 6.0, 14.0]
                .iter()
                .map(|s| t - s)
                .filter(|x| *x >= 0.0)
                .fold(f64::INFINITY, f64::min);
            if since > 1.0 {
                assert!(
                    (est - truth).amax() < 0.02 * bound,
                    "t = {t}: {est} vs {truth}"
                );
            }
        }
    }

    #[test]
    fn a_long_interval_in_sub_steps_keeps_the_estimate_where_one_euler_step_throws_it_off() {
        // Converged on a constant disturbance at 1 kHz, then one 300-ms interval (a stalled
        // machine) during which the vessel drifts without thrust (the plant's fail-safe).
        let model = VesselModel::new(&VesselParams::default());
        let d = Disturbance::new(&DisturbanceParams {
            kind: DisturbanceKind::Custom,
            steps: vec![Step {
                axis: Axis::U,
                time: 0.0,
                amplitude: -8.0,
            }],
            ..Default::default()
        });
        let tau = V3::new(15.0, 2.0, 0.5);
        let h = 0.001;
        let mut s = VesselState::default();
        let mut o = Tsmdo::new(&ObserverParams::default());
        let mut t = 0.0;
        while t < 3.0 {
            o.step(&model, &s.nu, &tau, h);
            s = rk4_step(&model, &d, &s, &tau, t, h);
            t += h;
        }
        let gap = 0.3;
        let zero = V3::zeros();
        for _ in 0..300 {
            s = rk4_step(&model, &d, &s, &zero, t, h);
            t += h;
        }
        let worst = |mut o: Tsmdo, (n, hs): (u32, f64)| {
            let mut e = (o.step_substeps(&model, &s.nu, &zero, n, hs) - d.at(t)).amax();
            let (mut s, mut t) = (s, t);
            for _ in 0..100 {
                s = rk4_step(&model, &d, &s, &tau, t, h);
                t += h;
                e = e.max((o.step(&model, &s.nu, &tau, h) - d.at(t)).amax());
            }
            e
        };
        let sub = worst(o.clone(), crate::math::substeps(gap, h));
        let one = worst(o, (1, gap));
        // Measured: 0.44 N sub-stepped (within the 1-N tolerance), 8.4 N in one step.
        assert!(sub < 1.0, "sub-stepped: {sub} N off");
        assert!(one > 5.0 * sub, "one step: {one} N off (sub-stepped {sub})");
    }

    #[test]
    fn finite_time_bound_grows_with_the_initial_error_and_needs_k3() {
        let model = VesselModel::new(&VesselParams::default());
        let p = ObserverParams::default();
        let a = finite_time_bound(&p, &model, &V3::new(0.01, 0.0, 0.0)).unwrap();
        let b = finite_time_bound(&p, &model, &V3::new(0.1, 0.0, 0.0)).unwrap();
        assert!(a > 0.0 && b > a);
        let no_k3 = ObserverParams { k3: [0.0; 3], ..p };
        assert_eq!(
            finite_time_bound(&no_k3, &model, &V3::new(0.1, 0.0, 0.0)),
            None
        );
    }

    #[test]
    fn the_per_axis_bound_is_no_longer_than_the_bound_that_mixes_the_axes() {
        // Each axis has its own K1 and inertia: none is as slow as the smallest K1 with
        // the largest inertia, which the scalar bound pairs.
        let model = VesselModel::new(&VesselParams::default());
        let p = ObserverParams::default();
        let xi0 = V3::new(-5.0 / 930.0, -10.0 / 1250.0, 0.0);
        let scalar = finite_time_bound(&p, &model, &xi0).unwrap();
        let axes = finite_time_bound_axes(&p, &model, &xi0);
        for (j, t) in axes.iter().enumerate() {
            let t = t.unwrap();
            assert!(t >= 0.0 && t < scalar, "axis {j}: {t} vs {scalar}");
        }
        assert_eq!(axes[2], Some(0.0), "no initial error in yaw");
        let no_k3 = ObserverParams {
            k3: [20.0, 0.0, 2.0],
            ..p.clone()
        };
        assert_eq!(finite_time_bound_axes(&no_k3, &model, &xi0)[1], None);
        // Eq 73's bound of 10 per axis against K2 = [5, 5, 1]: the assumption fails.
        let k = k2_over_sigma(&p, &V3::new(10.0, 10.0, 0.0));
        assert_eq!(k, [Some(0.5), Some(0.5), None]);
    }
}
