//! Axis ranges and tick labels: padded linear ranges that refuse spans an axis cannot hold
//! (a diverged run), log ranges, ranges rounded to a tick, and short number labels.

use anyhow::{anyhow, Result};

/// Finite [min, max] of the values, padded by 5 % (a flat series gets a unit-sized band);
/// `Ok(None)` when no value is finite. The overflow-safe axis check: an error when the
/// padded range or its span is not finite (values near the ends of f64, a diverged run),
/// since such an axis would never finish its ticks.
pub fn padded_range(vals: impl Iterator<Item = f64>) -> Result<Option<(f64, f64)>> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return Ok(None);
    }
    let span = hi - lo;
    let (a, b) = if span <= f64::EPSILON * lo.abs().max(hi.abs()).max(1e-300) {
        let d = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        (lo - d, hi + d)
    } else {
        (lo - 0.05 * span, hi + 0.05 * span)
    };
    // Values near the ends of f64 (a diverged run) overflow the axis: an infinite span
    // would never finish its ticks. Such a plot is skipped, with this reason.
    if !(a.is_finite() && b.is_finite() && (b - a).is_finite()) {
        return Err(anyhow!(
            "the values span {lo:e} to {hi:e}, beyond what an axis can hold (the run diverged)"
        ));
    }
    Ok(Some((a, b)))
}

/// A tick label for `v` on a linear axis spanning `span`: as many decimals as the tick
/// spacing needs, 0 for rounding noise, scientific for very large or small scales.
pub fn tick(v: f64, span: f64) -> String {
    if !(span.is_finite() && span > 0.0) {
        return trim_num(v);
    }
    let step = span / 8.0;
    if v.abs() < step * 1e-6 {
        return "0".into();
    }
    if !(1e-3..1e6).contains(&span) {
        return format!("{v:.1e}");
    }
    let decimals = (-step.log10()).ceil().clamp(0.0, 6.0) as usize;
    trim_zeros(&format!("{v:.decimals$}"))
}

/// Short labels: no trailing zeros, scientific only for very large or small values.
pub fn trim_num(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{v:.1e}");
    }
    trim_zeros(&format!("{v:.4}"))
}

pub(crate) fn trim_zeros(s: &str) -> String {
    if !s.contains('.') {
        return if s == "-0" { "0".into() } else { s.to_string() };
    }
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Log-axis range covering the positive finite values, from the decade at or below the
/// smallest, with headroom above the largest; `None` when no value is positive.
pub fn log_range(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    let lo = 10f64.powf(lo.log10().floor());
    let hi = (hi * 1.8).max(lo * 10.0);
    Some((lo, hi))
}

/// Tick labels of a log axis.
pub(crate) fn us_fmt(v: &f64) -> String {
    trim_num(*v)
}

/// Rounds a time range outwards to a tick step (1, 2 or 5 times a power of ten) when that
/// widens it by little, so the axis ends on a labelled tick.
pub fn nice_range((lo, hi): (f64, f64)) -> (f64, f64) {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return (lo, hi);
    }
    let raw = span / 10.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let (a, b) = ((lo / step).floor() * step, (hi / step).ceil() * step);
    if (b - a) <= span * 1.15 {
        (a, b)
    } else {
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_ranges_refuse_overflow_and_labels_are_short() {
        assert_eq!(
            padded_range([f64::NAN, 2.0, 2.0].into_iter()).unwrap(),
            Some((1.8, 2.2))
        );
        assert_eq!(padded_range([f64::NAN].into_iter()).unwrap(), None);
        // A diverged run's span overflows: refused (the plot is skipped), never a hang.
        let e = padded_range([-1e308, 1e308].into_iter()).unwrap_err();
        assert!(e.to_string().contains("diverged"), "{e}");
        assert_eq!(trim_num(0.5000), "0.5");
        assert_eq!(trim_num(-0.0), "0");
    }
}
