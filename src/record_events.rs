//! What the recorder adds for issue 15 (docs/paper-interpretation.md 11a): the events
//! (disturbance steps from the configuration, stalls of the plant's time, the plant's
//! fail-safe episodes per vessel), the true error of every sample (the true pose against
//! the desired one: `true_constraint_ratio`), the DO band widened by
//! `metrics.do_band_relative`, and t_ix per axis with the lemma's assumption K2 >= Sigma.

use flotilla_ipc_types::{PlantBlock, PlantVessel, FLAG_FAILSAFE};
use flotilla_tasks::controller::{Bounds, BoundsAt};
use flotilla_tasks::convergence::{EventKind, Uvr};
use flotilla_tasks::disturbance::Disturbance;
use flotilla_tasks::metrics::{Accumulator, ControlMetrics};
use flotilla_tasks::params::MetricParams;
use flotilla_tasks::reference::Leader;
use flotilla_tasks::tsmdo::{finite_time_bound_axes, k2_over_sigma};
use flotilla_tasks::vessel::VesselModel;
use flotilla_tasks::V3;

use crate::config::Config;

/// `[metrics]` with the DO band widened to `do_band_relative` times the disturbance bound
/// of each axis (band_j = max(do_band_j, do_band_relative Sigma_j)).
pub fn resolved_metrics(cfg: &Config) -> MetricParams {
    let mut m = cfg.metrics.clone();
    if m.do_band_relative > 0.0 {
        let sigma = Disturbance::new(&cfg.disturbance).bound();
        for j in 0..3 {
            m.do_band[j] = m.do_band[j].max(m.do_band_relative * sigma[j]);
        }
    }
    m
}

/// The recorder's event detection and true-error state.
pub struct Events {
    /// Switching times of the disturbance's steps after t = 0, sorted, distinct.
    steps: Vec<f64>,
    next_step: usize,
    stall_s: f64,
    last_t: Option<f64>,
    /// Per vessel: since when the fail-safe is on.
    failsafe_since: Vec<Option<f64>>,
    leader: Leader,
    bounds: Bounds,
    offsets: Vec<[f64; 2]>,
    /// The bounds at the current step's time.
    now: Option<(f64, BoundsAt)>,
    /// Real time: the plant's current late run (time of its first late block, the
    /// longest lateness), while its blocks come more than `stall_s` after their release.
    late: Option<(f64, f64)>,
}

impl Events {
    /// The state for a configuration.
    pub fn new(cfg: &Config) -> Self {
        let d = Disturbance::new(&cfg.disturbance);
        let mut steps: Vec<f64> = d.step_times().into_iter().filter(|&t| t > 0.0).collect();
        steps.sort_by(f64::total_cmp);
        steps.dedup();
        Self {
            steps,
            next_step: 0,
            // A gap of one step is no stall.
            stall_s: cfg.metrics.stall_s.max(1.5 * cfg.step),
            last_t: None,
            failsafe_since: vec![None; cfg.vessels.len()],
            leader: Leader::new(&cfg.reference),
            bounds: Bounds::new(&cfg.bounds),
            offsets: cfg.vessels.iter().map(|v| v.offset).collect(),
            now: None,
            late: None,
        }
    }

    /// Before the samples of the step at `t`: notes the steps that have switched by `t`,
    /// a stall (the plant's time jumped), and each vessel's fail-safe episode that began
    /// or ended.
    #[inline]
    pub fn before_step(&mut self, t: f64, plant: &PlantBlock, accs: &mut [Accumulator]) {
        while self.next_step < self.steps.len() && t >= self.steps[self.next_step] {
            let s = self.steps[self.next_step];
            accs.iter_mut()
                .for_each(|a| a.event(EventKind::DisturbanceStep, s, s));
            self.next_step += 1;
        }
        if let Some(t0) = self.last_t {
            if t - t0 > self.stall_s {
                accs.iter_mut()
                    .for_each(|a| a.event(EventKind::Stall, t0, t));
            }
        }
        self.last_t = Some(t);
        for (i, a) in accs.iter_mut().enumerate() {
            let on = plant.vessel_flags[i] & FLAG_FAILSAFE != 0;
            match (on, self.failsafe_since[i]) {
                (true, None) => self.failsafe_since[i] = Some(t),
                (false, Some(t0)) => {
                    a.event(EventKind::Failsafe, t0, t);
                    self.failsafe_since[i] = None;
                }
                _ => {}
            }
        }
        self.now = Some((t, self.bounds.at(t)));
    }

    /// Real time: the plant's block of time `t` was published `late_s` after its release.
    /// A run of blocks later than `metrics.stall_s` is a stall (a frozen machine: the plant
    /// catches up release by release, so its time has no gap), noted when the plant is
    /// back on time as [first late block, that + the longest lateness].
    pub fn lateness(&mut self, t: f64, late_s: f64, accs: &mut [Accumulator]) {
        if late_s > self.stall_s {
            let run = self.late.get_or_insert((t, late_s));
            run.1 = run.1.max(late_s);
        } else if let Some((t0, worst)) = self.late.take() {
            accs.iter_mut()
                .for_each(|a| a.event(EventKind::Stall, t0, t0 + worst));
        }
    }

    /// Adds vessel `i`'s true error at the current step (the controller's arithmetic on
    /// the true pose: without noise and at logical time it is the recorded z, bit for bit).
    #[inline]
    pub fn push_true(&mut self, i: usize, p: &PlantVessel, acc: &mut Accumulator) {
        let Some((t, b)) = self.now.as_ref() else {
            return;
        };
        let d = self.leader.desired(*t, &self.offsets[i]);
        let mut z = V3::from(p.eta) - d.eta;
        z.z = flotilla_tasks::math::wrap_angle(z.z);
        acc.push_true(&z, b);
    }

    /// At the end of the run: a fail-safe episode still open ends at the last sample.
    pub fn close(&mut self, accs: &mut [Accumulator]) {
        if let Some((t0, worst)) = self.late.take() {
            accs.iter_mut()
                .for_each(|a| a.event(EventKind::Stall, t0, t0 + worst));
        }
        let Some(t) = self.last_t else { return };
        for (i, a) in accs.iter_mut().enumerate() {
            if let Some(t0) = self.failsafe_since[i].take() {
                a.event(EventKind::Failsafe, t0, t);
            }
        }
    }

    /// A vessel's metrics with t_ix per axis and K2 / Sigma (from the initial estimation
    /// error carried by the linear gain, as the scalar t_ix: docs §10).
    pub fn finish(
        &self,
        mut m: ControlMetrics,
        cfg: &Config,
        model: &VesselModel,
    ) -> ControlMetrics {
        let d = Disturbance::new(&cfg.disturbance);
        let k1 = V3::from(cfg.observer.k1);
        let xi0 = (-d.at(0.0)).component_div(&k1);
        m.convergence.t_ix_axis_s = Uvr::new(finite_time_bound_axes(&cfg.observer, model, &xi0));
        m.convergence.t_ix_k2_over_sigma = Uvr::new(k2_over_sigma(&cfg.observer, &d.bound()));
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flotilla_tasks::convergence::ConvergenceEvent;

    fn kinds(accs: &[Accumulator]) -> Vec<Vec<ConvergenceEvent>> {
        accs.iter()
            .map(|a| a.finish(None).convergence.events)
            .collect()
    }

    #[test]
    fn steps_late_runs_and_fail_safe_flags_become_events() {
        let mut cfg = Config::paper();
        cfg.disturbance.kind = flotilla_tasks::disturbance::DisturbanceKind::Eq74;
        let mut ev = Events::new(&cfg);
        let mut accs: Vec<Accumulator> = (0..cfg.vessels.len())
            .map(|_| Accumulator::new(&cfg.metrics))
            .collect();
        let mut plant = PlantBlock::default();
        let h = cfg.step;
        for k in 0..7000u64 {
            let t = k as f64 * h;
            // Vessel 2 under the fail-safe from 2.0 to 2.3 s; the plant 0.2 s late at
            // 3.0 s, catching up by 1 ms per release.
            plant.vessel_flags[2] = if (2.0..2.3).contains(&t) {
                FLAG_FAILSAFE
            } else {
                0
            };
            let late = if (3.0..3.2).contains(&t) {
                0.2 - (t - 3.0)
            } else {
                0.0005
            };
            ev.lateness(t, late, &mut accs);
            ev.before_step(t, &plant, &mut accs);
        }
        ev.close(&mut accs);
        let all = kinds(&accs);
        for (i, e) in all.iter().enumerate() {
            let steps: Vec<f64> = e
                .iter()
                .filter(|e| e.kind == EventKind::DisturbanceStep)
                .map(|e| e.start_s)
                .collect();
            assert_eq!(
                steps,
                vec![6.0],
                "vessel {i}: the step at 0 is the start-up"
            );
            let stalls: Vec<_> = e.iter().filter(|e| e.kind == EventKind::Stall).collect();
            assert_eq!(stalls.len(), 1, "vessel {i}: {e:?}");
            assert!((stalls[0].start_s - 3.0).abs() < 1e-9);
            assert!((stalls[0].end_s - 3.2).abs() < 1e-9, "{:?}", stalls[0]);
            let fs: Vec<_> = e.iter().filter(|e| e.kind == EventKind::Failsafe).collect();
            if i == 2 {
                assert_eq!(fs.len(), 1);
                assert!((fs[0].start_s - 2.0).abs() < 1e-9 && (fs[0].end_s - 2.3).abs() < 2e-3);
            } else {
                assert!(fs.is_empty(), "vessel {i}: {fs:?}");
            }
        }
    }

    #[test]
    fn the_do_band_widens_to_a_fraction_of_the_disturbance_bound() {
        let mut cfg = Config::paper();
        assert_eq!(resolved_metrics(&cfg).do_band, cfg.metrics.do_band);
        // Eq 73 bounds every axis by 10: a fifth of it is 2 (wider than yaw's 0.56 only).
        cfg.metrics.do_band_relative = 0.2;
        let b = resolved_metrics(&cfg).do_band;
        assert_eq!(b, [5.2, 6.8, 2.0]);
    }
}
