//! Small statistics helpers shared by the benchmarks: one `median` for every table, and
//! whole-microsecond histograms read like cyclictest's.

use serde::Serialize;

/// A quantile read off a [`UsBuckets`]: a bucket value, or "beyond the histogram".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BucketValue {
    /// The quantile lies in bucket `us` (latency in `[us, us + 1)` microseconds).
    Us(u64),
    /// The quantile lies among the overflows: at least this many microseconds.
    AtLeast(u64),
}

impl BucketValue {
    /// Display form: `27` or `>=20000`.
    pub fn show(self) -> String {
        match self {
            BucketValue::Us(v) => v.to_string(),
            BucketValue::AtLeast(v) => format!(">={v}"),
        }
    }
}

/// A histogram of whole-microsecond buckets `0..len` plus an overflow count, exactly the shape
/// of cyclictest's `-h` histogram, so that both tools' figures are read off the same way.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsBuckets {
    /// Count per bucket; bucket `i` holds latencies in `[i, i + 1)` us.
    pub counts: Vec<u64>,
    /// Samples of `len` us or more.
    pub overflow: u64,
    /// Largest sample, us (truncated).
    pub max_us: u64,
}

impl UsBuckets {
    /// Empty histogram of `len` buckets (`len` >= 1).
    pub fn new(len: usize) -> UsBuckets {
        UsBuckets {
            counts: vec![0; len.max(1)],
            overflow: 0,
            max_us: 0,
        }
    }

    /// Records one latency given in ns, truncated to whole us as cyclictest does.
    #[inline]
    pub fn record_ns(&mut self, ns: u64) {
        self.record_us(ns / 1000);
    }

    /// Records one latency in whole us.
    #[inline]
    pub fn record_us(&mut self, us: u64) {
        match self.counts.get_mut(us as usize) {
            Some(c) => *c += 1,
            None => self.overflow += 1,
        }
        self.max_us = self.max_us.max(us);
    }

    /// Adds `other` (same length) to `self`.
    pub fn merge(&mut self, other: &UsBuckets) {
        assert_eq!(
            self.counts.len(),
            other.counts.len(),
            "bucket counts differ"
        );
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        self.overflow += other.overflow;
        self.max_us = self.max_us.max(other.max_us);
    }

    /// All samples, overflows included.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum::<u64>() + self.overflow
    }

    /// The `q` quantile: the first bucket whose cumulative count reaches `ceil(q * total)`
    /// (at least 1), the definition hdrhistogram uses. `None` when empty.
    pub fn quantile(&self, q: f64) -> Option<BucketValue> {
        let total = self.total();
        if total == 0 {
            return None;
        }
        let target = ((q * total as f64).ceil() as u64).clamp(1, total);
        let mut cum = 0;
        for (i, c) in self.counts.iter().enumerate() {
            cum += c;
            if cum >= target {
                return Some(BucketValue::Us(i as u64));
            }
        }
        Some(BucketValue::AtLeast(self.counts.len() as u64))
    }

    /// Share (0..=1) of samples at `us` microseconds or more.
    pub fn share_at_or_above(&self, us: u64) -> f64 {
        let total = self.total();
        if total == 0 {
            return 0.0;
        }
        let above: u64 = self.counts.iter().skip(us as usize).sum::<u64>() + self.overflow;
        above as f64 / total as f64
    }

    /// Number of samples at `us` microseconds or more.
    pub fn count_at_or_above(&self, us: u64) -> u64 {
        self.counts.iter().skip(us as usize).sum::<u64>() + self.overflow
    }
}

/// The microseconds of a bucket quantile that lies inside the histogram (None beyond it).
pub fn exact_us(v: Option<BucketValue>) -> Option<f64> {
    match v {
        Some(BucketValue::Us(u)) => Some(u as f64),
        _ => None,
    }
}

/// `a / b` of two bucket quantiles, when both lie inside their histograms.
pub fn bucket_ratio(a: Option<BucketValue>, b: Option<BucketValue>) -> Option<f64> {
    exact_us(a).zip(exact_us(b)).and_then(|(a, b)| ratio(a, b))
}

/// Display form of a bucket quantile, `-` for none.
pub fn show_bucket(v: Option<BucketValue>) -> String {
    v.map_or_else(|| "-".into(), BucketValue::show)
}

/// `a / b`, or `None` when `b` is 0.
pub fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| a / b)
}

/// `1.23` or `-` for a missing ratio.
pub fn show_ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "-".into(), |r| format!("{r:.2}"))
}

/// The median of `v` (the mean of the two middle values for an even count; NaN for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_even_odd_and_none() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(Vec::new()).is_nan());
    }

    #[test]
    fn quantiles_follow_the_hdr_definition() {
        let mut b = UsBuckets::new(10);
        for us in [1, 2, 2, 3, 9, 12] {
            b.record_us(us);
        }
        assert_eq!(b.total(), 6);
        assert_eq!(b.quantile(0.5), Some(BucketValue::Us(2)));
        assert_eq!(b.quantile(0.0), Some(BucketValue::Us(1)));
        assert_eq!(b.quantile(5.0 / 6.0), Some(BucketValue::Us(9)));
        assert_eq!(b.quantile(0.99), Some(BucketValue::AtLeast(10)));
        assert_eq!(b.max_us, 12);
        assert_eq!(b.count_at_or_above(3), 3);
        assert!((b.share_at_or_above(9) - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(UsBuckets::new(3).quantile(0.5), None);
    }

    #[test]
    fn truncates_like_cyclictest() {
        let mut b = UsBuckets::new(100);
        b.record_ns(27_999);
        assert_eq!(b.quantile(0.5), Some(BucketValue::Us(27)));
    }

    #[test]
    fn merge_adds() {
        let mut a = UsBuckets::new(4);
        let mut b = UsBuckets::new(4);
        a.record_us(1);
        b.record_us(3);
        b.record_us(7);
        a.merge(&b);
        assert_eq!(a.total(), 3);
        assert_eq!(a.overflow, 1);
        assert_eq!(a.max_us, 7);
    }
}
