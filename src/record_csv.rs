//! `trajectory.csv` written by a thread of its own: the recorder hands over rows of
//! numbers in chunks and goes on with the next step, while the writer formats them (the
//! float formatting is most of a recorded step's cost) on the other cpu. Optionally the
//! writer keeps the numbers too, column by column per vessel, so that the plots of an
//! in-process run are drawn from memory instead of parsing the file again.
//!
//! The chunks are recycled (a bounded channel there and back), so a run allocates a few
//! chunks at its start and no more; a writer that falls behind holds the recorder at the
//! next hand-over (the memory stays bounded). Every chunk is flushed to the file once
//! written, and the recorder hands one over every [`crate::record::FLUSH_EVERY_STEPS`]
//! steps: what a run killed at any moment loses stays about that many steps.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

use anyhow::{anyhow, Context, Result};

/// Number of values of a row after `t` and `vessel`.
pub const ROW_VALUES: usize = 33;

/// One trajectory.csv row.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    /// Time (s).
    pub t: f64,
    /// Vessel index.
    pub vessel: u32,
    /// eta, nu, eta_d, z, (lo, hi) interleaved, tau, tau_d, tau_d_hat, nu_hat, theta_norm.
    pub v: [f64; ROW_VALUES],
}

/// trajectory.csv's numbers as the plots read them: vessel id -> columns in the header's
/// order (`t`, `vessel`, then the row's values), rows in the order written.
pub type Columns = BTreeMap<u32, Vec<Vec<f64>>>;

/// What the writer thread returns: the columns kept (when asked).
type Outcome = std::result::Result<Option<Columns>, String>;

/// Chunks on their way to the writer at most (beside the one being written).
const IN_FLIGHT: usize = 2;

/// The recorder's end of the writer thread.
pub struct CsvSink {
    path: PathBuf,
    chunk: Vec<Row>,
    cap: usize,
    tx: Option<SyncSender<Vec<Row>>>,
    back: Receiver<Vec<Row>>,
    thread: Option<JoinHandle<Outcome>>,
    /// The writer's error, once it stopped on one.
    failed: Option<String>,
}

impl CsvSink {
    /// Creates `path` with `header` as its first line and starts the writer; `rows_per_chunk`
    /// is the most rows handed over at once (the recorder's rows between two flushes), and
    /// `keep` keeps the numbers for [`CsvSink::finish`].
    pub fn create(path: &Path, header: &str, rows_per_chunk: usize, keep: bool) -> Result<Self> {
        let mut f =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        writeln!(f, "{header}").with_context(|| format!("cannot write {}", path.display()))?;
        let (tx, rx) = sync_channel::<Vec<Row>>(IN_FLIGHT);
        let (back_tx, back) = sync_channel::<Vec<Row>>(IN_FLIGHT + 2);
        let shown = path.display().to_string();
        let thread = std::thread::Builder::new()
            .name("trajectory.csv".into())
            .spawn(move || writer(f, rx, back_tx, keep).map_err(|e| format!("{shown}: {e}")))
            .context("cannot start the trajectory.csv writer thread")?;
        let cap = rows_per_chunk.max(1);
        Ok(Self {
            path: path.to_path_buf(),
            chunk: Vec::with_capacity(cap),
            cap,
            tx: Some(tx),
            back,
            thread: Some(thread),
            failed: None,
        })
    }

    /// Adds a row; hands the chunk over when it is full.
    #[inline]
    pub fn push(&mut self, row: Row) -> Result<()> {
        self.chunk.push(row);
        if self.chunk.len() >= self.cap {
            self.flush()?;
        }
        Ok(())
    }

    /// Hands the rows so far to the writer, which writes and flushes them to the file.
    pub fn flush(&mut self) -> Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let next = self
            .back
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(self.cap));
        let full = std::mem::replace(&mut self.chunk, next);
        let sent = self.tx.as_ref().map(|tx| tx.send(full).is_ok());
        if sent != Some(true) {
            return Err(self.writer_error());
        }
        Ok(())
    }

    /// The writer's error (it stopped, so it is joined here).
    fn writer_error(&mut self) -> anyhow::Error {
        self.tx = None;
        if self.failed.is_none() {
            self.failed = Some(match self.thread.take().map(JoinHandle::join) {
                Some(Ok(Err(e))) => e,
                Some(Ok(Ok(_))) | None => format!("{}: the writer stopped", self.path.display()),
                Some(Err(_)) => format!("{}: the writer panicked", self.path.display()),
            });
        }
        anyhow!("{}", self.failed.clone().unwrap_or_default())
    }

    /// Writes the last rows, waits for the writer and returns the columns it kept (`None`
    /// when not asked to keep them).
    pub fn finish(mut self) -> Result<Option<Columns>> {
        self.flush()?;
        self.tx = None; // the writer ends when the channel closes
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(Ok(c))) => Ok(c),
            Some(Ok(Err(e))) => Err(anyhow!("{e}")),
            Some(Err(_)) => Err(anyhow!("{}: the writer panicked", self.path.display())),
            None => Err(anyhow!(
                "{}",
                self.failed
                    .clone()
                    .unwrap_or_else(|| "the writer stopped".into())
            )),
        }
    }
}

/// The writer thread: formats each chunk, writes and flushes it, keeps its numbers when
/// asked and returns the chunk for reuse.
fn writer(
    mut f: File,
    rx: Receiver<Vec<Row>>,
    back: SyncSender<Vec<Row>>,
    keep: bool,
) -> std::io::Result<Option<Columns>> {
    let mut text: Vec<u8> = Vec::with_capacity(1 << 20);
    let mut cols: Columns = BTreeMap::new();
    while let Ok(mut chunk) = rx.recv() {
        text.clear();
        for row in &chunk {
            write_row(&mut text, row)?;
        }
        f.write_all(&text)?;
        if keep {
            for row in &chunk {
                let c = cols
                    .entry(row.vessel)
                    .or_insert_with(|| vec![Vec::new(); 2 + ROW_VALUES]);
                c[0].push(row.t);
                c[1].push(f64::from(row.vessel));
                for (c, &x) in c[2..].iter_mut().zip(row.v.iter()) {
                    c.push(x);
                }
            }
        }
        chunk.clear();
        let _ = back.try_send(chunk);
    }
    f.flush()?;
    Ok(keep.then_some(cols))
}

/// One row as Rust's `{}` prints each number (the shortest text that reads back as the
/// same float).
pub fn write_row(w: &mut impl Write, row: &Row) -> std::io::Result<()> {
    write!(w, "{},{}", row.t, row.vessel)?;
    for x in &row.v {
        write!(w, ",{x}")?;
    }
    writeln!(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: usize, vessel: u32) -> Row {
        let mut v = [0.0; ROW_VALUES];
        for (j, x) in v.iter_mut().enumerate() {
            *x = (k * 31 + j) as f64 / 7.0 - 3.0;
        }
        v[5] = f64::NAN;
        Row {
            t: k as f64 * 1e-3,
            vessel,
            v,
        }
    }

    #[test]
    fn the_file_holds_every_row_in_order_and_the_columns_match_it() {
        let d = std::env::temp_dir().join(format!("flotilla-csv-sink-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let path = d.join("t.csv");
        // A chunk of 7 rows: hand-overs by size and by flush both happen.
        let mut s = CsvSink::create(&path, "h", 7, true).unwrap();
        let mut expected = b"h\n".to_vec();
        for k in 0..50 {
            for vessel in 0..3 {
                let r = row(k, vessel);
                write_row(&mut expected, &r).unwrap();
                s.push(r).unwrap();
            }
            if k % 11 == 0 {
                s.flush().unwrap();
            }
        }
        let cols = s.finish().unwrap().expect("kept");
        assert_eq!(std::fs::read(&path).unwrap(), expected);
        assert_eq!(cols.len(), 3);
        for (vessel, c) in &cols {
            assert_eq!(c.len(), 2 + ROW_VALUES);
            for (k, &t) in c[0].iter().enumerate() {
                let r = row(k, *vessel);
                assert_eq!(t, r.t);
                assert_eq!(c[1][k], f64::from(*vessel));
                for j in 0..ROW_VALUES {
                    let (a, b) = (c[2 + j][k], r.v[j]);
                    assert!(a == b || (a.is_nan() && b.is_nan()), "{a} {b}");
                }
            }
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_writer_that_cannot_write_reports_the_file() {
        // /dev/full takes the open and fails every write: the header's at once, or a
        // chunk's later; either error names the file.
        let e = match CsvSink::create(Path::new("/dev/full"), "h", 4, false) {
            Err(e) => e,
            Ok(mut s) => {
                let mut err = None;
                for k in 0..100 {
                    if let Err(e) = s.push(row(k, 0)) {
                        err = Some(e);
                        break;
                    }
                }
                match err {
                    Some(e) => e,
                    None => s.finish().expect_err("the writes fail"),
                }
            }
        };
        assert!(format!("{e:#}").contains("/dev/full"), "{e:#}");
    }
}
