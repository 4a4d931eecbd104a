//! The 3-DOF vessel model of eqs 1-4: M nu' = tau + tau_d - C(nu) nu - D(nu) nu, eta' = J(psi) nu.

use crate::params::VesselParams;
use crate::V3;

/// A vessel model with diagonal inertia, the Coriolis term of eq 3 and the damping of
/// the CyberShip II model.
#[derive(Debug, Clone, PartialEq)]
pub struct VesselModel {
    /// Diagonal of M.
    pub m: V3,
    /// Reciprocal of the diagonal of M.
    pub m_inv: V3,
    d11: [f64; 3],
    d22: [f64; 3],
    d33: [f64; 3],
}

impl VesselModel {
    /// Builds the model from its parameters.
    pub fn new(p: &VesselParams) -> Self {
        let m = V3::from(p.m);
        Self {
            m,
            m_inv: V3::new(1.0 / m.x, 1.0 / m.y, 1.0 / m.z),
            d11: p.d11,
            d22: p.d22,
            d33: p.d33,
        }
    }

    /// C(nu) nu = [-m22 v r, m11 u r, (m22 - m11) u v] (eq 3).
    #[inline]
    pub fn coriolis(&self, nu: &V3) -> V3 {
        let (u, v, r) = (nu.x, nu.y, nu.z);
        V3::new(
            -self.m.y * v * r,
            self.m.x * u * r,
            (self.m.y - self.m.x) * u * v,
        )
    }

    /// The diagonal damping coefficients [d11, d22, d33] at nu.
    #[inline]
    pub fn damping_coeffs(&self, nu: &V3) -> V3 {
        let (u, v, r) = (nu.x, nu.y, nu.z);
        V3::new(
            self.d11[0] + self.d11[1] * u.abs() + self.d11[2] * u * u,
            self.d22[0] + self.d22[1] * v.abs() + self.d22[2] * r.abs(),
            self.d33[0] + self.d33[1] * v.abs() + self.d33[2] * r.abs(),
        )
    }

    /// D(nu) x for an arbitrary vector x (the damping matrix evaluated at nu).
    #[inline]
    pub fn damping_times(&self, nu: &V3, x: &V3) -> V3 {
        self.damping_coeffs(nu).component_mul(x)
    }

    /// C(nu) x with the skew-symmetric Coriolis matrix of eq 3, for an arbitrary x.
    #[inline]
    pub fn coriolis_times(&self, nu: &V3, x: &V3) -> V3 {
        // C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]]
        let (u, v) = (nu.x, nu.y);
        V3::new(
            -self.m.y * v * x.z,
            self.m.x * u * x.z,
            self.m.y * v * x.x - self.m.x * u * x.y,
        )
    }

    /// nu' = M^-1 (tau + tau_d - C(nu) nu - D(nu) nu), eq 4.
    #[inline]
    pub fn accel(&self, nu: &V3, tau: &V3, tau_d: &V3) -> V3 {
        let rhs = tau + tau_d - self.coriolis(nu) - self.damping_times(nu, nu);
        rhs.component_mul(&self.m_inv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coriolis_matrix_matches_the_vector_form_and_does_no_work() {
        let m = VesselModel::new(&VesselParams::default());
        let nu = V3::new(0.7, -0.2, 0.4);
        assert!((m.coriolis_times(&nu, &nu) - m.coriolis(&nu)).norm() < 1e-12);
        // Skew symmetry: nu^T C(nu) nu = 0, so C does no work (used by the energy test).
        assert!(nu.dot(&m.coriolis(&nu)).abs() < 1e-12);
    }
}
