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
    /// Intervals longer than this (s) are gaps; infinite when the policy is off.
    gap_s: f64,
    p: RecoveryParams,
    /// Gaps found so far.
    gaps: u64,
}

impl GapPolicy {
    /// The policy of `p` for a task of nominal step `h`.
    pub fn new(p: &RecoveryParams, h: f64) -> Self {
        Self {
            gap_s: if p.enabled {
                p.gap_steps as f64 * h
            } else {
                f64::INFINITY
            },
            p: p.clone(),
            gaps: 0,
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

    /// The disturbance observer after a gap, given the velocity estimate now: with
    /// `observer_reinit`, it skips the gap ([`Tsmdo::skip_gap`]) and returns the
    /// sub-steps of one nominal step `h` for the step that follows; else the sub-steps
    /// of `dt` (integrated across, as without a policy).
    pub fn observer(&self, obs: &mut Tsmdo, nu_hat: &V3, dt: f64, h: f64) -> (u32, f64) {
        if self.p.observer_reinit {
            obs.skip_gap(nu_hat);
            (1, h)
        } else {
            crate::math::substeps(dt, h)
        }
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
}
