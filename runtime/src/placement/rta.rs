//! Fixed-priority schedulability on one cpu: the Liu-Layland utilization bound and the
//! exact response-time analysis (Joseph and Pandya 1986; Audsley et al. 1993) for
//! independent periodic tasks with constrained deadlines (D <= T), preemptive, no
//! blocking, released together (the critical instant, so phases are ignored: the
//! analysis is safe for any phasing).

/// One task as the analysis sees it: worst-case execution time C, period T, relative
/// deadline D (all ns) and its SCHED_FIFO priority (higher runs first).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtaTask {
    /// Worst-case execution time C (ns).
    pub c_ns: u64,
    /// Period T (ns).
    pub t_ns: u64,
    /// Relative deadline D (ns), at most T.
    pub d_ns: u64,
    /// Priority: a larger number runs first.
    pub priority: i32,
}

/// The Liu-Layland bound n (2^(1/n) - 1) on the utilization of n tasks under
/// rate-monotonic priorities with implicit deadlines (1 for n = 0 or 1; tends to ln 2).
pub fn liu_layland_bound(n: usize) -> f64 {
    if n <= 1 {
        return 1.0;
    }
    let n = n as f64;
    n * (2f64.powf(1.0 / n) - 1.0)
}

/// Utilization sum C_i / T_i.
pub fn utilization(tasks: &[RtaTask]) -> f64 {
    tasks
        .iter()
        .map(|t| t.c_ns as f64 / t.t_ns.max(1) as f64)
        .sum()
}

/// The worst-case response time of each task (ns), `None` where it exceeds the task's
/// deadline: R = C_i + sum over the tasks j that can delay it of ceil(R / T_j) C_j,
/// iterated from R = C_i to its fixed point. A task is delayed by every task of a higher
/// priority and, SCHED_FIFO running equal priorities in arrival order, by every other
/// task of the same priority (each released at the critical instant ahead of it).
pub fn response_times(tasks: &[RtaTask]) -> Vec<Option<u64>> {
    tasks
        .iter()
        .enumerate()
        .map(|(i, me)| {
            let hp: Vec<&RtaTask> = tasks
                .iter()
                .enumerate()
                .filter(|(j, o)| *j != i && o.priority >= me.priority)
                .map(|(_, o)| o)
                .collect();
            let mut r = me.c_ns;
            loop {
                if r > me.d_ns {
                    return None;
                }
                let next = me.c_ns
                    + hp.iter()
                        .map(|o| r.div_ceil(o.t_ns.max(1)) * o.c_ns)
                        .sum::<u64>();
                if next == r {
                    return Some(r);
                }
                r = next;
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(c: u64, p: u64, prio: i32) -> RtaTask {
        RtaTask {
            c_ns: c,
            t_ns: p,
            d_ns: p,
            priority: prio,
        }
    }

    #[test]
    fn the_bound_is_one_for_one_task_and_falls_towards_ln_2() {
        assert_eq!(liu_layland_bound(1), 1.0);
        assert!((liu_layland_bound(2) - 0.8284).abs() < 1e-4);
        assert!((liu_layland_bound(3) - 0.7798).abs() < 1e-4);
        let mut last = 1.0;
        for n in 2..200 {
            let b = liu_layland_bound(n);
            assert!(b < last && b > std::f64::consts::LN_2, "{n}: {b}");
            last = b;
        }
    }

    /// Buttazzo, Hard Real-Time Computing Systems (3rd ed.), example 4.7 ff.: C = (1, 2,
    /// 3), T = D = (4, 6, 10) under rate-monotonic priorities: R = (1, 3, 10), exactly
    /// schedulable at U = 0.883, above the bound 0.780 for three tasks.
    #[test]
    fn rta_gives_the_textbook_response_times() {
        let ts = [t(1, 4, 3), t(2, 6, 2), t(3, 10, 1)];
        assert_eq!(response_times(&ts), vec![Some(1), Some(3), Some(10)]);
        let u = utilization(&ts);
        assert!(u > liu_layland_bound(3) && u < 1.0, "{u}");
        // One more unit of work in the lowest task: it misses (R would pass 10).
        let ts = [t(1, 4, 3), t(2, 6, 2), t(4, 10, 1)];
        assert_eq!(response_times(&ts)[2], None);
    }

    /// Liu and Layland's own example of a set that utilization 1 cannot show, harmonic
    /// periods: C = (1, 2), T = (2, 4), U = 1.0 is schedulable (R = 1, 4).
    #[test]
    fn harmonic_periods_fill_the_cpu_and_equal_priorities_delay_each_other() {
        let ts = [t(1, 2, 2), t(2, 4, 1)];
        assert_eq!(response_times(&ts), vec![Some(1), Some(4)]);
        // Three tasks of one period and one priority: each waits for the two others.
        let ts = [t(300, 1000, 5), t(300, 1000, 5), t(300, 1000, 5)];
        assert_eq!(response_times(&ts), vec![Some(900); 3]);
        let ts = [t(400, 1000, 5), t(400, 1000, 5), t(300, 1000, 5)];
        assert_eq!(response_times(&ts), vec![None; 3]);
        // A constrained deadline: the same work, due at half the period.
        let mut ts = [t(200, 1000, 2), t(200, 1000, 1)];
        ts[1].d_ns = 300;
        assert_eq!(response_times(&ts), vec![Some(200), None]);
    }
}
