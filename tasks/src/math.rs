//! Small numeric helpers shared by the algorithms.

use crate::V3;

/// sig^a(x) = |x|^a sign(x), with sig^a(0) = 0 (never NaN for negative x): the
/// finite-time terms of eqs 36, 46 and 58/61.
///
/// |x|^a = exp(a ln|x|) with libm's exp and ln: a third of the cost of powf. (Inlined
/// fdlibm-style exp and ln measured slower than libm's table-driven pair, whose critical
/// path has no division; see docs/BENCHMARKS.md.)
#[inline]
pub fn sig(x: f64, a: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else if x > 0.0 {
        (a * x.ln()).exp()
    } else {
        -(a * (-x).ln()).exp()
    }
}

/// Component-wise [`sig`].
#[inline]
pub fn sig3(x: &V3, a: f64) -> V3 {
    V3::new(sig(x.x, a), sig(x.y, a), sig(x.z, a))
}

/// The saturation Delta(a) of eq 21: clamp to [-1, 1].
#[inline]
pub fn sat(a: f64) -> f64 {
    a.clamp(-1.0, 1.0)
}

/// Wrap an angle to (-pi, pi].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut w = a % (2.0 * PI);
    if w <= -PI {
        w += 2.0 * PI;
    } else if w > PI {
        w -= 2.0 * PI;
    }
    w
}

/// sin and cos of `psi1` from those of a nearby angle `psi0`: (sin psi0, cos psi0) rotated
/// by delta = psi1 - psi0 with Taylor series for sin delta and cos delta, used for the RK4
/// stage headings of eq 2 (|delta| is a few h r, below 1e-2 rad at h = 1 ms).
///
/// For |delta| <= 0.05 the series end at delta^7 and delta^8: the truncation errors are
/// below delta^9 / 9! < 6e-18 (sin) and delta^10 / 10! < 3e-20 (cos), absolute, so the
/// result is sin_cos(psi1) to a few ulp (about 1e-15 absolute, with delta itself exact
/// when psi1 and psi0 are within a factor of 2). Larger |delta| falls back to sin_cos.
#[inline]
pub fn rotate_small(s0: f64, c0: f64, psi0: f64, psi1: f64) -> (f64, f64) {
    let d = psi1 - psi0;
    if d.abs() > 0.05 {
        return psi1.sin_cos();
    }
    let d2 = d * d;
    let sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)));
    let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)));
    (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
}

/// The rotation J(psi) of eq 2 applied to a body-frame vector: world = J(psi) body.
#[inline]
pub fn body_to_world(psi_sin: f64, psi_cos: f64, b: &V3) -> V3 {
    V3::new(
        psi_cos * b.x - psi_sin * b.y,
        psi_sin * b.x + psi_cos * b.y,
        b.z,
    )
}

/// J(psi)^T = J(psi)^-1 applied to a world-frame vector: body = J^T world.
#[inline]
pub fn world_to_body(psi_sin: f64, psi_cos: f64, w: &V3) -> V3 {
    V3::new(
        psi_cos * w.x + psi_sin * w.y,
        -psi_sin * w.x + psi_cos * w.y,
        w.z,
    )
}

/// Splits an interval `dt` into n equal sub-steps no longer than `h` (n = 0 for dt <= 0).
/// A dt that exceeds h by rounding only (dt = (k+1) h - k h) is one step.
#[inline]
pub fn substeps(dt: f64, h: f64) -> (u32, f64) {
    if dt <= 0.0 {
        return (0, 0.0);
    }
    let n = ((dt / h) - 1e-6).ceil().max(1.0) as u32;
    (n, dt / n as f64)
}

/// A small deterministic generator (splitmix64): uniform and Gaussian draws for sensor
/// noise and timing models, the same sequence for a seed on every machine.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// True when every component is finite.
#[inline]
pub fn finite3(v: &V3) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sig_is_zero_at_zero_and_odd() {
        assert_eq!(sig(0.0, 0.85), 0.0);
        assert_eq!(sig(-0.0, 0.85), 0.0);
        assert!((sig(-4.0, 0.5) + 2.0).abs() < 1e-15);
        assert!((sig(4.0, 0.5) - 2.0).abs() < 1e-15);
    }

    #[test]
    fn wrap_stays_in_half_open_interval() {
        use std::f64::consts::PI;
        for k in -20..=20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(((a - w) / (2.0 * PI)).round() * 2.0 * PI - (a - w) < 1e-9);
        }
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
    }

    #[test]
    fn rotate_small_matches_sin_cos() {
        let mut worst = 0.0f64;
        for i in 0..400 {
            let psi0 = -25.0 + i as f64 * 0.1371;
            let (s0, c0) = psi0.sin_cos();
            for j in -50..=50 {
                let psi1 = psi0 + j as f64 * 1.1e-3;
                let (s, c) = rotate_small(s0, c0, psi0, psi1);
                let (se, ce) = psi1.sin_cos();
                worst = worst.max((s - se).abs()).max((c - ce).abs());
            }
        }
        assert!(worst < 1e-14, "worst error {worst}");
        // Beyond the guard it is sin_cos itself.
        assert_eq!(rotate_small(0.0, 1.0, 0.0, 0.3), 0.3f64.sin_cos());
    }

    #[test]
    fn rotation_round_trip() {
        let (s, c) = 0.7f64.sin_cos();
        let b = V3::new(1.0, -2.0, 0.3);
        let back = world_to_body(s, c, &body_to_world(s, c, &b));
        assert!((back - b).norm() < 1e-14);
    }
}
