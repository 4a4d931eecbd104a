//! The checks a graph passes before anything starts (names, periods, phases, edges, one
//! producer per topic, port types, cycles closed by a delay), and the start order they
//! derive.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::OnceLock;

use super::{Graph, GraphError, GraphSpec, Input, LOCAL_HOST};
use crate::block::PortType;

fn name_ok(n: &str) -> bool {
    !n.is_empty()
        && n.len() <= 64
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

fn topic_ok(n: &str) -> bool {
    !n.is_empty()
        && n.len() <= 128
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-' | '/'))
}

impl Graph {
    /// Validates a description against the port types of its tasks (`ports[i]` = task
    /// i's input types and output type, from [`crate::task::AnyTask`]).
    pub fn new(spec: GraphSpec, ports: &[(Vec<PortType>, PortType)]) -> Result<Graph, GraphError> {
        let g = Self::structure(spec)?;
        g.check_types(ports)?;
        Ok(g)
    }

    /// Validates everything but the port types (for a process that builds only its own
    /// task; the launcher checked the types).
    pub fn structure(spec: GraphSpec) -> Result<Graph, GraphError> {
        if spec.tick_ns == 0 {
            return Err(GraphError::ZeroTick);
        }
        if spec.tasks.is_empty() {
            return Err(GraphError::Empty);
        }
        let mut hosts = BTreeSet::from([LOCAL_HOST]);
        for h in &spec.hosts {
            let ok = !h.is_empty()
                && h.len() <= 32
                && h.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'));
            if !ok || !hosts.insert(h.as_str()) {
                return Err(GraphError::BadHost(h.clone()));
            }
        }
        let mut names = BTreeSet::new();
        let mut producer: BTreeMap<&str, usize> = BTreeMap::new();
        for (i, t) in spec.tasks.iter().enumerate() {
            if !name_ok(&t.name) {
                return Err(GraphError::BadName(t.name.clone()));
            }
            if !names.insert(t.name.as_str()) {
                return Err(GraphError::DuplicateName(t.name.clone()));
            }
            if t.period_ns == 0 || !t.period_ns.is_multiple_of(spec.tick_ns) {
                return Err(GraphError::Period {
                    task: t.name.clone(),
                    period_ns: t.period_ns,
                    tick_ns: spec.tick_ns,
                });
            }
            if t.phase_ns >= t.period_ns {
                return Err(GraphError::Phase {
                    task: t.name.clone(),
                    phase_ns: t.phase_ns,
                    period_ns: t.period_ns,
                });
            }
            if t.deadline_ns > t.period_ns {
                return Err(GraphError::Deadline {
                    task: t.name.clone(),
                    deadline_ns: t.deadline_ns,
                    period_ns: t.period_ns,
                });
            }
            if !hosts.contains(t.host.as_str()) {
                return Err(GraphError::UnknownHost {
                    task: t.name.clone(),
                    host: t.host.clone(),
                    known: hosts.iter().copied().collect::<Vec<_>>().join(", "),
                });
            }
            if let Some(p) = t.priority {
                if !(1..=99).contains(&p) {
                    return Err(GraphError::Priority {
                        task: t.name.clone(),
                        priority: p,
                    });
                }
            }
            if !topic_ok(&t.output) {
                return Err(GraphError::BadName(format!(
                    "{} (output {:?})",
                    t.name, t.output
                )));
            }
            if let Some(&first) = producer.get(t.output.as_str()) {
                return Err(GraphError::TwoProducers {
                    topic: t.output.clone(),
                    first: spec.tasks[first].name.clone(),
                    second: t.name.clone(),
                });
            }
            producer.insert(&t.output, i);
        }
        let mut inputs = Vec::with_capacity(spec.tasks.len());
        for t in &spec.tasks {
            let mut v = Vec::with_capacity(t.inputs.len());
            for e in &t.inputs {
                let p = *producer
                    .get(e.topic.as_str())
                    .ok_or_else(|| GraphError::NoProducer {
                        task: t.name.clone(),
                        topic: e.topic.clone(),
                    })?;
                v.push(Input {
                    producer: p,
                    delay: e.delay,
                });
            }
            inputs.push(v);
        }
        let period_ticks = spec
            .tasks
            .iter()
            .map(|t| t.period_ns / spec.tick_ns)
            .collect();
        for (c, t) in spec.tasks.iter().enumerate() {
            let why = if !t.drain {
                None
            } else if t.inputs.is_empty() {
                Some("needs at least one input".to_string())
            } else if let Some((e, p)) = t
                .inputs
                .iter()
                .zip(&inputs[c])
                .find(|(_, p)| spec.tasks[p.producer].host != t.host)
            {
                Some(format!(
                    "reads every sample through a ring of its own host, but its input {:?} comes from host {:?}",
                    e.topic, spec.tasks[p.producer].host
                ))
            } else {
                t.inputs.iter().find(|e| e.delay).map(|e| {
                    format!(
                        "reads every sample: its input {:?} cannot be a delay edge",
                        e.topic
                    )
                })
            };
            let why = why.or_else(|| {
                let reader = inputs
                    .iter()
                    .position(|v: &Vec<Input>| v.iter().any(|inp| inp.producer == c))?;
                t.drain.then(|| {
                    format!(
                        "runs off the real-time path, so no task may read its output, but {:?} reads {:?}",
                        spec.tasks[reader].name, t.output
                    )
                })
            });
            if let Some(why) = why {
                return Err(GraphError::Drain {
                    task: t.name.clone(),
                    why,
                });
            }
        }
        // Before the cycle check, so that a chained cycle is named as one.
        let chains = super::chain::chains(&spec, &inputs)?;
        let mut g = Graph {
            spec,
            inputs,
            period_ticks,
            order: Vec::new(),
            acks: OnceLock::new(),
            chains,
        };
        g.order = g.topological()?;
        Ok(g)
    }

    fn check_types(&self, ports: &[(Vec<PortType>, PortType)]) -> Result<(), GraphError> {
        for (i, t) in self.spec.tasks.iter().enumerate() {
            let (ins, _) = &ports[i];
            if ins.len() != t.inputs.len() {
                return Err(GraphError::InputCount {
                    task: t.name.clone(),
                    kind: t.kind.clone(),
                    declared: ins.len(),
                    given: t.inputs.len(),
                });
            }
            for (j, inp) in self.inputs[i].iter().enumerate() {
                let found = ports[inp.producer].1;
                if found != ins[j] {
                    return Err(GraphError::TypeMismatch {
                        task: t.name.clone(),
                        topic: t.inputs[j].topic.clone(),
                        expected: ins[j].name,
                        found: found.name,
                    });
                }
            }
        }
        Ok(())
    }

    /// Kahn's algorithm over plain edges (producer before consumer) and reversed delay
    /// edges (consumer before producer), ties broken by start order.
    fn topological(&self) -> Result<Vec<usize>, GraphError> {
        let n = self.spec.tasks.len();
        let mut after: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut indeg = vec![0usize; n];
        for (c, ins) in self.inputs.iter().enumerate() {
            for inp in ins {
                let (a, b) = if inp.delay {
                    (c, inp.producer)
                } else {
                    (inp.producer, c)
                };
                if a == b {
                    // A task keeps its own state; reading its own output is refused.
                    return Err(GraphError::Cycle {
                        task: self.spec.tasks[c].name.clone(),
                        path: format!("{0} -> {0}", self.spec.tasks[c].name),
                    });
                }
                after[a].push(b);
                indeg[b] += 1;
            }
        }
        let mut ready: BTreeSet<usize> = (0..n).filter(|&i| indeg[i] == 0).collect();
        let mut order = Vec::with_capacity(n);
        while let Some(&i) = ready.iter().next() {
            ready.remove(&i);
            order.push(i);
            for &j in &after[i] {
                indeg[j] -= 1;
                if indeg[j] == 0 {
                    ready.insert(j);
                }
            }
        }
        if order.len() == n {
            return Ok(order);
        }
        // What is left holds a cycle: of plain edges alone, or one that a delay edge's
        // ordering closes.
        let left: Vec<usize> = (0..n).filter(|i| !order.contains(i)).collect();
        if let Some(path) = self.plain_cycle(&left) {
            return Err(GraphError::Cycle {
                task: self.spec.tasks[path[0]].name.clone(),
                path: path
                    .iter()
                    .chain(std::iter::once(&path[0]))
                    .map(|&i| self.spec.tasks[i].name.as_str())
                    .collect::<Vec<_>>()
                    .join(" -> "),
            });
        }
        for &c in &left {
            for (j, inp) in self.inputs[c].iter().enumerate() {
                if inp.delay && left.contains(&inp.producer) {
                    return Err(GraphError::DelayOrder {
                        task: self.spec.tasks[c].name.clone(),
                        topic: self.spec.tasks[c].inputs[j].topic.clone(),
                    });
                }
            }
        }
        unreachable!("a remainder without a cycle")
    }

    /// A cycle of plain edges among `among`, as producer -> consumer order.
    fn plain_cycle(&self, among: &[usize]) -> Option<Vec<usize>> {
        // Depth-first search on consumer -> producer links, restricted to `among`.
        fn dfs(
            g: &Graph,
            v: usize,
            among: &[usize],
            state: &mut [u8],
            stack: &mut Vec<usize>,
        ) -> Option<Vec<usize>> {
            state[v] = 1;
            stack.push(v);
            for inp in &g.inputs[v] {
                let p = inp.producer;
                if inp.delay || !among.contains(&p) {
                    continue;
                }
                if state[p] == 1 {
                    let at = stack.iter().position(|&x| x == p).expect("on the stack");
                    let mut cyc: Vec<usize> = stack[at..].to_vec();
                    cyc.reverse();
                    return Some(cyc);
                }
                if state[p] == 0 {
                    if let Some(c) = dfs(g, p, among, state, stack) {
                        return Some(c);
                    }
                }
            }
            stack.pop();
            state[v] = 2;
            None
        }
        let mut state = vec![0u8; self.spec.tasks.len()];
        for &v in among {
            if state[v] == 0 {
                let mut stack = Vec::new();
                if let Some(c) = dfs(self, v, among, &mut state, &mut stack) {
                    return Some(c);
                }
            }
        }
        None
    }
}
