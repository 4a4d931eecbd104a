//! The high-gain observer of eqs 20-22 with the saturation of eq 21.
//!
//! m lambda1' = lambda2, m lambda2' = -m1 lambda2 - lambda1 + eta; lambda2 / m estimates
//! eta' (world frame) and nu_hat = J^T(psi) lambda2 / m (eq 24). Integrated with explicit
//! Euler at the task's step; stable for h < 2 m when m1 = 2.

use crate::math::{sat, world_to_body};
use crate::params::HgoParams;
use crate::V3;

/// HGO for one vessel (three independent channels x, y, psi).
#[derive(Debug, Clone, PartialEq)]
pub struct Hgo {
    m: f64,
    m1: f64,
    /// Bound on lambda2 (= m * B of eq 21 on the velocity estimate).
    lambda2_bound: V3,
    lambda1: V3,
    lambda2: V3,
    last_eta: V3,
    started: bool,
}

impl Hgo {
    /// A new observer; it locks onto the first measurement it sees (lambda1 = eta, lambda2 = 0).
    pub fn new(p: &HgoParams) -> Self {
        Self {
            m: p.m,
            m1: p.m1,
            lambda2_bound: V3::from(p.bound) * p.m,
            lambda1: V3::zeros(),
            lambda2: V3::zeros(),
            last_eta: V3::zeros(),
            started: false,
        }
    }

    /// Feeds the measurement eta at the current step and returns the estimate of eta'
    /// (world frame) for this step; then advances the observer by `h`.
    pub fn step(&mut self, eta: &V3, h: f64) -> V3 {
        if !self.started {
            self.lambda1 = *eta;
            self.lambda2 = V3::zeros();
            self.started = true;
        }
        let deta_hat = self.lambda2 / self.m;
        let d1 = self.lambda2 / self.m;
        let d2 = (-self.lambda2 * self.m1 - self.lambda1 + eta) / self.m;
        self.lambda1 += d1 * h;
        self.lambda2 += d2 * h;
        // b sat(lambda2 / b) per axis, the three divisions as one vector operation.
        let q = self.lambda2.component_div(&self.lambda2_bound);
        for j in 0..3 {
            self.lambda2[j] = self.lambda2_bound[j] * sat(q[j]);
        }
        deta_hat
    }

    /// Like [`Hgo::step`] over an interval `dt` that may be longer than the nominal step
    /// (a late sample in real time): Euler sub-steps no longer than `h`, the measurement
    /// interpolated linearly from the previous sample to this one (a zero-order hold of the
    /// new sample would read a late sample as a jump). `dt = 0` (no new sample) leaves the
    /// observer unchanged.
    pub fn step_dt(&mut self, eta: &V3, dt: f64, h: f64) -> V3 {
        let (n, hs) = crate::math::substeps(dt, h);
        self.step_substeps(eta, n, hs)
    }

    /// [`Hgo::step_dt`] with the sub-steps already found: `n` Euler steps of `hs`
    /// ([`crate::math::substeps`] of the interval; the sensor finds them once for all its
    /// observers, which share the interval).
    pub fn step_substeps(&mut self, eta: &V3, n: u32, hs: f64) -> V3 {
        let prev = if self.started { self.last_eta } else { *eta };
        self.last_eta = *eta;
        if n == 0 {
            if !self.started {
                return self.step(eta, 0.0);
            }
            return self.lambda2 / self.m;
        }
        let at = |j: u32| {
            if j + 1 == n {
                *eta
            } else {
                prev + (eta - prev) * ((j + 1) as f64 / n as f64)
            }
        };
        let est = self.step(&at(0), hs);
        for j in 1..n {
            self.step(&at(j), hs);
        }
        est
    }

    /// The body-frame velocity estimate nu_hat = J^T(psi) eta'_hat of eq 24.
    pub fn body_velocity(deta_hat: &V3, psi: f64) -> V3 {
        let (s, c) = crate::math::sin_cos(psi);
        world_to_body(s, c, deta_hat)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_the_derivative_of_a_known_signal() {
        let p = HgoParams::default();
        let mut o = Hgo::new(&p);
        let h = 0.001;
        let sig = |t: f64| V3::new(2.0 * (0.8 * t).sin(), 0.5 * t, (1.5 * t).cos());
        let dsig = |t: f64| V3::new(1.6 * (0.8 * t).cos(), 0.5, -1.5 * (1.5 * t).sin());
        let mut worst_late = 0.0f64;
        for k in 0..5000 {
            let t = k as f64 * h;
            let est = o.step(&sig(t), h);
            if t > 0.5 {
                worst_late = worst_late.max((est - dsig(t)).amax());
            }
        }
        // Lag of a critically damped 100 rad/s filter on signals of <= 1.5 rad/s.
        assert!(worst_late < 0.05, "worst error after 0.5 s: {worst_late}");
    }

    #[test]
    fn saturation_limits_peaking() {
        let p = HgoParams::default();
        let mut o = Hgo::new(&p);
        o.step(&V3::zeros(), 0.001);
        // A jump of 10 m would make an unsaturated estimate peak far above the bound.
        let mut peak = 0.0f64;
        for _ in 0..200 {
            peak = peak.max(o.step(&V3::new(10.0, 0.0, 0.0), 0.001).amax());
        }
        assert!(peak <= p.bound[0] + 1e-12, "peak {peak}");
    }
}
