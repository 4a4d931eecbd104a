//! The bench's end of one peer: its control pipe and its stdout.

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::process::ChildStdout;

use anyhow::{bail, Context, Result};

/// The bench's end of one peer: its control pipe and its stdout.
pub(super) struct PeerCtl {
    pub(super) index: usize,
    pub(super) pid: u32,
    pub(super) ctl: File,
    pub(super) out: BufReader<ChildStdout>,
}

impl PeerCtl {
    pub(super) fn send(&mut self, line: &str) -> Result<()> {
        self.ctl
            .write_all(format!("{line}\n").as_bytes())
            .with_context(|| {
                format!(
                    "writing to ring member {} (pid {}): it has exited",
                    self.index, self.pid
                )
            })
    }

    /// Reads lines until one starting with `word`; returns the rest of it.
    pub(super) fn expect(&mut self, word: &str) -> Result<String> {
        let mut line = String::new();
        loop {
            line.clear();
            if self.out.read_line(&mut line)? == 0 {
                bail!(
                    "ring member {} (pid {}) exited while the bench waited for {word}",
                    self.index,
                    self.pid
                );
            }
            let l = line.trim_end();
            if let Some(msg) = l.strip_prefix("E ") {
                bail!(
                    "ring member {} (pid {}) failed: {msg}",
                    self.index,
                    self.pid
                );
            }
            if let Some(rest) = l.strip_prefix(word) {
                return Ok(rest.trim().to_owned());
            }
            eprintln!("ring member {}: {l}", self.index);
        }
    }
}
