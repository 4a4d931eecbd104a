//! The start gate: a launcher starts its children, waits until every one of them is ready
//! (ports open, real-time setup done), and only then fixes the common epoch T0 and hands
//! it to all of them at once.
//!
//! A fixed start-up allowance cannot be right on a shared machine: too short, and a
//! slow-starting task finds its first releases already past and the loop starts with a
//! stall; too long, and every launch waits for nothing. With the gate, T0 lies a small,
//! fixed margin after the slowest child was ready.
//!
//! The protocol, per child: it creates the file `<root>/ready/<name>` when ready, then
//! blocks reading one line from its stdin, the epoch in CLOCK_MONOTONIC ns. The launcher
//! polls the folder (it is not real-time) and writes the line to every child's stdin
//! (see [`crate::SpawnOptions::pipe_stdin`]).

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

/// Errors of the start gate.
#[derive(Debug, thiserror::Error)]
pub enum GateError {
    /// The ready file could not be written.
    #[error("cannot announce readiness in {path}")]
    Announce {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Reading the epoch from stdin failed.
    #[error("cannot read the epoch from stdin")]
    Read(#[source] std::io::Error),
    /// Stdin closed before an epoch came: the launcher went away or gave up.
    #[error("stdin closed before the launcher sent the epoch")]
    Closed,
    /// The line was not an epoch.
    #[error("the launcher sent {0:?} where an epoch (ns) was expected")]
    Garbled(String),
}

/// The folder of the ready files under a run's root folder.
pub fn ready_dir(root: &Path) -> PathBuf {
    root.join("ready")
}

/// Child side: announces that `name` is ready, then blocks until the epoch arrives on
/// stdin and returns it.
pub fn announce_and_await(root: &Path, name: &str) -> Result<u64, GateError> {
    announce(root, name)?;
    read_epoch(&mut std::io::stdin().lock())
}

/// Child side, first half: creates `<root>/ready/<name>`.
pub fn announce(root: &Path, name: &str) -> Result<(), GateError> {
    let dir = ready_dir(root);
    let path = dir.join(name);
    std::fs::create_dir_all(&dir)
        .and_then(|_| std::fs::write(&path, b""))
        .map_err(|source| GateError::Announce { path, source })
}

/// Child side, second half: reads one line holding the epoch (ns).
pub fn read_epoch(input: &mut impl BufRead) -> Result<u64, GateError> {
    let mut line = String::new();
    let n = input.read_line(&mut line).map_err(GateError::Read)?;
    if n == 0 {
        return Err(GateError::Closed);
    }
    line.trim()
        .parse()
        .map_err(|_| GateError::Garbled(line.trim_end().to_string()))
}

/// Launcher side: the names that have not announced readiness yet.
pub fn not_ready<'a>(root: &Path, names: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let dir = ready_dir(root);
    names
        .into_iter()
        .filter(|n| !dir.join(n).exists())
        .collect()
}

/// Launcher side: sends the epoch to one child.
pub fn send_epoch(to: &mut impl Write, epoch_ns: u64) -> std::io::Result<()> {
    writeln!(to, "{epoch_ns}")?;
    to.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_epoch_sent_is_the_epoch_read_and_bad_lines_are_refused() {
        let mut buf = Vec::new();
        send_epoch(&mut buf, 1_234_567_890_123).unwrap();
        assert_eq!(read_epoch(&mut &buf[..]).unwrap(), 1_234_567_890_123);
        assert!(matches!(read_epoch(&mut &b""[..]), Err(GateError::Closed)));
        match read_epoch(&mut &b"soon\n"[..]) {
            Err(GateError::Garbled(s)) => assert_eq!(s, "soon"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn readiness_is_seen_per_name() {
        let root = std::env::temp_dir().join(format!("flotilla-gate-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        assert_eq!(not_ready(&root, ["a", "b"]), ["a", "b"]);
        announce(&root, "b").unwrap();
        assert_eq!(not_ready(&root, ["a", "b"]), ["a"]);
        announce(&root, "a").unwrap();
        assert!(not_ready(&root, ["a", "b"]).is_empty());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
