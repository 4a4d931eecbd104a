//! Event-chained release ([`TaskSpec::trigger`](super::TaskSpec::trigger)): which input
//! releases a task, the chain's time-triggered source its deadline is measured from, the
//! checks at load, and the wake-up word a trigger's producer notifies.
//!
//! A chain is followed up the trigger edges: `controller.0` is triggered by
//! `disturbance/0` (observer.0), which is triggered by `sensor`, which has no trigger: the
//! sensor is the chain's source, and the controller's deadline counts from the sensor's
//! release. Only real time releases by arrival; lockstep and in-process already step a
//! task once its inputs of the tick are there, so a chained graph runs there exactly as
//! the same graph without triggers (the same ticks, the same samples, the same digest).

use super::{Graph, GraphError, GraphSpec, Input};

/// How a chained task is released.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chain {
    /// The index, among the task's inputs, of the trigger.
    pub trigger: usize,
    /// The chain's time-triggered source (a task index): the first task up the trigger
    /// edges that has no trigger of its own.
    pub source: usize,
}

/// The chains of a graph's tasks (`None`: released by its timer), checked: the trigger is
/// one of the task's plain inputs, from a task of the same period (on this host or, through
/// its bridge, another), not a drain task's; and following the triggers up ends at a task
/// without one.
pub(super) fn chains(
    spec: &GraphSpec,
    inputs: &[Vec<Input>],
) -> Result<Vec<Option<Chain>>, GraphError> {
    let err = |c: usize, why: String| GraphError::Trigger {
        task: spec.tasks[c].name.clone(),
        topic: spec.tasks[c].trigger.clone().unwrap_or_default(),
        why,
    };
    // First each task's trigger input, then the sources.
    let mut trig: Vec<Option<usize>> = Vec::with_capacity(spec.tasks.len());
    for (c, t) in spec.tasks.iter().enumerate() {
        let Some(topic) = &t.trigger else {
            trig.push(None);
            continue;
        };
        if t.drain {
            return Err(err(
                c,
                "cannot be set on a drain task (it drains its rings on its own period)".into(),
            ));
        }
        let Some(j) = t.inputs.iter().position(|e| &e.topic == topic) else {
            let known = t
                .inputs
                .iter()
                .map(|e| e.topic.as_str())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(err(c, format!("is not one of its inputs ({known})")));
        };
        if t.inputs[j].delay {
            return Err(err(
                c,
                "is a delay edge; a task can be released only by a sample of its own tick (a plain edge)".into(),
            ));
        }
        // A trigger from another host is published here by this host's bridge, which
        // notifies the chain word on arrival (`BridgePlan::chain`).
        let p = &spec.tasks[inputs[c][j].producer];
        if p.period_ns != t.period_ns {
            return Err(err(
                c,
                format!(
                    "comes from {:?} with period {} ns; a chained task's `period_ns` ({}) must equal its trigger's",
                    p.name, p.period_ns, t.period_ns
                ),
            ));
        }
        trig.push(Some(j));
    }
    let mut out = Vec::with_capacity(spec.tasks.len());
    for (c, tj) in trig.iter().enumerate() {
        let Some(j) = *tj else {
            out.push(None);
            continue;
        };
        // Up the trigger edges until a task without a trigger; a task seen twice is a
        // chained cycle.
        let mut path = vec![c];
        let mut at = inputs[c][j].producer;
        while let Some(jj) = trig[at] {
            if path.contains(&at) {
                path.push(at);
                let names: Vec<&str> = path.iter().map(|&i| spec.tasks[i].name.as_str()).collect();
                return Err(err(
                    c,
                    format!(
                        "closes a chained cycle ({}): a chain needs a time-triggered source, a task without `trigger`",
                        names.join(" <- ")
                    ),
                ));
            }
            path.push(at);
            at = inputs[at][jj].producer;
        }
        out.push(Some(Chain {
            trigger: j,
            source: at,
        }));
    }
    Ok(out)
}

impl Graph {
    /// Task `c`'s chain, if it is released by the arrival of an input.
    #[inline]
    pub fn chain(&self, c: usize) -> Option<Chain> {
        self.chains[c]
    }

    /// The wake-up word a chained task listens on and its trigger's producer notifies:
    /// one per trigger topic, so one notify wakes every task that topic releases (the
    /// paper's sensor wakes all N observers with one `FUTEX_WAKE`).
    pub fn chain_word(&self, topic: &str) -> String {
        format!("chain/{topic}")
    }

    /// The words task `p`'s publication must notify: its output's, when some task is
    /// triggered by it.
    pub fn chain_words_of(&self, p: usize) -> Vec<String> {
        let topic = &self.spec.tasks[p].output;
        let read = self
            .spec
            .tasks
            .iter()
            .any(|t| t.trigger.as_deref() == Some(topic.as_str()));
        if read {
            vec![self.chain_word(topic)]
        } else {
            Vec::new()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Edge, Graph, GraphSpec, TaskSpec};

    fn task(name: &str, inputs: &[Edge], trigger: Option<&str>) -> TaskSpec {
        TaskSpec {
            trigger: trigger.map(str::to_owned),
            ..super::super::tests::task(name, 1000, inputs)
        }
    }

    /// plant -> sensor -> observer -> controller -> (delay) plant, the last three chained.
    fn chained() -> GraphSpec {
        GraphSpec {
            tick_ns: 1000,
            tasks: vec![
                task("plant", &[Edge::delayed("controller")], None),
                task("sensor", &[Edge::on("plant")], None),
                task(
                    "observer",
                    &[Edge::on("sensor"), Edge::on("plant")],
                    Some("sensor"),
                ),
                task(
                    "controller",
                    &[Edge::on("sensor"), Edge::on("observer")],
                    Some("observer"),
                ),
            ],
            hosts: Vec::new(),
        }
    }

    #[test]
    fn a_chain_finds_its_time_triggered_source_and_keeps_the_order() {
        let plain = {
            let mut s = chained();
            s.tasks.iter_mut().for_each(|t| t.trigger = None);
            Graph::structure(s).unwrap()
        };
        let g = Graph::structure(chained()).unwrap();
        assert_eq!(g.chain(0), None);
        assert_eq!(g.chain(1), None);
        let o = g.chain(2).unwrap();
        let c = g.chain(3).unwrap();
        assert_eq!((o.trigger, o.source), (0, 1));
        assert_eq!((c.trigger, c.source), (1, 1));
        // Triggers change nothing the data-driven executors derive.
        assert_eq!(g.order, plain.order);
        assert_eq!(g.acks(), plain.acks());
        for t in 0..4 {
            assert_eq!(g.wakers(t), plain.wakers(t));
        }
        assert_eq!(g.chain_words_of(1), vec!["chain/sensor".to_string()]);
        assert_eq!(g.chain_words_of(2), vec!["chain/observer".to_string()]);
        assert!(g.chain_words_of(0).is_empty() && g.chain_words_of(3).is_empty());
    }

    #[test]
    fn a_trigger_from_another_host_is_accepted_with_its_source_there() {
        let mut s = chained();
        s.hosts = vec!["b".into()];
        s.tasks[3].host = "b".into();
        let g = Graph::structure(s).expect("a chain across hosts (the bridge notifies)");
        let c = g.chain(3).expect("controller chained");
        assert_eq!(c.source, 1, "its source, the sensor, on the other host");
    }

    #[test]
    fn bad_chains_are_refused_naming_task_and_field() {
        type Edit = Box<dyn Fn(&mut GraphSpec)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|s| s.tasks[2].trigger = Some("nope".into())),
                "is not one of its inputs (sensor, plant)",
            ),
            (
                Box::new(|s| s.tasks[0].trigger = Some("controller".into())),
                "is a delay edge",
            ),
            (
                Box::new(|s| {
                    s.tasks[2].period_ns = 2000;
                    s.tasks[3].period_ns = 2000;
                }),
                "must equal its trigger's",
            ),
            (
                Box::new(|s| {
                    // observer <-> controller, both chained: no time-triggered source.
                    s.tasks[2].inputs[1] = Edge::on("controller");
                    s.tasks[2].trigger = Some("controller".into());
                    s.tasks[0].inputs = vec![Edge::delayed("sensor")];
                }),
                "closes a chained cycle",
            ),
            (
                Box::new(|s| {
                    let mut r = super::tests::task("rec", &[Edge::on("plant")], Some("plant"));
                    r.drain = true;
                    s.tasks.push(r);
                }),
                "cannot be set on a drain task",
            ),
        ];
        for (edit, want) in cases {
            let mut s = chained();
            edit(&mut s);
            let e = Graph::structure(s).unwrap_err().to_string();
            assert!(e.contains("`trigger`") && e.contains(want), "{want}: {e}");
            assert!(e.starts_with("graph: task \""), "{e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }
}
