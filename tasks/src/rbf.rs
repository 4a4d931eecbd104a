//! The RBF network of eq 17, phi_k(nu) = exp(-||nu - mu_k||^2 / c) (the paper's basis with
//! its missing minus sign restored), with the sigma-modification update of eq 45.
//!
//! Centres form a grid (the product of one list per input), so each basis value is a
//! product of three one-dimensional Gaussians. When every list is equally spaced the
//! Gaussians follow from 1 + 3 exp per evaluation instead of one per centre (see
//! [`Rbf::eval`]).

use crate::params::RbfParams;
use crate::V3;

/// Recurrence data of one equally spaced centre list c_j = c_m + (j - m) d, m its middle.
#[derive(Debug, Clone, PartialEq)]
struct Spacing {
    /// Index m of the reference (middle) centre.
    m: usize,
    /// 2 d / c: exp(2 d e / c) is the ratio's variable part, e = nu - c_m.
    two_d_over_c: f64,
    /// Per centre j != m: exp(-(2 |j - m| - 1) d^2 / c), the ratio's constant part.
    f: Vec<f64>,
}

/// An RBF network with three outputs (one per body axis).
#[derive(Debug, Clone, PartialEq)]
pub struct Rbf {
    centres: [Vec<f64>; 3],
    inv_width: f64,
    gamma: V3,
    sigma: f64,
    theta0: V3,
    /// Weights theta_hat, one row [w_u, w_v, w_r] per node.
    weights: Vec<V3>,
    /// Per-axis norms of `weights`, kept current by every change of the weights.
    norms: V3,
    /// The weights after the step prepared by [`Rbf::eval_step`], and their norms
    /// ([`Rbf::commit`] makes them current).
    next: Vec<V3>,
    next_norms: V3,
    /// Basis values of the last evaluation, one per node.
    phi: Vec<f64>,
    /// Scratch one-dimensional Gaussians per input.
    g: [Vec<f64>; 3],
    /// Recurrences of the three centre lists, when all three are equally spaced.
    spacing: Option<[Spacing; 3]>,
    /// The CPU has AVX: [`Rbf::eval_step`]'s node loop runs on 256-bit vectors.
    avx: bool,
}

/// Largest sum of e_d^2 / c (e_d the offset from the middle centres), and largest
/// n_d |2 d e_d / c|, for which the recurrence is used. Every r_j is at most exp(e_d^2 / c)
/// and every ratio at most exp(|2 d e_d / c|), so all intermediate products stay within
/// exp(+-600), far from overflow (exp(709)). Beyond it (inputs far outside the grid) each
/// Gaussian is one exp.
const RECURRENCE_MAX_EXPONENT: f64 = 300.0;

/// The recurrence of one centre list, if it is equally spaced (to 4 ulp of its largest
/// centre: the direct and recurrent Gaussians then differ by rounding only).
fn spacing(c: &[f64], inv_width: f64) -> Option<Spacing> {
    let n = c.len();
    if n == 0 {
        return None;
    }
    let m = n / 2;
    let d = if n > 1 {
        (c[n - 1] - c[0]) / (n - 1) as f64
    } else {
        0.0
    };
    let scale = c.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let tol = 4.0 * f64::EPSILON * scale;
    for (j, &cj) in c.iter().enumerate() {
        let want = c[m] + (j as f64 - m as f64) * d;
        if (cj - want).abs() > tol || !cj.is_finite() {
            return None;
        }
    }
    let f = (0..n)
        .map(|j| {
            let k = (j as f64 - m as f64).abs();
            if k == 0.0 {
                1.0
            } else {
                (-(2.0 * k - 1.0) * d * d * inv_width).exp()
            }
        })
        .collect();
    Some(Spacing {
        m,
        two_d_over_c: 2.0 * d * inv_width,
        f,
    })
}

/// Calls `f(w, next, phi)` for every node in the weights' order (the first input's centres
/// outermost), with phi = (gu gv) gr the node's basis value (eq 17), the one loop of both
/// node passes.
#[inline(always)]
fn for_each_node(
    g: &[Vec<f64>; 3],
    w: &[V3],
    next: &mut [V3],
    mut f: impl FnMut(&V3, &mut V3, f64),
) {
    let mut nodes = w.iter().zip(next.iter_mut());
    for &gu in &g[0] {
        for &gv in &g[1] {
            let guv = gu * gv;
            for &gr in &g[2] {
                let Some((w, next)) = nodes.next() else {
                    return;
                };
                f(w, next, guv * gr);
            }
        }
    }
}

/// Whether the CPU has AVX (checked once per network, when it is built).
fn has_avx() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// [`Rbf::fused_pass`] with AVX: each node's three axes in one 256-bit vector (the fourth
/// lane zero and never stored), about half the instructions per node. Every lane does the
/// scalar loop's operations on its axis in the same order (multiplications and additions,
/// no FMA), so the results are the same bits.
#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;

    use crate::V3;

    /// Load/store mask of a node's x, y, z (lanes 0-2).
    #[inline]
    #[target_feature(enable = "avx")]
    fn mask3() -> __m256i {
        _mm256_set_epi64x(0, -1, -1, -1)
    }

    /// x, y, z of `v` in lanes 0-2, lane 3 zero (from scalars).
    #[inline]
    #[target_feature(enable = "avx")]
    fn vec(v: &V3) -> __m256d {
        _mm256_set_pd(0.0, v.z, v.y, v.x)
    }

    /// A weight row in lanes 0-2, lane 3 zero.
    #[inline]
    #[target_feature(enable = "avx")]
    fn load(v: &V3) -> __m256d {
        // SAFETY: `v` is 3 contiguous f64 (nalgebra's ArrayStorage is `repr(C)`
        // `[[f64; 3]; 1]`); the mask reads lanes 0-2 only, lane 3 is neither read nor
        // able to fault.
        unsafe { _mm256_maskload_pd(v.as_ptr(), mask3()) }
    }

    /// Lanes 0-2 of `x` into `v`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn store(v: &mut V3, x: __m256d) {
        // SAFETY: as in `load`: lanes 0-2 are `v`'s 3 f64, lane 3 is not written.
        unsafe { _mm256_maskstore_pd(v.as_mut_ptr(), mask3(), x) }
    }

    /// Lanes 0-2 as a V3.
    #[inline]
    #[target_feature(enable = "avx")]
    fn to_v3(x: __m256d) -> V3 {
        let lo = _mm256_castpd256_pd128(x);
        let hi = _mm256_extractf128_pd::<1>(x);
        V3::new(
            _mm_cvtsd_f64(lo),
            _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo)),
            _mm_cvtsd_f64(hi),
        )
    }

    /// One node of the pass: `phi` = (gu gv) gr, the scalar product, in every lane; adds
    /// w phi to `out`, writes the next weights w keep (+ pull) + push phi to `next` and
    /// adds their squares to `s`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn node<const PULL: bool>(
        w: &V3,
        next: &mut V3,
        phi: f64,
        (keep, pull, push): (__m256d, __m256d, __m256d),
        out: &mut __m256d,
        s: &mut __m256d,
    ) {
        let phi = _mm256_set1_pd(phi);
        let wk = load(w);
        *out = _mm256_add_pd(*out, _mm256_mul_pd(wk, phi));
        let mut x = _mm256_mul_pd(wk, keep);
        if PULL {
            x = _mm256_add_pd(x, pull);
        }
        x = _mm256_add_pd(x, _mm256_mul_pd(push, phi));
        *s = _mm256_add_pd(*s, _mm256_mul_pd(x, x));
        store(next, x);
    }

    /// [`super::Rbf::fused_pass`] over `w` (current weights), `next` and the Gaussians
    /// `g`: returns f_hat and the per-axis sums of squares of the next weights.
    #[target_feature(enable = "avx")]
    pub(super) fn fused_pass<const PULL: bool>(
        w: &[V3],
        next: &mut [V3],
        g: &[Vec<f64>; 3],
        keep: &V3,
        pull: &V3,
        push: &V3,
    ) -> (V3, V3) {
        let (keep, pull, push) = (vec(keep), vec(pull), vec(push));
        let mut out = _mm256_setzero_pd();
        let mut s = _mm256_setzero_pd();
        let [g0, g1, g2] = g;
        if let Ok(gr3) = <&[f64; 3]>::try_from(&g2[..]) {
            if w.len() == g0.len() * g1.len() * 3 && next.len() == w.len() {
                // Three centres on the last input (the paper's grid): the innermost loop
                // unrolled, the same nodes in the same order.
                let mut rows = w.chunks_exact(3).zip(next.chunks_exact_mut(3));
                for &gu in g0 {
                    for &gv in g1 {
                        let guv = gu * gv;
                        let Some((w3, next3)) = rows.next() else {
                            break;
                        };
                        for j in 0..3 {
                            let f = (keep, pull, push);
                            node::<PULL>(&w3[j], &mut next3[j], guv * gr3[j], f, &mut out, &mut s);
                        }
                    }
                }
                return (to_v3(out), to_v3(s));
            }
        }
        super::for_each_node(g, w, next, |w, next, phi| {
            node::<PULL>(w, next, phi, (keep, pull, push), &mut out, &mut s)
        });
        (to_v3(out), to_v3(s))
    }
}

impl Rbf {
    /// Builds the network with every weight at theta_0.
    pub fn new(p: &RbfParams) -> Self {
        let centres = [
            p.centres_u.clone(),
            p.centres_v.clone(),
            p.centres_r.clone(),
        ];
        let nodes = centres.iter().map(Vec::len).product();
        let theta0 = V3::from(p.theta0);
        let inv_width = 1.0 / p.width;
        let spacing = match (
            spacing(&centres[0], inv_width),
            spacing(&centres[1], inv_width),
            spacing(&centres[2], inv_width),
        ) {
            (Some(a), Some(b), Some(c)) if inv_width.is_finite() && inv_width > 0.0 => {
                Some([a, b, c])
            }
            _ => None,
        };
        let mut net = Self {
            g: [
                vec![0.0; centres[0].len()],
                vec![0.0; centres[1].len()],
                vec![0.0; centres[2].len()],
            ],
            centres,
            inv_width,
            gamma: V3::from(p.gamma),
            sigma: p.sigma,
            theta0,
            weights: vec![theta0; nodes],
            norms: V3::zeros(),
            next: vec![theta0; nodes],
            next_norms: V3::zeros(),
            phi: vec![0.0; nodes],
            spacing,
            avx: has_avx(),
        };
        net.norms = net.compute_norms();
        net
    }

    /// Number of nodes l.
    pub fn nodes(&self) -> usize {
        self.weights.len()
    }

    /// The one-dimensional Gaussians g_d,j = exp(-(nu_d - c_d,j)^2 / c) into `self.g`,
    /// the factor exp(-sum_d e_d^2 / c) folded into g_0 when the recurrence is used.
    ///
    /// Recurrence (equally spaced centres c_j = c_m + (j - m) d, e = nu - c_m): with
    /// k = j - m, (e - k d)^2 = e^2 - 2 k d e + k^2 d^2, so
    /// g_j = exp(-e^2 / c) r_j, r_m = 1 and r_(j+-1) = r_j exp(+-2 d e / c)
    /// exp(-(2 |k| + 1) d^2 / c): one exp for the three exp(-e_d^2 / c) together, one per
    /// input for exp(2 d e / c) (its reciprocal for the other side), the constants
    /// precomputed. Each factor adds a few ulp; for the paper's 3 x 3 x 3 grid the basis
    /// values agree with the direct exp to about 1e-15 relative.
    #[inline]
    fn gaussians(&mut self, nu: &V3) {
        if let Some(sp) = &self.spacing {
            let e = [
                nu[0] - self.centres[0][sp[0].m],
                nu[1] - self.centres[1][sp[1].m],
                nu[2] - self.centres[2][sp[2].m],
            ];
            let s = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) * self.inv_width;
            let big = (0..3).any(|d| {
                (e[d] * sp[d].two_d_over_c).abs() * self.g[d].len() as f64 > RECURRENCE_MAX_EXPONENT
            });
            if s <= RECURRENCE_MAX_EXPONENT && !big {
                for d in 0..3 {
                    let q = (e[d] * sp[d].two_d_over_c).exp();
                    let g = &mut self.g[d];
                    let (m, f) = (sp[d].m, &sp[d].f);
                    g[m] = 1.0;
                    for j in m + 1..g.len() {
                        g[j] = g[j - 1] * q * f[j];
                    }
                    if m > 0 {
                        let qi = 1.0 / q;
                        for j in (0..m).rev() {
                            g[j] = g[j + 1] * qi * f[j];
                        }
                    }
                }
                let common = (-s).exp();
                for g in self.g[0].iter_mut() {
                    *g *= common;
                }
                return;
            }
        }
        for d in 0..3 {
            for (g, c) in self.g[d].iter_mut().zip(&self.centres[d]) {
                let e = nu[d] - c;
                *g = (-e * e * self.inv_width).exp();
            }
        }
    }

    /// Evaluates f_hat = theta_hat^T phi(nu) (eq 17), keeping phi for the update.
    pub fn eval(&mut self, nu: &V3) -> V3 {
        self.gaussians(nu);
        let mut out = V3::zeros();
        let mut k = 0;
        for &gu in &self.g[0] {
            for &gv in &self.g[1] {
                let guv = gu * gv;
                for &gr in &self.g[2] {
                    let phi = guv * gr;
                    self.phi[k] = phi;
                    out += self.weights[k] * phi;
                    k += 1;
                }
            }
        }
        out
    }

    /// The per-step factors of [`Rbf::update`]: keep = 1 - h gamma delta,
    /// pull = h gamma delta theta_0, push = h gamma z2.
    #[inline]
    fn step_factors(&self, z2: &V3, h: f64) -> (V3, V3, V3) {
        let hgs = self.gamma * (self.sigma * h);
        (
            V3::repeat(1.0) - hgs,
            hgs.component_mul(&self.theta0),
            z2.component_mul(&self.gamma) * h,
        )
    }

    /// One explicit-Euler step of eq 45: theta' = gamma (phi z2^T - delta (theta - theta_0)),
    /// using the phi of the last [`Rbf::eval`]. The weight norms are accumulated on the way.
    ///
    /// The step theta + h theta' is regrouped per axis as
    /// theta (1 - h gamma delta) + h gamma delta theta_0 + (h gamma z2) phi, the bracketed
    /// factors once per step: the same Euler step, rounded differently (a few ulp of theta).
    pub fn update(&mut self, z2: &V3, h: f64) {
        let (keep, pull, push) = self.step_factors(z2, h);
        let mut s = V3::zeros();
        if pull == V3::zeros() {
            // theta_0 = 0 (or delta = 0): the same step without adding zero (which could
            // only change the sign of an exact zero).
            for (w, &phi) in self.weights.iter_mut().zip(&self.phi) {
                *w = w.component_mul(&keep) + push * phi;
                s += w.component_mul(w);
            }
        } else {
            for (w, &phi) in self.weights.iter_mut().zip(&self.phi) {
                *w = w.component_mul(&keep) + pull + push * phi;
                s += w.component_mul(w);
            }
        }
        self.norms = s.map(f64::sqrt);
    }

    /// [`Rbf::eval`] and [`Rbf::update`] in one pass over the nodes: returns f_hat at `nu`
    /// with the current weights (eq 17) and prepares the weights after one step of eq 45
    /// with `z2` over `h`, which [`Rbf::commit`] makes current (a caller that finds the
    /// step's results unusable does not commit, and the weights stay as they were).
    /// The same operations in the same order: `eval_step` then `commit` equals `eval` then
    /// `update` bit for bit, with one pass over the weights instead of two. (It does not
    /// keep phi: a later [`Rbf::update`] needs an [`Rbf::eval`] first.)
    pub fn eval_step(&mut self, nu: &V3, z2: &V3, h: f64) -> V3 {
        self.gaussians(nu);
        let (keep, pull, push) = self.step_factors(z2, h);
        #[cfg(target_arch = "x86_64")]
        if self.avx {
            let (w, next, g) = (&self.weights, &mut self.next, &self.g);
            // SAFETY: `self.avx` is set only when the CPU reports AVX (`Rbf::new`).
            let (out, s) = unsafe {
                if pull == V3::zeros() {
                    avx::fused_pass::<false>(w, next, g, &keep, &pull, &push)
                } else {
                    avx::fused_pass::<true>(w, next, g, &keep, &pull, &push)
                }
            };
            self.next_norms = s.map(f64::sqrt);
            return out;
        }
        if pull == V3::zeros() {
            self.fused_pass::<false>(&keep, &pull, &push)
        } else {
            self.fused_pass::<true>(&keep, &pull, &push)
        }
    }

    /// The loop of [`Rbf::eval_step`]; `PULL` false leaves out the zero `pull` as
    /// [`Rbf::update`] does.
    #[inline]
    fn fused_pass<const PULL: bool>(&mut self, keep: &V3, pull: &V3, push: &V3) -> V3 {
        let mut out = V3::zeros();
        let mut s = V3::zeros();
        for_each_node(&self.g, &self.weights, &mut self.next, |w, next, phi| {
            out += w * phi;
            let x = if PULL {
                w.component_mul(keep) + pull + push * phi
            } else {
                w.component_mul(keep) + push * phi
            };
            s += x.component_mul(&x);
            *next = x;
        });
        self.next_norms = s.map(f64::sqrt);
        out
    }

    /// Makes the weights prepared by the last [`Rbf::eval_step`] current.
    #[inline]
    pub fn commit(&mut self) {
        std::mem::swap(&mut self.weights, &mut self.next);
        self.norms = self.next_norms;
    }

    /// [`Rbf::commit`] except on the axes `hold` marks, whose weights (and norms) stay as
    /// they were: the anti-windup of a limited command (eq 45 stopped on that axis).
    pub fn commit_holding(&mut self, hold: [bool; 3]) {
        if hold.iter().any(|&h| h) {
            for (n, w) in self.next.iter_mut().zip(&self.weights) {
                for j in 0..3 {
                    if hold[j] {
                        n[j] = w[j];
                    }
                }
            }
            for (j, _) in hold.iter().enumerate().filter(|(_, &h)| h) {
                self.next_norms[j] = self.norms[j];
            }
        }
        self.commit();
    }

    /// The weights, one row per node.
    pub fn weights(&self) -> &[V3] {
        &self.weights
    }

    /// Sets the weights (a resumed controller); rows beyond the network's size are ignored.
    pub fn set_weights(&mut self, rows: &[[f64; 3]]) {
        for (w, r) in self.weights.iter_mut().zip(rows) {
            *w = V3::from(*r);
        }
        self.norms = self.compute_norms();
    }

    /// Frobenius norm of the weights per output axis (Fig 11), as of the last change of
    /// the weights (no work per call).
    pub fn weight_norms(&self) -> V3 {
        self.norms
    }

    fn compute_norms(&self) -> V3 {
        let mut s = V3::zeros();
        for w in &self.weights {
            s += w.component_mul(w);
        }
        s.map(f64::sqrt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_peaks_at_a_centre_and_decays() {
        let mut n = Rbf::new(&RbfParams {
            theta0: [1.0, 0.0, 0.0],
            ..Default::default()
        });
        assert_eq!(n.nodes(), 27);
        let at_centre = n.eval(&V3::new(0.0, 0.0, 0.0));
        let far = n.eval(&V3::new(10.0, 10.0, 10.0));
        assert!(at_centre.x > 1.0 && far.x < 1e-20);
        assert_eq!(at_centre.y, 0.0);
    }

    /// The network with the recurrence disabled (one exp per centre).
    fn direct(p: &RbfParams) -> Rbf {
        let mut n = Rbf::new(p);
        n.spacing = None;
        n
    }

    /// A grid of 5 x 4 x 1 centres, unevenly many per input, with its own width.
    fn uneven_grid() -> RbfParams {
        RbfParams {
            centres_u: vec![-2.0, -1.0, 0.0, 1.0, 2.0],
            centres_v: vec![-0.3, 0.1, 0.5, 0.9],
            centres_r: vec![0.25],
            width: 0.7,
            ..Default::default()
        }
    }

    #[test]
    fn recurrent_gaussians_match_direct_ones() {
        for p in [RbfParams::default(), uneven_grid()] {
            let mut a = Rbf::new(&p);
            assert!(a.spacing.is_some());
            let mut b = direct(&p);
            let mut worst = 0.0f64;
            for i in 0..2000 {
                let x = i as f64 * 0.001;
                let nu = V3::new(3.0 * (7.0 * x).sin(), 2.0 * (3.0 * x).cos(), 4.0 * x - 4.0);
                a.eval(&nu);
                b.eval(&nu);
                for (pa, pb) in a.phi.iter().zip(&b.phi) {
                    if *pb > 1e-300 {
                        worst = worst.max((pa - pb).abs() / pb);
                    }
                }
            }
            assert!(worst < 1e-13, "worst relative error {worst}");
        }
        // Far outside the grid the direct path is used.
        let mut a = Rbf::new(&RbfParams::default());
        let mut b = direct(&RbfParams::default());
        let far = V3::new(40.0, -30.0, 20.0);
        assert_eq!(a.eval(&far), b.eval(&far));
        // An unequally spaced list disables the recurrence.
        let uneven = RbfParams {
            centres_u: vec![-1.0, 0.0, 2.0],
            ..Default::default()
        };
        assert!(Rbf::new(&uneven).spacing.is_none());
    }

    #[test]
    fn cached_norms_follow_the_weights() {
        let mut n = Rbf::new(&RbfParams {
            theta0: [0.5, -1.0, 2.0],
            ..Default::default()
        });
        assert_eq!(n.weight_norms(), n.compute_norms());
        for _ in 0..10 {
            n.eval(&V3::new(0.2, -0.1, 0.4));
            n.update(&V3::new(1.0, 0.5, -2.0), 0.001);
            assert_eq!(n.weight_norms(), n.compute_norms());
        }
        n.set_weights(&[[3.0, 4.0, 0.0]]);
        assert_eq!(n.weight_norms(), n.compute_norms());
    }

    /// The networks of the bit-for-bit tests: the paper's grid and an uneven one.
    fn bit_for_bit_networks() -> [RbfParams; 2] {
        [
            RbfParams::default(),
            RbfParams {
                theta0: [0.3, -0.2, 0.0],
                ..uneven_grid()
            },
        ]
    }

    /// The inputs (nu, z2) of the bit-for-bit tests, 2000 steps.
    fn bit_for_bit_inputs() -> impl Iterator<Item = (V3, V3)> {
        (0..2000).map(|i| {
            let x = i as f64 * 0.001;
            let nu = V3::new((7.0 * x).sin(), 0.5 * (3.0 * x).cos(), x - 1.5);
            let z2 = V3::new((5.0 * x).cos(), -0.7 * x, 0.3 * (11.0 * x).sin());
            (nu, z2)
        })
    }

    #[test]
    fn fused_step_equals_eval_then_update_bit_for_bit() {
        for p in bit_for_bit_networks() {
            let mut fused = Rbf::new(&p);
            let mut split = Rbf::new(&p);
            for (nu, z2) in bit_for_bit_inputs() {
                let f = fused.eval_step(&nu, &z2, 0.001);
                fused.commit();
                let g = split.eval(&nu);
                split.update(&z2, 0.001);
                assert_eq!(f, g);
                assert_eq!(fused.weight_norms(), split.weight_norms());
            }
            assert_eq!(fused.weights(), split.weights());
        }
    }

    #[test]
    fn vector_and_scalar_node_loops_agree_bit_for_bit() {
        if !has_avx() {
            eprintln!("this CPU has no AVX: only the scalar loop exists here, nothing to compare");
            return;
        }
        for p in bit_for_bit_networks() {
            let mut vector = Rbf::new(&p);
            let mut scalar = Rbf::new(&p);
            scalar.avx = false;
            assert!(vector.avx);
            for (nu, z2) in bit_for_bit_inputs() {
                assert_eq!(
                    vector.eval_step(&nu, &z2, 0.001),
                    scalar.eval_step(&nu, &z2, 0.001)
                );
                vector.commit();
                scalar.commit();
                assert_eq!(vector.weight_norms(), scalar.weight_norms());
            }
            assert_eq!(vector.weights(), scalar.weights());
        }
    }

    #[test]
    fn an_uncommitted_step_leaves_the_weights() {
        let mut n = Rbf::new(&RbfParams::default());
        let before = n.weights().to_vec();
        let norms = n.weight_norms();
        n.eval_step(&V3::new(0.2, -0.1, 0.4), &V3::new(1.0, 0.5, -2.0), 0.001);
        assert_eq!(n.weights(), &before[..]);
        assert_eq!(n.weight_norms(), norms);
        n.commit();
        assert_ne!(n.weights(), &before[..]);
    }

    #[test]
    fn adaptation_learns_a_constant_offset() {
        // With a constant "error" the weights move along phi, and sigma pulls them back.
        let mut n = Rbf::new(&RbfParams::default());
        let nu = V3::new(0.3, 0.0, 0.0);
        let before = n.eval(&nu);
        for _ in 0..1000 {
            n.eval(&nu);
            n.update(&V3::new(1.0, -1.0, 0.0), 0.001);
        }
        let after = n.eval(&nu);
        assert!(after.x > before.x && after.y < before.y && after.z == before.z);
    }
}
