//! The value checks of the control problem (scenario, step, duration, fleet, vessel model,
//! reference, disturbance, bounds, controller, observers, faults, injection, metrics), in
//! the order their first failure is reported; the graph's checks follow in
//! `validate_graph.rs`. Above 400 lines because it is one ordered sequence of checks,
//! each with its own message, and its tests.

use flotilla_ipc_types::MAX_VESSELS;
use flotilla_tasks::reference::Leader;

use super::{
    Config, ConfigError, MAX_DISTURBANCE_TERMS, MAX_DURATION_S, MAX_MAGNITUDE, MAX_STEPS,
    MIN_STEP_S,
};

/// A number for a message: short (scientific beyond 1e9 or below 1e-6).
fn num(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-6..1e9).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        x.to_string()
    }
}

impl Config {
    /// Checks every value; the first problem found is returned.
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            path: name.to_string(),
            field: field.to_string(),
            value: flotilla_runtime::app::cut(&value),
            allowed: allowed.to_string(),
        };
        let pos = |field: &str, x: f64| {
            if x.is_finite() && x > 0.0 && x <= MAX_MAGNITUDE {
                Ok(())
            } else {
                Err(bad(
                    field,
                    num(x),
                    "must be a finite number > 0 and at most 1e9",
                ))
            }
        };
        let nonneg = |field: &str, x: f64| {
            if x.is_finite() && (0.0..=MAX_MAGNITUDE).contains(&x) {
                Ok(())
            } else {
                Err(bad(
                    field,
                    num(x),
                    "must be a finite number >= 0 and at most 1e9",
                ))
            }
        };
        let fin = |field: &str, x: f64| {
            if x.is_finite() && x.abs() <= MAX_MAGNITUDE {
                Ok(())
            } else {
                Err(bad(field, num(x), "must be a finite number in [-1e9, 1e9]"))
            }
        };
        let each = |field: &str, v: &[f64], f: &dyn Fn(&str, f64) -> Result<(), ConfigError>| {
            v.iter()
                .enumerate()
                .try_for_each(|(i, &x)| f(&format!("{field}[{i}]"), x))
        };

        if !(1..=4).contains(&self.scenario) {
            return Err(bad(
                "scenario",
                self.scenario.to_string(),
                "must be 1, 2, 3 or 4",
            ));
        }
        if !(self.step.is_finite() && self.step >= MIN_STEP_S && self.step <= 0.1) {
            return Err(bad(
                "step",
                num(self.step),
                "must be a finite number of seconds > 0, in [1e-7, 0.1]",
            ));
        }
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= MAX_DURATION_S) {
            return Err(bad(
                "duration",
                num(self.duration),
                "must be a finite number of seconds > 0 and at most 86400 (one day)",
            ));
        }
        let steps = self.duration / self.step;
        if steps.round() < 1.0 {
            return Err(bad(
                "duration",
                num(self.duration),
                &format!(
                    "gives {} steps of step = {} s: must be at least one step (duration >= {} s)",
                    steps.round(),
                    self.step,
                    self.step / 2.0
                ),
            ));
        }
        if steps.round() > MAX_STEPS as f64 {
            return Err(bad(
                "duration",
                num(self.duration),
                &format!(
                    "gives {:.0} steps of step = {} s: at most {MAX_STEPS} steps are allowed",
                    steps.round(),
                    self.step
                ),
            ));
        }
        if self.record_every == 0 || self.record_every > MAX_STEPS {
            return Err(bad(
                "record_every",
                self.record_every.to_string(),
                "must be an integer in 1..=100000000",
            ));
        }
        if self.vessels.is_empty() || self.vessels.len() > MAX_VESSELS {
            return Err(bad(
                "vessels",
                format!("{} vessels", self.vessels.len()),
                &format!("must list between 1 and {MAX_VESSELS} [[vessels]]"),
            ));
        }
        each("vessel.m", &self.vessel.m, &pos)?;
        each("vessel.d11", &self.vessel.d11, &fin)?;
        each("vessel.d22", &self.vessel.d22, &fin)?;
        each("vessel.d33", &self.vessel.d33, &fin)?;
        for (i, v) in self.vessels.iter().enumerate() {
            each(&format!("vessels[{i}].initial"), &v.initial, &fin)?;
            each(&format!("vessels[{i}].offset"), &v.offset, &fin)?;
        }
        let r = &self.reference;
        pos("reference.radius", r.radius)?;
        nonneg("reference.speed", r.speed)?;
        each("reference.start", &r.start, &fin)?;
        if let Some(c) = &r.centre {
            each("reference.centre", c, &fin)?;
        }
        fin("reference.start_angle", r.start_angle)?;
        let terms = self.disturbance.sines.len() + self.disturbance.steps.len();
        if terms > MAX_DISTURBANCE_TERMS {
            return Err(bad(
                "disturbance.sines",
                format!("{terms} sines and steps"),
                "at most 64 [[disturbance.sines]] and [[disturbance.steps]] together",
            ));
        }
        for (i, s) in self.disturbance.sines.iter().enumerate() {
            fin(&format!("disturbance.sines[{i}].amplitude"), s.amplitude)?;
            fin(&format!("disturbance.sines[{i}].omega"), s.omega)?;
            fin(&format!("disturbance.sines[{i}].phase"), s.phase)?;
        }
        for (i, s) in self.disturbance.steps.iter().enumerate() {
            fin(&format!("disturbance.steps[{i}].time"), s.time)?;
            fin(&format!("disturbance.steps[{i}].amplitude"), s.amplitude)?;
        }
        let b = &self.bounds;
        for j in 0..3 {
            pos(&format!("bounds.hi_inf[{j}]"), b.hi_inf[j])?;
            if b.hi0[j].partial_cmp(&b.hi_inf[j]).is_none_or(|o| o.is_lt())
                || !b.hi0[j].is_finite()
                || b.hi0[j] > MAX_MAGNITUDE
            {
                return Err(bad(
                    &format!("bounds.hi0[{j}]"),
                    num(b.hi0[j]),
                    &format!(
                        "must be finite, >= bounds.hi_inf[{j}] = {} and at most 1e9",
                        b.hi_inf[j]
                    ),
                ));
            }
            if !b.lo_inf[j].is_finite() || b.lo_inf[j] >= 0.0 || b.lo_inf[j] < -MAX_MAGNITUDE {
                return Err(bad(
                    &format!("bounds.lo_inf[{j}]"),
                    num(b.lo_inf[j]),
                    "must be a finite number < 0 and at least -1e9",
                ));
            }
            if !b.lo0[j].is_finite() || b.lo0[j] > b.lo_inf[j] || b.lo0[j] < -MAX_MAGNITUDE {
                return Err(bad(
                    &format!("bounds.lo0[{j}]"),
                    num(b.lo0[j]),
                    &format!(
                        "must be finite, <= bounds.lo_inf[{j}] = {} and at least -1e9",
                        b.lo_inf[j]
                    ),
                ));
            }
        }
        nonneg("bounds.rate", b.rate)?;
        // Every initial error strictly inside the initial bound (eq 34's ||z(0)|| < beta).
        let leader = Leader::new(&self.reference);
        for (i, v) in self.vessels.iter().enumerate() {
            let d = leader.desired(0.0, &v.offset);
            for (j, axis) in ["x", "y", "psi"].iter().enumerate() {
                let mut z = v.initial[j] - d.eta[j];
                if j == 2 {
                    z = flotilla_tasks::math::wrap_angle(z);
                }
                if !(z > b.lo0[j] && z < b.hi0[j]) {
                    return Err(bad(
                        &format!("vessels[{i}].initial[{j}]"),
                        v.initial[j].to_string(),
                        &format!(
                            "the initial {axis} error {z:.4} (desired {:.4}) must lie strictly inside the initial bound ({}, {}); move the vessel, change vessels[{i}].offset or widen bounds.lo0/hi0",
                            d.eta[j], b.lo0[j], b.hi0[j]
                        ),
                    ));
                }
            }
        }
        let c = &self.controller;
        each("controller.c1", &c.c1, &pos)?;
        each("controller.c2", &c.c2, &nonneg)?;
        each("controller.c3", &c.c3, &pos)?;
        each("controller.c4", &c.c4, &nonneg)?;
        if !(c.alpha > 0.5 && c.alpha < 1.0) {
            return Err(bad(
                "controller.alpha",
                num(c.alpha),
                "must lie in (0.5, 1)",
            ));
        }
        pos("controller.filter_tau", c.filter_tau)?;
        nonneg("controller.coupling_gain", c.coupling_gain)?;
        each("controller.tau_max", &c.tau_max, &pos)?;
        let n = &c.rbf;
        for (field, v) in [
            ("controller.rbf.centres_u", &n.centres_u),
            ("controller.rbf.centres_v", &n.centres_v),
            ("controller.rbf.centres_r", &n.centres_r),
        ] {
            if v.is_empty() || v.len() > 8 {
                return Err(bad(
                    field,
                    format!("{} centres", v.len()),
                    "must list between 1 and 8 centres (at most 512 nodes fit a state block)",
                ));
            }
            each(field, v, &fin)?;
        }
        pos("controller.rbf.width", n.width)?;
        each("controller.rbf.gamma", &n.gamma, &nonneg)?;
        nonneg("controller.rbf.sigma", n.sigma)?;
        each("controller.rbf.theta0", &n.theta0, &fin)?;
        each(
            "controller.saturation.rate_limit",
            &c.saturation.rate_limit,
            &nonneg,
        )?;
        let r = &self.recovery;
        if !(1..=1_000_000).contains(&r.gap_steps) {
            return Err(bad(
                "recovery.gap_steps",
                r.gap_steps.to_string(),
                "must be an integer number of control steps in 1..=1000000",
            ));
        }
        if r.ramp_cycles > 1_000_000 {
            return Err(bad(
                "recovery.ramp_cycles",
                r.ramp_cycles.to_string(),
                "must be an integer number of cycles in 0..=1000000",
            ));
        }
        each("recovery.ramp_rate", &r.ramp_rate, &nonneg)?;
        let h = &self.hgo;
        pos("hgo.m", h.m)?;
        pos("hgo.m1", h.m1)?;
        if h.m <= self.step {
            return Err(bad(
                "hgo.m",
                num(h.m),
                &format!(
                    "must exceed step = {} (the explicit Euler update needs step well below 2 m)",
                    self.step
                ),
            ));
        }
        each("hgo.bound", &h.bound, &pos)?;
        each("hgo.noise_std", &h.noise_std, &nonneg)?;
        let o = &self.observer;
        each("observer.k1", &o.k1, &pos)?;
        each("observer.k2", &o.k2, &nonneg)?;
        each("observer.k3", &o.k3, &nonneg)?;
        pos("observer.q", o.q)?;
        if !(o.p > 0.0 && o.p < o.q) {
            return Err(bad(
                "observer.p",
                num(o.p),
                &format!("must lie in (0, observer.q = {})", o.q),
            ));
        }
        pos("observer.epsilon", o.epsilon)?;
        for j in 0..3 {
            let rate = (o.k1[j] + o.k2[j] / o.epsilon) / self.vessel.m[j];
            if rate * self.step >= 1.0 {
                return Err(bad(&format!("observer.k1[{j}]"), num(o.k1[j]), &format!("(k1 + k2 / epsilon) / m = {rate:.1} 1/s is too fast for step {} s: must be below 1 / step", self.step)));
            }
        }
        if let Some(t) = &self.faults.nan_task {
            let ok = t
                .strip_prefix("controller.")
                .and_then(|i| i.parse::<usize>().ok())
                .is_some_and(|i| i < self.vessels.len());
            if !ok {
                return Err(bad(
                    "faults.nan_task",
                    format!("{t:?}"),
                    &format!(
                        "must name a controller of this fleet: controller.0 ..= controller.{}",
                        self.vessels.len() - 1
                    ),
                ));
            }
            fin("faults.nan_at_s", self.faults.nan_at_s)?;
        }
        if self.faults.slow_start_ms > 3_600_000 {
            return Err(bad(
                "faults.slow_start_ms",
                self.faults.slow_start_ms.to_string(),
                "must be an integer number of ms in 0..=3600000",
            ));
        }
        if let Some(t) = &self.faults.slow_start_task {
            let n = self.vessels.len();
            let vessel = |kind: &str| {
                t.strip_prefix(kind)
                    .and_then(|i| i.parse::<usize>().ok())
                    .is_some_and(|i| i < n)
            };
            if !(t == "plant" || t == "sensor" || vessel("observer.") || vessel("controller.")) {
                return Err(bad(
                    "faults.slow_start_task",
                    format!("{t:?}"),
                    &format!(
                        "must name a task of this graph: plant, sensor, observer.0 ..= observer.{m}, controller.0 ..= controller.{m}",
                        m = n - 1
                    ),
                ));
            }
        }
        let inj = &self.inject;
        if inj.tasks.len() > MAX_VESSELS + 1 {
            return Err(bad(
                "inject.tasks",
                format!("{} names", inj.tasks.len()),
                &format!("must list at most {} names", MAX_VESSELS + 1),
            ));
        }
        for (i, t) in inj.tasks.iter().enumerate() {
            let ok = t == "controller"
                || t.strip_prefix("controller.")
                    .and_then(|i| i.parse::<usize>().ok())
                    .is_some_and(|i| i < self.vessels.len());
            if !ok {
                return Err(bad(&format!("inject.tasks[{i}]"), format!("{t:?}"), &format!("must be \"controller\" or a controller of this fleet: controller.0 ..= controller.{}", self.vessels.len() - 1)));
            }
        }
        for (field, p) in [
            ("inject.delay_prob", inj.delay_prob),
            ("inject.drop_prob", inj.drop_prob),
            ("inject.stall_prob", inj.stall_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad(field, num(p), "must be a probability in [0, 1]"));
            }
        }
        if !(inj.delay_us.is_finite() && (0.0..=1e6).contains(&inj.delay_us)) {
            return Err(bad(
                "inject.delay_us",
                num(inj.delay_us),
                "must be a finite number of us in [0, 1e6] (at most 1 s)",
            ));
        }
        if inj.stall_cycles > 100_000 {
            return Err(bad(
                "inject.stall_cycles",
                inj.stall_cycles.to_string(),
                "must be at most 100000",
            ));
        }
        if inj.transport_delay_cycles > 1000 {
            return Err(bad(
                "inject.transport_delay_cycles",
                inj.transport_delay_cycles.to_string(),
                "must be at most 1000",
            ));
        }
        for (i, l) in inj.links.iter().enumerate() {
            l.validate(i).map_err(|e| {
                bad(
                    &format!("inject.links[{}].{}", e.index, e.field),
                    e.value.clone(),
                    e.allowed,
                )
            })?;
        }
        pos("metrics.settle_band", self.metrics.settle_band)?;
        pos("metrics.hgo_tolerance", self.metrics.hgo_tolerance)?;
        pos("metrics.do_tolerance", self.metrics.do_tolerance)?;
        self.validate_plant(name)?;
        self.validate_budget(name)?;
        self.validate_record(name)?;
        self.validate_deployment(name)?;
        self.validate_metrics(name)?;
        self.validate_graph(name)
    }
}

#[cfg(test)]
mod tests {
    use crate::config::tests::{err, minimal_fleet};
    use crate::config::Config;

    #[test]
    fn link_faults_in_inject_are_read_and_checked() {
        let base = minimal_fleet();
        let e = err(&format!("{base}[[inject.links]]\nloss = 1.5\n"));
        assert!(
            e.contains("inject.links[0].loss") && e.contains("1.5") && e.contains("probability"),
            "{e}"
        );
        let e = err(&format!("{base}[[inject.links]]\nburst_prob = 0.1\n"));
        assert!(e.contains("inject.links[0].burst_len"), "{e}");
        let e = err(&format!("{base}[[inject.links]]\nlos = 0.1\n"));
        assert!(e.contains("los"), "an unknown field is refused: {e}");
    }

    #[test]
    fn bad_values_name_the_field_the_value_and_what_is_allowed() {
        let base = minimal_fleet();
        let e = err(&format!("step = -0.001\n{base}"));
        assert!(
            e.contains("`step`") && e.contains("-0.001") && e.contains("> 0"),
            "{e}"
        );
        let e = err(&format!("scenario = 7\n{base}"));
        assert!(
            e.contains("`scenario`") && e.contains("7") && e.contains("1, 2, 3 or 4"),
            "{e}"
        );
        let e = err("vessels = []\n");
        assert!(e.contains("`vessels`") && e.contains("0 vessels"), "{e}");
        let e = err(&format!("{base}[controller]\nalpha = 1.5\n"));
        assert!(e.contains("controller.alpha") && e.contains("1.5"), "{e}");
        let e = err(&format!("{base}[graph.tasks.sensor]\nphase_us = 1000\n"));
        assert!(
            e.contains("graph.tasks.sensor.phase_us") && e.contains("1000"),
            "{e}"
        );
        let e = err(&format!("{base}[graph.tasks.plant]\ncpu = 4096\n"));
        assert!(
            e.contains("graph.tasks.plant.cpu") && e.contains("4096"),
            "{e}"
        );
        // A cpu index is not checked against this machine (the task falls back, unpinned).
        let far = Config::parse(&format!("{base}[graph.tasks.plant]\ncpu = 64\n"), "x");
        assert_eq!(
            far.unwrap().graph.tasks.plant.cpu,
            flotilla_runtime::placement::Choice::Fixed(64)
        );
        // The placement's settings: a cost per cycle, a check by name, "auto" or a value.
        let e = err(&format!("{base}[graph]\ncycle_overhead_us = -1.0\n"));
        assert!(
            e.contains("graph.cycle_overhead_us") && e.contains("-1") && e.contains("0..="),
            "{e}"
        );
        let e = err(&format!("{base}[graph]\nschedulability = \"maybe\"\n"));
        assert!(e.contains("maybe") && e.contains("refuse"), "{e}");
        let e = err(&format!("{base}[graph.tasks.plant]\npriority = \"high\"\n"));
        assert!(
            e.contains("high") && e.contains("\"auto\" or \"none\""),
            "{e}"
        );
        let e = err(&format!("{base}[graph.tasks.plant]\npriority = 0\n"));
        assert!(
            e.contains("graph.tasks.plant.priority") && e.contains("\"auto\""),
            "{e}"
        );
        let e = err(&format!("{base}[graph.tasks.plant]\nperiod_us = 0\n"));
        assert!(
            e.contains("graph.tasks.plant.period_us") && e.contains("> 0"),
            "{e}"
        );
        let e = err(&format!("{base}[graph]\nlockstep_priority = 3\n"));
        assert!(
            e.contains("graph.lockstep_priority") && e.contains("3") && e.contains("4..=99"),
            "{e}"
        );
        for v in ["0", "-1", "4000"] {
            let e = err(&format!("{base}[graph]\nstartup_timeout_s = {v}\n"));
            assert!(
                e.contains("graph.startup_timeout_s") && e.contains(v) && e.contains("(0, 3600]"),
                "{e}"
            );
        }
        let e = err(&format!(
            "{base}[faults]\nslow_start_task = \"controller.9\"\nslow_start_ms = 10\n"
        ));
        assert!(
            e.contains("faults.slow_start_task")
                && e.contains("controller.9")
                && e.contains("plant, sensor"),
            "{e}"
        );
        for t in ["plant", "sensor", "observer.0", "controller.0"] {
            let c = Config::parse(&format!("{base}[faults]\nslow_start_task = \"{t}\"\n"), "x");
            assert_eq!(c.unwrap().faults.slow_start_task.as_deref(), Some(t));
        }
    }

    #[test]
    fn an_initial_error_outside_the_initial_bound_is_refused() {
        let text = minimal_fleet().replacen(
            "initial = [1.0, -8.0, -1.0]",
            "initial = [4.0, -8.0, -1.0]",
            1,
        );
        let e = err(&text);
        assert!(
            e.contains("vessels[0].initial[0]") && e.contains("initial bound"),
            "{e}"
        );
    }

    #[test]
    fn saturation_and_recovery_values_are_checked_with_the_field() {
        let base = minimal_fleet();
        let e = err(&format!(
            "{base}[controller.saturation]\nrate_limit = [1000.0, -1.0, 0.0]\n"
        ));
        assert!(
            e.contains("controller.saturation.rate_limit[1]") && e.contains(">= 0"),
            "{e}"
        );
        let e = err(&format!(
            "{base}[controller.saturation]\nanti_windup = \"sometimes\"\n"
        ));
        assert!(e.contains("sometimes") && e.contains("conditional"), "{e}");
        let e = err(&format!("{base}[recovery]\ngap_steps = 0\n"));
        assert!(
            e.contains("recovery.gap_steps") && e.contains("1..="),
            "{e}"
        );
        let e = err(&format!("{base}[recovery]\nramp_rate = [1.0, 1.0, inf]\n"));
        assert!(e.contains("recovery.ramp_rate[2]"), "{e}");
        let e = err(&format!(
            "{base}[reference]\nformation_heading = \"north\"\n"
        ));
        assert!(e.contains("north") && e.contains("tangent"), "{e}");
        // Every new section accepts its documented values.
        let ok = format!("{base}[controller.saturation]\nanti_windup = \"conditional\"\nrate_limit = [5000.0, 5000.0, 0.0]\n[recovery]\nenabled = true\ngap_steps = 30\nramp_cycles = 50\n[reference]\nformation_heading = \"tangent\"\n");
        Config::parse(&ok, "ok.toml").unwrap();
    }
}
