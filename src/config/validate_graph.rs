//! The value checks of the process graph (`[graph]` and each task kind's timing) and the
//! run's memory budget, after the control problem's (`validate.rs`).

use super::limits::MAX_CPU_INDEX;
use super::{Config, ConfigError, MEMORY_BUDGET_BYTES};

impl Config {
    pub(super) fn validate_graph(&self, name: &str) -> Result<(), ConfigError> {
        let bad = |field: String, value: String, allowed: String| ConfigError::Invalid {
            path: name.to_string(),
            field,
            value,
            allowed,
        };
        let g = &self.graph;
        if !(1..=100_000).contains(&g.stale_after) {
            return Err(bad(
                "graph.stale_after".into(),
                g.stale_after.to_string(),
                "must be an integer number of cycles in 1..=100000".into(),
            ));
        }
        for (field, v, max, what) in [
            (
                "graph.timer_slack_ns",
                g.timer_slack_ns,
                1_000_000_000,
                "ns",
            ),
            ("graph.watchdog_ms", g.watchdog_ms, 3_600_000, "ms"),
            (
                "graph.max_restarts",
                g.max_restarts as u64,
                1000,
                "restarts",
            ),
            (
                "graph.restart_backoff_ms",
                g.restart_backoff_ms,
                60_000,
                "ms",
            ),
        ] {
            if v > max {
                return Err(bad(
                    field.into(),
                    v.to_string(),
                    format!("must be an integer number of {what} in 0..={max}"),
                ));
            }
        }
        if !(g.timing_log_s.is_finite() && (0.0..=3600.0).contains(&g.timing_log_s)) {
            return Err(bad(
                "graph.timing_log_s".into(),
                g.timing_log_s.to_string(),
                "must be a number of seconds in 0..=3600 (0 turns the log off)".into(),
            ));
        }
        if g.cpu_sample_every > 1_000_000 {
            return Err(bad(
                "graph.cpu_sample_every".into(),
                g.cpu_sample_every.to_string(),
                "must be a number of cycles in 0..=1000000 (0 turns the CPU sampling off)".into(),
            ));
        }
        if !(g.miss_sample_ms.is_finite() && (1.0..=1000.0).contains(&g.miss_sample_ms)) {
            return Err(bad(
                "graph.miss_sample_ms".into(),
                g.miss_sample_ms.to_string(),
                "must be a number of milliseconds in 1..=1000".into(),
            ));
        }
        if !(g.miss_irq_ms.is_finite() && (10.0..=10_000.0).contains(&g.miss_irq_ms)) {
            return Err(bad(
                "graph.miss_irq_ms".into(),
                g.miss_irq_ms.to_string(),
                "must be a number of milliseconds in 10..=10000".into(),
            ));
        }
        if g.spread_vessels
            && (g.tasks.observer.cpu.fixed().is_none() || g.tasks.controller.cpu.fixed().is_none())
        {
            return Err(bad(
                "graph.spread_vessels".into(),
                "true".into(),
                "needs graph.tasks.observer.cpu and graph.tasks.controller.cpu set to a cpu index: vessels are spread from their kind's cpu (superseded by cpu = \"auto\", the default, which places every task by its estimated execution time)".into(),
            ));
        }
        if g.outage_after_cycles > 1_000_000 {
            return Err(bad(
                "graph.outage_after_cycles".into(),
                g.outage_after_cycles.to_string(),
                "must be an integer number of cycles in 0..=1000000 (0: off)".into(),
            ));
        }
        if g.watchdog_ms == 0 {
            return Err(bad(
                "graph.watchdog_ms".into(),
                "0".into(),
                "must be an integer >= 1 (ms)".into(),
            ));
        }
        if !(g.startup_timeout_s.is_finite()
            && g.startup_timeout_s > 0.0
            && g.startup_timeout_s <= 3600.0)
        {
            return Err(bad(
                "graph.startup_timeout_s".into(),
                g.startup_timeout_s.to_string(),
                "must be a number of seconds in (0, 3600]".into(),
            ));
        }
        let period_us = self.step * 1e6;
        // CPU indices (graph.lockstep_cpu, graph.tasks.<kind>.cpu) are checked against the
        // range a cpu set can hold, not against this machine: a configuration is valid or
        // not whatever runs it (the built-in one too, on a 1-cpu machine or under
        // `taskset`). A task asked for a cpu the machine lacks runs unpinned, with a
        // warning in its report (`rt::apply`).
        let cpu_ok = |field: String, c: usize| {
            if c < MAX_CPU_INDEX {
                Ok(())
            } else {
                Err(bad(
                    field,
                    c.to_string(),
                    format!("must be a cpu index 0..={} (a cpu this machine lacks leaves the task unpinned, with a warning)", MAX_CPU_INDEX - 1),
                ))
            }
        };
        if let Some(c) = g.lockstep_cpu {
            cpu_ok("graph.lockstep_cpu".into(), c)?;
        }
        let p = g.lockstep_priority;
        if p != 0 && !(4..=99).contains(&p) {
            return Err(bad(
                "graph.lockstep_priority".into(),
                p.to_string(),
                "must be a SCHED_FIFO priority 4..=99 (data-flow order below it, the plant last), or 0 for the per-task priorities".into(),
            ));
        }
        for (field, v) in [
            ("graph.cycle_overhead_us", g.cycle_overhead_us),
            ("graph.input_overhead_us", g.input_overhead_us),
        ] {
            // Not bounded by the period: a cost above it is the check's to refuse, with
            // its figures.
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                return Err(bad(
                    field.into(),
                    v.to_string(),
                    "must be a CPU time per cycle in us, 0..=1000000".into(),
                ));
            }
        }
        for (kind, t) in [
            ("plant", &g.tasks.plant),
            ("sensor", &g.tasks.sensor),
            ("observer", &g.tasks.observer),
            ("controller", &g.tasks.controller),
            ("recorder", &g.tasks.recorder),
        ] {
            let f = |x: &str| format!("graph.tasks.{kind}.{x}");
            if let Some(p) = t.period_us {
                if !(p.is_finite() && p > 0.0) {
                    return Err(bad(
                        f("period_us"),
                        p.to_string(),
                        "must be a finite number > 0".into(),
                    ));
                }
                if (p - period_us).abs() > 1e-6 {
                    return Err(bad(f("period_us"), p.to_string(), format!("must equal the control step ({period_us} us): every task integrates with h = step")));
                }
            }
            if !(t.phase_us.is_finite() && t.phase_us >= 0.0 && t.phase_us < period_us) {
                return Err(bad(
                    f("phase_us"),
                    t.phase_us.to_string(),
                    format!("must satisfy 0 <= phase_us < period ({period_us} us)"),
                ));
            }
            let per_vessel = kind == "observer" || kind == "controller";
            let last = t.phase_us
                + if per_vessel {
                    t.stagger_us * (self.vessels.len() - 1) as f64
                } else {
                    0.0
                };
            if !(t.stagger_us.is_finite() && t.stagger_us >= 0.0) || last >= period_us {
                return Err(bad(
                    f("stagger_us"),
                    t.stagger_us.to_string(),
                    format!("must be >= 0 with phase_us + (vessels - 1) * stagger_us = {last} below the period ({period_us} us)"),
                ));
            }
            if let Some(d) = t.deadline_us {
                if !(d.is_finite() && d > 0.0 && d <= period_us) {
                    return Err(bad(
                        f("deadline_us"),
                        d.to_string(),
                        format!("must satisfy 0 < deadline_us <= period ({period_us} us)"),
                    ));
                }
            }
            if let Some(c) = t.cpu.fixed() {
                cpu_ok(f("cpu"), c)?;
            }
            if t.release == super::graph::Release::Chained && matches!(kind, "plant" | "recorder") {
                return Err(bad(
                    f("release"),
                    "\"chained\"".into(),
                    format!("must be \"timer\" for the {kind}: the sensor, observers and controllers may be chained (the plant heads the loop and samples the sea at its releases; the recorder drains its rings on its own period)"),
                ));
            }
            if let Some(p) = t.priority.fixed() {
                if !(1..=99).contains(&p) {
                    return Err(bad(
                        f("priority"),
                        p.to_string(),
                        "must be a SCHED_FIFO priority 1..=99, \"auto\" (the launcher's choice) or \"none\" (SCHED_OTHER)".into(),
                    ));
                }
            }
            if t.priority_step != 0 {
                let last = t
                    .priority
                    .fixed()
                    .map(|p| p - t.priority_step * (self.vessels.len() as i32 - 1));
                if !per_vessel || !last.is_some_and(|l| (1..=99).contains(&l)) {
                    return Err(bad(
                        f("priority_step"),
                        t.priority_step.to_string(),
                        format!("must keep every vessel's priority (priority - i * priority_step, here down to {}) within 1..=99, and is for observers and controllers with a priority only", last.map_or("none".into(), |l| l.to_string())),
                    ));
                }
            }
        }
        let need = self.preallocated_bytes();
        if need > MEMORY_BUDGET_BYTES {
            return Err(bad(
                "graph.timing_log_s".into(),
                g.timing_log_s.to_string(),
                format!(
                    "with duration = {} s and step = {} s the run's processes would preallocate {:.0} MiB (timelines and timing logs), above the budget of {} MiB: shorten the log, the run or lengthen the step",
                    self.duration,
                    self.step,
                    need as f64 / (1u64 << 20) as f64,
                    MEMORY_BUDGET_BYTES >> 20
                ),
            ));
        }
        Ok(())
    }

    /// What the run's processes preallocate together (bytes): every task's timeline
    /// (12 bytes per 0.1-s bucket) and its timing log for `graph.timing_log_s` (8 bytes a
    /// word, 7 + inputs words per cycle), held against [`MEMORY_BUDGET_BYTES`].
    pub fn preallocated_bytes(&self) -> u64 {
        let n = self.vessels.len() as u64;
        let tasks = 2 * n + 3;
        let timeline = ((self.duration / 0.1).ceil() as u64 + 2) * 12;
        let log_s = self.graph.timing_log_s.min(self.duration);
        let cycles = (log_s / self.step).ceil() as u64;
        // Inputs: plant n, sensor 1, observers 2 each, controllers 2 each, recorder 2n + 2.
        let inputs = n + 1 + 4 * n + 2 * n + 2;
        let log_words = cycles * (7 * tasks + inputs);
        tasks * timeline + log_words * 8
    }
}
