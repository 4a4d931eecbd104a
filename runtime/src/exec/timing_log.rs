//! The timing log of a real-time task, for replay: one fixed-width record of
//! `u64` words per cycle with the cycle's release, wake-up, output and completion times
//! (CLOCK_MONOTONIC ns) and the sequence number of every input sample its step used.
//!
//! The log is preallocated (and written through, so its pages are resident before the
//! first cycle) and filled in place: no allocation or I/O in the cycle. It is written to
//! `<run>/timing/<task>.bin` when the task ends. A log that fills up stops recording and
//! says so (`FLAG_TRUNCATED`); replay then covers the logged beginning of the run.
//!
//! File layout (little-endian `u64` words): `MAGIC`, `FORMAT`, the task's index in the
//! graph, its number of inputs, record width W, record count R, epoch (ns), period (ns),
//! flags, then R records of W words.

use std::path::{Path, PathBuf};

/// A timing log that cannot be written or read.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct TimingLogError(String);

type Result<T> = core::result::Result<T, TimingLogError>;

macro_rules! bail {
    ($($t:tt)*) => { return Err(TimingLogError(format!($($t)*))) };
}

/// "No sample": the input was absent (or, for a plant command, not fresh).
pub const NONE: u64 = u64::MAX;
/// First word of every timing log.
pub const MAGIC: u64 = u64::from_le_bytes(*b"FLTIMLOG");
/// Layout version of the file (bump when a record changes).
pub const FORMAT: u64 = 2;
const HEADER_WORDS: usize = 9;

/// The log filled up: later cycles are not in it.
pub const FLAG_TRUNCATED: u64 = 1;
/// The task was a restart (joined the running graph, perhaps resumed from a saved state).
pub const FLAG_RESTARTED: u64 = 2;

/// Words common to every record.
pub mod col {
    /// Cycle index k.
    pub const K: usize = 0;
    /// Release time (ns).
    pub const RELEASE: usize = 1;
    /// Wake-up time (ns).
    pub const WAKE: usize = 2;
    /// Time the step's output was computed, after its inputs were read and just before
    /// it was published (ns); replay orders every task's steps by it.
    pub const OUTPUT: usize = 3;
    /// Time the cycle's work ended (ns).
    pub const DONE: usize = 4;
    /// The base tick of the release.
    pub const TICK: usize = 5;
    /// Time the step returned (ns; `NONE`: the task did not step). Without injected
    /// faults the step's output is published at once (`OUTPUT`); with them it may be
    /// published later, in another cycle, or never.
    pub const STEP: usize = 6;
    /// First of one word per input: the seq of the sample the step used (`NONE`: absent).
    pub const INPUTS: usize = 7;
}

/// Record width of a task with `inputs` inputs.
pub fn width(inputs: usize) -> usize {
    col::INPUTS + inputs
}

/// Path of a task's timing log in a run folder.
pub fn path(run_dir: &Path, task: &str) -> PathBuf {
    run_dir.join("timing").join(format!("{task}.bin"))
}

/// A task's timing log being filled (one record per cycle).
pub struct TimingLog {
    words: Vec<u64>,
    width: usize,
    len: usize,
    flags: u64,
}

impl TimingLog {
    /// A log for up to `records` cycles of `width` words (0 records: logging off).
    pub fn new(width: usize, records: usize) -> Self {
        Self {
            // Written through (not just reserved) so the pages are resident now and the
            // process's memory does not grow during the run.
            words: vec![NONE; width * records],
            width,
            len: 0,
            flags: 0,
        }
    }

    /// Marks the log as that of a restarted task.
    pub fn set_restarted(&mut self) {
        self.flags |= FLAG_RESTARTED;
    }

    /// Appends one record (`width` words); once the log is full, records are dropped and
    /// the log is marked truncated.
    #[inline]
    pub fn push(&mut self, rec: &[u64]) {
        let start = self.len * self.width;
        if start + self.width > self.words.len() {
            if !self.words.is_empty() {
                self.flags |= FLAG_TRUNCATED;
            }
            return;
        }
        self.words[start..start + self.width].copy_from_slice(&rec[..self.width]);
        self.len += 1;
    }

    /// Writes the log to `path` (nothing when logging was off).
    pub fn write(&self, path: &Path, task: usize, epoch_ns: u64, period_ns: u64) -> Result<()> {
        if self.words.is_empty() {
            return Ok(());
        }
        let header = [
            MAGIC,
            FORMAT,
            task as u64,
            (self.width - col::INPUTS) as u64,
            self.width as u64,
            self.len as u64,
            epoch_ns,
            period_ns,
            self.flags,
        ];
        let mut bytes = Vec::with_capacity((HEADER_WORDS + self.len * self.width) * 8);
        for w in header.iter().chain(&self.words[..self.len * self.width]) {
            bytes.extend_from_slice(&w.to_le_bytes());
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| TimingLogError(format!("cannot create {}: {e}", dir.display())))?;
        }
        std::fs::write(path, bytes)
            .map_err(|e| TimingLogError(format!("cannot write {}: {e}", path.display())))
    }
}

/// A timing log read back.
#[derive(Debug, Clone)]
pub struct LoadedLog {
    /// The task's index in the graph.
    pub task: usize,
    /// Record width.
    pub width: usize,
    /// Epoch of the run (ns).
    pub epoch_ns: u64,
    /// Period (ns).
    pub period_ns: u64,
    /// `FLAG_*` bits.
    pub flags: u64,
    words: Vec<u64>,
}

impl LoadedLog {
    /// Reads `path` and checks it is the log of task `task` with `inputs` inputs.
    pub fn read(path: &Path, task: usize, inputs: usize) -> Result<Self> {
        let bytes = std::fs::read(path)
            .map_err(|e| TimingLogError(format!("cannot read {}: {e}", path.display())))?;
        if bytes.len() % 8 != 0 || bytes.len() < HEADER_WORDS * 8 {
            bail!(
                "{}: not a timing log (size {} bytes)",
                path.display(),
                bytes.len()
            );
        }
        let words: Vec<u64> = bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        if words[0] != MAGIC {
            bail!("{}: not a timing log (bad magic)", path.display());
        }
        if words[1] != FORMAT {
            bail!(
                "{}: timing log format {} but this build reads format {FORMAT}",
                path.display(),
                words[1]
            );
        }
        let w = width(inputs);
        if words[2] != task as u64 || words[3] != inputs as u64 || words[4] != w as u64 {
            bail!(
                "{}: the log is of task {} with {} inputs; expected task {task} with {inputs} (a log from another configuration?)",
                path.display(),
                words[2],
                words[3]
            );
        }
        let len = words[5] as usize;
        if words.len() != HEADER_WORDS + len * w {
            bail!(
                "{}: the header says {len} records but the file holds {} words",
                path.display(),
                words.len() - HEADER_WORDS
            );
        }
        Ok(Self {
            task,
            width: w,
            epoch_ns: words[6],
            period_ns: words[7],
            flags: words[8],
            words: words[HEADER_WORDS..].to_vec(),
        })
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.words.len() / self.width
    }

    /// Whether the log is empty.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// Record `r`.
    pub fn record(&self, r: usize) -> &[u64] {
        &self.words[r * self.width..(r + 1) * self.width]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation() {
        let dir = std::env::temp_dir().join(format!("flotilla-tlog-{}", std::process::id()));
        let p = path(&dir, "observer.1");
        let w = width(2);
        let mut log = TimingLog::new(w, 2);
        for k in 0..3u64 {
            let mut r = vec![NONE; w];
            r[col::K] = k;
            r[col::INPUTS] = 10 + k;
            log.push(&r);
        }
        log.write(&p, 3, 7, 1_000_000).unwrap();
        let l = LoadedLog::read(&p, 3, 2).unwrap();
        assert_eq!(l.len(), 2);
        assert_eq!(l.record(1)[col::K], 1);
        assert_eq!(l.record(1)[col::INPUTS], 11);
        assert_eq!(l.record(1)[col::INPUTS + 1], NONE);
        assert_eq!(l.flags & FLAG_TRUNCATED, FLAG_TRUNCATED);
        assert_eq!((l.epoch_ns, l.period_ns), (7, 1_000_000));
        let e = LoadedLog::read(&p, 4, 2).unwrap_err();
        assert!(e.to_string().contains("expected task 4"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn off_log_writes_nothing() {
        let dir = std::env::temp_dir().join(format!("flotilla-tlog-off-{}", std::process::id()));
        let p = path(&dir, "sensor");
        let mut log = TimingLog::new(width(1), 0);
        log.push(&[0; 8]);
        log.write(&p, 0, 0, 1).unwrap();
        assert!(!p.exists());
    }
}
