//! `flotilla soak`: the real-time graph with its periodic checks, against the real binary.

mod common;

use std::time::Duration;

use common::*;

/// `flotilla soak` of `cfg` for `duration` s with checks every second and the miss-rate
/// limit lifted, into `out`, with `extra` arguments; killed after `timeout`.
fn soak(
    cfg: &str,
    duration: &str,
    extra: &[&str],
    out: &std::path::Path,
    timeout: u64,
) -> std::process::Output {
    let mut args = vec![
        "soak",
        "--config",
        cfg,
        "--duration",
        duration,
        "--check-every",
        "1",
        "--max-miss-ppm",
        "1000000",
    ];
    args.extend_from_slice(extra);
    launch(&args, out, Duration::from_secs(timeout))
}

#[test]
fn a_short_soak_checks_every_property_and_passes() {
    let _graph = graph_slot();
    let d = TmpDir::new("soak");
    // The miss-rate limit and the timing margins' factor are lifted: a shared test
    // machine decides misses and jitter, not the code.
    let cfg = paper_with(d.path(), "soak", "[budget]\nmin_margin = 0.0\n");
    let run = d.path().join("run");
    let junit = d.path().join("soak.xml");
    let out = soak(
        cfg.to_str().unwrap(),
        "5",
        &["--junit", junit.to_str().unwrap()],
        &run,
        60,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&run);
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
            "deadline-miss rate",
            "timing margins"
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
    // The JUnit file: one passing case per check, in order.
    let cases = junit_cases(&junit);
    let case_names: Vec<&str> = cases.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(case_names, names);
    assert!(cases.iter().all(|c| c.1.is_none()), "{cases:?}");
    assert_clean(&r);
}

/// The test cases of a JUnit XML file, parsed by Python's `xml.etree` (an XML parser
/// that is not ours): each case's name and, if it failed, its failure's message. Also
/// checks the suite's `tests` and `failures` counts against the cases.
fn junit_cases(path: &std::path::Path) -> Vec<(String, Option<String>)> {
    let script = r#"
import json, sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
assert root.tag == "testsuites", root.tag
(suite,) = root.findall("testsuite")
cases = suite.findall("testcase")
fails = [c.find("failure") for c in cases]
assert int(suite.get("tests")) == len(cases)
assert int(suite.get("failures")) == sum(f is not None for f in fails)
print(json.dumps([[c.get("name"), None if f is None else f.get("message")] for c, f in zip(cases, fails)]))
"#;
    let out = std::process::Command::new("python3")
        .args(["-c", script])
        .arg(path)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_failed_soak_check_exits_1_and_names_it() {
    let _graph = graph_slot();
    let d = TmpDir::new("soak-fail");
    // The paper's printed gains leave the barrier constraint within a second.
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-literal.toml");
    let out = soak(cfg, "3", &[], d.path(), 60);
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

/// The timing budget: the report holds finite margins of the measured timing against the
/// control's tolerances, and a factor above them fails the soak, naming the check.
#[test]
fn a_margin_below_the_configured_factor_fails_the_soak() {
    let _graph = graph_slot();
    let d = TmpDir::new("soak-margin");
    // No real run keeps a margin of 1e9 (the longest tolerance is 60 s against a cycle).
    let cfg = paper_with(
        d.path(),
        "margin",
        "[budget]\nmin_margin = 1e9\nstall_onsets_s = [0.1, 1.0]\n",
    );
    let run = d.path().join("run");
    let junit = d.path().join("soak.xml");
    let out = soak(
        cfg.to_str().unwrap(),
        "2",
        &["--junit", junit.to_str().unwrap()],
        &run,
        90,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("[FAIL] timing margins"), "{stdout}");
    assert!(stdout.contains("below budget.min_margin"), "{stdout}");
    let r = report(&run);
    let m = r.margins.as_ref().expect("margins");
    for x in [&m.stall, &m.lateness, &m.misses] {
        assert!(x.margin.is_finite() && x.margin >= 0.0, "{m:?}");
        assert!(x.measured.is_finite() && x.tolerated.is_finite(), "{m:?}");
    }
    // The stall tolerance is the least over the onsets searched, each a real bracket.
    let t = &m.tolerances;
    assert_eq!(t.stall_onsets.len(), 2);
    let least = t
        .stall_onsets
        .iter()
        .map(|o| o.tolerated_s)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(t.stall_s, least);
    assert!(t.stall_s > 0.0 && t.runs > 0, "{t:?}");
    for o in &t.stall_onsets {
        if let Some(b) = o.broke_at_s {
            assert!(b > o.tolerated_s, "{o:?}");
        }
    }
    // At least one vessel-cycle: a gap between fresh commands is never shorter.
    assert!(m.stall.measured >= 0.001 - 1e-12);
    let soak = r.soak.as_ref().unwrap();
    let c = soak
        .checks
        .iter()
        .find(|c| c.name == "timing margins")
        .unwrap();
    assert!(!c.pass);
    assert_eq!(r.soak_passed(), Some(false));
    // The JUnit file: one case per check, the failed one with the check's figures.
    let cases = junit_cases(&junit);
    assert_eq!(cases.len(), soak.checks.len());
    for (case, check) in cases.iter().zip(&soak.checks) {
        assert_eq!(case.0, check.name);
        assert_eq!(
            case.1.as_deref(),
            (!check.pass).then_some(check.detail.as_str())
        );
    }
    assert!(cases.iter().any(|c| c.0 == "timing margins"
        && c.1
            .as_ref()
            .is_some_and(|m| m.contains("below budget.min_margin"))));
    assert!(std::fs::read_to_string(run.join("report.md"))
        .unwrap()
        .contains("## Timing margins"));
    assert_clean(&r);
}
