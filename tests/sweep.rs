//! `flotilla sweep` on a tiny grid: plausible, monotone results.

mod common;

use common::*;

#[test]
fn a_tiny_sweep_gives_plausible_results() {
    let d = TmpDir::new("sweep");
    let out = bin()
        .args([
            "sweep",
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
        ])
        .arg("--out")
        .arg(d.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
