//! The fleet's deployment shape (`[deployment] shape = "vessels"`, issue 18): the same
//! variant in-process and in the lockstep process graph gives the same result, and it
//! reports the leader's staleness per vessel.

mod common;

use std::time::Duration;

use common::*;

const VESSELS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-vessels.toml");

#[test]
fn the_vessels_shape_is_the_same_in_process_and_in_lockstep() {
    let _graph = graph_slot();
    let (a, b) = (TmpDir::new("shape-ls"), TmpDir::new("shape-ip"));
    let args = [
        "--config",
        VESSELS,
        "--duration",
        "1",
        "--record-every",
        "1",
    ];
    let mut la = vec!["launch", "--mode", "lockstep"];
    la.extend_from_slice(&args);
    let r = report_of_success(&launch(&la, a.path(), Duration::from_secs(80)), a.path());
    let mut sa = vec!["sim"];
    sa.extend_from_slice(&args);
    let out = bin().args(&sa).arg("--out").arg(b.path()).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ta = std::fs::read(a.path().join("trajectory.csv")).unwrap();
    let tb = std::fs::read(b.path().join("trajectory.csv")).unwrap();
    assert!(ta.len() > 1000);
    assert!(
        ta == tb,
        "the lockstep trajectory differs from the in-process one"
    );
    let sim = flotilla::report::Summary::read(b.path()).unwrap();
    assert_eq!(r.output_digest.as_deref(), Some(sim.output_digest.as_str()));
    assert_eq!(r.inprocess_output_digest, sim.output_digest);
    // 5 vessels: leader, plant, recorder and six tasks each.
    assert_eq!(r.tasks.len(), 33);
    // The leader's staleness, per vessel, equal in both: at 20 Hz and 1 ms over the delay
    // edge, no broadcast at step 0, then one update per 50 steps (at steps 1, 51, ...),
    // the other 49 on a held one, never older than 50 steps.
    let (lr, ls) = (r.leader.expect("report.json leader"), sim.leader.unwrap());
    assert_eq!(lr, ls);
    assert_eq!(lr.len(), 5);
    for s in &lr {
        assert_eq!((s.updates, s.stale_cycles), (20, 979), "{s:?}");
        assert_eq!(
            (s.longest_stale_cycles, s.lost, s.no_leader_cycles),
            (49, 0, 1)
        );
        assert!(s.age_max_s > 0.0498 && s.age_max_s < 0.0502, "{s:?}");
    }
    assert_clean(&report(a.path()));
}

#[test]
fn paper_vessels_toml_is_the_paper_with_the_shape() {
    let v = flotilla::config::Config::load(std::path::Path::new(VESSELS)).unwrap();
    assert!(v.vessel_shape());
    let mut as_paper = v.clone();
    as_paper.deployment = Default::default();
    // The file keeps the placement by hand it was written with (the paper's default is
    // now "auto"); its other fields were the paper's and still are.
    let mut paper = flotilla::config::Config::paper();
    paper.graph.tasks.pin_by_hand();
    assert_eq!(as_paper, paper);
}
