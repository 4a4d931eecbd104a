//! `flotilla doctor`: the preflight as a user runs it (table and JSON), and `--strict`.

mod common;

use common::{bin, TmpDir};

#[test]
fn doctor_prints_every_check_with_a_verdict_and_writes_the_same_as_json() {
    let dir = TmpDir::new("doctor");
    let json = dir.path().join("doctor.json");
    let out = bin()
        .args(["doctor", "--json"])
        .arg(&json)
        .output()
        .expect("flotilla runs");
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    let checks: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(checks.len(), 11);
    let (mut ok, mut warn, mut bad, mut unknown) = (0, 0, 0, 0);
    for c in &checks {
        let name = c["name"].as_str().unwrap();
        let verdict = c["verdict"].as_str().unwrap();
        let advice = c["advice"].as_str().unwrap();
        match verdict {
            "ok" => ok += 1,
            "warn" => warn += 1,
            "bad" => bad += 1,
            "unknown" => unknown += 1,
            v => panic!("{name}: verdict {v}"),
        }
        assert_eq!(advice.is_empty(), verdict == "ok", "{c}");
        // The table has a row for it, and the advice under it.
        assert!(text.contains(name), "{name} not in\n{text}");
        if !advice.is_empty() {
            assert!(
                text.contains(&format!("-> {advice}")),
                "{name}'s advice not in\n{text}"
            );
        }
    }
    let summary = format!("{ok} ok, {warn} to improve, {bad} bad, {unknown} unknown");
    assert!(text.contains(&summary), "{summary} not in\n{text}");
    // --strict fails exactly when a check is bad.
    let strict = bin().args(["doctor", "--strict"]).output().unwrap();
    assert_eq!(strict.status.code(), Some(i32::from(bad > 0)), "{strict:?}");
}

#[test]
fn doctor_names_the_file_it_cannot_write() {
    let out = bin()
        .args(["doctor", "--json", "/nonexistent-dir/doctor.json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("/nonexistent-dir/doctor.json"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
