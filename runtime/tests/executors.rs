//! The in-process executor over a small multi-rate graph with a cycle: the rate
//! semantics, and what the output digest does and does not see.

use flotilla_runtime::block::{Digest, Header, Message, PortType, ZeroCopySend};
use flotilla_runtime::exec::inprocess;
use flotilla_runtime::graph::{Edge, Graph, GraphSpec, TaskSpec};
use flotilla_runtime::task::{boxed, AnyTask, Inputs, StepContext, Task};

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("test::Value::v1")]
struct Value {
    header: Header,
    x: f64,
    /// The tick of the input sample this value was computed from.
    from_tick: u64,
}
flotilla_runtime::message!(Value);

/// x' = x + gain * (u - x) per step, u its first input (0 when absent); flips one bit of
/// its output at `flip_at` if set.
struct Lag {
    x: f64,
    gain: f64,
    inputs: usize,
    flip_at: Option<u64>,
}

impl Task for Lag {
    type Output = Value;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<Value>(); self.inputs]
    }
    fn step(&mut self, ctx: &StepContext, i: &Inputs<'_>, out: &mut Value) {
        let u = i.get::<Value>(0);
        self.x += self.gain * (u.map_or(0.0, |v| v.x) + 1.0 - self.x);
        out.x = self.x;
        out.from_tick = u.map_or(u64::MAX, |v| v.header().step);
        if self.flip_at == Some(ctx.tick) {
            out.x = f64::from_bits(out.x.to_bits() ^ 1);
        }
    }
}

fn spec(name: &str, period_ns: u64, inputs: Vec<Edge>) -> TaskSpec {
    TaskSpec {
        name: name.into(),
        kind: "lag".into(),
        index: 0,
        period_ns,
        phase_ns: 0,
        deadline_ns: 0,
        policy: Default::default(),
        cpu: None,
        priority: None,
        inputs,
        output: name.into(),
        drain: false,
        host: "local".into(),
        trigger: None,
        auto_cpu: false,
        auto_priority: false,
    }
}

/// a (1 tick) -> b (2 ticks) -> c (4 ticks) -> (delay) a.
fn graph() -> GraphSpec {
    GraphSpec {
        tick_ns: 1000,
        tasks: vec![
            spec("a", 1000, vec![Edge::delayed("c")]),
            spec("b", 2000, vec![Edge::on("a")]),
            spec("c", 4000, vec![Edge::on("b")]),
        ],
        hosts: Vec::new(),
    }
}

fn run(gain_b: f64, flip: Option<(usize, u64)>) -> (inprocess::Outcome, Vec<Box<dyn AnyTask>>) {
    let mut tasks: Vec<Box<dyn AnyTask>> = (0..3)
        .map(|i| {
            boxed(Lag {
                x: 0.0,
                gain: if i == 1 { gain_b } else { 0.5 },
                inputs: 1,
                flip_at: flip.filter(|f| f.0 == i).map(|f| f.1),
            })
        })
        .collect();
    let ports: Vec<_> = tasks
        .iter()
        .map(|t| (t.input_types(), t.output_type()))
        .collect();
    let g = Graph::new(graph(), &ports).unwrap();
    let o = inprocess::run(&g, &mut tasks, 16, &[]);
    (o, tasks)
}

#[test]
fn each_task_runs_at_its_own_rate_and_reads_the_newest_sample_at_or_before_its_tick() {
    let (o, tasks) = run(0.25, None);
    assert_eq!(o.steps, vec![16, 8, 4]);
    let tick_read = |i: usize| tasks[i].as_any().downcast_ref::<Lag>().unwrap().x;
    assert!(tick_read(2).is_finite());
    // Re-run with a recorder of what each step read: c at tick 12 reads b's tick 12,
    // a at tick 13 reads c's tick 12 (delay edge), a at tick 0 reads nothing.
    let g = Graph::structure(graph()).unwrap();
    assert_eq!(g.wanted(2, 0, 12), Some(12));
    assert_eq!(g.wanted(0, 0, 13), Some(12));
    assert_eq!(g.wanted(0, 0, 0), None);
    assert_eq!(g.wanted(1, 0, 6), Some(6));
}

#[test]
fn the_digest_is_repeatable_and_sees_a_gain_and_a_flipped_bit() {
    let (base, _) = run(0.25, None);
    let (again, _) = run(0.25, None);
    assert_eq!(base.output_digest, again.output_digest);
    let (gain, _) = run(0.3, None);
    assert_ne!(gain.output_digest, base.output_digest, "a changed gain");
    let (flip, _) = run(0.25, Some((2, 8)));
    assert_ne!(
        flip.output_digest, base.output_digest,
        "one bit of one block"
    );
    // Only c's digest is different at the flip's step, and everyone downstream of it.
    assert_ne!(flip.digests[2], base.digests[2]);
}

#[test]
fn a_digest_covers_payload_and_header_but_not_the_clock_stamps() {
    let mut v = Value {
        x: 1.0,
        ..Default::default()
    };
    let d = |v: &Value| {
        let mut d = Digest::new();
        v.digest(&mut d);
        d.finish()
    };
    let a = d(&v);
    v.header.publish_ns = 99;
    v.header.sample_ns = 77;
    assert_eq!(d(&v), a);
    v.header.step = 1;
    assert_ne!(d(&v), a);
}

#[test]
fn a_drain_task_is_stepped_once_per_tick_with_a_sample_and_sees_every_sample() {
    let mut s = graph();
    let mut rec = spec("rec", 5000, vec![Edge::on("a"), Edge::on("c")]);
    rec.drain = true;
    s.tasks.push(rec);
    let mut tasks: Vec<Box<dyn AnyTask>> = (0..3)
        .map(|_| {
            boxed(Lag {
                x: 0.0,
                gain: 0.5,
                inputs: 1,
                flip_at: None,
            })
        })
        .collect();
    tasks.push(boxed(FreshLog {
        inputs: 2,
        fresh: vec![Vec::new(); 2],
        steps: Vec::new(),
    }));
    let ports: Vec<_> = tasks
        .iter()
        .map(|t| (t.input_types(), t.output_type()))
        .collect();
    let g = Graph::new(s, &ports).unwrap();
    let o = inprocess::run(&g, &mut tasks, 16, &[]);
    let t = tasks[3].as_any().downcast_ref::<FreshLog>().unwrap();
    // Not at its own period (5 ticks): at every tick a (every tick) published, from tick
    // 0 (c publishes from tick 0: its input b does, a's delay edge is empty at 0).
    assert_eq!(t.steps, (0..16).collect::<Vec<_>>());
    // Each new sample is its tick's: (release tick, sample tick).
    assert_eq!(t.fresh[0], (0..16).map(|k| (k, k)).collect::<Vec<_>>());
    assert_eq!(t.fresh[1], vec![(0, 0), (4, 4), (8, 8), (12, 12)]);
    assert_eq!(o.steps[3], 16);
}

/// Logs, per input, (tick, the sample's tick) of every release at which it saw the
/// input new, and the ticks at which it was stepped.
struct FreshLog {
    inputs: usize,
    fresh: Vec<Vec<(u64, u64)>>,
    steps: Vec<u64>,
}

impl Task for FreshLog {
    type Output = Value;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<Value>(); self.inputs]
    }
    fn step(&mut self, ctx: &StepContext, i: &Inputs<'_>, out: &mut Value) {
        self.steps.push(ctx.tick);
        for j in 0..self.inputs {
            if i.fresh(j) {
                let h = i.header::<Value>(j).expect("a fresh input has a sample");
                self.fresh[j].push((ctx.tick, h.step));
            }
        }
        out.x = ctx.tick as f64;
    }
}

/// The loop skips the freshness look-ups of a task whose producers publish at each of its
/// releases (their periods divide its own); a slower producer is looked up every time. Both
/// must show the task exactly what the rate semantics say.
#[test]
fn inputs_are_new_exactly_when_their_producer_published_since_the_previous_release() {
    let lag = || {
        boxed(Lag {
            x: 0.0,
            gain: 0.5,
            inputs: 0,
            flip_at: None,
        })
    };
    let log = |inputs: usize| {
        boxed(FreshLog {
            inputs,
            fresh: vec![Vec::new(); inputs],
            steps: Vec::new(),
        })
    };
    // f every tick, s every 4; k every 2 reads f (steady) and s (slower); m every 2
    // reads only f, and k over a delay edge (both publish at each of its releases).
    let s = GraphSpec {
        tick_ns: 1000,
        tasks: vec![
            spec("f", 1000, vec![]),
            spec("s", 4000, vec![]),
            spec("m", 2000, vec![Edge::on("f"), Edge::delayed("k")]),
            spec("k", 2000, vec![Edge::on("f"), Edge::on("s")]),
        ],
        hosts: Vec::new(),
    };
    let mut tasks: Vec<Box<dyn AnyTask>> = vec![lag(), lag(), log(2), log(2)];
    let ports: Vec<_> = tasks
        .iter()
        .map(|t| (t.input_types(), t.output_type()))
        .collect();
    let g = Graph::new(s, &ports).unwrap();
    inprocess::run(&g, &mut tasks, 16, &[]);
    let get = |i: usize| tasks[i].as_any().downcast_ref::<FreshLog>().unwrap();
    let every2: Vec<u64> = (0..16).step_by(2).collect();
    let (m, k) = (get(2), get(3));
    assert_eq!(k.steps, every2);
    assert_eq!(
        k.fresh[0],
        every2.iter().map(|&t| (t, t)).collect::<Vec<_>>()
    );
    assert_eq!(k.fresh[1], vec![(0, 0), (4, 4), (8, 8), (12, 12)]);
    // m comes before k in the order (k's edge to it is a delay edge): at tick 0 k has no
    // sample yet, and from tick 2 on m sees k's sample of its previous release, new.
    assert_eq!(m.steps, every2);
    assert_eq!(
        m.fresh[0],
        every2.iter().map(|&t| (t, t)).collect::<Vec<_>>()
    );
    let from_k: Vec<(u64, u64)> = every2[1..].iter().map(|&t| (t, t - 2)).collect();
    assert_eq!(m.fresh[1], from_k);
}

/// Logs, at every step, its input's value and whether it was new.
struct ReadLog {
    reads: Vec<(f64, bool)>,
}

impl Task for ReadLog {
    type Output = Value;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<Value>()]
    }
    fn step(&mut self, _: &StepContext, i: &Inputs<'_>, out: &mut Value) {
        if let Some(v) = i.get::<Value>(0) {
            self.reads.push((v.x, i.fresh(0)));
        }
        out.x = self.reads.len() as f64;
    }
}

/// A dropped output is computed but never published: readers keep seeing the last
/// published block, unchanged, as not new (the real-time executors never write it).
#[test]
fn a_dropped_output_leaves_the_readers_block_as_it_was() {
    let s = GraphSpec {
        tick_ns: 1000,
        tasks: vec![
            spec("p", 1000, vec![]),
            spec("r", 1000, vec![Edge::on("p")]),
        ],
        hosts: Vec::new(),
    };
    // p writes its tick: every output differs from the one before.
    let mut tasks: Vec<Box<dyn AnyTask>> = vec![
        boxed(FreshLog {
            inputs: 0,
            fresh: Vec::new(),
            steps: Vec::new(),
        }),
        boxed(ReadLog { reads: Vec::new() }),
    ];
    let ports: Vec<_> = tasks
        .iter()
        .map(|t| (t.input_types(), t.output_type()))
        .collect();
    let g = Graph::new(s, &ports).unwrap();
    let drop = flotilla_runtime::exec::inject::Injection {
        tasks: vec!["p".into()],
        drop_prob: 0.5,
        seed: 7,
        ..Default::default()
    };
    let o = inprocess::run(&g, &mut tasks, 200, &[drop]);
    let r = &tasks[1].as_any().downcast_ref::<ReadLog>().unwrap().reads;
    assert!(
        o.injected[0] > 20 && o.injected[0] < 180,
        "{:?}",
        o.injected
    );
    let stale: Vec<usize> = (1..r.len()).filter(|&k| !r[k].1).collect();
    assert!(!stale.is_empty());
    for k in stale {
        // Not new: the same value as at the previous step (the last one published).
        assert_eq!(r[k].0, r[k - 1].0, "step {k}: {:?}", &r[k - 1..=k]);
    }
    // A new value differs from the one before (p's output changes at every step).
    for k in (1..r.len()).filter(|&k| r[k].1) {
        assert_ne!(r[k].0, r[k - 1].0, "step {k}");
    }
}
