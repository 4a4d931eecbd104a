//! What the servo's integration tests share: their run folders, the processes a launch
//! left behind, reading a report, and running the binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The servo binary under test.
pub const SERVO: &str = env!("CARGO_BIN_EXE_servo");

/// A fresh folder for one test of `group`.
pub fn folder(group: &str, test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("servo-{group}-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Processes whose command line mentions `dir` (the task processes of a launch into it).
pub fn processes_in(dir: &Path) -> Vec<u32> {
    use flotilla_runtime::procfs;
    let needle = dir.display().to_string();
    procfs::pids()
        .into_iter()
        .filter(|&pid| pid != std::process::id())
        .filter(|&pid| procfs::cmdline(pid).is_some_and(|c| c.contains(&needle)))
        .collect()
}

/// A JSON file, or a panic naming it.
pub fn json(path: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&t).unwrap()
}

/// Runs `servo` with `args` to its end, output captured; returns its pid and output.
pub fn run(args: &[&std::ffi::OsStr]) -> (u32, Output) {
    let child = Command::new(SERVO)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    (pid, child.wait_with_output().unwrap())
}
