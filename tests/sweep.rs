//! `flotilla sweep` on a tiny grid: plausible, monotone results.

mod common;

use common::*;

/// `flotilla sweep ARGS --out OUT`, run to its end.
fn sweep(out: &std::path::Path, args: &[&str]) -> std::process::Output {
    bin()
        .arg("sweep")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// Asserts that a command succeeded, showing its stderr if not.
fn assert_ok(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_tiny_sweep_gives_plausible_results() {
    let _graph = graph_slot();
    let d = TmpDir::new("sweep");
    let out = sweep(
        d.path(),
        &[
            "--duration",
            "4",
            "--seeds",
            "3",
            "--drops",
            "0,0.3",
            "--delays",
            "0,32",
            "--stalls",
            "0,200",
            "--uncertainties",
            "0,0.3",
            "--spot-checks",
            "delay=4",
        ],
    );
    assert_ok(&out);
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("sweep.json")).unwrap()).unwrap();
    let pts = s["points"].as_array().unwrap();
    let get = |factor: &str, value: f64, obs: &str| {
        pts.iter()
            .find(|p| {
                p["factor"] == factor && p["value"].as_f64() == Some(value) && p["observer"] == obs
            })
            .unwrap_or_else(|| panic!("{factor} {value} {obs}"))
            .clone()
    };
    // More misses never improve the constraint ratio on average over the seeds.
    let (d0, d3) = (get("drop", 0.0, "applied"), get("drop", 0.3, "applied"));
    assert!(
        d3["constraint_ratio"].as_f64().unwrap() >= d0["constraint_ratio"].as_f64().unwrap() - 1e-3
    );
    assert!(
        (d3["late_share"].as_f64().unwrap() - 0.3).abs() < 0.02,
        "drop share measured"
    );
    let (s0, s200) = (get("stall", 0.0, "applied"), get("stall", 200.0, "applied"));
    assert!(
        s200["constraint_ratio"].as_f64().unwrap()
            >= s0["constraint_ratio"].as_f64().unwrap() - 1e-3
    );
    assert!(s200["late_share"].as_f64().unwrap() > 0.0);
    // Ideal points equal the ideal run; a 32-step delay hurts the observer fed the computed command.
    assert_eq!(d0["constraint_ratio"], s["ideal"]["constraint_ratio"]);
    let (c0, c32) = (
        get("delay", 0.0, "computed"),
        get("delay", 32.0, "computed"),
    );
    assert!(c32["iae"].as_f64().unwrap() > c0["iae"].as_f64().unwrap());
    assert_eq!(s["first_failures"].as_array().unwrap().len(), 5);
    // The model-uncertainty axis: no model error is the ideal run; 30 % is another plant.
    let (u0, u3) = (
        get("uncertainty", 0.0, "applied"),
        get("uncertainty", 0.3, "applied"),
    );
    assert_eq!(u0["constraint_ratio"], s["ideal"]["constraint_ratio"]);
    assert_ne!(u3["iae"], u0["iae"]);
    assert!(u3["constraint_ratio"].as_f64().unwrap() < 1.0);
    // The spot check ran the real graph with a 4-cycle transport delay in every controller:
    // harmless in-process, and the real-time run kept the barrier too.
    let spots = s["spot_checks"].as_array().unwrap();
    assert_eq!(spots.len(), 1);
    let c = &spots[0];
    assert_eq!(
        (c["factor"].as_str(), c["value"].as_f64()),
        (Some("delay"), Some(4.0))
    );
    assert!(c["inprocess"]["constraint_ratio"].as_f64().unwrap() < 1.0);
    let rt = c["constraint_ratio"].as_f64().unwrap();
    assert!(rt > 0.0 && rt < 1.0, "real-time ratio {rt}");
    let run = std::path::PathBuf::from(c["run"].as_str().unwrap());
    let rep = report(&run);
    assert_eq!(rep.outcome, "completed");
    assert_clean(&rep);
    let png = std::fs::read(d.path().join("sweep.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);
}

#[test]
fn a_leader_link_point_runs_on_seven_hosts_beside_its_inprocess_point() {
    let _graph = graph_slot();
    let d = TmpDir::new("sweep-leader");
    let args = |spots: &str| {
        let a = [
            "--duration",
            "3",
            "--seeds",
            "1",
            "--drops",
            "0",
            "--delays",
            "0",
            "--stalls",
            "0",
            "--uncertainties",
            "none",
            "--noise",
            "none",
            "--spot-checks",
            "none",
            "--leader-link",
            "--leader-spots",
            spots,
        ];
        sweep(d.path(), &a)
    };
    // A delay the in-process side cannot express (whole broadcasts) is refused first.
    let bad = args("delay=30");
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("delay 30"), "{err}");
    assert!(!d.path().join("sweep.json").exists());
    assert_ok(&args("loss=0.2,rate=5"));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("sweep.json")).unwrap()).unwrap();
    let spots = s["leader_spots"].as_array().unwrap();
    assert_eq!(spots.len(), 2);
    // A 5-Hz leader reports its status every 10 of its cycles, 2 s apart: the watchdog
    // waits for two of them and does not stop it (it did at 1 s).
    let slow = &spots[1];
    assert_eq!(
        (slow["factor"].as_str(), slow["value"].as_f64()),
        (Some("rate"), Some(5.0))
    );
    let outcome = slow["outcome"].as_str().unwrap();
    assert!(!outcome.contains("stopped publishing"), "{slow}");
    // 5 Hz, 3 s, 5 vessels: about 75 broadcasts forwarded.
    assert!(slow["leader_arrived"].as_u64().unwrap() >= 50, "{slow}");
    let c = &spots[0];
    assert_eq!(c["factor"], "loss");
    assert_eq!(c["inprocess"]["factor"], "loss");
    // The vessel hosts' bridges dropped about a fifth of the leader's broadcasts
    // (20 Hz, 3 s, 5 vessels: about 300 in all) and forwarded the rest.
    let (lost, arrived) = (
        c["leader_injected_lost"].as_u64().unwrap(),
        c["leader_arrived"].as_u64().unwrap(),
    );
    let share = lost as f64 / (lost + arrived).max(1) as f64;
    assert!(arrived > 150 && (0.08..0.35).contains(&share), "{c}");
    // A lost broadcast leaves a controller on one more than a period old.
    assert!(c["age_max_s"].as_f64().unwrap() > 0.06, "{c}");
    let ratio = c["true_constraint_ratio"].as_f64().unwrap();
    assert!(ratio > 0.0 && ratio.is_finite(), "{c}");
    assert!(c["outcome"].is_string(), "{c}");
    let iso = c["isolation"].as_str().unwrap();
    assert!(iso == "netns" || iso == "none", "{c}");
    let r: serde_json::Value = serde_json::from_slice(
        &std::fs::read(std::path::Path::new(c["run"].as_str().unwrap()).join("report.json"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(r["leftovers"], serde_json::json!([]), "{}", r["leftovers"]);
    assert_eq!(r["hosts"].as_array().unwrap().len(), 7);
}
