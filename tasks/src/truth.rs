//! Model uncertainty: the true vessel the plant integrates (`[plant]`) against the nominal
//! one (`[vessel]`) that the controllers and observers are given, and the ablation
//! switches (`[ablation]`) that take the RBF term (eqs 17, 45) or the disturbance
//! observer's estimate (eq 46) out of the control law.
//!
//! The paper's eq 4 model has one M, C(nu) and D(nu); its design claims that the RBF
//! network learns what the model lacks and that the observer absorbs the rest. With the
//! plant built from the very parameters the observer is given, there is nothing to learn:
//! `[plant]` makes the difference explicit.

use serde::{Deserialize, Serialize};

use crate::params::{ControllerParams, VesselParams};

/// The true vessel as scale factors on the nominal `[vessel]`: a factor 1.3 on mass makes
/// every vessel 30 % heavier than the model the controller and the observer are given.
/// The default (every factor 1, no per-vessel entry) is the nominal vessel itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Factor on the nominal inertia [m11, m22, m33] (and so on the Coriolis terms of
    /// eq 3, built from m11 and m22), for every vessel without its own entry.
    pub mass_scale: f64,
    /// Factor on every nominal damping coefficient (d11, d22 and d33, linear and
    /// nonlinear terms), for every vessel without its own entry.
    pub damping_scale: f64,
    /// Per-vessel true models; a vessel listed here takes its factors from its entry.
    pub vessels: Vec<PlantVessel>,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            damping_scale: 1.0,
            vessels: Vec::new(),
        }
    }
}

/// One vessel's true model, as factors on the nominal one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantVessel {
    /// The vessel's index in `[[vessels]]` (0-based).
    pub index: usize,
    /// Factor on its nominal inertia (default: the fleet's `mass_scale`).
    #[serde(default)]
    pub mass_scale: Option<f64>,
    /// Factor on its nominal damping (default: the fleet's `damping_scale`).
    #[serde(default)]
    pub damping_scale: Option<f64>,
}

impl PlantParams {
    /// Every vessel is the nominal one (the default: nothing to serialise).
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }

    /// The same factors on mass and damping for the whole fleet.
    pub fn uniform(scale: f64) -> Self {
        Self {
            mass_scale: scale,
            damping_scale: scale,
            vessels: Vec::new(),
        }
    }

    /// The (mass, damping) factors of vessel `i`.
    pub fn scales(&self, i: usize) -> (f64, f64) {
        // The last entry naming a vessel wins (validation refuses duplicates anyway).
        match self.vessels.iter().rev().find(|v| v.index == i) {
            Some(v) => (
                v.mass_scale.unwrap_or(self.mass_scale),
                v.damping_scale.unwrap_or(self.damping_scale),
            ),
            None => (self.mass_scale, self.damping_scale),
        }
    }

    /// The true parameters of vessel `i`. With factors 1 they are the nominal ones,
    /// bit for bit (x * 1.0 == x), so default runs are unchanged.
    pub fn true_vessel(&self, nominal: &VesselParams, i: usize) -> VesselParams {
        let (ms, ds) = self.scales(i);
        let sc = |a: [f64; 3], s: f64| a.map(|x| x * s);
        VesselParams {
            m: sc(nominal.m, ms),
            d11: sc(nominal.d11, ds),
            d22: sc(nominal.d22, ds),
            d33: sc(nominal.d33, ds),
        }
    }
}

/// Ablation switches of the control law (eq 46), for the model-uncertainty study: each
/// part of the design on by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ablation {
    /// The RBF term f_hat of eqs 17 and 45. Off: its learning rate and prior are zero, so
    /// its weights stay 0 and f_hat = 0.
    pub rbf: bool,
    /// The disturbance observer's estimate in eq 46. Off: the controller uses 0 for
    /// tau_d_hat (the observer still runs and its estimate is still recorded).
    pub disturbance_observer: bool,
}

impl Default for Ablation {
    fn default() -> Self {
        Self {
            rbf: true,
            disturbance_observer: true,
        }
    }
}

impl Ablation {
    /// Every part on (the default: nothing to serialise).
    pub fn is_full(&self) -> bool {
        *self == Self::default()
    }

    /// The controller's parameters under this ablation: with the RBF term off, a zero
    /// learning rate and prior.
    pub fn controller(&self, p: &ControllerParams) -> ControllerParams {
        let mut p = p.clone();
        if !self.rbf {
            p.rbf.gamma = [0.0; 3];
            p.rbf.theta0 = [0.0; 3];
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factors_scale_the_nominal_vessel_and_one_leaves_it_bit_identical() {
        let nom = VesselParams::default();
        assert_eq!(PlantParams::default().true_vessel(&nom, 3), nom);
        let p = PlantParams {
            mass_scale: 1.3,
            damping_scale: 0.5,
            vessels: vec![PlantVessel {
                index: 1,
                mass_scale: Some(2.0),
                damping_scale: None,
            }],
        };
        let v0 = p.true_vessel(&nom, 0);
        assert_eq!(v0.m[1], nom.m[1] * 1.3);
        assert_eq!(v0.d22[1], nom.d22[1] * 0.5);
        let v1 = p.true_vessel(&nom, 1);
        assert_eq!(v1.m[2], nom.m[2] * 2.0);
        assert_eq!(v1.d33[0], nom.d33[0] * 0.5);
    }

    #[test]
    fn the_rbf_ablation_zeroes_the_learning_rate_and_prior_only() {
        let p = ControllerParams::default();
        assert_eq!(Ablation::default().controller(&p), p);
        let off = Ablation {
            rbf: false,
            disturbance_observer: true,
        }
        .controller(&p);
        assert_eq!((off.rbf.gamma, off.rbf.theta0), ([0.0; 3], [0.0; 3]));
        assert_eq!((off.c3, off.rbf.centres_u), (p.c3, p.rbf.centres_u));
    }
}
