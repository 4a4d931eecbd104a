//! `configs/barrier-stress.toml`: the scenario where the barrier is what keeps the
//! constraint. `flotilla sim --compare --config` on it must show scenarios 1 and 3 (no
//! barrier) leaving the bound and scenarios 2 and 4 (BLF) inside it, under every
//! disturbance of the comparison.

use std::path::Path;
use std::process::Command;

#[test]
fn only_the_barrier_scenarios_keep_the_constraint_of_barrier_stress() {
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/barrier-stress.toml");
    // The file loads, and every initial error lies strictly inside the initial bound
    // (the loader refuses it otherwise).
    flotilla::config::Config::load(&cfg).expect("barrier-stress.toml is valid");
    let out = std::env::temp_dir().join(format!("flotilla-test-{}-stress", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_flotilla"))
        .args(["sim", "--compare", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("compare.json")).unwrap()).unwrap();
    let tables = doc["tables"].as_array().expect("tables");
    let kinds: Vec<&str> = tables
        .iter()
        .map(|t| t["disturbance"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["none", "eq73"], "every disturbance of --compare");
    for t in tables {
        let rows = t["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 4);
        for r in rows {
            let s = r["scenario"].as_u64().unwrap();
            // A non-finite ratio is written as null: it is no held constraint.
            let ratio = r["metrics"]["constraint_ratio"]
                .as_f64()
                .unwrap_or(f64::INFINITY);
            let barrier = s == 2 || s == 4;
            assert!(
                if barrier { ratio < 1.0 } else { ratio > 1.0 },
                "{}: scenario {s} has max |z|/bound {ratio}",
                t["disturbance"]
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}
