use super::*;
use crate::graph::{Edge, GraphSpec, TaskSpec, LOCAL_HOST};

fn task(name: &str, period_us: u64, inputs: &[Edge]) -> TaskSpec {
    TaskSpec {
        name: name.into(),
        kind: name.split('.').next().unwrap().into(),
        index: 0,
        period_ns: period_us * 1000,
        phase_ns: 0,
        deadline_ns: 0,
        policy: Default::default(),
        cpu: None,
        priority: None,
        inputs: inputs.to_vec(),
        output: name.into(),
        drain: false,
        host: LOCAL_HOST.into(),
        trigger: None,
        auto_cpu: true,
        auto_priority: true,
    }
}

/// The paper's shape with `n` vessels: plant -> sensor -> observer.i -> controller.i ->
/// (delay) plant, and a drain recorder.
fn fleet(n: usize) -> Graph {
    let mut tasks = vec![
        task(
            "plant",
            1000,
            &(0..n)
                .map(|i| Edge::delayed(format!("controller.{i}")))
                .collect::<Vec<_>>(),
        ),
        task("sensor", 1000, &[Edge::on("plant")]),
    ];
    for i in 0..n {
        tasks.push(task(
            &format!("observer.{i}"),
            1000,
            &[Edge::on("sensor"), Edge::on("plant")],
        ));
    }
    for i in 0..n {
        tasks.push(task(
            &format!("controller.{i}"),
            1000,
            &[Edge::on("sensor"), Edge::on(format!("observer.{i}"))],
        ));
    }
    let mut rec = task(
        "recorder",
        10_000,
        &[Edge::on("plant"), Edge::on("controller.0")],
    );
    rec.drain = true;
    tasks.push(rec);
    Graph::structure(GraphSpec {
        tick_ns: 1_000_000,
        tasks,
        hosts: vec![],
    })
    .unwrap()
}

fn est(g: &Graph, c_us: u64) -> Vec<Estimate> {
    (0..g.len())
        .map(|_| Estimate {
            step_ns: 0,
            c_ns: c_us * 1000,
            from: "calibration",
        })
        .collect()
}

fn all(g: &Graph) -> Vec<usize> {
    (0..g.len()).collect()
}

#[test]
fn priorities_are_deadline_monotonic_and_producers_outrank_consumers() {
    // Five tasks of four deadlines, none feeding the next out of deadline order.
    let mut spec = GraphSpec {
        tick_ns: 100_000,
        tasks: vec![
            task("slow", 10_000, &[]),
            task("fast", 500, &[]),
            task("mid", 2000, &[Edge::on("fast")]),
            task("mid2", 2000, &[Edge::on("mid")]),
            task("tight", 4000, &[]),
        ],
        hosts: vec![],
    };
    spec.tasks[4].deadline_ns = 1_000_000; // period 4 ms, deadline 1 ms
    let g = Graph::structure(spec).unwrap();
    let p = priorities(&g, &all(&g), 80);
    let p: Vec<i32> = p.into_iter().map(Option::unwrap).collect();
    for a in 0..g.len() {
        for b in 0..g.len() {
            if deadline_ns(&g, a) < deadline_ns(&g, b) {
                assert!(p[a] > p[b], "{a} {b} {p:?}");
            }
        }
    }
    // Equal deadlines: the producer first.
    assert!(p[2] > p[3], "{p:?}");
    assert_eq!(p, vec![76, 80, 78, 77, 79]);
    // Hand-set ones are left alone; a task without `auto_priority` gets none.
    let mut spec = g.spec.clone();
    spec.tasks[0].priority = Some(99);
    spec.tasks[0].auto_priority = false;
    let g = Graph::structure(spec).unwrap();
    let p = priorities(&g, &all(&g), 80);
    assert_eq!(p[0], None);
    assert_eq!(p[1], Some(80));
    // Never below 1.
    let p = priorities(&g, &all(&g), 2);
    assert!(p.iter().flatten().all(|&x| x >= 1), "{p:?}");
}

#[test]
fn along_trigger_edges_a_consumer_outranks_the_producer_that_releases_it() {
    // The fleet with the chained releases: sensor by the plant's block, observer i by the
    // sensor's, controller i by observer i's.
    let n = 3;
    let mut spec = fleet(n).spec.clone();
    for t in spec.tasks.iter_mut() {
        t.trigger = match t.kind.as_str() {
            "sensor" => Some("plant".into()),
            "observer" => Some("sensor".into()),
            "controller" => Some(t.name.replace("controller", "observer")),
            _ => None,
        };
    }
    let g = Graph::structure(spec).unwrap();
    let h = trigger_heights(&g);
    let at = |n: &str| g.spec.tasks.iter().position(|t| t.name == n).unwrap();
    assert_eq!(h[at("plant")], 3);
    assert_eq!(h[at("sensor")], 2);
    assert_eq!(h[at("observer.1")], 1);
    assert_eq!(h[at("controller.1")], 0);
    let p = priorities(&g, &all(&g), 80);
    let prio = |n: &str| p[at(n)].unwrap();
    for i in 0..n {
        let (o, c) = (format!("observer.{i}"), format!("controller.{i}"));
        assert_eq!(prio(&c), 80, "{p:?}");
        assert_eq!(prio(&o), 79, "{p:?}");
    }
    assert_eq!(prio("sensor"), 78);
    assert_eq!(prio("plant"), 77);
    // The same graph without triggers keeps producers above consumers.
    let g = fleet(n);
    assert!(trigger_heights(&g).iter().all(|&x| x == 0));
    let p = priorities(&g, &all(&g), 80);
    let prio = |n: &str| p[at(n)].unwrap();
    assert!(prio("plant") > prio("sensor") && prio("sensor") > prio("observer.0"));
    assert!(prio("observer.0") > prio("controller.0"));
}

#[test]
fn the_fleet_gets_levels_by_depth_and_its_vessels_chains_stay_on_one_cpu() {
    let g = fleet(6);
    let plan = Plan::new(&g, &all(&g), &est(&g, 25), &[0, 1], &Default::default());
    let by = |n: &str| plan.tasks.iter().find(|t| t.name == n).unwrap().clone();
    assert_eq!(by("plant").priority, Some(80));
    assert_eq!(by("sensor").priority, Some(79));
    assert_eq!(by("observer.3").priority, Some(78));
    assert_eq!(by("controller.3").priority, Some(77));
    // The recorder (a drain task) is off the real-time path: not placed.
    assert!(plan.tasks.iter().all(|t| t.name != "recorder"));
    for i in 0..6 {
        let (o, c) = (by(&format!("observer.{i}")), by(&format!("controller.{i}")));
        assert_eq!(o.cpu, c.cpu, "vessel {i}");
        assert!(o.cpu_auto && o.priority_auto);
    }
    // Balanced: 14 tasks of 25 us, 7 on each cpu.
    assert_eq!(plan.cpus.len(), 2);
    for l in &plan.cpus {
        assert_eq!(l.tasks, 7, "{l:?}");
        assert!((l.utilization - 0.175).abs() < 1e-9);
        assert!(l.schedulable);
    }
    assert_eq!(plan.verdict, Verdict::Schedulable);
    assert!(plan.refusal().is_none() && plan.warning().is_none());
    // One cpu holds everything.
    let one = Plan::new(&g, &all(&g), &est(&g, 25), &[3], &Default::default());
    assert!(one.tasks.iter().all(|t| t.cpu == Some(3)));
}

#[test]
fn hand_pinned_tasks_stay_and_count_on_their_cpu() {
    let mut spec = fleet(2).spec;
    for t in spec.tasks.iter_mut().take(2) {
        t.cpu = Some(1);
        t.auto_cpu = false;
    }
    let g = Graph::structure(spec).unwrap();
    let plan = Plan::new(&g, &all(&g), &est(&g, 100), &[0, 1], &Default::default());
    let cpu = |n: &str| plan.tasks.iter().find(|t| t.name == n).unwrap().cpu;
    assert_eq!(cpu("plant"), Some(1));
    assert_eq!(cpu("sensor"), Some(1));
    assert!(!plan.tasks[0].cpu_auto);
    // cpu 1 holds 0.2 already: the first vessel goes to cpu 0, the second to the least
    // loaded then (cpu 0 at 0.2 ties cpu 1 at 0.2: the first).
    assert_eq!(cpu("observer.0"), Some(0));
    assert_eq!(cpu("controller.0"), Some(0));
    assert_eq!(plan.chosen("plant"), (None, Some(80)));
    assert_eq!(plan.chosen("observer.0"), (Some(0), Some(78)));
}

#[test]
fn a_chain_that_fits_nowhere_is_split_and_an_overload_is_refused_naming_cpu_and_figures() {
    // 50 vessels of 25 us on two cpus: 102 tasks, 2.55 ms of work per 1-ms period.
    let g = fleet(50);
    let plan = Plan::new(&g, &all(&g), &est(&g, 25), &[0, 1], &Default::default());
    assert_eq!(plan.verdict, Verdict::Unschedulable);
    let e = plan.refusal().expect("refused");
    assert!(!e.contains('\n'), "{e}");
    for want in [
        "cpu 0:",
        "cpu 1:",
        "51 tasks",
        "utilization 1.275",
        "bound 0.6",
        "fails",
    ] {
        assert!(e.contains(want), "{e} lacks {want}");
    }
    // Warned, not refused.
    let o = PlacementOptions {
        schedulability: Schedulability::Warn,
        ..Default::default()
    };
    assert_eq!(plan.cpus[0].capacity, 1.0);
    let plan = Plan::new(&g, &all(&g), &est(&g, 25), &[0, 1], &o);
    assert!(plan.refusal().is_none());
    assert!(plan.warning().unwrap().contains("started anyway"));
    // A chain larger than a cpu is split into its tasks.
    let mut spec = fleet(1).spec;
    spec.tasks[2].inputs = vec![Edge::on("sensor")];
    let g = Graph::structure(spec).unwrap();
    let mut e = est(&g, 10);
    e[2].c_ns = 600_000; // observer.0
    e[3].c_ns = 600_000; // controller.0
    let plan = Plan::new(&g, &all(&g), &e, &[0, 1], &Default::default());
    let cpu = |n: &str| plan.tasks.iter().find(|t| t.name == n).unwrap().cpu;
    assert_ne!(cpu("observer.0"), cpu("controller.0"));
    assert_eq!(plan.verdict, Verdict::Schedulable, "{}", plan.summary());
}

#[test]
fn above_the_bound_but_within_the_analysis_is_a_warning() {
    // 12 tasks of 70 us on one cpu: U = 0.84, above the bound for 12 (0.71), and one
    // period (equal periods) holds all 12: R = 840 us.
    let g = fleet(5);
    let plan = Plan::new(&g, &all(&g), &est(&g, 70), &[0], &Default::default());
    assert_eq!(plan.verdict, Verdict::AboveBound);
    assert!(plan.refusal().is_none());
    let w = plan.warning().unwrap();
    assert!(
        w.contains("above the Liu-Layland bound") && w.contains("cpu 0: 12 tasks"),
        "{w}"
    );
    let worst = plan.cpus[0].worst.clone().unwrap();
    assert_eq!(worst.1, Some(840_000));
}

#[test]
fn a_cpu_past_the_kernels_real_time_share_is_unschedulable_though_its_analysis_passes() {
    // 12 tasks of 80 us on one cpu: U = 0.96, every response within 1 ms (960 us), but
    // above the 0.95 that sched_rt_runtime_us leaves SCHED_FIFO by default.
    let g = fleet(5);
    let o = PlacementOptions {
        capacity: Some(0.95),
        ..Default::default()
    };
    let plan = Plan::new(&g, &all(&g), &est(&g, 80), &[0], &o);
    assert_eq!(plan.cpus[0].worst.clone().unwrap().1, Some(960_000));
    assert_eq!(plan.verdict, Verdict::Unschedulable);
    let e = plan.refusal().unwrap();
    assert!(
        e.contains("above the 0.95") && e.contains("analysis passes"),
        "{e}"
    );
    // Unlimited: schedulable (above the bound).
    let plan = Plan::new(&g, &all(&g), &est(&g, 80), &[0], &Default::default());
    assert_eq!(plan.verdict, Verdict::AboveBound);
    let cap = rt_capacity();
    assert!(cap > 0.0 && cap <= 1.0, "{cap}");
}
