//! `flotilla soak`: the real-time graph with its periodic checks, against the real binary.

mod common;

use std::time::Duration;

use common::*;

#[test]
fn a_short_soak_checks_every_property_and_passes() {
    let _graph = graph_slot();
    let d = TmpDir::new("soak");
    // The miss-rate limit is lifted: a shared test machine decides misses, not the code.
    let out = launch(
        &[
            "soak",
            "--duration",
            "5",
            "--check-every",
            "1",
            "--max-miss-ppm",
            "1000000",
        ],
        d.path(),
        Duration::from_secs(60),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(d.path());
    let soak = r.soak.as_ref().expect("a soak section");
    let checks = &soak.checks;
    let names: Vec<&str> = checks.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "no process died",
            "memory and descriptors flat",
            "the recorder kept every sample",
            "no sample lost beyond misses and stale inputs",
            "barrier constraint held",
            "deadline-miss rate"
        ]
    );
    assert!(checks.iter().all(|c| c.pass), "{checks:?}");
    assert_eq!(r.soak_passed(), Some(true));
    // Resource checks while all 13 ran: at 1, 2, 3 and 4 s.
    let res = &soak.resources;
    assert!(res.len() >= 3, "{res:?}");
    for c in res {
        assert_eq!(c.tasks.len(), 13);
    }
    assert!(stdout.contains("soak: every check passed"));
    assert_clean(&r);
}

#[test]
fn a_failed_soak_check_exits_1_and_names_it() {
    let _graph = graph_slot();
    let d = TmpDir::new("soak-fail");
    // The paper's printed gains leave the barrier constraint within a second.
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-literal.toml");
    let out = launch(
        &[
            "soak",
            "--config",
            cfg,
            "--duration",
            "3",
            "--check-every",
            "1",
            "--max-miss-ppm",
            "1000000",
        ],
        d.path(),
        Duration::from_secs(60),
    );
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("[FAIL] barrier constraint held"),
        "{stdout}"
    );
    let r = report(d.path());
    let barrier = r
        .soak
        .as_ref()
        .unwrap()
        .checks
        .iter()
        .find(|c| c.name == "barrier constraint held")
        .unwrap();
    assert!(!barrier.pass);
    assert_eq!(r.soak_passed(), Some(false));
    assert_clean(&r);
}
