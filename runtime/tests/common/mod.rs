//! Shared test scaffolding: per-test run isolation with guaranteed cleanup.
#![allow(dead_code)]

use flotilla_runtime::RunId;
use std::path::PathBuf;

/// Removes the run's shared memory and root folder when dropped, also on panic.
/// Declare it first in a test so it is dropped last.
pub struct RunGuard(pub RunId);

impl RunGuard {
    pub fn new(tag: &str) -> RunGuard {
        RunGuard(RunId::new_unique(tag))
    }
}

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.0.cleanup();
    }
}

pub fn helper() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_flotilla-runtime-helper"))
}

/// Arguments that hand the run to the helper: `<mode> <prefix> <root> rest...`.
pub fn run_args(mode: &str, run: &RunId, rest: &[&str]) -> Vec<String> {
    let mut v = vec![
        mode.to_owned(),
        run.prefix.clone(),
        run.root.to_string_lossy().into_owned(),
    ];
    v.extend(rest.iter().map(|s| s.to_string()));
    v
}

/// True if `pid` exists and is not a zombie.
pub fn process_running(pid: u32) -> bool {
    flotilla_runtime::procfs::alive(pid)
}
