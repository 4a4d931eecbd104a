//! Small numeric helpers shared by the algorithms.

use std::cell::Cell;
use std::sync::{Arc, Mutex};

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

/// Component-wise [`sig`] (to 6e-16 relative, see [`SigPow`]; builds the tables for `a`
/// on every call: for repeated use keep a [`SigPow`]).
pub fn sig3(x: &V3, a: f64) -> V3 {
    SigPow::new(a).sig3(x)
}

/// Number of cells of [1, 2) in [`SigPow`]'s reduction.
const POW_CELLS: usize = 256;

/// [`SigPow`]'s tables for one exponent a.
struct PowTables {
    /// 1/c_i rounded to 10 significant bits, c_i = 1 + (i + 1/2)/256 the centre of the
    /// i-th cell of [1, 2); 1 for i = 0.
    invc: [f64; POW_CELLS],
    /// c_i^a = invc_i^-a.
    ca: [f64; POW_CELLS],
    /// 2^(a (e - 1023)) for the biased exponent e of a normal x; 0 where the fast path
    /// does not apply (e = 0 or 2047, or |a (e - 1023)| >= 1000).
    ka: [f64; 2048],
}

/// The tables for exponent a, built on first use and shared by every [`SigPow`] with the
/// same a (a pure function of a: where it was built first does not matter).
fn pow_tables(a: f64) -> Arc<PowTables> {
    static CACHE: Mutex<Vec<(u64, Arc<PowTables>)>> = Mutex::new(Vec::new());
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, t)) = cache.iter().find(|(b, _)| *b == a.to_bits()) {
        return Arc::clone(t);
    }
    let mut t = Box::new(PowTables {
        invc: [0.0; POW_CELLS],
        ca: [0.0; POW_CELLS],
        ka: [0.0; 2048],
    });
    for i in 0..POW_CELLS {
        let c = 1.0 + (i as f64 + 0.5) / POW_CELLS as f64;
        t.invc[i] = if i == 0 {
            1.0
        } else {
            (1024.0 / c).round() / 1024.0
        };
        t.ca[i] = t.invc[i].powf(-a);
    }
    for (e, ka) in t.ka.iter_mut().enumerate() {
        // (2^k)^a, not 2^(a k): the product a k would be rounded (by up to 6e-14
        // relative in the result), pow is accurate for the exact 2^k.
        let k = e as i32 - 1023;
        if (1..2047).contains(&e) && (a * k as f64).abs() < 1000.0 {
            *ka = 2f64.powi(k).powf(a);
        }
    }
    let t: Arc<PowTables> = Arc::from(t);
    cache.push((a.to_bits(), Arc::clone(&t)));
    t
}

/// sig^a(x) = |x|^a sign(x) for a fixed exponent a (the finite-time terms' alpha of eqs
/// 36 and 46, p/q of eq 58/61), several lanes at a time: the same function as [`sig`] to
/// the bound below, without libm calls or divisions and branch-free for ordinary
/// arguments, so that the three components run side by side (SSE2 vectors of two where
/// LLVM finds them) with a short critical path.
///
/// Method, per lane with |x| = 2^k z, z in [1, 2) (normal x): z = c_i (1 + r), c_i the
/// centre of the cell of [1, 2) (256 cells) that z lies in, 1/c_i = invc_i rounded to 10
/// significant bits (1 for the first cell, so |x|^a is exact for x = 2^k when 2^(a k) is),
/// so that r = z invc_i - 1 is computed exactly but for one rounding (z split into its
/// top 43 and low 10 bits, each product exact) and |r| < 2.5e-3. Then
///
/// |x|^a = 2^(a k) c_i^a (1 + r)^a
///
/// with (2^k)^a and c_i^a from tables made with `powf` when the exponent is set, and
/// (1 + r)^a by its binomial series to r^6 (truncation below |C(a, 7)| r^7 < 2e-17 for
/// |a| <= 2, below 1e-19 for 0 < a <= 1), evaluated by Estrin's scheme.
///
/// Error bound: the two table entries (glibc's pow, < 0.52 ulp each), their product and
/// the final product add at most 4 roundings of about 1.1e-16 relative, the series'
/// evaluation below 1e-18: below 6e-16 relative (about 3 ulp) for every normal x whose
/// result is normal and |a k| < 1000 (the test finds 4.4e-16 at most against powf).
/// Unlike exp(a ln x) in [`sig`] (up to 6e-14 relative for |x| near 1e+-300, the
/// rounding of a ln x), the error does not grow with |log x|. Zero, subnormal, infinite
/// and NaN lanes, lanes whose |a k| reaches 1000 (a result near overflow or underflow),
/// and every lane when |a| > 2 or a is NaN, are computed by [`sig`] itself, so
/// their results are [`sig`]'s exactly.
#[derive(Clone)]
pub struct SigPow {
    a: f64,
    /// The binomial coefficients C(a, n), n = 1..=6.
    c: [f64; 6],
    /// `None` when |a| > 2 or a is NaN: every lane by [`sig`].
    t: Option<Arc<PowTables>>,
}

impl std::fmt::Debug for SigPow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SigPow").field("a", &self.a).finish()
    }
}

impl PartialEq for SigPow {
    /// The tables are functions of a.
    fn eq(&self, other: &Self) -> bool {
        self.a.to_bits() == other.a.to_bits()
    }
}

impl SigPow {
    /// For the exponent `a` (the tables are built once per exponent: 2304 powf).
    pub fn new(a: f64) -> Self {
        let mut c = [0.0; 6];
        let mut cn = 1.0;
        for (n, cn_out) in c.iter_mut().enumerate() {
            // C(a, n + 1) = C(a, n) (a - n) / (n + 1).
            cn = cn * (a - n as f64) / (n + 1) as f64;
            *cn_out = cn;
        }
        let t = (a.abs() <= 2.0).then(|| pow_tables(a));
        Self { a, c, t }
    }

    /// The exponent a.
    pub fn exponent(&self) -> f64 {
        self.a
    }

    /// Component-wise sig^a.
    #[inline]
    pub fn sig3(&self, x: &V3) -> V3 {
        let [u, v, w] = self.lanes([x.x, x.y, x.z]);
        V3::new(u, v, w)
    }

    /// sig^a of each lane.
    #[inline]
    pub fn lanes<const N: usize>(&self, x: [f64; N]) -> [f64; N] {
        const MANT: u64 = (1 << 52) - 1;
        const ONE: u64 = 0x3ff0_0000_0000_0000;
        const SIGN: u64 = 1 << 63;
        let Some(t) = &self.t else {
            return x.map(|x| sig(x, self.a));
        };
        let c = &self.c;
        let mut out = [0.0; N];
        let mut ok = [true; N];
        for l in 0..N {
            let bits = x[l].to_bits();
            let ka = t.ka[((bits >> 52) & 0x7ff) as usize];
            let i = ((bits >> 44) & (POW_CELLS as u64 - 1)) as usize;
            let zb = (bits & MANT) | ONE;
            let z_hi = f64::from_bits(zb & !0x3ff);
            let z_lo = f64::from_bits(zb) - z_hi;
            let invc = t.invc[i];
            let r = (z_hi * invc - 1.0) + z_lo * invc;
            // (1 + r)^a - 1 = sum_n C(a, n) r^n, n = 1..=6.
            let r2 = r * r;
            let b01 = c[0] + c[1] * r;
            let b23 = c[2] + c[3] * r;
            let b45 = c[4] + c[5] * r;
            let bm1 = r * (b01 + (b23 + b45 * r2) * r2);
            let p = ka * t.ca[i];
            let v = p + p * bm1;
            out[l] = f64::from_bits(v.to_bits() | (bits & SIGN));
            ok[l] = ka != 0.0;
        }
        for l in 0..N {
            if !ok[l] {
                out[l] = sig(x[l], self.a);
            }
        }
        out
    }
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
    if a > -PI && a <= PI {
        // Already in range (a % 2 pi would return a itself): no fmod.
        return a;
    }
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
///
/// For |delta| <= 2^-8 (the usual case: h r / 2 and h r at h = 1 ms) shorter series do:
/// delta - delta^3/6 + delta^5/120 and 1 - delta^2/2 + delta^4/24, truncated below
/// delta^7 / 7! < 3e-21 and delta^6 / 6! < 5e-18 (a fiftieth of an ulp of 1), evaluated
/// with a short dependency chain (the RK4 stages wait for these values).
#[inline]
pub fn rotate_small(s0: f64, c0: f64, psi0: f64, psi1: f64) -> (f64, f64) {
    let d = psi1 - psi0;
    if d.abs() <= 1.0 / 256.0 {
        let d2 = d * d;
        let sd = d + (d * d2) * (-1.0 / 6.0 + d2 * (1.0 / 120.0));
        let cd = (1.0 - 0.5 * d2) + (d2 * d2) * (1.0 / 24.0);
        return (s0 * cd + c0 * sd, c0 * cd - s0 * sd);
    }
    if d.abs() > 0.05 {
        return psi1.sin_cos();
    }
    // The nested factors d^2 / ((2n)(2n + 1)) and d^2 / ((2n - 1)(2n)) of the series, with
    // the divisions as products by the (rounded) reciprocals: each factor is then off by
    // an ulp more at most, a relative 1e-16 of a correction below 1e-3.
    const R: [f64; 7] = [
        1.0 / 6.0,
        1.0 / 20.0,
        1.0 / 42.0,
        1.0 / 12.0,
        1.0 / 30.0,
        1.0 / 56.0,
        0.5,
    ];
    let d2 = d * d;
    let sd = d * (1.0 - d2 * R[0] * (1.0 - d2 * R[1] * (1.0 - d2 * R[2])));
    let cd = 1.0 - d2 * R[6] * (1.0 - d2 * R[3] * (1.0 - d2 * R[4] * (1.0 - d2 * R[5])));
    (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
}

/// A per-thread memo of a function of one f64 with up to two results: (bits of x, results)
/// per slot, direct-mapped by the bits of x.
type Memo<const N: usize> = [Cell<(u64, f64, f64)>; N];

thread_local! {
    /// [`sin_cos`]'s memo; every slot starts as x = +0: (sin 0, cos 0) = (0, 1).
    static SIN_COS_MEMO: Memo<64> = const { [const { Cell::new((0, 0.0, 1.0)) }; 64] };
    /// [`exp_memo`]'s memo; every slot starts as x = +0: exp 0 = 1.
    static EXP_MEMO: Memo<8> = const { [const { Cell::new((0, 1.0, 0.0)) }; 8] };
}

/// Looks x up in `memo`, calling `f` and remembering its result on a miss.
#[inline(always)]
fn memoised<const N: usize>(
    memo: &'static std::thread::LocalKey<Memo<N>>,
    x: f64,
    f: impl FnOnce(f64) -> (f64, f64),
) -> (f64, f64) {
    let bits = x.to_bits();
    // Fibonacci hashing: the top log2(N) bits of bits * 2^64 / phi pick the slot.
    let slot = (bits.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - N.trailing_zeros())) as usize;
    memo.with(|m| {
        let e = &m[slot % N];
        let (key, a, b) = e.get();
        if key == bits {
            (a, b)
        } else {
            let (a, b) = f(x);
            e.set((bits, a, b));
            (a, b)
        }
    })
}

/// `x.sin_cos()`, remembered per thread in a small direct-mapped table keyed by the bits
/// of x, so that repeated evaluations at the same angle cost a lookup.
///
/// In one process the roles evaluate the same angles several times per step: the
/// sensor's J(psi) (eq 24), the controller's J(psi) (eqs 36, 46) and the plant's first RK4
/// stage (eq 2) all rotate by the same measured heading, and every vessel's reference
/// evaluates the leader's heading at the same time. The result is the same bits as
/// `x.sin_cos()` for every x (a hit returns what `sin_cos` returned for the same bits; a
/// miss calls it), so it changes nothing but the time: executors with one role per
/// process simply miss more often.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    memoised(&SIN_COS_MEMO, x, f64::sin_cos)
}

/// `x.exp()`, remembered per thread like [`sin_cos`]: every controller evaluates the
/// bounds of eq 53 at the same time, so the fleet computes exp(-k t) once per step. The
/// same bits as `x.exp()` for every x.
#[inline]
pub fn exp_memo(x: f64) -> f64 {
    memoised(&EXP_MEMO, x, |x| (x.exp(), 0.0)).0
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

    /// Relative error of `p` against powf (glibc pow, < 1 ulp); lanes with
    /// |a k| >= 1000 (k the binary exponent of x) are sig's (checked elsewhere): 0 for those.
    fn sig_pow_error(p: &SigPow, x: f64) -> f64 {
        let a = p.exponent();
        if (a * x.abs().log2().floor()).abs() >= 999.0 {
            return 0.0;
        }
        let got = p.lanes([x])[0];
        let want = x.abs().powf(a).copysign(x);
        assert_eq!(got.is_sign_negative(), x < 0.0, "sign at {x:e}");
        ((got - want) / want).abs()
    }

    #[test]
    fn sig_pow_matches_powf_over_the_whole_normal_range() {
        let mut rng = SplitMix64(7);
        for a in [
            0.85,
            0.6,
            0.5,
            1.0 / 3.0,
            0.999,
            1.0,
            0.01,
            1.7,
            2.0,
            -0.5,
            -2.0,
        ] {
            let p = SigPow::new(a);
            let mut worst = 0.0f64;
            // Random mantissas and exponents over all normal numbers, both signs.
            for _ in 0..200_000 {
                let e = (rng.next_u64() % 2046) as i32 - 1022;
                let x = (1.0 + rng.unit()) * 2f64.powi(e);
                let x = if rng.next_u64() & 1 == 1 { -x } else { x };
                worst = worst.max(sig_pow_error(&p, x));
            }
            // Dense near 1 (log near 0 from both sides), near the table's cell edges, at
            // powers of 2 and at the extremes of the normal range.
            for k in 1..=20_000 {
                let d = k as f64 * 1e-9;
                worst = worst.max(sig_pow_error(&p, 1.0 + d));
                worst = worst.max(sig_pow_error(&p, 1.0 - d));
                let edge = 1.0 + (k % POW_CELLS) as f64 / POW_CELLS as f64;
                worst = worst.max(sig_pow_error(&p, edge * (1.0 + 1e-16 * (k % 7) as f64)));
                worst = worst.max(sig_pow_error(&p, edge * (1.0 - 1e-16 * (k % 7) as f64)));
                worst = worst.max(sig_pow_error(&p, 2f64.powi((k % 2046) as i32 - 1022)));
                worst = worst.max(sig_pow_error(&p, f64::MIN_POSITIVE * (1.0 + d)));
                worst = worst.max(sig_pow_error(&p, f64::MAX * (1.0 - d)));
            }
            assert!(worst < 1e-15, "alpha = {a}: worst relative error {worst:e}");
        }
        // The controller's typical arguments, against sig (exp(a ln x)) as well.
        let p = SigPow::new(0.85);
        let mut worst = 0.0f64;
        for k in -4000..=4000 {
            let x = k as f64 * 2.5e-4 + 1e-7;
            let got = p.lanes([x])[0];
            worst = worst.max(((got - sig(x, 0.85)) / sig(x, 0.85)).abs());
        }
        assert!(worst < 1e-15, "worst relative difference to sig {worst:e}");
        assert_eq!(p.lanes([1.0, -1.0, 0.25]), [1.0, -1.0, 0.25f64.powf(0.85)]);
    }

    #[test]
    fn sig_pow_special_values_are_sigs() {
        let specials = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE / 3.0,
            -f64::MIN_POSITIVE / 1e10,
            5e-324,
            -5e-324,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for a in [0.85, 0.6, 2.0, 1500.0, -0.5] {
            for &x in &specials {
                let got = SigPow::new(a).lanes([x, 1.0, x]);
                let want = sig(x, a);
                assert_eq!(got[0].to_bits(), want.to_bits(), "sig^{a}({x:e})");
                assert_eq!(got[2].to_bits(), want.to_bits(), "sig^{a}({x:e})");
                assert_eq!(got[1], 1.0);
            }
            // Results near overflow or underflow: sig as well.
            for x in [1e300, -1e-300, 3.0, -7.5e-5] {
                let got = SigPow::new(a).lanes([x])[0];
                if (a * x.abs().log2().floor()).abs() >= 1000.0 {
                    assert_eq!(got.to_bits(), sig(x, a).to_bits(), "sig^{a}({x:e})");
                } else {
                    let want = sig(x, a);
                    assert!(((got - want) / want).abs() < 1e-13, "sig^{a}({x:e})");
                }
            }
        }
        assert_eq!(sig3(&V3::new(0.0, -4.0, 4.0), 0.5), V3::new(0.0, -2.0, 2.0));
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
        // In range it is the identity, as a % 2 pi is there.
        for a in [0.0, -0.0, 1e-300, 3.0, -3.1, PI - 1e-15, -PI + 1e-15] {
            assert_eq!(wrap_angle(a).to_bits(), a.to_bits());
            assert_eq!((a % (2.0 * PI)).to_bits(), a.to_bits());
        }
        assert!(wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn rotate_small_matches_sin_cos() {
        // Largest difference of rotate_small from sin_cos in either output.
        let error = |s0: f64, c0: f64, psi0: f64, psi1: f64| {
            let (s, c) = rotate_small(s0, c0, psi0, psi1);
            let (se, ce) = psi1.sin_cos();
            (s - se).abs().max((c - ce).abs())
        };
        let mut worst = 0.0f64;
        for i in 0..400 {
            let psi0 = -25.0 + i as f64 * 0.1371;
            let (s0, c0) = psi0.sin_cos();
            for j in -50..=50 {
                worst = worst.max(error(s0, c0, psi0, psi0 + j as f64 * 1.1e-3));
            }
        }
        assert!(worst < 1e-14, "worst error {worst}");
        // The short series of |delta| <= 2^-8, densely, and around the switch.
        let mut worst = 0.0f64;
        for i in 0..200 {
            let psi0 = -12.0 + i as f64 * 0.1237;
            let (s0, c0) = psi0.sin_cos();
            for j in -2000..=2000 {
                worst = worst.max(error(s0, c0, psi0, psi0 + j as f64 * 2.0e-6));
            }
            for d in [1.0 / 256.0, -1.0 / 256.0, 1.0001 / 256.0, 0.9999 / 256.0] {
                worst = worst.max(error(s0, c0, psi0, psi0 + d));
            }
        }
        assert!(worst < 1e-15, "worst error {worst}");
        // Beyond the guard it is sin_cos itself.
        assert_eq!(rotate_small(0.0, 1.0, 0.0, 0.3), 0.3f64.sin_cos());
    }

    #[test]
    fn memoised_sin_cos_and_exp_are_the_functions_bit_for_bit() {
        let same = |x: f64| {
            let (s, c) = sin_cos(x);
            let (se, ce) = x.sin_cos();
            s.to_bits() == se.to_bits() && c.to_bits() == ce.to_bits()
        };
        let mut rng = SplitMix64(3);
        // Fresh angles, repeated ones (hits) and many colliding ones (misses that replace
        // slots), interleaved; then special values.
        let xs: Vec<f64> = (0..500).map(|_| 40.0 * (rng.unit() - 0.5)).collect();
        for round in 0..4 {
            for (i, &x) in xs.iter().enumerate() {
                assert!(same(x), "round {round}, x = {x}");
                if i % 3 == 0 {
                    assert!(same(xs[i / 2]));
                }
            }
        }
        for x in [
            0.0,
            -0.0,
            1e-300,
            -5e-324,
            1e300,
            f64::MAX,
            f64::INFINITY,
            -f64::INFINITY,
        ] {
            assert!(same(x), "x = {x:e}");
            assert!(same(x), "x = {x:e} (hit)");
        }
        assert!(sin_cos(f64::NAN).0.is_nan() && sin_cos(f64::NAN).1.is_nan());
        for &x in xs
            .iter()
            .chain(&[0.0, -0.0, -745.5, 709.9, 1e-310, f64::INFINITY])
        {
            for _ in 0..2 {
                assert_eq!(exp_memo(-x).to_bits(), (-x).exp().to_bits(), "exp({})", -x);
            }
        }
    }

    #[test]
    fn rotation_round_trip() {
        let (s, c) = 0.7f64.sin_cos();
        let b = V3::new(1.0, -2.0, 0.3);
        let back = world_to_body(s, c, &body_to_world(s, c, &b));
        assert!((back - b).norm() < 1e-14);
    }
}
