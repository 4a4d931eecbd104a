//! The formation controller of section 4.3: dynamic surface control with the first-order
//! filter of eq 25, the barrier-Lyapunov virtual control with the time-varying bounds of
//! eqs 53-56 (or eq 36 as printed), finite-time terms sig^alpha, the RBF network of eqs 17
//! and 45, and the control law of eq 46 using the disturbance observer's estimate.
//!
//! The barrier function and the finite-time terms are switches ([`Features`]), so the
//! paper's four scenarios are configurations of one code path.

use crate::math::{finite3, world_to_body, wrap_angle, SigPow};
use crate::params::{BlfForm, BoundParams, ControllerParams};
use crate::rbf::Rbf;
use crate::reference::PoseRef;
use crate::vessel::VesselModel;
use crate::V3;

/// Which parts of the design are active; the paper's scenarios 1-4 of section 5.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Features {
    /// Barrier Lyapunov function (scenarios 2 and 4).
    pub blf: bool,
    /// Finite-time terms c2 sig^alpha and c4 sig^alpha (scenarios 3 and 4).
    pub finite_time: bool,
}

impl Features {
    /// The features of scenario 1 (DSC), 2 (BLF), 3 (finite time) or 4 (both).
    pub fn scenario(s: u8) -> Option<Self> {
        match s {
            1 => Some(Self {
                blf: false,
                finite_time: false,
            }),
            2 => Some(Self {
                blf: true,
                finite_time: false,
            }),
            3 => Some(Self {
                blf: false,
                finite_time: true,
            }),
            4 => Some(Self {
                blf: true,
                finite_time: true,
            }),
            _ => None,
        }
    }
}

/// The time-varying bounds of eq 53 per error component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    hi0: V3,
    hi_inf: V3,
    lo0: V3,
    lo_inf: V3,
    rate: f64,
}

/// Bounds and their time derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundsAt {
    /// Lower bound (negative).
    pub lo: V3,
    /// Upper bound (positive).
    pub hi: V3,
    /// d lo / dt.
    pub dlo: V3,
    /// d hi / dt.
    pub dhi: V3,
}

impl Bounds {
    /// From the configuration.
    pub fn new(p: &BoundParams) -> Self {
        Self {
            hi0: V3::from(p.hi0),
            hi_inf: V3::from(p.hi_inf),
            lo0: V3::from(p.lo0),
            lo_inf: V3::from(p.lo_inf),
            rate: p.rate,
        }
    }

    /// beta(t) = beta_inf + (beta_0 - beta_inf) exp(-k t), eq 53.
    #[inline]
    pub fn at(&self, t: f64) -> BoundsAt {
        // Memoised: every vessel's controller evaluates it at the same t.
        let e = crate::math::exp_memo(-self.rate * t);
        BoundsAt {
            hi: self.hi_inf + (self.hi0 - self.hi_inf) * e,
            lo: self.lo_inf + (self.lo0 - self.lo_inf) * e,
            dhi: (self.hi0 - self.hi_inf) * (-self.rate * e),
            dlo: (self.lo0 - self.lo_inf) * (-self.rate * e),
        }
    }

    /// max_j |z_j| / beta_j with beta the bound on z_j's side (1 or more = violated).
    #[inline]
    pub fn ratio(b: &BoundsAt, z: &V3) -> f64 {
        let mut r = 0.0f64;
        for j in 0..3 {
            let beta = if z[j] >= 0.0 { b.hi[j] } else { -b.lo[j] };
            r = r.max(z[j].abs() / beta);
        }
        r
    }
}

/// What one controller step produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Command tau (eq 46), saturated to tau_max.
    pub tau: V3,
    /// Tracking error z_1 = eta - eta_d, heading wrapped.
    pub z: V3,
    /// Bounds at this step.
    pub bounds: BoundsAt,
    /// The desired pose.
    pub eta_d: V3,
    /// RBF weight norms per axis.
    pub theta_norm: V3,
    /// The computation produced a non-finite value; `tau` is the last safe command.
    pub numeric_error: bool,
}

/// One vessel's controller.
#[derive(Debug, Clone)]
pub struct Controller {
    p: ControllerParams,
    c1: V3,
    c2: V3,
    c3: V3,
    c4: V3,
    tau_max: V3,
    /// sig^alpha of the finite-time terms.
    sig: SigPow,
    features: Features,
    bounds: Bounds,
    model: VesselModel,
    rbf: Rbf,
    /// Filtered virtual control P_F of eq 25.
    pf: V3,
    started: bool,
    last_tau: V3,
    decay_h: f64,
    decay: f64,
    /// 1 / filter_tau (eq 25), for the filter's rate.
    inv_filter_tau: f64,
}

/// Largest |xi| the barrier terms are evaluated at, so a sampled error that reached the
/// bound gives a large finite push instead of a sign flip or infinity.
const XI_MAX: f64 = 0.999;

impl Controller {
    /// A controller with the given gains, features, bounds and nominal model.
    pub fn new(
        p: &ControllerParams,
        features: Features,
        bounds: &BoundParams,
        model: VesselModel,
    ) -> Self {
        Self {
            c1: V3::from(p.c1),
            c2: V3::from(p.c2),
            c3: V3::from(p.c3),
            c4: V3::from(p.c4),
            tau_max: V3::from(p.tau_max),
            sig: SigPow::new(p.alpha),
            features,
            bounds: Bounds::new(bounds),
            rbf: Rbf::new(&p.rbf),
            model,
            pf: V3::zeros(),
            started: false,
            last_tau: V3::zeros(),
            decay_h: f64::NAN,
            inv_filter_tau: 1.0 / p.filter_tau,
            decay: 0.0,
            p: p.clone(),
        }
    }

    /// The saturation of every command (eq 46), per axis.
    pub fn tau_max(&self) -> V3 {
        self.tau_max
    }

    /// The state a resumed controller needs: P_F, whether it started, the last safe command
    /// and the RBF weights.
    pub fn state(&self) -> (V3, bool, V3, &[V3]) {
        (self.pf, self.started, self.last_tau, self.rbf.weights())
    }

    /// Restores what [`Controller::state`] returned.
    pub fn restore(&mut self, pf: V3, started: bool, last_tau: V3, weights: &[[f64; 3]]) {
        self.pf = pf;
        self.started = started;
        self.last_tau = last_tau;
        self.rbf.set_weights(weights);
    }

    /// The virtual world-frame velocity w (so that P = J^T w) and the barrier gradient
    /// dV1/dz for error z, bounds b, reference velocity deta_d, without the finite-time
    /// term; and that term's arguments and gains: with it, w_j = w_j - gain_j sig^a(arg_j).
    #[inline]
    fn virtual_velocity(&self, z: &V3, b: &BoundsAt, deta_d: &V3) -> (V3, V3, V3, V3) {
        let mut w = *deta_d;
        let mut grad = V3::zeros();
        // The finite-time term of component j is -gain[j] sig^a(arg[j]).
        let mut arg = V3::zeros();
        let mut gain = V3::zeros();
        // One loop per form (the form is fixed per run), each straight-line code over the
        // three components that LLVM can run side by side.
        if !self.features.blf {
            // Quadratic Lyapunov function 1/2 z^2.
            for j in 0..3 {
                let zj = z[j];
                w[j] += -self.c1[j] * zj;
                (arg[j], gain[j]) = (zj, self.c2[j]);
                grad[j] = zj;
            }
            return (w, grad, arg, gain);
        }
        // The bound on z_j's side and its rate.
        let side = |j: usize| {
            if z[j] >= 0.0 {
                (b.hi[j], b.dhi[j])
            } else {
                (-b.lo[j], -b.dlo[j])
            }
        };
        match self.p.blf_form {
            BlfForm::Transformed => {
                // xi = z / beta (eq 55), V1 = 1/2 log 1/(1 - xi^2) (eq 56).
                // w makes xi' = -c1 xi - c2 sig^a(xi): it carries the beta'/beta term.
                for j in 0..3 {
                    let (beta, dbeta) = side(j);
                    let xi = (z[j] / beta).clamp(-XI_MAX, XI_MAX);
                    w[j] += dbeta * xi - self.c1[j] * beta * xi;
                    (arg[j], gain[j]) = (xi, self.c2[j] * beta);
                    grad[j] = xi / (beta * (1.0 - xi * xi));
                }
            }
            BlfForm::Literal => {
                // Eq 36 as printed, per component, with V1 = 1/2 log b^2/(b^2 - z^2).
                for j in 0..3 {
                    let (beta, _) = side(j);
                    let zc = z[j].clamp(-XI_MAX * beta, XI_MAX * beta);
                    let room = beta * beta - zc * zc;
                    w[j] += -self.c1[j] * zc * room;
                    (arg[j], gain[j]) = (zc, self.c2[j]);
                    grad[j] = zc / room;
                }
            }
        }
        (w, grad, arg, gain)
    }

    /// One control step at time t: measured pose `eta` (heading unwrapped), HGO estimate
    /// `nu_hat`, disturbance estimate `tau_d_hat`, desired pose `r`; `h` the time since the previous step (the nominal
    /// step, or longer after a late cycle; 0 repeats the step without advancing the states).
    ///
    /// Always inlined (its one caller is the controller role): the output then goes to the
    /// role's block from registers, without a round trip through a returned struct.
    #[inline(always)]
    pub fn step(
        &mut self,
        t: f64,
        eta: &V3,
        nu_hat: &V3,
        tau_d_hat: &V3,
        r: &PoseRef,
        h: f64,
    ) -> ControlOutput {
        let mut z = eta - r.eta;
        z.z = wrap_angle(z.z);
        let b = self.bounds.at(t);
        let (sn, cs) = crate::math::sin_cos(eta.z);
        let (mut w, grad, arg, gain) = self.virtual_velocity(&z, &b, &r.deta);
        let ft = self.features.finite_time;
        if !self.started {
            // P_F(0) = P(0) (eq 25): the first step needs P, and so sig^alpha(arg), before z2.
            let mut w0 = w;
            if ft {
                w0 -= gain.component_mul(&self.sig.sig3(&arg));
            }
            self.pf = world_to_body(sn, cs, &w0);
            self.started = true;
        }
        // z2 (eq 24) and the finite-time terms of eqs 36 and 46: the six sig^alpha
        // together ([`SigPow`]).
        let z2 = nu_hat - self.pf;
        let sig_z2 = if ft {
            let s = self.sig.lanes([arg.x, arg.y, arg.z, z2.x, z2.y, z2.z]);
            for j in 0..3 {
                w[j] -= gain[j] * s[j];
            }
            V3::new(s[3], s[4], s[5])
        } else {
            V3::zeros()
        };
        // Virtual control P = J^-1 w (eq 36) and the DSC filter (eq 25).
        let p = world_to_body(sn, cs, &w);
        let dpf = (p - self.pf) * self.inv_filter_tau;
        // Exact discretisation of eq 25 over h (stable for any h, e.g. a late cycle).
        // (recomputed only when h really changes: logical steps differ from h by rounding)
        if (h - self.decay_h).abs() > 1e-9 * h || self.decay_h.is_nan() {
            self.decay_h = h;
            self.decay = (-h / self.p.filter_tau).exp();
        }
        // f_hat (eq 17) and the network's next weights (eq 45), committed below.
        let f_hat = self.rbf.eval_step(nu_hat, &z2, h);
        // Eq 46: the coupling J^T dV1/dz cancels the cross term of step 1.
        let couple = world_to_body(sn, cs, &grad) * self.p.coupling_gain;
        let mut tau = -self.c3.component_mul(&z2)
            - if ft {
                self.c4.component_mul(&sig_z2)
            } else {
                V3::zeros()
            }
            - f_hat
            - couple
            - tau_d_hat;
        if self.p.model_feedforward {
            let m = &self.model;
            tau += m.m.component_mul(&dpf)
                + m.coriolis_times(nu_hat, &self.pf)
                + m.damping_times(nu_hat, &self.pf);
        }
        for j in 0..3 {
            tau[j] = tau[j].clamp(-self.tau_max[j], self.tau_max[j]);
        }
        let numeric_error = !(finite3(&tau) && finite3(&dpf));
        if numeric_error {
            tau = self.last_tau;
        } else {
            // Advance the filter and the network (eq 45) only with finite values.
            self.pf = p + (self.pf - p) * self.decay;
            self.rbf.commit();
            self.last_tau = tau;
        }
        ControlOutput {
            tau,
            z,
            bounds: b,
            eta_d: r.eta,
            theta_norm: self.rbf.weight_norms(),
            numeric_error,
        }
    }
}
