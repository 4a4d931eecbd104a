//! What the edges imply in lockstep: whom a task waits for and wakes, the acks that keep a
//! producer from overwriting a sample still to be read, SCHED_FIFO priorities in
//! data-flow order, and the rings and lag of drain tasks.

use std::collections::{BTreeMap, BTreeSet};

use super::{Graph, Input, RING_S};

impl Graph {
    /// Whether `a` depends on `b` at the same tick through plain edges.
    fn downstream_of(&self, a: usize, b: usize) -> bool {
        let mut seen = vec![false; self.len()];
        let mut stack = vec![a];
        while let Some(v) = stack.pop() {
            for inp in &self.inputs[v] {
                if inp.delay || seen[inp.producer] {
                    continue;
                }
                if inp.producer == b {
                    return true;
                }
                seen[inp.producer] = true;
                stack.push(inp.producer);
            }
        }
        false
    }

    /// Lockstep: the tasks whose publication may make task `c` ready, i.e. whom `c`
    /// listens to. A producer `p` of `c` is left out when another producer of `c` depends
    /// on `p` within the tick: that one publishes later and wakes `c` (waking `c` before
    /// would be a futile context switch). Tasks that `c` waits for as acks are included.
    pub fn wakers(&self, c: usize) -> Vec<usize> {
        if self.spec.tasks[c].drain {
            // A drain task polls its rings once per period: nobody wakes it.
            return Vec::new();
        }
        let prods: Vec<Input> = self.inputs[c].clone();
        let mut v: Vec<usize> = Vec::new();
        for inp in &prods {
            let p = inp.producer;
            if p == c {
                continue;
            }
            let later = prods
                .iter()
                .any(|q| !q.delay && q.producer != p && self.downstream_of(q.producer, p));
            if (inp.delay || !later) && !v.contains(&p) {
                v.push(p);
            }
        }
        for &a in &self.acks()[c] {
            if !v.contains(&a) {
                v.push(a);
            }
        }
        v
    }

    /// The (task, tick) completions that task `x` released at `r` waits for in lockstep,
    /// transitively: per task, the newest such tick.
    fn closure(&self, x: usize, r: u64, acks: &[Vec<usize>], out: &mut [Option<u64>]) {
        let mut stack = vec![(x, r)];
        while let Some((v, t)) = stack.pop() {
            let mut deps: Vec<(usize, u64)> = Vec::new();
            for j in 0..self.inputs[v].len() {
                if let Some(w) = self.wanted(v, j, t) {
                    deps.push((self.inputs[v][j].producer, w));
                }
            }
            for &a in &acks[v] {
                if let Some(w) = self.ack_wanted(v, a, t) {
                    deps.push((a, w));
                }
            }
            for (q, w) in deps {
                if out[q].is_none_or(|o| o < w) {
                    out[q] = Some(w);
                    stack.push((q, w));
                }
            }
        }
    }

    /// The release of consumer `c` that producer `p`, released at `r`, must see completed
    /// before it publishes: the last one that reads `p`'s previous sample. `None` when
    /// there is none.
    pub fn ack_wanted(&self, p: usize, c: usize, r: u64) -> Option<u64> {
        let prev = r.checked_sub(self.period_ticks[p])?;
        let mut best: Option<u64> = None;
        for inp in &self.inputs[c] {
            if inp.producer != p {
                continue;
            }
            // Plain edge: c's releases in [prev, r - 1] read the sample of `prev`; delay
            // edge: those in [prev + 1, r].
            let (lo, hi) = if inp.delay {
                (prev + 1, r)
            } else {
                (prev, r - 1)
            };
            let last = self.last_release(c, hi);
            if last >= lo {
                best = best.max(Some(last));
            }
        }
        best
    }

    /// For every task, the consumers it must wait for before overwriting its output in
    /// lockstep (latest-value topics hold one sample): those whose completion its own
    /// inputs do not already imply. Decided in topological order, so that one task's
    /// acks also cover the tasks downstream of it.
    pub(super) fn derive_acks(&self) -> Vec<Vec<usize>> {
        let n = self.len();
        let mut acks: Vec<Vec<usize>> = vec![Vec::new(); n];
        let hyper = self
            .period_ticks
            .iter()
            .fold(1u64, |a, &b| lcm(a, b))
            .min(1 << 12);
        let horizon = 3 * hyper + self.period_ticks.iter().max().copied().unwrap_or(1);
        for &p in &self.order {
            let consumers: BTreeSet<usize> =
                self.consumers(p).into_iter().map(|(c, _)| c).collect();
            for c in consumers {
                if c == p || self.spec.tasks[c].drain {
                    continue;
                }
                let mut needed = false;
                let mut r = self.period_ticks[p];
                while r < horizon && !needed {
                    if let Some(w) = self.ack_wanted(p, c, r) {
                        let mut req = vec![None; n];
                        self.closure(p, r, &acks, &mut req);
                        needed = req[c].is_none_or(|got| got < w);
                    }
                    r += self.period_ticks[p];
                }
                if needed {
                    acks[p].push(c);
                }
            }
        }
        acks
    }

    /// Lockstep SCHED_FIFO priorities in data-flow order below `top`: the topological
    /// order, with the tasks whose inputs are all delay edges (the heads of the graph's
    /// cycles, e.g. a plant) last. On one CPU a notify preempts the notifier only for a
    /// higher priority, so every task then runs once per tick, when its inputs are
    /// complete, and a head finds all of its inputs without sleeping.
    /// Drain tasks get 0 (off the data-flow chain; a pinned one runs on its own cpu at
    /// [`crate::app::LOCKSTEP_DRAIN_PRIORITY`], [`crate::app::rt_requests`]).
    pub fn lockstep_priorities(&self, top: i32) -> Vec<i32> {
        let drain = |i: usize| self.spec.tasks[i].drain;
        let head =
            |i: usize| !self.inputs[i].is_empty() && self.inputs[i].iter().all(|inp| inp.delay);
        let mut ranked: Vec<usize> = self
            .order
            .iter()
            .copied()
            .filter(|&i| !head(i) && !drain(i))
            .collect();
        ranked.extend(self.order.iter().copied().filter(|&i| head(i) && !drain(i)));
        let mut prio = vec![0; self.len()];
        for (rank, &i) in ranked.iter().enumerate() {
            prio[i] = (top - rank as i32).max(1);
        }
        // Tasks of one kind share a level (they never feed each other in the graphs this
        // serves; if they do, the order above still holds between kinds).
        let mut by_kind: BTreeMap<&str, i32> = BTreeMap::new();
        for &i in &ranked {
            let k = self.spec.tasks[i].kind.as_str();
            let p = *by_kind.entry(k).or_insert(prio[i]);
            prio[i] = p;
        }
        // Re-number the levels densely, keeping their order.
        let mut levels: Vec<i32> = prio.clone();
        levels.sort_unstable_by(|a, b| b.cmp(a));
        levels.dedup();
        levels.retain(|&l| l != 0);
        prio.iter()
            .enumerate()
            .map(|(i, p)| {
                if drain(i) {
                    0
                } else {
                    (top - levels.iter().position(|l| l == p).expect("a level") as i32).max(1)
                }
            })
            .collect()
    }

    /// The drain tasks that read task `p`'s output, with the input index: `p` publishes
    /// each sample into one ring per such edge ([`Graph::ring_name`]).
    pub fn drain_consumers(&self, p: usize) -> Vec<(usize, usize)> {
        self.consumers(p)
            .into_iter()
            .filter(|&(c, _)| self.spec.tasks[c].drain)
            .collect()
    }

    /// The ring service of drain task `c`'s input `j`.
    pub fn ring_name(&self, c: usize, j: usize) -> String {
        format!("ring/{}/{j}", self.spec.tasks[c].name)
    }

    /// Samples in the ring of drain task `c`'s input `j`: [`RING_S`] seconds of its
    /// producer's rate, within 64..=8192.
    pub fn ring_depth(&self, c: usize, j: usize) -> usize {
        let p = self.inputs[c][j].producer;
        let per_s = 1e9 / self.spec.tasks[p].period_ns as f64;
        ((RING_S * per_s).ceil() as usize).clamp(64, 8192)
    }

    /// The most memory drain task `c` holds in its backlog by design (bytes): every ring
    /// of its inputs held in full, [`Graph::ring_depth`] blocks of `sizes[producer]`
    /// bytes each (`sizes`: every task's output size, in graph order), and the current
    /// sample of each. A drain task's
    /// resident memory may grow by this much when one input falls behind the others; it
    /// is a bound, not a leak. 0 for a task that is not a drain task.
    pub fn drain_backlog_bytes(&self, c: usize, sizes: &[usize]) -> usize {
        if !self.spec.tasks[c].drain {
            return 0;
        }
        self.inputs[c]
            .iter()
            .enumerate()
            .map(|(j, i)| (self.ring_depth(c, j) + 1) * sizes.get(i.producer).copied().unwrap_or(0))
            .sum()
    }

    /// Lockstep: producer `p` released at `r` waits until drain task `c` has taken every
    /// tick up to `r - lag` (half a ring of `p`'s samples), so that the ring never
    /// overflows; the drain task runs freely otherwise.
    pub fn drain_lag(&self, p: usize, c: usize) -> u64 {
        let j = self.inputs[c]
            .iter()
            .position(|i| i.producer == p)
            .expect("p feeds c");
        (self.ring_depth(c, j) as u64 / 2) * self.period_ticks[p]
    }

    /// The wake-up word task `i` listens on in lockstep: with `shared`, tasks of one kind
    /// share one (a single notify wakes them all); otherwise its own.
    pub fn wake_name(&self, i: usize, shared: bool) -> String {
        let t = &self.spec.tasks[i];
        if shared {
            format!("kind.{}", t.kind)
        } else {
            t.name.clone()
        }
    }
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn lcm(a: u64, b: u64) -> u64 {
    a / gcd(a, b) * b
}
