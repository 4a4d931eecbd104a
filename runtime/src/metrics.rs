//! Timing metrics: preallocated HDR histograms, counters, summaries, `.hgrm` files and a wire
//! format for sending histograms from a child process to the launcher.
//!
//! All histograms cover 1 ns .. 60 s with 3 significant digits and never resize, so
//! recording is a bounded array update: no allocation, no lock, no I/O. Values above 60 s
//! are clamped to the top bucket.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Lowest value a histogram distinguishes, in ns.
pub const HIST_LOW_NS: u64 = 1;
/// Highest value a histogram records without clamping, in ns (60 s).
pub const HIST_HIGH_NS: u64 = 60_000_000_000;
/// Significant decimal digits kept by every histogram.
pub const HIST_SIGFIG: u8 = 3;

/// Errors of metrics I/O and (de)serialisation.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Writing or reading a file failed.
    #[error("metrics file {path:?}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Serialising a histogram failed.
    #[error("cannot serialise histogram: {0}")]
    Serialize(String),
    /// Deserialising a histogram failed.
    #[error("cannot deserialise histogram: {0}")]
    Deserialize(String),
    /// Base64 text is malformed.
    #[error("malformed base64 at byte {0}")]
    Base64(usize),
    /// Merging histograms failed (incompatible ranges).
    #[error("cannot merge histograms: {0}")]
    Merge(String),
}

/// A new empty histogram with the runtime's fixed settings (1 ns .. 60 s, 3 digits, no
/// auto-resize).
pub fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(HIST_LOW_NS, HIST_HIGH_NS, HIST_SIGFIG)
        .expect("constant histogram bounds are valid");
    h.auto(false);
    h
}

/// Selected percentiles of a histogram, in ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Number of recorded values.
    pub count: u64,
    /// Smallest recorded value (0 when empty).
    pub min: u64,
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest recorded value (0 when empty).
    pub max: u64,
    /// Arithmetic mean, rounded to ns.
    pub mean: u64,
}

impl Percentiles {
    /// Reads the percentiles off `h` (all zero when `h` is empty).
    pub fn from_histogram(h: &Histogram<u64>) -> Percentiles {
        if h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            count: h.len(),
            min: h.min(),
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            mean: h.mean().round() as u64,
        }
    }
}

/// Timing statistics of one periodic task: release jitter, execution and response time
/// histograms and event counters. Preallocated at construction.
#[derive(Debug, Clone)]
pub struct TaskMetrics {
    /// wake - release, ns.
    pub jitter: Histogram<u64>,
    /// end - wake, ns.
    pub exec: Histogram<u64>,
    /// end - release, ns.
    pub response: Histogram<u64>,
    /// Completed cycles.
    pub cycles: u64,
    /// Cycles whose response exceeded the relative deadline.
    pub deadline_misses: u64,
    /// Releases skipped because they passed entirely while the task was late.
    pub skipped: u64,
    /// Inputs found older than expected.
    pub stale_inputs: u64,
}

impl Default for TaskMetrics {
    fn default() -> Self {
        Self::new()
    }
}

/// Cycles a [`CycleBatch`] holds before it adds them to the histograms.
pub const CYCLE_BATCH: usize = 256;

/// Records cycles into a [`TaskMetrics`] with the counters at once and the histograms in
/// batches of [`CYCLE_BATCH`].
///
/// Each of a task's three histograms touches its own cache lines on every record. When
/// eleven other processes run on the same core between two cycles (a lockstep step), those
/// lines are cold every time, and recording cost microseconds per step of the paper's
/// graph (docs/BENCHMARKS.md). A batch stores the cycle in a small array and adds the whole batch one histogram
/// at a time, with its lines warm. The histograms are behind by fewer than
/// [`CYCLE_BATCH`] cycles until [`CycleBatch::flush`], which must be called before they
/// are read; the counters (what a status block reports) are never behind.
#[derive(Debug)]
pub struct CycleBatch {
    pending: Box<[[u64; 3]; CYCLE_BATCH]>,
    len: usize,
}

impl Default for CycleBatch {
    fn default() -> Self {
        Self::new()
    }
}

impl CycleBatch {
    /// An empty batch (allocates its array once).
    pub fn new() -> CycleBatch {
        CycleBatch {
            pending: Box::new([[0; 3]; CYCLE_BATCH]),
            len: 0,
        }
    }

    /// [`TaskMetrics::record_cycle`], with the histograms updated at the next full batch or
    /// [`CycleBatch::flush`] (hot path: no allocation).
    #[inline]
    pub fn record(
        &mut self,
        m: &mut TaskMetrics,
        jitter_ns: u64,
        exec_ns: u64,
        response_ns: u64,
        missed: bool,
    ) {
        m.cycles += 1;
        m.deadline_misses += missed as u64;
        self.pending[self.len] = [jitter_ns, exec_ns, response_ns];
        self.len += 1;
        if self.len == CYCLE_BATCH {
            self.flush(m);
        }
    }

    /// Cycles recorded and not yet in the histograms.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Adds the pending cycles to `m`'s histograms.
    pub fn flush(&mut self, m: &mut TaskMetrics) {
        let batch = &self.pending[..self.len];
        for (h, i) in [(&mut m.jitter, 0), (&mut m.exec, 1), (&mut m.response, 2)] {
            for c in batch {
                h.saturating_record(c[i]);
            }
        }
        self.len = 0;
    }
}

/// Summary of a [`TaskMetrics`]: counters and percentiles, for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TaskTimingSummary {
    /// Completed cycles.
    pub cycles: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Skipped releases.
    pub skipped: u64,
    /// Stale inputs.
    pub stale_inputs: u64,
    /// Release jitter (wake - release), ns.
    pub jitter: Percentiles,
    /// Execution time (end - wake), ns.
    pub exec: Percentiles,
    /// Response time (end - release), ns.
    pub response: Percentiles,
}

/// A [`TaskMetrics`] in a form that survives serde (JSON etc.): counters plus the three
/// histograms V2-serialised and base64-encoded. For sending from a child to the launcher.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskMetricsWire {
    /// Completed cycles.
    pub cycles: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Skipped releases.
    pub skipped: u64,
    /// Stale inputs.
    pub stale_inputs: u64,
    /// Jitter histogram, [`encode_histogram`] form.
    pub jitter: String,
    /// Execution-time histogram, [`encode_histogram`] form.
    pub exec: String,
    /// Response-time histogram, [`encode_histogram`] form.
    pub response: String,
}

impl TaskMetrics {
    /// Empty metrics with preallocated histograms.
    pub fn new() -> TaskMetrics {
        TaskMetrics {
            jitter: new_histogram(),
            exec: new_histogram(),
            response: new_histogram(),
            cycles: 0,
            deadline_misses: 0,
            skipped: 0,
            stale_inputs: 0,
        }
    }

    /// Records one completed cycle (hot path: no allocation). `missed` counts a deadline
    /// miss.
    #[inline]
    pub fn record_cycle(&mut self, jitter_ns: u64, exec_ns: u64, response_ns: u64, missed: bool) {
        self.jitter.saturating_record(jitter_ns);
        self.exec.saturating_record(exec_ns);
        self.response.saturating_record(response_ns);
        self.cycles += 1;
        if missed {
            self.deadline_misses += 1;
        }
    }

    /// Counts `n` skipped releases.
    #[inline]
    pub fn record_skipped(&mut self, n: u64) {
        self.skipped += n;
    }

    /// Counts one stale input.
    #[inline]
    pub fn record_stale(&mut self) {
        self.stale_inputs += 1;
    }

    /// Counters and percentiles.
    pub fn summary(&self) -> TaskTimingSummary {
        TaskTimingSummary {
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            skipped: self.skipped,
            stale_inputs: self.stale_inputs,
            jitter: Percentiles::from_histogram(&self.jitter),
            exec: Percentiles::from_histogram(&self.exec),
            response: Percentiles::from_histogram(&self.response),
        }
    }

    /// Adds `other`'s counts and histograms to `self` (e.g. to aggregate tasks).
    pub fn merge(&mut self, other: &TaskMetrics) -> Result<(), MetricsError> {
        for (a, b) in [
            (&mut self.jitter, &other.jitter),
            (&mut self.exec, &other.exec),
            (&mut self.response, &other.response),
        ] {
            a.add(b)
                .map_err(|e| MetricsError::Merge(format!("{e:?}")))?;
        }
        self.cycles += other.cycles;
        self.deadline_misses += other.deadline_misses;
        self.skipped += other.skipped;
        self.stale_inputs += other.stale_inputs;
        Ok(())
    }

    /// Serde-friendly form with encoded histograms.
    pub fn to_wire(&self) -> Result<TaskMetricsWire, MetricsError> {
        Ok(TaskMetricsWire {
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            skipped: self.skipped,
            stale_inputs: self.stale_inputs,
            jitter: encode_histogram(&self.jitter)?,
            exec: encode_histogram(&self.exec)?,
            response: encode_histogram(&self.response)?,
        })
    }

    /// Rebuilds metrics from their wire form.
    pub fn from_wire(w: &TaskMetricsWire) -> Result<TaskMetrics, MetricsError> {
        Ok(TaskMetrics {
            jitter: decode_histogram(&w.jitter)?,
            exec: decode_histogram(&w.exec)?,
            response: decode_histogram(&w.response)?,
            cycles: w.cycles,
            deadline_misses: w.deadline_misses,
            skipped: w.skipped,
            stale_inputs: w.stale_inputs,
        })
    }

    /// Writes `<dir>/<stem>.jitter.hgrm`, `.exec.hgrm` and `.response.hgrm` (values in
    /// microseconds) and returns their paths.
    pub fn write_hgrm(&self, dir: &Path, stem: &str) -> Result<Vec<PathBuf>, MetricsError> {
        let mut out = Vec::with_capacity(3);
        for (kind, h) in [
            ("jitter", &self.jitter),
            ("exec", &self.exec),
            ("response", &self.response),
        ] {
            let path = dir.join(format!("{stem}.{kind}.hgrm"));
            write_hgrm(h, &path, HGRM_US)?;
            out.push(path);
        }
        Ok(out)
    }
}

/// One preallocated histogram for a generic latency (e.g. sensor sample to actuation), ns.
#[derive(Debug, Clone)]
pub struct LatencyRecorder {
    /// The histogram, ns.
    pub hist: Histogram<u64>,
}

impl Default for LatencyRecorder {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyRecorder {
    /// Empty recorder.
    pub fn new() -> LatencyRecorder {
        LatencyRecorder {
            hist: new_histogram(),
        }
    }

    /// Records one latency in ns (hot path; clamps above 60 s).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns);
    }

    /// Records `later - earlier`, or 0 if `later` is before `earlier`.
    #[inline]
    pub fn record_between(&mut self, earlier_ns: u64, later_ns: u64) {
        self.record(later_ns.saturating_sub(earlier_ns));
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    /// Percentiles of what was recorded.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles::from_histogram(&self.hist)
    }

    /// Adds another recorder's values.
    pub fn merge(&mut self, other: &LatencyRecorder) -> Result<(), MetricsError> {
        self.hist
            .add(&other.hist)
            .map_err(|e| MetricsError::Merge(format!("{e:?}")))
    }

    /// Base64 V2 form of the histogram.
    pub fn encode(&self) -> Result<String, MetricsError> {
        encode_histogram(&self.hist)
    }

    /// Rebuilds a recorder from [`LatencyRecorder::encode`]'s output.
    pub fn decode(text: &str) -> Result<LatencyRecorder, MetricsError> {
        Ok(LatencyRecorder {
            hist: decode_histogram(text)?,
        })
    }

    /// Writes the `.hgrm` percentile distribution (values in microseconds).
    pub fn write_hgrm(&self, path: &Path) -> Result<(), MetricsError> {
        write_hgrm(&self.hist, path, HGRM_US)
    }
}

/// Values a [`Pending`] holds before it adds them to its recorder.
pub const PENDING: usize = 64;

/// Values for a [`LatencyRecorder`] held back and added [`PENDING`] at a time, with the
/// histogram's lines warm (as [`CycleBatch`] does for a task's three). The recorder is
/// behind until [`Pending::flush`], which must be called before it is read.
#[derive(Debug)]
pub struct Pending {
    v: [u64; PENDING],
    n: usize,
}

impl Default for Pending {
    fn default() -> Self {
        Self::new()
    }
}

impl Pending {
    /// Nothing held.
    pub fn new() -> Pending {
        Pending {
            v: [0; PENDING],
            n: 0,
        }
    }

    /// Holds `ns` for `into`, adding the batch when it is full.
    #[inline]
    pub fn push(&mut self, ns: u64, into: &mut LatencyRecorder) {
        self.v[self.n] = ns;
        self.n += 1;
        if self.n == PENDING {
            self.flush(into);
        }
    }

    /// Adds what is held to `into`.
    pub fn flush(&mut self, into: &mut LatencyRecorder) {
        for &x in &self.v[..self.n] {
            into.record(x);
        }
        self.n = 0;
    }
}

/// `.hgrm` unit ratio for values in microseconds (histograms hold ns).
pub const HGRM_US: f64 = 1_000.0;
/// `.hgrm` unit ratio for values in milliseconds (histograms hold ns).
pub const HGRM_MS: f64 = 1_000_000.0;

/// Ticks per half distance of the percentile iteration, as in HdrHistogram's default output.
const HGRM_TICKS: u32 = 5;

/// Renders `h` in HdrHistogram's classic percentile-distribution text format (the `.hgrm`
/// read by HdrHistogram's plotter): header, one row per percentile step with Value,
/// Percentile, TotalCount and 1/(1-Percentile), and the Mean/StdDeviation/Max/Total
/// count/Buckets footer. Values are divided by `unit_ratio` (e.g. [`HGRM_US`]).
pub fn hgrm_string(h: &Histogram<u64>, unit_ratio: f64) -> String {
    let digits = usize::from(h.sigfig());
    let mut s = String::new();
    let _ = write!(
        s,
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let mut total: u64 = 0;
    if !h.is_empty() {
        for v in h.iter_quantiles(HGRM_TICKS) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / unit_ratio;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                let _ = writeln!(
                    s,
                    "{value:12.digits$} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(s, "{value:12.digits$} {q:2.12} {total:10}");
            }
        }
    }
    let (mean, stdev, max) = if h.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (
            h.mean() / unit_ratio,
            h.stdev() / unit_ratio,
            h.max() as f64 / unit_ratio,
        )
    };
    let _ = writeln!(
        s,
        "#[Mean    = {mean:12.digits$}, StdDeviation   = {stdev:12.digits$}]"
    );
    let _ = writeln!(
        s,
        "#[Max     = {max:12.digits$}, Total count    = {:12}]",
        h.len()
    );
    let sub_buckets = (2.0 * 10f64.powi(i32::from(h.sigfig())))
        .log2()
        .ceil()
        .exp2() as u64;
    let _ = writeln!(
        s,
        "#[Buckets = {:12}, SubBuckets     = {sub_buckets:12}]",
        h.buckets()
    );
    s
}

/// Writes [`hgrm_string`] of `h` to `path`.
pub fn write_hgrm(h: &Histogram<u64>, path: &Path, unit_ratio: f64) -> Result<(), MetricsError> {
    std::fs::write(path, hgrm_string(h, unit_ratio)).map_err(|source| MetricsError::Io {
        path: path.to_owned(),
        source,
    })
}

/// One row of a parsed `.hgrm` file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HgrmRow {
    /// Value, in the file's unit.
    pub value: f64,
    /// Quantile in 0..=1.
    pub percentile: f64,
    /// Cumulative count up to this value.
    pub total_count: u64,
}

/// A parsed `.hgrm` file: its rows and footer numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct Hgrm {
    /// Percentile rows in file order.
    pub rows: Vec<HgrmRow>,
    /// Footer mean.
    pub mean: f64,
    /// Footer max.
    pub max: f64,
    /// Footer total count.
    pub total_count: u64,
}

/// Parses the percentile-distribution text written by [`hgrm_string`] (or by HdrHistogram
/// itself). Returns `None` if the header or footer is missing or a row is malformed.
pub fn parse_hgrm(text: &str) -> Option<Hgrm> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split_whitespace().collect();
    if header != ["Value", "Percentile", "TotalCount", "1/(1-Percentile)"] {
        return None;
    }
    let mut rows = Vec::new();
    let (mut mean, mut max, mut total) = (None, None, None);
    for line in lines {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(footer) = line.strip_prefix("#[") {
            let footer = footer.trim_end_matches(']');
            for field in footer.split(',') {
                let (k, v) = field.split_once('=')?;
                match k.trim() {
                    "Mean" => mean = v.trim().parse::<f64>().ok(),
                    "Max" => max = v.trim().parse::<f64>().ok(),
                    "Total count" => total = v.trim().parse::<u64>().ok(),
                    _ => {}
                }
            }
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.len() < 3 || cols.len() > 4 {
            return None;
        }
        rows.push(HgrmRow {
            value: cols[0].parse().ok()?,
            percentile: cols[1].parse().ok()?,
            total_count: cols[2].parse().ok()?,
        });
    }
    Some(Hgrm {
        rows,
        mean: mean?,
        max: max?,
        total_count: total?,
    })
}

/// Serialises `h` with HdrHistogram's V2 format (uncompressed) to bytes.
pub fn histogram_to_bytes(h: &Histogram<u64>) -> Result<Vec<u8>, MetricsError> {
    let mut buf = Vec::new();
    V2Serializer::new()
        .serialize(h, &mut buf)
        .map_err(|e| MetricsError::Serialize(format!("{e:?}")))?;
    Ok(buf)
}

/// Deserialises a V2 (or V2-deflate) histogram from bytes.
pub fn histogram_from_bytes(bytes: &[u8]) -> Result<Histogram<u64>, MetricsError> {
    let mut h: Histogram<u64> = Deserializer::new()
        .deserialize(&mut std::io::Cursor::new(bytes))
        .map_err(|e| MetricsError::Deserialize(format!("{e:?}")))?;
    h.auto(false);
    Ok(h)
}

/// V2-serialises `h` and encodes it as standard base64 (with padding).
pub fn encode_histogram(h: &Histogram<u64>) -> Result<String, MetricsError> {
    Ok(base64_encode(&histogram_to_bytes(h)?))
}

/// Decodes [`encode_histogram`]'s output.
pub fn decode_histogram(text: &str) -> Result<Histogram<u64>, MetricsError> {
    histogram_from_bytes(&base64_decode(text)?)
}

/// Writes `h` V2-serialised to a binary file.
pub fn write_histogram_file(h: &Histogram<u64>, path: &Path) -> Result<(), MetricsError> {
    let bytes = histogram_to_bytes(h)?;
    std::fs::write(path, bytes).map_err(|source| MetricsError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Reads a histogram written by [`write_histogram_file`].
pub fn read_histogram_file(path: &Path) -> Result<Histogram<u64>, MetricsError> {
    let bytes = std::fs::read(path).map_err(|source| MetricsError::Io {
        path: path.to_owned(),
        source,
    })?;
    histogram_from_bytes(&bytes)
}

mod b64;
pub use b64::{base64_decode, base64_encode};

#[cfg(test)]
mod tests {
    #[test]
    fn pending_values_reach_the_recorder_in_batches_and_on_flush() {
        let (mut p, mut r) = (super::Pending::new(), super::LatencyRecorder::new());
        for i in 0..150u64 {
            p.push(1000 + i, &mut r);
        }
        assert_eq!(r.count(), 2 * super::PENDING as u64);
        p.flush(&mut r);
        assert_eq!(r.count(), 150);
        assert_eq!(r.percentiles().min, 1000);
        p.flush(&mut r);
        assert_eq!(r.count(), 150, "a second flush adds nothing");
    }
    use super::*;

    #[test]
    fn a_cycle_batch_records_what_record_cycle_records() {
        // Not a multiple of the batch: two full batches and a part left for the flush.
        let n = 2 * CYCLE_BATCH as u64 + 77;
        let (mut direct, mut batched, mut batch) =
            (TaskMetrics::new(), TaskMetrics::new(), CycleBatch::new());
        for i in 1..=n {
            let (j, e, r) = (i * 37 % 5000 + 1, i * 13 % 900 + 1, i * 101 % 70_000 + 1);
            direct.record_cycle(j, e, r, i % 50 == 0);
            batch.record(&mut batched, j, e, r, i % 50 == 0);
            // The counters are never behind.
            assert_eq!(batched.cycles, i);
            assert_eq!(batched.deadline_misses, direct.deadline_misses);
        }
        assert_eq!(batch.pending(), 77);
        assert_eq!(batched.jitter.len(), 2 * CYCLE_BATCH as u64);
        batch.flush(&mut batched);
        assert_eq!(batch.pending(), 0);
        assert_eq!(batched.summary(), direct.summary());
        for (a, b) in [
            (&batched.jitter, &direct.jitter),
            (&batched.exec, &direct.exec),
            (&batched.response, &direct.response),
        ] {
            assert_eq!(a, b);
        }
        // A flush of nothing changes nothing.
        batch.flush(&mut batched);
        assert_eq!(batched.summary(), direct.summary());
    }

    #[test]
    fn histogram_roundtrips_and_merges() {
        let mut m = TaskMetrics::new();
        for i in 1..=1000u64 {
            m.record_cycle(i * 10, i, i * 20, i % 100 == 0);
        }
        m.record_skipped(3);
        m.record_stale();
        let wire = m.to_wire().unwrap();
        let json = serde_json::to_string(&wire).unwrap();
        let back: TaskMetricsWire = serde_json::from_str(&json).unwrap();
        let m2 = TaskMetrics::from_wire(&back).unwrap();
        assert_eq!(m.summary(), m2.summary());
        assert_eq!(m2.summary().deadline_misses, 10);
        let mut sum = TaskMetrics::new();
        sum.merge(&m).unwrap();
        sum.merge(&m2).unwrap();
        let s = sum.summary();
        assert_eq!(s.cycles, 2000);
        assert_eq!(s.jitter.count, 2000);
        assert_eq!(s.skipped, 6);
        assert_eq!(s.stale_inputs, 2);
        assert_eq!(s.jitter.p50, m.summary().jitter.p50);
    }

    #[test]
    fn values_beyond_range_are_clamped_not_lost() {
        let mut r = LatencyRecorder::new();
        r.record(0);
        r.record(u64::MAX);
        assert_eq!(r.count(), 2);
        assert!(r.percentiles().max >= HIST_HIGH_NS);
    }

    #[test]
    fn percentiles_are_ordered() {
        let mut r = LatencyRecorder::new();
        for i in 0..10_000u64 {
            r.record((i * 7919) % 100_000 + 1);
        }
        let p = r.percentiles();
        assert!(p.min <= p.p50 && p.p50 <= p.p90 && p.p90 <= p.p99);
        assert!(p.p99 <= p.p999 && p.p999 <= p.max);
        assert_eq!(p.count, 10_000);
        assert_eq!(
            Percentiles::from_histogram(&new_histogram()),
            Percentiles::default()
        );
    }

    #[test]
    fn hgrm_format_parses_and_is_monotone() {
        let mut r = LatencyRecorder::new();
        for i in 1..=5000u64 {
            r.record(i * 1000 + (i % 7) * 13);
        }
        let text = hgrm_string(&r.hist, HGRM_US);
        assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)\n\n"));
        let parsed = parse_hgrm(&text).expect("parses");
        assert!(parsed.rows.len() > 10);
        for w in parsed.rows.windows(2) {
            assert!(w[0].value <= w[1].value);
            assert!(w[0].percentile <= w[1].percentile);
            assert!(w[0].total_count <= w[1].total_count);
        }
        let last = parsed.rows.last().unwrap();
        assert_eq!(last.percentile, 1.0);
        assert_eq!(last.total_count, 5000);
        assert_eq!(parsed.total_count, 5000);
        assert!((parsed.max - r.hist.max() as f64 / 1000.0).abs() < 1e-9);
        assert!(text.contains("#[Buckets = "));
        // An empty histogram still has header and footer.
        let empty = parse_hgrm(&hgrm_string(&new_histogram(), HGRM_US)).unwrap();
        assert!(empty.rows.is_empty());
        assert_eq!(empty.total_count, 0);
    }

    #[test]
    fn hgrm_and_histogram_files_roundtrip() {
        let dir = std::env::temp_dir().join(format!("flrt-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        struct Rm(PathBuf);
        impl Drop for Rm {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
        let _rm = Rm(dir.clone());
        let mut m = TaskMetrics::new();
        for i in 0..100 {
            m.record_cycle(i, i + 1, i + 2, false);
        }
        let paths = m.write_hgrm(&dir, "task").unwrap();
        assert_eq!(paths.len(), 3);
        for p in &paths {
            let text = std::fs::read_to_string(p).unwrap();
            assert_eq!(parse_hgrm(&text).unwrap().total_count, 100);
        }
        let f = dir.join("jitter.hist");
        write_histogram_file(&m.jitter, &f).unwrap();
        assert_eq!(read_histogram_file(&f).unwrap(), m.jitter);
    }
}
