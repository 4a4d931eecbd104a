//! `flotilla runs` against the real binary.

mod common;

use common::*;

/// `flotilla runs` lists a folder of runs newest first, with a sim's figures, and says
/// what is wrong with a broken or partial folder instead of failing; an old-style name
/// (`<kind>-<unix seconds>-<pid>`) still gives the kind and start.
#[test]
fn runs_lists_recorded_runs_and_tolerates_broken_folders() {
    let d = TmpDir::new("runs-list");
    let runs = d.path().join("runs");
    let sim = runs.join("sim-1781234567-42");
    let out = bin()
        .args(["sim", "--duration", "0.5", "--out", sim.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Newer (by name), broken and partial folders.
    let broken = runs.join("2030-01-02T03-04-05-launch");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("report.json"), b"{ not json").unwrap();
    let partial = runs.join("2030-01-02T03-04-06-soak");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(partial.join("trajectory.csv"), b"t\n").unwrap();
    std::fs::write(runs.join("a-file"), b"x").unwrap();
    let out = bin()
        .args(["runs", "--dir", runs.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    assert!(
        lines[1].contains("2030-01-02T03-04-06-soak") && lines[1].contains("partial"),
        "{text}"
    );
    assert!(
        lines[2].contains("2030-01-02T03-04-05-launch") && lines[2].contains("unreadable"),
        "{text}"
    );
    assert!(
        lines[3].contains("sim-1781234567-42") && lines[3].contains("completed"),
        "{text}"
    );
    assert!(lines[4].starts_with("3 runs"), "{text}");
    // The sim's figures are its summary's.
    let rows = flotilla::runs::list(&runs).unwrap();
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sim.join("summary.json")).unwrap()).unwrap();
    let m = &s["metrics"];
    assert_eq!(rows[2].kind, "sim");
    assert_eq!(rows[2].started.unwrap().timestamp(), 1_781_234_567);
    assert_eq!(rows[2].ratio, m["true_constraint_ratio"].as_f64());
    let iae = ["x", "y", "psi"]
        .iter()
        .map(|k| m["iae"][k].as_f64().unwrap())
        .sum::<f64>()
        / 3.0;
    assert_eq!(rows[2].iae, Some(iae));
    // A folder that does not exist is an error naming it, not a panic.
    let out = bin()
        .args(["runs", "--dir", "/nonexistent/runs"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/runs"));
}
