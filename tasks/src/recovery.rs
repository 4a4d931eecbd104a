//! Recovery after a gap: a task that finds the interval since its previous input longer
//! than `recovery.gap_steps` control steps (a stalled machine, a frozen process) applies
//! the configured policy ([`crate::params::RecoveryParams`]) instead of integrating
//! across an interval it did not observe.
//!
//! The test reads only the blocks' times (logical time in the in-process and lockstep
//! executors, the plant's time in real time), never a clock: every executor that feeds a
//! task the same inputs takes the same decisions, and at logical time, where every
//! interval is one step, no gap is ever found.

use crate::params::RecoveryParams;
use crate::tsmdo::Tsmdo;
use crate::V3;

/// The gap test and the policy of one task.
#[derive(Debug, Clone, PartialEq)]
pub struct GapPolicy {
    /// Intervals longer than this (s) are gaps (`gap_steps` + 1/2 steps); infinite when
    /// the policy is off.
    gap_s: f64,
    p: RecoveryParams,
    /// Gaps found so far.
    gaps: u64,
    /// Observer: the input time (s) up to which the estimate holds after a gap.
    hold_until: f64,
    /// The hold's length in input time (s): `observer_hold_cycles` nominal steps.
    hold_s: f64,
}

impl GapPolicy {
    /// The policy of `p` for a task of nominal step `h`.
    pub fn new(p: &RecoveryParams, h: f64) -> Self {
        Self {
            // Half a step more, so that the rounding of logical times (t_(k+1) - t_k is h
            // to within ulps) never makes a gap.
            gap_s: if p.enabled {
                (p.gap_steps as f64 + 0.5) * h
            } else {
                f64::INFINITY
            },
            p: p.clone(),
            gaps: 0,
            hold_until: f64::NEG_INFINITY,
            hold_s: p.observer_hold_cycles as f64 * h,
        }
    }

    /// Whether an interval `dt` since the previous input is a gap (counted).
    #[inline]
    pub fn gap(&mut self, dt: f64) -> bool {
        let g = dt > self.gap_s;
        self.gaps += g as u64;
        g
    }

    /// Gaps found so far.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// One step of the disturbance observer at input time `t`, over `dt` since its
    /// previous input (nominal step `h`), `nu` the velocity estimate and `applied` the
    /// plant's command. Without a gap (or without `observer_reinit`) it is
    /// [`Tsmdo::step_substeps`] over `dt`. After a gap the observer skips it
    /// ([`Tsmdo::skip_gap`]) and keeps skipping for `observer_hold_cycles` nominal steps of
    /// input time (not of its own cycles: after a stall the plant's time runs ahead of the
    /// observer's releases while the graph catches up): the estimate holds its value from
    /// before the gap while the HGO re-converges; then it integrates again from that Xi.
    /// With no hold, the step after the skip is one nominal step.
    #[allow(clippy::too_many_arguments)]
    pub fn observer_step(
        &mut self,
        t: f64,
        obs: &mut Tsmdo,
        model: &crate::vessel::VesselModel,
        nu: &V3,
        applied: &V3,
        dt: f64,
        h: f64,
    ) -> V3 {
        let gap = self.gap(dt) && self.p.observer_reinit;
        if gap {
            obs.skip_gap(nu);
            self.hold_until = t + self.hold_s;
            if self.hold_s <= 0.0 {
                return obs.step(model, nu, applied, h);
            }
        } else if t < self.hold_until {
            obs.skip_gap(nu);
        } else {
            let (n, hs) = crate::math::substeps(dt, h);
            return obs.step_substeps(model, nu, applied, n, hs);
        }
        obs.state().2
    }

    /// The controller after a gap: with `controller_restart`, the filter restart, the
    /// nominal RBF step and the ramp ([`crate::controller::Controller::recover`]).
    pub fn controller(&self, ctrl: &mut crate::controller::Controller, h: f64) {
        if self.p.controller_restart {
            ctrl.recover(h, self.p.ramp_cycles, V3::from(self.p.ramp_rate));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_enabled_policy_finds_gaps_and_only_beyond_the_threshold() {
        let h = 0.001;
        let mut off = GapPolicy::new(&RecoveryParams::default(), h);
        assert!(!off.gap(10.0));
        let on = RecoveryParams {
            enabled: true,
            gap_steps: 20,
            ..Default::default()
        };
        let mut p = GapPolicy::new(&on, h);
        // One step, a late cycle of a few steps, the threshold itself: no gap.
        for dt in [h, 3.0 * h, 20.0 * h] {
            assert!(!p.gap(dt), "{dt}");
        }
        assert!(p.gap(0.3));
        assert_eq!((off.gaps(), p.gaps()), (0, 1));
    }

    #[test]
    fn after_a_gap_the_observer_holds_its_estimate_then_integrates_again() {
        use crate::params::{ObserverParams, VesselParams};
        let model = crate::vessel::VesselModel::new(&VesselParams::default());
        let h = 0.001;
        let on = RecoveryParams {
            enabled: true,
            observer_hold_cycles: 4,
            ..Default::default()
        };
        let mut p = GapPolicy::new(&on, h);
        let mut obs = Tsmdo::new(&ObserverParams::default());
        let mut t = 0.0;
        // Converge on a constant push (no disturbance: the estimate moves, then settles).
        let tau = V3::new(2.0, 0.0, 0.0);
        let mut nu = V3::new(0.5, 0.0, 0.0);
        for _ in 0..200 {
            t += h;
            p.observer_step(t, &mut obs, &model, &nu, &tau, h, h);
            nu.x += 0.001;
        }
        let (phi, prev_nu, before, _) = obs.state();
        let xi_before = prev_nu - phi;
        // A gap of 0.3 s and a velocity that jumped: the estimate holds for the gap's
        // step and the steps within four steps of input time after it, whatever the
        // velocity does.
        for k in 0..4 {
            nu.y += 0.2;
            let dt = if k == 0 { 0.3 } else { h };
            t += dt;
            assert_eq!(
                p.observer_step(t, &mut obs, &model, &nu, &tau, dt, h),
                before
            );
        }
        // Xi is the one from before the gap (Phi followed the velocity).
        let (phi, prev_nu, _, _) = obs.state();
        assert!(((prev_nu - phi) - xi_before).norm() < 1e-12);
        // Then it integrates again: the plain observer step from that state.
        let mut plain = obs.clone();
        let want = plain.step(&model, &nu, &tau, h);
        t += h * 1.01;
        let after = p.observer_step(t, &mut obs, &model, &nu, &tau, h, h);
        assert_eq!(after, want);
        assert_ne!(after, before);
    }
}
