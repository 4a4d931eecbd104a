//! Hostile and broken input against the real binary: values that would overflow the
//! loop, files that never end, crafted run folders, folders holding other files, and runs
//! whose barrier breaks. Each is refused with one line naming what is wrong, or ends with
//! an outcome that says the truth (never `completed` with exit 0).

mod common;

use std::process::Output;

use common::*;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// One line on stderr, exit 2, no panic.
fn refused(out: &Output) -> String {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn a_value_that_would_overflow_the_loop_is_refused_naming_the_field() {
    let d = TmpDir::new("hostile-1e308");
    for (from, to, field) in [
        (
            "tau_max = [200.0, 200.0, 50.0]",
            "tau_max = [1e308, 200.0, 50.0]",
            "controller.tau_max[0]",
        ),
        (
            "c3 = [260.0, 340.0, 28.0]",
            "c3 = [260.0, 1e300, 28.0]",
            "controller.c3[1]",
        ),
    ] {
        let text = paper_toml();
        assert!(text.contains(from), "configs/paper.toml holds {from}");
        let cfg = d.path().join("big.toml");
        std::fs::write(&cfg, text.replace(from, to)).unwrap();
        let out_dir = d.path().join("out");
        let out = bin()
            .args(["sim", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        let err = refused(&out);
        assert!(err.contains(field) && err.contains("1e9"), "{err}");
        assert!(!out_dir.exists(), "nothing written");
    }
}

#[test]
fn a_file_without_end_is_refused_without_reading_it_all() {
    let out = bin()
        .args(["sim", "--config", "/dev/zero"])
        .output()
        .unwrap();
    let err = refused(&out);
    assert!(
        err.contains("/dev/zero") && err.contains("larger than"),
        "{err}"
    );
}

#[test]
fn a_crafted_run_folder_is_refused_by_replay_like_a_users_file() {
    let d = TmpDir::new("hostile-replay");
    // A real run folder's configuration, then a value no user file may hold.
    let run = d.path().join("run");
    let out = bin()
        .args(["sim", "--duration", "0.01", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let path = run.join("config.resolved.json");
    let mut cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    cfg["controller"]["tau_max"][2] = serde_json::json!(1e308);
    std::fs::write(&path, serde_json::to_vec(&cfg).unwrap()).unwrap();
    let out = bin().arg("replay").arg(&run).output().unwrap();
    let err = stderr(&out);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("config.resolved.json") && err.contains("controller.tau_max[2]"),
        "{err}"
    );
}

#[test]
fn an_output_folder_holding_other_files_is_refused_unless_forced() {
    let d = TmpDir::new("hostile-out");
    let out_dir = d.path().join("mine");
    std::fs::create_dir_all(&out_dir).unwrap();
    std::fs::write(out_dir.join("notes.txt"), b"keep me").unwrap();
    let out = bin()
        .args(["sim", "--duration", "0.01", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    let err = refused(&out);
    assert!(
        err.contains("not empty") && err.contains("notes.txt") && err.contains("--force"),
        "{err}"
    );
    assert!(!out_dir.join("summary.json").exists());
    let out = bin()
        .args(["sim", "--duration", "0.01", "--force", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(out_dir.join("summary.json").exists());
    assert_eq!(
        std::fs::read(out_dir.join("notes.txt")).unwrap(),
        b"keep me"
    );
    // A folder that holds a run is never written over, forced or not.
    let out = bin()
        .args(["sim", "--duration", "0.01", "--force", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    refused(&out);
}

#[test]
fn a_broken_barrier_is_the_outcome_with_exit_1_not_a_completed_run() {
    let d = TmpDir::new("hostile-barrier");
    // The paper's printed gains leave the barrier within a second (NOTES.md).
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-literal.toml");
    let out = bin()
        .args(["sim", "--duration", "3", "--config", cfg, "--out"])
        .arg(d.path().join("run"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("run/summary.json")).unwrap()).unwrap();
    assert_eq!(s["outcome"], "constraint_violated", "{s}");
    assert!(
        s["verdict"].as_str().unwrap().contains("max |z|/bound"),
        "{}",
        s["verdict"]
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout
            .lines()
            .next()
            .unwrap()
            .starts_with("outcome: constraint_violated"),
        "{stdout}"
    );
    // The default setup holds it: completed, exit 0.
    let out = bin()
        .args(["sim", "--duration", "3", "--out"])
        .arg(d.path().join("ok"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("ok/summary.json")).unwrap()).unwrap();
    assert_eq!(s["outcome"], "completed", "{s}");
}

#[test]
fn a_non_utf8_output_folder_is_refused_with_a_clear_message() {
    use std::os::unix::ffi::OsStrExt;
    let d = TmpDir::new("hostile-utf8");
    let mut bytes = d.path().as_os_str().as_bytes().to_vec();
    bytes.extend_from_slice(b"/run-\xff");
    let out_dir = std::ffi::OsStr::from_bytes(&bytes);
    let out = bin()
        .args(["sim", "--duration", "0.01", "--out"])
        .arg(out_dir)
        .output()
        .unwrap();
    let err = refused(&out);
    assert!(err.contains("not valid UTF-8"), "{err}");
    assert!(!std::path::Path::new(out_dir).exists(), "nothing written");
}
