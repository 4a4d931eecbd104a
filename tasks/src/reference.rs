//! The leader's trajectory eta_0(t) on a circle, with analytic derivatives, and each
//! vessel's desired pose: the leader's pose plus a formation offset in the leader's frame.
//! The desired heading is the leader's (the paper) or, with
//! `reference.formation_heading = "tangent"`, the tangent of the vessel's own path.

use crate::params::{Direction, FormationHeading, ReferenceParams};
use crate::V3;

/// A pose and its first two time derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseRef {
    /// [x, y, psi].
    pub eta: V3,
    /// First derivative.
    pub deta: V3,
    /// Second derivative.
    pub ddeta: V3,
}

/// The leader on a circle of radius R at speed U.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leader {
    centre: [f64; 2],
    radius: f64,
    psi0: f64,
    /// Signed turn rate s * U / R (rad/s).
    omega: f64,
    /// +1 counter-clockwise, -1 clockwise.
    s: f64,
    /// Which heading a follower is given.
    heading: FormationHeading,
}

impl Leader {
    /// Builds the circle from the configuration.
    pub fn new(p: &ReferenceParams) -> Self {
        let s = match p.direction {
            Direction::Ccw => 1.0,
            Direction::Cw => -1.0,
        };
        let r = p.radius;
        let (centre, psi0) = match p.centre {
            // Start at polar angle a around the centre, heading along the tangent.
            Some(c) => (c, p.start_angle + s * std::f64::consts::FRAC_PI_2),
            None => {
                let [x, y, psi] = p.start;
                // p0 = c + s R [sin psi, -cos psi]  =>  c = p0 - s R [sin psi, -cos psi].
                ([x - s * r * psi.sin(), y + s * r * psi.cos()], psi)
            }
        };
        Self {
            centre,
            radius: r,
            psi0,
            omega: s * p.speed / r,
            s,
            heading: p.formation_heading,
        }
    }

    /// eta_0(t) and its derivatives.
    #[inline]
    pub fn at(&self, t: f64) -> PoseRef {
        self.at_with(t).0
    }

    /// eta_0(t) and (sin, cos) of its heading, computed once.
    #[inline]
    fn at_with(&self, t: f64) -> (PoseRef, (f64, f64)) {
        let psi = self.psi0 + self.omega * t;
        let (sn, cs) = crate::math::sin_cos(psi);
        let (r, w, s) = (self.radius, self.omega, self.s);
        let p = PoseRef {
            eta: V3::new(
                self.centre[0] + s * r * sn,
                self.centre[1] - s * r * cs,
                psi,
            ),
            deta: V3::new(s * r * cs * w, s * r * sn * w, w),
            ddeta: V3::new(-s * r * sn * w * w, s * r * cs * w * w, 0.0),
        };
        (p, (sn, cs))
    }

    /// Desired pose of a vessel with `offset` = [forward, left] in the leader's frame.
    #[inline]
    pub fn desired(&self, t: f64, offset: &[f64; 2]) -> PoseRef {
        let (l, (sn, cs)) = self.at_with(t);
        self.offset_by(&l, sn, cs, offset)
    }

    /// Desired pose of a vessel with `offset` from a leader state `l` given from outside
    /// (the leader's broadcast, held or extrapolated): the same formation as
    /// [`Leader::desired`], with the heading's turn rate `l.deta.z` taken as constant.
    #[inline]
    pub fn desired_of(&self, l: &PoseRef, offset: &[f64; 2]) -> PoseRef {
        let (sn, cs) = crate::math::sin_cos(l.eta.z);
        self.offset_by(l, sn, cs, offset)
    }

    /// The formation offset applied to the leader's state `l` whose heading has sine `sn`
    /// and cosine `cs`.
    #[inline]
    fn offset_by(&self, l: &PoseRef, sn: f64, cs: f64, offset: &[f64; 2]) -> PoseRef {
        let w = l.deta.z;
        let [a, b] = *offset;
        // R(psi) o, and its derivatives w S R o and -w^2 R o (w constant).
        let ro = V3::new(cs * a - sn * b, sn * a + cs * b, 0.0);
        let sro = V3::new(-ro.y, ro.x, 0.0);
        let mut d = PoseRef {
            eta: l.eta + ro,
            deta: l.deta + sro * w,
            ddeta: l.ddeta - ro * (w * w),
        };
        if self.heading == FormationHeading::Tangent {
            tangent_heading(&mut d, l.eta.z, w);
        }
        d
    }
}

/// Squared speed below which a path has no tangent (a follower placed at the circle's
/// centre): it keeps the leader's heading.
const MIN_SPEED_SQ: f64 = 1e-12;

/// Replaces the heading of `d` (which holds the leader's, `psi0`, turning at `w`) by the
/// tangent of d's path: psi = atan2(y', x') on the branch nearest psi0 (continuous, as
/// the rigidly turning formation keeps the difference constant), psi' = (x' y'' - y' x'')
/// / v^2 and its derivative, with the circle's third derivatives x^(3) = -w^2 x' (and
/// y^(3) = -w^2 y'): the heading and its derivatives stay consistent for the DSC (eqs
/// 24-25 use eta_d and eta_d').
#[inline]
fn tangent_heading(d: &mut PoseRef, psi0: f64, w: f64) {
    let (dx, dy) = (d.deta.x, d.deta.y);
    let v2 = dx * dx + dy * dy;
    if v2 <= MIN_SPEED_SQ {
        return;
    }
    let (ddx, ddy) = (d.ddeta.x, d.ddeta.y);
    let (dddx, dddy) = (-w * w * dx, -w * w * dy);
    let num = dx * ddy - dy * ddx;
    let dnum = dx * dddy - dy * dddx;
    let dv2 = 2.0 * (dx * ddx + dy * ddy);
    d.eta.z = psi0 + crate::math::wrap_angle(dy.atan2(dx) - psi0);
    d.deta.z = num / v2;
    d.ddeta.z = (dnum * v2 - num * dv2) / (v2 * v2);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivatives(p: &ReferenceParams, offset: [f64; 2]) {
        let l = Leader::new(p);
        let h = 1e-5;
        for t in [0.0, 1.3, 7.7] {
            let a = l.desired(t, &offset);
            let (m, pl) = (l.desired(t - h, &offset), l.desired(t + h, &offset));
            let fd = (pl.eta - m.eta) / (2.0 * h);
            let fdd = (pl.deta - m.deta) / (2.0 * h);
            assert!((fd - a.deta).norm() < 1e-7, "{fd} vs {}", a.deta);
            assert!((fdd - a.ddeta).norm() < 1e-6);
        }
    }

    #[test]
    fn starts_at_the_configured_pose_on_the_right_circle() {
        let p = ReferenceParams::default();
        let l = Leader::new(&p);
        let s = l.at(0.0);
        assert!((s.eta - V3::from(p.start)).norm() < 1e-12);
        // Distance to the centre stays R, speed stays U.
        for t in [0.0, 3.0, 40.0] {
            let q = l.at(t);
            let d = ((q.eta.x - l.centre[0]).powi(2) + (q.eta.y - l.centre[1]).powi(2)).sqrt();
            assert!((d - 12.0).abs() < 1e-9);
            assert!((q.deta.xy().norm() - p.speed).abs() < 1e-12);
            // Heading is the direction of travel.
            assert!((q.deta.y.atan2(q.deta.x) - crate::math::wrap_angle(q.eta.z)).abs() < 1e-9);
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        check_derivatives(&ReferenceParams::default(), [1.5, -2.0]);
        check_derivatives(
            &ReferenceParams {
                direction: Direction::Cw,
                centre: Some([3.0, 4.0]),
                start_angle: 0.4,
                ..Default::default()
            },
            [0.0, 3.0],
        );
        for direction in [Direction::Ccw, Direction::Cw] {
            let p = ReferenceParams {
                direction,
                formation_heading: FormationHeading::Tangent,
                ..Default::default()
            };
            for o in [[1.5, -2.0], [6.4, 5.2], [0.0, 0.0], [-3.0, 20.0]] {
                check_derivatives(&p, o);
            }
        }
    }

    #[test]
    fn the_tangent_heading_points_along_the_followers_own_path() {
        for direction in [Direction::Ccw, Direction::Cw] {
            let leader = ReferenceParams {
                direction,
                ..Default::default()
            };
            let tangent = ReferenceParams {
                formation_heading: FormationHeading::Tangent,
                ..leader.clone()
            };
            let (a, b) = (Leader::new(&leader), Leader::new(&tangent));
            for t in [0.0, 2.5, 17.0] {
                // No offset: the leader's own pose.
                assert!((b.desired(t, &[0.0, 0.0]).eta - a.at(t).eta).norm() < 1e-12);
                let o = [4.8, 3.6];
                let (pa, pb) = (a.desired(t, &o), b.desired(t, &o));
                // The same position, only the heading differs: now along the velocity
                // (no crab angle), near the leader's branch, turning at the leader's rate.
                assert_eq!(pa.eta.xy(), pb.eta.xy());
                let crab = pb.deta.y.atan2(pb.deta.x) - pb.eta.z;
                assert!(crate::math::wrap_angle(crab).abs() < 1e-12, "{crab}");
                assert!((pb.eta.z - pa.eta.z).abs() < std::f64::consts::PI);
                assert!((pb.deta.z - pa.deta.z).abs() < 1e-12);
                assert!(pb.ddeta.z.abs() < 1e-12);
            }
        }
    }
}
