//! The formation controller of section 4.3: dynamic surface control with the first-order
//! filter of eq 25, the barrier-Lyapunov virtual control with the time-varying bounds of
//! eqs 53-56 (or eq 36 as printed), finite-time terms sig^alpha, the RBF network of eqs 17
//! and 45, and the control law of eq 46 using the disturbance observer's estimate.
//!
//! The barrier function and the finite-time terms are switches ([`Features`]), so the
//! paper's four scenarios are configurations of one code path.

use crate::math::{finite3, world_to_body, wrap_angle, SigPow};
use crate::params::{AntiWindup, BlfForm, BoundParams, ControllerParams};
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
    /// Anti-windup while a command is limited ([`AntiWindup`]).
    anti_windup: AntiWindup,
    /// Rate limit per axis (N/s, N m/s; 0 = none).
    rate_limit: V3,
    /// Any axis has a rate limit.
    rate_limited: bool,
    /// Recovery after a gap ([`Controller::recover`]): the step of the next RBF update,
    /// the cycles left of the ramp, its rate and its longest step.
    next_adapt_h: Option<f64>,
    ramp_left: u32,
    ramp_rate: V3,
    ramp_h: f64,
}

impl Controller {
    /// The commit of a step under anti-windup: `pf` the filter's next state, `excess` the
    /// computed command minus the applied one (non-zero on a limited axis, its sign the
    /// side of the limit). On a limited axis the RBF weights and P_F_j hold (freeze), or
    /// hold only when their step would drive the command further that way (conditional):
    /// the network's step moves f_hat_j with z2_j and the command (eq 46, -f_hat) against
    /// it; the filter's step raises the command with P_F_j (through -c3 z2).
    fn commit_anti_windup(&mut self, pf: &V3, z2: &V3, excess: &V3) {
        let conditional = self.anti_windup == AntiWindup::Conditional;
        let mut hold_w = [false; 3];
        for j in 0..3 {
            // (an infinite computed command is limited too; a NaN one never gets here:
            // its step is refused as a numeric error)
            if excess[j] != 0.0 && !excess[j].is_nan() {
                let deeper_f = (pf[j] - self.pf[j]) * excess[j] > 0.0;
                let deeper_w = z2[j] * excess[j] < 0.0;
                if conditional && !deeper_f {
                    self.pf[j] = pf[j];
                }
                hold_w[j] = !conditional || deeper_w;
            } else {
                self.pf[j] = pf[j];
            }
        }
        self.rbf.commit_holding(hold_w);
    }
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
            anti_windup: p.saturation.anti_windup,
            rate_limit: V3::from(p.saturation.rate_limit),
            rate_limited: p.saturation.rate_limit.iter().any(|&r| r > 0.0),
            next_adapt_h: None,
            ramp_left: 0,
            ramp_rate: V3::zeros(),
            ramp_h: 0.0,
            p: p.clone(),
        }
    }

    /// Recovery after a gap in the controller's inputs (its task detected an interval
    /// longer than the configured gap from the blocks' times): the DSC filter restarts at
    /// the next step (P_F = P, as eq 25 at t = 0, instead of decaying across the gap), the
    /// next RBF step of eq 45 is taken over `h` (the nominal step) instead of the gap, and
    /// for `ramp_cycles` steps each command moves by at most `ramp_rate` per second (steps
    /// counted at most `h` long).
    pub fn recover(&mut self, h: f64, ramp_cycles: u32, ramp_rate: V3) {
        self.started = false;
        self.next_adapt_h = Some(h);
        self.ramp_left = ramp_cycles;
        self.ramp_rate = ramp_rate;
        self.ramp_h = h;
    }

    /// The rate limits of this step of length `h`: each command within `last_tau` +- the
    /// allowed change (the configured limit, and the ramp after a gap).
    #[inline]
    fn limit_rate(&mut self, tau: &mut V3, h: f64) {
        let ramp = self.ramp_left > 0;
        if ramp {
            self.ramp_left -= 1;
        }
        for j in 0..3 {
            let mut d = if self.rate_limit[j] > 0.0 {
                self.rate_limit[j] * h
            } else {
                f64::INFINITY
            };
            if ramp && self.ramp_rate[j] > 0.0 {
                d = d.min(self.ramp_rate[j] * h.min(self.ramp_h));
            }
            // (a NaN allowance limits nothing; `clamp` needs ordered finite-or-infinite ends)
            if (0.0..f64::INFINITY).contains(&d) {
                tau[j] = tau[j].clamp(self.last_tau[j] - d, self.last_tau[j] + d);
            }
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
        let h_adapt = self.next_adapt_h.take().unwrap_or(h);
        let f_hat = self.rbf.eval_step(nu_hat, &z2, h_adapt);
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
        let unlimited = tau;
        for j in 0..3 {
            tau[j] = tau[j].clamp(-self.tau_max[j], self.tau_max[j]);
        }
        if self.rate_limited || self.ramp_left > 0 {
            self.limit_rate(&mut tau, h);
        }
        let numeric_error = !(finite3(&tau) && finite3(&dpf));
        if numeric_error {
            tau = self.last_tau;
        } else {
            // Advance the filter and the network (eq 45) only with finite values.
            let pf = p + (self.pf - p) * self.decay;
            if self.anti_windup == AntiWindup::Off {
                self.pf = pf;
                self.rbf.commit();
            } else {
                self.commit_anti_windup(&pf, &z2, &(unlimited - tau));
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{SaturationParams, VesselParams};

    /// A controller of scenario 4 with small limits, so that an error of 0.5 m saturates.
    fn controller(saturation: SaturationParams) -> Controller {
        let p = ControllerParams {
            tau_max: [5.0, 5.0, 1.0],
            saturation,
            ..Default::default()
        };
        Controller::new(
            &p,
            Features::scenario(4).unwrap(),
            &BoundParams::default(),
            VesselModel::new(&VesselParams::default()),
        )
    }

    /// `n` steps from rest 0.5 m behind and beside a reference moving at 1 m/s; the
    /// commands, and the weights' per-axis norms after each step.
    fn run(c: &mut Controller, n: usize) -> Vec<(V3, V3)> {
        let h = 0.001;
        (0..n)
            .map(|k| {
                let t = k as f64 * h;
                let r = PoseRef {
                    eta: V3::new(t, 0.0, 0.0),
                    deta: V3::new(1.0, 0.0, 0.0),
                    ddeta: V3::zeros(),
                };
                let eta = V3::new(-0.5, 0.5, 0.2);
                let nu = V3::new(0.1 * (k as f64).sin(), 0.0, 0.0);
                let o = c.step(t, &eta, &nu, &V3::zeros(), &r, h);
                (o.tau, o.theta_norm)
            })
            .collect()
    }

    #[test]
    fn freeze_holds_the_weights_of_a_saturated_axis_and_off_does_not() {
        let off = run(&mut controller(SaturationParams::default()), 50);
        let frozen = run(
            &mut controller(SaturationParams {
                anti_windup: AntiWindup::Freeze,
                ..Default::default()
            }),
            50,
        );
        let tau_max = [5.0, 5.0, 1.0];
        // The same first command (nothing differs before the first commit).
        assert_eq!(off[0].0, frozen[0].0);
        let mut held = 0;
        for k in 1..50 {
            for (j, &max) in tau_max.iter().enumerate() {
                if frozen[k].0[j].abs() >= max && frozen[k - 1].0[j].abs() >= max {
                    // Saturated on both steps: the norm after step k - 1 is the one that
                    // step k saw, and the frozen network did not move it.
                    assert_eq!(frozen[k].1[j], frozen[k - 1].1[j], "step {k} axis {j}");
                    held += 1;
                }
            }
        }
        assert!(held > 50, "the test saturated only {held} axis-steps");
        // Without anti-windup the weights grow while saturated.
        assert!(off[49].1.norm() > frozen[49].1.norm());
    }

    #[test]
    fn conditional_integration_holds_no_more_than_freeze() {
        let frozen = run(
            &mut controller(SaturationParams {
                anti_windup: AntiWindup::Freeze,
                ..Default::default()
            }),
            200,
        );
        let cond = run(
            &mut controller(SaturationParams {
                anti_windup: AntiWindup::Conditional,
                ..Default::default()
            }),
            200,
        );
        let off = run(&mut controller(SaturationParams::default()), 200);
        let n = |v: &[(V3, V3)]| v[199].1.norm();
        assert!(n(&frozen) <= n(&cond) && n(&cond) <= n(&off));
    }

    #[test]
    fn the_rate_limit_bounds_every_change_of_the_command() {
        let rate = [1000.0, 2000.0, 0.0];
        let mut c = controller(SaturationParams {
            rate_limit: rate,
            ..Default::default()
        });
        let out = run(&mut c, 100);
        let mut prev = V3::zeros();
        let mut limited = false;
        for (tau, _) in &out {
            for j in 0..2 {
                let d = (tau[j] - prev[j]).abs();
                assert!(d <= rate[j] * 0.001 * (1.0 + 1e-12), "{d}");
                limited |= d >= rate[j] * 0.001 * (1.0 - 1e-12);
            }
            prev = *tau;
        }
        assert!(limited);
        // Axis 2 has no limit: its first command jumps to the saturation at once.
        assert_eq!(out[0].0.z.abs(), 1.0);
    }

    #[test]
    fn recovery_restarts_the_filter_and_ramps_the_commands() {
        let mut c = controller(SaturationParams::default());
        run(&mut c, 20);
        let before = c.state().0;
        let last = c.last_tau;
        c.recover(0.001, 5, V3::new(100.0, 100.0, 10.0));
        // The first step after a gap of 0.3 s moves each command by at most
        // ramp_rate * h, and P_F starts over from the virtual control.
        let r = PoseRef {
            eta: V3::new(0.32, 0.0, 0.0),
            deta: V3::new(1.0, 0.0, 0.0),
            ddeta: V3::zeros(),
        };
        let o = c.step(
            0.32,
            &V3::new(-0.5, 0.5, 0.2),
            &V3::zeros(),
            &V3::zeros(),
            &r,
            0.3,
        );
        for j in 0..3 {
            let lim = [0.1, 0.1, 0.01][j];
            assert!((o.tau[j] - last[j]).abs() <= lim * (1.0 + 1e-12));
        }
        assert_ne!(c.state().0, before);
        assert_eq!(c.ramp_left, 4);
    }
}
