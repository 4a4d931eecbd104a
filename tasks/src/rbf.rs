//! The RBF network of eq 17, phi_k(nu) = exp(-||nu - mu_k||^2 / c) (the paper's basis with
//! its missing minus sign restored), with the sigma-modification update of eq 45.
//!
//! Centres form a grid (the product of one list per input), so each basis value is a
//! product of three one-dimensional Gaussians: 3 short exp lists per step instead of one
//! exp per node.

use crate::params::RbfParams;
use crate::V3;

/// An RBF network with three outputs (one per body axis).
#[derive(Debug, Clone, PartialEq)]
pub struct Rbf {
    centres: [Vec<f64>; 3],
    inv_width: f64,
    gamma: V3,
    sigma: f64,
    theta0: V3,
    /// Weights theta_hat, one row [w_u, w_v, w_r] per node.
    weights: Vec<V3>,
    /// Basis values of the last evaluation, one per node.
    phi: Vec<f64>,
    /// Scratch one-dimensional Gaussians per input.
    g: [Vec<f64>; 3],
}

impl Rbf {
    /// Builds the network with every weight at theta_0.
    pub fn new(p: &RbfParams) -> Self {
        let centres = [
            p.centres_u.clone(),
            p.centres_v.clone(),
            p.centres_r.clone(),
        ];
        let nodes = centres.iter().map(Vec::len).product();
        let theta0 = V3::from(p.theta0);
        Self {
            g: [
                vec![0.0; centres[0].len()],
                vec![0.0; centres[1].len()],
                vec![0.0; centres[2].len()],
            ],
            centres,
            inv_width: 1.0 / p.width,
            gamma: V3::from(p.gamma),
            sigma: p.sigma,
            theta0,
            weights: vec![theta0; nodes],
            phi: vec![0.0; nodes],
        }
    }

    /// Number of nodes l.
    pub fn nodes(&self) -> usize {
        self.weights.len()
    }

    /// Evaluates f_hat = theta_hat^T phi(nu) (eq 17), keeping phi for the update.
    pub fn eval(&mut self, nu: &V3) -> V3 {
        for d in 0..3 {
            for (g, c) in self.g[d].iter_mut().zip(&self.centres[d]) {
                let e = nu[d] - c;
                *g = (-e * e * self.inv_width).exp();
            }
        }
        let mut out = V3::zeros();
        let mut k = 0;
        for &gu in &self.g[0] {
            for &gv in &self.g[1] {
                let guv = gu * gv;
                for &gr in &self.g[2] {
                    let phi = guv * gr;
                    self.phi[k] = phi;
                    out += self.weights[k] * phi;
                    k += 1;
                }
            }
        }
        out
    }

    /// One explicit-Euler step of eq 45: theta' = gamma (phi z2^T - delta (theta - theta_0)),
    /// using the phi of the last [`Rbf::eval`].
    pub fn update(&mut self, z2: &V3, h: f64) {
        for (w, &phi) in self.weights.iter_mut().zip(&self.phi) {
            let dw = (z2 * phi - (*w - self.theta0) * self.sigma).component_mul(&self.gamma);
            *w += dw * h;
        }
    }

    /// The weights, one row per node.
    pub fn weights(&self) -> &[V3] {
        &self.weights
    }

    /// Sets the weights (a resumed controller); rows beyond the network's size are ignored.
    pub fn set_weights(&mut self, rows: &[[f64; 3]]) {
        for (w, r) in self.weights.iter_mut().zip(rows) {
            *w = V3::from(*r);
        }
    }

    /// Frobenius norm of the weights per output axis (Fig 11).
    pub fn weight_norms(&self) -> V3 {
        let mut s = V3::zeros();
        for w in &self.weights {
            s += w.component_mul(w);
        }
        s.map(f64::sqrt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_peaks_at_a_centre_and_decays() {
        let mut n = Rbf::new(&RbfParams {
            theta0: [1.0, 0.0, 0.0],
            ..Default::default()
        });
        assert_eq!(n.nodes(), 27);
        let at_centre = n.eval(&V3::new(0.0, 0.0, 0.0));
        let far = n.eval(&V3::new(10.0, 10.0, 10.0));
        assert!(at_centre.x > 1.0 && far.x < 1e-20);
        assert_eq!(at_centre.y, 0.0);
    }

    #[test]
    fn adaptation_learns_a_constant_offset() {
        // With a constant "error" the weights move along phi, and sigma pulls them back.
        let mut n = Rbf::new(&RbfParams::default());
        let nu = V3::new(0.3, 0.0, 0.0);
        let before = n.eval(&nu);
        for _ in 0..1000 {
            n.eval(&nu);
            n.update(&V3::new(1.0, -1.0, 0.0), 0.001);
        }
        let after = n.eval(&nu);
        assert!(after.x > before.x && after.y < before.y && after.z == before.z);
    }
}
