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
            push_row(&mut text, row);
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
/// same float), byte for byte ([`push_f64`]).
pub fn write_row(w: &mut impl Write, row: &Row) -> std::io::Result<()> {
    let mut line = Vec::with_capacity(32 * (2 + ROW_VALUES));
    push_row(&mut line, row);
    w.write_all(&line)
}

/// Appends one row and its newline to `out` ([`write_row`] without the `Write` machinery).
pub fn push_row(out: &mut Vec<u8>, row: &Row) {
    push_f64(out, row.t);
    out.push(b',');
    push_u32(out, row.vessel);
    for &x in &row.v {
        out.push(b',');
        push_f64(out, x);
    }
    out.push(b'\n');
}

/// Appends `n` in decimal.
fn push_u32(out: &mut Vec<u8>, mut n: u32) {
    let mut buf = [0u8; 10];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    out.extend_from_slice(&buf[i..]);
}

/// Whether the shortest digits of the finite `x` could be a tie between two candidates
/// equally near it. A tie at n digits needs the exact value of `x` to have n + 1 <= 18
/// significant digits (the last a 5), which only a float with few binary digits after the
/// point has (`m` * 2^`q`, `m` odd: `m` * 5^-`q` below 10^18), or an integer of 2^53 or
/// more. Rare in a trajectory (0.5, 1.25, ...); such numbers are written by `{}` itself.
fn may_tie(x: f64) -> bool {
    let bits = x.to_bits();
    let (frac, exp) = (bits & ((1 << 52) - 1), ((bits >> 52) & 0x7ff) as i32);
    let (mut m, mut q) = if exp == 0 {
        (frac, -1074)
    } else {
        (frac | (1 << 52), exp - 1075)
    };
    if m == 0 {
        return false;
    }
    let tz = m.trailing_zeros();
    m >>= tz;
    q += tz as i32;
    if q >= 0 {
        return x.abs() >= 9_007_199_254_740_992.0; // 2^53
    }
    // 5^26 > 10^18: the exact value has 19 or more significant digits.
    -q < 26 && u128::from(m) * 5u128.pow((-q) as u32) < 1_000_000_000_000_000_000
}

/// Appends `x` exactly as `format!("{x}")` prints it: the shortest digits that read back
/// as the same float, in plain decimal notation (never an exponent), no `.0` on a whole
/// number, `-0` for negative zero, and `NaN`, `inf`, `-inf`. The digits come from the
/// `ryu` crate (the same shortest, closest digits as the standard library's, several times
/// faster); only their layout is rewritten here.
pub fn push_f64(out: &mut Vec<u8>, x: f64) {
    if !x.is_finite() {
        out.extend_from_slice(if x.is_nan() {
            b"NaN"
        } else if x > 0.0 {
            b"inf"
        } else {
            b"-inf"
        });
        return;
    }
    if may_tie(x) {
        // Two shortest candidates equally near: ryu and `{}` round such a tie differently.
        let _ = write!(out, "{x}");
        return;
    }
    let mut buf = ryu::Buffer::new();
    let s = buf.format_finite(x).as_bytes();
    // ryu writes `[-]digits.digits` for 1e-5 <= |x| < 1e16 and `[-]d[.ddd]e[-]n` outside;
    // zero is `0.0`.
    let Some(e) = s.iter().position(|&c| c == b'e') else {
        // Plain decimal: only a `.0` ending differs from `{}`.
        out.extend_from_slice(s.strip_suffix(b".0").unwrap_or(s));
        return;
    };
    let (mant, exp) = (&s[..e], &s[e + 1..]);
    let (neg, mant) = match mant.split_first() {
        Some((b'-', m)) => (true, m),
        _ => (false, mant),
    };
    let (exp_neg, exp_digits) = match exp.split_first() {
        Some((b'-', d)) => (true, d),
        _ => (false, exp),
    };
    let mut p: i32 = 0;
    for &d in exp_digits {
        p = p * 10 + i32::from(d - b'0');
    }
    if exp_neg {
        p = -p;
    }
    // The significant digits d0 d1 d2 ... mean d0.d1d2... x 10^p.
    let mut digits = [0u8; 17];
    let mut n = 0;
    for &c in mant.iter().filter(|c| c.is_ascii_digit()) {
        digits[n] = c;
        n += 1;
    }
    let digits = &digits[..n];
    if neg {
        out.push(b'-');
    }
    if p < 0 {
        out.extend_from_slice(b"0.");
        out.resize(out.len() + (-p - 1) as usize, b'0');
        out.extend_from_slice(digits);
    } else {
        let int = p as usize + 1;
        if digits.len() <= int {
            out.extend_from_slice(digits);
            out.resize(out.len() + (int - digits.len()), b'0');
        } else {
            out.extend_from_slice(&digits[..int]);
            out.push(b'.');
            out.extend_from_slice(&digits[int..]);
        }
    }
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

    /// A small generator of test values (xorshift64*), so that the test needs no crate.
    struct Bits(u64);
    impl Bits {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
    }

    fn same_as_display(x: f64) {
        let mut out = Vec::new();
        push_f64(&mut out, x);
        assert_eq!(
            std::str::from_utf8(&out).unwrap(),
            format!("{x}"),
            "bits {:#x}",
            x.to_bits()
        );
    }

    #[test]
    fn numbers_are_written_byte_for_byte_as_display_prints_them() {
        let special = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            1e-5,
            9.999e-6,
            1e-7,
            1.5e-300,
            f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            1e15,
            9_999_999_999_999_998.0,
            1e16,
            1.234_567_890_123_456_7e16,
            1e21,
            1e22,
            1.797_693_134_862_315_7e308,
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            123_456.789,
            0.001,
            19.999,
            // Ties between two shortest candidates (ryu rounds them to even, `{}` up).
            f64::from_bits(0x431d_6286_a463_0359),
            2.5,
            0.125,
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for x in special {
            same_as_display(x);
        }
        let mut g = Bits(0x9e37_79b9_7f4a_7c15);
        for _ in 0..300_000 {
            // Any bit pattern (every exponent), and values of a trajectory's sizes.
            same_as_display(f64::from_bits(g.next()));
            let m = (g.next() >> 11) as f64 / (1u64 << 53) as f64;
            let e = (g.next() % 24) as i32 - 12;
            same_as_display((m - 0.5) * 10f64.powi(e));
            same_as_display((g.next() % 20_000) as f64 * 1e-3);
        }
    }

    #[test]
    fn a_row_reads_back_as_the_same_numbers() {
        let mut g = Bits(7);
        for _ in 0..2000 {
            let mut v = [0.0; ROW_VALUES];
            for x in v.iter_mut() {
                *x = f64::from_bits(g.next());
            }
            let r = Row {
                t: (g.next() % 20_000) as f64 * 1e-3,
                vessel: (g.next() % 7) as u32,
                v,
            };
            let mut line = Vec::new();
            write_row(&mut line, &r).unwrap();
            let text = std::str::from_utf8(&line).unwrap();
            let fields: Vec<&str> = text.strip_suffix('\n').unwrap().split(',').collect();
            assert_eq!(fields.len(), 2 + ROW_VALUES);
            assert_eq!(fields[0].parse::<f64>().unwrap().to_bits(), r.t.to_bits());
            assert_eq!(fields[1].parse::<u32>().unwrap(), r.vessel);
            for (f, x) in fields[2..].iter().zip(&r.v) {
                let y: f64 = f.parse().unwrap();
                assert!(
                    y.to_bits() == x.to_bits() || (x.is_nan() && y.is_nan()),
                    "{f}"
                );
            }
        }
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
