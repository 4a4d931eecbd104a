//! Issue 15's convergence figures against the in-process executor and the real process
//! graph: re-convergence after eq 74's steps, true against measured error under sensor
//! noise, and a 200-ms freeze of the machine as an event the observers recover from.

mod common;

use std::time::Duration;

use common::*;
use flotilla::config::Config;
use flotilla::exec::inprocess;
use flotilla_tasks::convergence::EventKind;
use flotilla_tasks::disturbance::DisturbanceKind;

#[test]
fn under_eq74_every_step_is_an_event_the_do_recovers_from_within_100_ms() {
    let mut c = Config::paper();
    c.disturbance.kind = DisturbanceKind::Eq74;
    let r = inprocess::run(&c, None).unwrap();
    for (who, m) in r
        .vessels
        .iter()
        .enumerate()
        .map(|(i, m)| (format!("vessel {i}"), m))
        .chain([("fleet".to_string(), &r.fleet)])
    {
        let steps: Vec<_> = m
            .convergence
            .events
            .iter()
            .filter(|e| e.kind == EventKind::DisturbanceStep)
            .collect();
        // The switches at 6 and 14 s (the one at 0 is the start-up).
        let times: Vec<f64> = steps.iter().map(|e| e.start_s).collect();
        assert_eq!(times, vec![6.0, 14.0], "{who}");
        for e in &steps {
            let d = e.do_reconverged_s.unwrap_or(f64::INFINITY);
            assert!(
                d < 0.1,
                "{who}: DO re-converged {d} s after the step at {}",
                e.start_s
            );
            assert!(e.hgo_reconverged_s.is_some(), "{who}: {e:?}");
        }
        // The report does not call the DO unconverged: it converged first long before the
        // first step, and the old figure (the last entry) is kept beside it.
        let first = m.do_convergence_s.expect("the DO converges");
        assert!(first < 6.0, "{who}: {first}");
        let last = m.convergence.do_last_entry_s.expect("a last entry");
        assert!(
            last > first,
            "{who}: the last entry {last} follows the steps"
        );
        let f = m.convergence.do_in_band_fraction.unwrap();
        assert!(f > 0.9 && f < 1.0, "{who}: in band {f}");
    }
}

#[test]
fn without_noise_the_true_ratio_is_the_measured_one_and_with_1_cm_both_are_reported() {
    let c = Config::paper();
    let r = inprocess::run(&c, None).unwrap();
    assert_eq!(
        r.fleet.true_constraint_ratio.to_bits(),
        r.fleet.constraint_ratio.to_bits(),
        "the same arithmetic on the same pose"
    );
    // 1 cm of position noise (a GNSS receiver): the measured error carries the noise, the
    // true pose does not.
    let mut n = Config::paper();
    n.hgo.noise_std = [0.01, 0.01, 0.0];
    n.validate("test").unwrap();
    let r = inprocess::run(&n, None).unwrap();
    let (meas, tru) = (r.fleet.constraint_ratio, r.fleet.true_constraint_ratio);
    assert!(tru.is_finite() && meas.is_finite());
    assert!(meas > tru, "measured {meas} vs true {tru}");
    let s = flotilla::sim::summary(&n, &r, "in-process").to_value();
    assert_eq!(s["metrics"]["constraint_ratio"].as_f64(), Some(meas));
    assert_eq!(s["metrics"]["true_constraint_ratio"].as_f64(), Some(tru));
    // The barrier's verdict is the true ratio's.
    let want = if tru < 1.0 {
        "completed"
    } else {
        "constraint_violated"
    };
    assert_eq!(s["outcome"], want, "{}", s["verdict"]);
    // And only the true one's: a measured violation alone is no verdict, a true one is.
    let mut m = r.fleet.clone();
    (m.constraint_ratio, m.true_constraint_ratio) = (1.26, 0.55);
    assert_eq!(flotilla::sim::outcome(&m).0.to_string(), "completed");
    (m.constraint_ratio, m.true_constraint_ratio) = (0.5, 1.1);
    assert_eq!(
        flotilla::sim::outcome(&m).0.to_string(),
        "constraint_violated"
    );
}

#[test]
fn the_noise_configuration_holds_the_true_barrier_through_1_cm_of_noise() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/noise-1cm.toml");
    let c = Config::load(std::path::Path::new(path)).unwrap();
    assert_eq!(c.hgo.noise_std, [0.01, 0.01, 0.0]);
    let r = inprocess::run(&c, None).unwrap();
    let (meas, tru) = (r.fleet.constraint_ratio, r.fleet.true_constraint_ratio);
    assert!(tru < 1.0 && meas > tru, "true {tru}, measured {meas}");
    assert_eq!(flotilla::sim::outcome(&r.fleet).0.to_string(), "completed");
}

#[test]
fn a_200_ms_freeze_in_real_time_is_an_event_the_observers_recover_from() {
    let _graph = graph_slot();
    let d = TmpDir::new("conv-freeze");
    let l = Launch::start(&["launch", "--duration", "4"], d.path());
    // About 1.6 s into the run.
    freeze_graph(
        l.pid(),
        5,
        Duration::from_millis(2500),
        Duration::from_millis(200),
    );
    let out = l.wait(Duration::from_secs(60));
    let r = report(d.path());
    let err = String::from_utf8_lossy(&out.stderr);
    let ev = &r.timing_vs_convergence.events;
    let stall = ev
        .iter()
        .filter(|e| e.kind == EventKind::Stall)
        .max_by(|a, b| (a.end_s - a.start_s).total_cmp(&(b.end_s - b.start_s)))
        .unwrap_or_else(|| panic!("no stall among the events {ev:?}; {err}"));
    assert!(
        stall.end_s - stall.start_s >= 0.15,
        "the freeze is the stall: {stall:?}"
    );
    let by = stall
        .reconverged_by_s
        .unwrap_or_else(|| panic!("the observers re-converge after the freeze: {stall:?}"));
    assert!(by >= stall.end_s && by < r.duration_s, "{stall:?}");
    assert!(stall.do_reconverged_s.is_some() && stall.hgo_reconverged_s.is_some());
    // The same event in the graph run's metrics, and the printed report names it.
    let m = r.metrics.as_ref().unwrap();
    assert!(m
        .convergence
        .events
        .iter()
        .any(|e| e.kind == EventKind::Stall && e.start_s == stall.start_s));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("event: stall at"), "{stdout}");
    assert_clean(&r);
}
