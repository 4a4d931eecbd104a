//! `flotilla replay`: a recorded real-time run re-run in-process reproduces its trajectory,
//! a tampered timing log does not, and what cannot be replayed is refused clearly.

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;

fn replay(dir: &Path) -> std::process::Output {
    bin().arg("replay").arg(dir).output().unwrap()
}

fn replay_doc(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("replay/replay.json")).unwrap()).unwrap()
}

fn launch_ok(args: &[&str], out: &Path) {
    let o = launch(args, out, Duration::from_secs(60));
    assert!(
        o.status.success(),
        "launch failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_clean(&report(out));
}

fn assert_reproduced(out: &Path) -> serde_json::Value {
    let o = replay(out);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "replay failed: {text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let doc = replay_doc(out);
    let c = &doc["comparison"];
    assert_eq!(doc["matched"], true, "{doc}");
    assert_eq!(doc["same_build"], true, "{doc}");
    // Every block every task published, reproduced: the run's output digest.
    assert_eq!(doc["digest_matched"], true, "{doc}");
    assert_eq!(
        doc["output_digest"].as_str(),
        report(out).output_digest.as_deref(),
        "{doc}"
    );
    assert!(c["rows_recorded"].as_u64().unwrap() > 0);
    assert_eq!(c["rows_compared"], c["rows_recorded"], "{doc}");
    assert!(c["max_abs_diff"].as_f64().unwrap() <= 1e-9, "{doc}");
    assert!(text.contains("reproduced"), "{text}");
    doc
}

#[test]
fn a_real_time_run_replays_to_its_trajectory_and_a_tampered_log_does_not() {
    let _graph = graph_slot();
    let d = TmpDir::new("replay-plain");
    let out = d.path().join("run");
    launch_ok(&["launch", "--duration", "2"], &out);
    assert_reproduced(&out);
    // Replaying into the run's own folder would write over its trajectory: refused.
    let before = std::fs::read(out.join("trajectory.csv")).unwrap();
    let o = bin()
        .arg("replay")
        .arg(&out)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already holds a run"));
    assert_eq!(std::fs::read(out.join("trajectory.csv")).unwrap(), before);

    // The replay follows the log: give controller.0 the previous disturbance estimate at
    // one mid-run cycle and the trajectory no longer matches.
    let p = out.join("timing/controller.0.bin");
    let mut b = std::fs::read(&p).unwrap();
    let word = |i: usize| u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap());
    let (width, records) = (word(4) as usize, word(5) as usize);
    assert!(records > 1500, "{records} records");
    // Record words: k, release, wake, output, done, tick, step, then one seq per input
    // (sensor, disturbance).
    let (k_col, in1_col) = (0, 8);
    let r = (1000..records)
        .find(|&r| word(9 + r * width + in1_col) != u64::MAX && word(9 + r * width + 6) != u64::MAX)
        .expect("a cycle that used an estimate");
    let k = word(9 + r * width + k_col);
    let at = (9 + r * width + in1_col) * 8;
    let older = word(9 + r * width + in1_col) - 1;
    b[at..at + 8].copy_from_slice(&older.to_le_bytes());
    std::fs::write(&p, &b).unwrap();
    let o = replay(&out);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let doc = replay_doc(&out);
    assert_eq!(doc["matched"], false);
    let first = doc["comparison"]["first_mismatch"].as_array().unwrap();
    // The first difference is at or after the tampered cycle (rows are read by their time:
    // a late recorder may have skipped a plant block, so row numbers are not times).
    let row = first[0].as_u64().unwrap() as usize;
    let text = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let t: f64 = text
        .lines()
        .nth(row + 1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        t >= k as f64 * 1e-3 - 0.02,
        "row {row} at t = {t}, tampered k {k}"
    );
}

#[test]
fn a_run_with_timing_injection_and_a_numeric_fault_replays() {
    let _graph = graph_slot();
    let d = TmpDir::new("replay-inject");
    let cfg = d.path().join("inject.toml");
    let toml = paper_toml()
        + r#"
[inject]
tasks = ["controller"]
delay_prob = 0.05
delay_us = 700.0
drop_prob = 0.2
transport_delay_cycles = 3
stall_prob = 0.002
stall_cycles = 30
seed = 11

[faults]
nan_task = "controller.1"
nan_at_s = 1.0
"#;
    std::fs::write(&cfg, toml).unwrap();
    let out = d.path().join("run");
    launch_ok(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "2",
        ],
        &out,
    );
    let rep = report(&out);
    let faults = serde_json::to_string(&rep).unwrap();
    assert!(faults.contains("non-finite"), "the fault fired: {faults}");
    assert_reproduced(&out);
}

#[test]
fn replay_refuses_what_it_cannot_replay() {
    let d = TmpDir::new("replay-bad");
    // Not a run folder.
    let o = replay(&d.path().join("nothing-here"));
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("not a run folder"), "{e}");
    // A sim run has no timing log.
    let sim = d.path().join("sim");
    let s = bin()
        .args(["sim", "--duration", "0.2", "--out"])
        .arg(&sim)
        .output()
        .unwrap();
    assert!(s.status.success());
    let o = replay(&sim);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("no timing log for task plant"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    // A bad tolerance.
    let o = bin()
        .arg("replay")
        .arg(&sim)
        .arg("--tolerance=-1")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--tolerance"));
}
