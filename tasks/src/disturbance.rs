//! Environmental disturbances tau_d(t), added to the dynamics as in eq 4.

use serde::{Deserialize, Serialize};

use crate::V3;

/// Which axis a disturbance term acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Surge force (N).
    U,
    /// Sway force (N).
    V,
    /// Yaw moment (N m).
    R,
}

impl Axis {
    fn index(self) -> usize {
        match self {
            Axis::U => 0,
            Axis::V => 1,
            Axis::R => 2,
        }
    }
}

/// One sinusoid amplitude * sin(omega t + phase).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sine {
    /// Axis acted on.
    pub axis: Axis,
    /// Amplitude.
    pub amplitude: f64,
    /// Angular frequency (rad/s).
    pub omega: f64,
    /// Phase (rad); pi/2 turns the sine into a cosine.
    #[serde(default)]
    pub phase: f64,
}

/// One step amplitude * u(t - time), u the unit step (1 for t >= time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Axis acted on.
    pub axis: Axis,
    /// Switching time (s).
    pub time: f64,
    /// Height of the step.
    pub amplitude: f64,
}

/// Named disturbance sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DisturbanceKind {
    /// No disturbance.
    None,
    /// Eq 73: sums of sinusoids on every axis.
    Eq73,
    /// Eq 74: unit steps at t = 0, 6 and 14 s.
    Eq74,
    /// Only the `sines` and `steps` of the configuration.
    Custom,
}

/// Disturbance configuration: a named set plus any extra sinusoids and steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceParams {
    /// The named set.
    pub kind: DisturbanceKind,
    /// Extra sinusoids, added to the named set.
    pub sines: Vec<Sine>,
    /// Extra steps, added to the named set.
    pub steps: Vec<Step>,
}

impl Default for DisturbanceParams {
    fn default() -> Self {
        Self {
            kind: DisturbanceKind::Eq73,
            sines: Vec::new(),
            steps: Vec::new(),
        }
    }
}

/// An evaluable disturbance; the term lists are built once, evaluation does not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    sines: Vec<Sine>,
    steps: Vec<Step>,
    /// The sinusoids regrouped for evaluation: one sin_cos per group and time.
    groups: Vec<Group>,
}

/// Highest multiple of a group's base frequency reached by angle addition; each addition
/// adds a few ulp of error, so the k-th harmonic is within about 3k ulp of amplitude.
const MAX_HARMONIC: u32 = 8;

/// Sinusoids whose frequencies are integer multiples k omega_0 (k = 1..=[`MAX_HARMONIC`])
/// of one base frequency: sin(k omega_0 t) and cos(k omega_0 t) follow from one sin_cos by
/// angle addition.
#[derive(Debug, Clone, PartialEq)]
struct Group {
    omega0: f64,
    /// Sorted by multiple, one entry per distinct multiple.
    harmonics: Vec<Harmonic>,
}

/// The terms of one frequency k omega_0: sum over its sinusoids of
/// amplitude sin(k omega_0 t + phase) = a_sin sin(k omega_0 t) + a_cos cos(k omega_0 t).
#[derive(Debug, Clone, PartialEq)]
struct Harmonic {
    k: u32,
    a_sin: [f64; 3],
    a_cos: [f64; 3],
}

/// Groups sinusoids by frequency (terms of the same frequency add per axis) and frequencies
/// by exact integer ratio to the smallest frequency of their group.
fn group_sines(sines: &[Sine]) -> Vec<Group> {
    let mut sorted: Vec<&Sine> = sines.iter().collect();
    sorted.sort_by(|a, b| a.omega.total_cmp(&b.omega));
    let mut groups: Vec<Group> = Vec::new();
    for s in sorted {
        let (sp, cp) = s.phase.sin_cos();
        let axis = s.axis.index();
        // The multiple of an existing base frequency, when the ratio is an exact integer.
        let found = groups.iter().position(|g| {
            let k = (s.omega / g.omega0).round();
            k >= 1.0 && k <= MAX_HARMONIC as f64 && k * g.omega0 == s.omega
        });
        let (gi, k) = match found {
            Some(gi) => (gi, (s.omega / groups[gi].omega0).round() as u32),
            None => {
                groups.push(Group {
                    omega0: s.omega,
                    harmonics: Vec::new(),
                });
                (groups.len() - 1, 1)
            }
        };
        let hs = &mut groups[gi].harmonics;
        let hi = match hs.iter().position(|h| h.k == k) {
            Some(hi) => hi,
            None => {
                hs.push(Harmonic {
                    k,
                    a_sin: [0.0; 3],
                    a_cos: [0.0; 3],
                });
                hs.sort_by_key(|h| h.k);
                hs.iter().position(|h| h.k == k).expect("just pushed")
            }
        };
        hs[hi].a_sin[axis] += s.amplitude * cp;
        hs[hi].a_cos[axis] += s.amplitude * sp;
    }
    groups
}

impl Disturbance {
    /// Builds the disturbance of a configuration.
    pub fn new(p: &DisturbanceParams) -> Self {
        use std::f64::consts::FRAC_PI_2;
        let mut sines = Vec::new();
        let mut steps = Vec::new();
        match p.kind {
            DisturbanceKind::None | DisturbanceKind::Custom => {}
            DisturbanceKind::Eq73 => {
                let s = |axis, amplitude, omega, phase| Sine {
                    axis,
                    amplitude,
                    omega,
                    phase,
                };
                // tau_d1 = 5 sin(2t) + 5 cos(t)
                sines.push(s(Axis::U, 5.0, 2.0, 0.0));
                sines.push(s(Axis::U, 5.0, 1.0, FRAC_PI_2));
                // tau_d2 = 5 cos(3t) + 5 cos(2t)
                sines.push(s(Axis::V, 5.0, 3.0, FRAC_PI_2));
                sines.push(s(Axis::V, 5.0, 2.0, FRAC_PI_2));
                // tau_d3 = 5 sin(2t) + 5 sin(t)
                sines.push(s(Axis::R, 5.0, 2.0, 0.0));
                sines.push(s(Axis::R, 5.0, 1.0, 0.0));
            }
            DisturbanceKind::Eq74 => {
                for time in [0.0, 6.0, 14.0] {
                    steps.push(Step {
                        axis: Axis::U,
                        time,
                        amplitude: 0.5,
                    });
                    steps.push(Step {
                        axis: Axis::V,
                        time,
                        amplitude: -0.5,
                    });
                }
                for (time, amplitude) in [(0.0, 1.0), (6.0, -2.0), (14.0, -2.5)] {
                    steps.push(Step {
                        axis: Axis::R,
                        time,
                        amplitude,
                    });
                }
            }
        }
        sines.extend_from_slice(&p.sines);
        steps.extend_from_slice(&p.steps);
        Self {
            groups: group_sines(&sines),
            sines,
            steps,
        }
    }

    /// tau_d(t).
    ///
    /// The sinusoids are evaluated as a_sin sin(w t) + a_cos cos(w t) per frequency, and the
    /// k-th multiple of a group's base frequency by k - 1 angle additions from one sin_cos
    /// (eq 73's frequencies 1, 2 and 3 rad/s cost one sin_cos). Against summing
    /// amplitude * sin(w t + phase) term by term the result differs by rounding only: at
    /// most about 3k ulp of the amplitude for the k-th multiple (k <= 8), e.g. below 1e-14
    /// for eq 73's amplitudes of 5.
    #[inline]
    pub fn at(&self, t: f64) -> V3 {
        let mut d = [0.0; 3];
        for g in &self.groups {
            let (s1, c1) = (g.omega0 * t).sin_cos();
            let (mut s, mut c, mut k) = (s1, c1, 1);
            for h in &g.harmonics {
                while k < h.k {
                    // sin((k+1)x) = sin kx cos x + cos kx sin x, cos((k+1)x) likewise.
                    (s, c) = (s * c1 + c * s1, c * c1 - s * s1);
                    k += 1;
                }
                for ((dj, a_sin), a_cos) in d.iter_mut().zip(h.a_sin).zip(h.a_cos) {
                    *dj += a_sin * s + a_cos * c;
                }
            }
        }
        for s in &self.steps {
            if t >= s.time {
                d[s.axis.index()] += s.amplitude;
            }
        }
        V3::from(d)
    }

    /// The switching times of the steps (any axis, in configuration order, repeats kept).
    pub fn step_times(&self) -> Vec<f64> {
        self.steps.iter().map(|s| s.time).collect()
    }

    /// An upper bound on |tau_d_j(t)| per axis (the Sigma of assumption 3).
    pub fn bound(&self) -> V3 {
        let mut b = [0.0; 3];
        for s in &self.sines {
            b[s.axis.index()] += s.amplitude.abs();
        }
        // Steps: the largest |partial sum| over switching times.
        for (axis, slot) in b.iter_mut().enumerate() {
            let mut times: Vec<f64> = self
                .steps
                .iter()
                .filter(|s| s.axis.index() == axis)
                .map(|s| s.time)
                .collect();
            times.sort_by(f64::total_cmp);
            let worst = times
                .iter()
                .map(|&t| {
                    self.steps
                        .iter()
                        .filter(|s| s.axis.index() == axis && s.time <= t)
                        .map(|s| s.amplitude)
                        .sum::<f64>()
                        .abs()
                })
                .fold(0.0, f64::max);
            *slot += worst;
        }
        V3::from(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn of(kind: DisturbanceKind) -> Disturbance {
        Disturbance::new(&DisturbanceParams {
            kind,
            ..Default::default()
        })
    }

    #[test]
    fn eq73_matches_the_paper() {
        let d = of(DisturbanceKind::Eq73);
        for t in [0.0, 0.3, 1.7, 12.5] {
            let x: f64 = t;
            let e = V3::new(
                5.0 * (2.0 * x).sin() + 5.0 * x.cos(),
                5.0 * (3.0 * x).cos() + 5.0 * (2.0 * x).cos(),
                5.0 * (2.0 * x).sin() + 5.0 * x.sin(),
            );
            assert!((d.at(t) - e).norm() < 1e-12, "t = {t}");
        }
    }

    #[test]
    fn grouped_sines_match_term_by_term_evaluation() {
        // Unrelated, equal and harmonic frequencies with arbitrary phases, on one axis each
        // and shared; the grouped evaluation equals the direct sum to rounding.
        let terms = [
            (Axis::U, 2.0, 0.7, 0.3),
            (Axis::U, -1.5, 1.4, 1.1),
            (Axis::V, 3.0, 0.7, -2.0),
            (Axis::V, 0.5, 5.6, 0.0),
            (Axis::R, 4.0, 2.9, 0.25),
            (Axis::R, 1.0, 0.7, 3.0),
            (Axis::R, 2.5, 2.9, 0.0),
            (Axis::U, 1.0, 9.1, 0.4), // 13 x 0.7: beyond MAX_HARMONIC, its own group
        ];
        let d = Disturbance::new(&DisturbanceParams {
            kind: DisturbanceKind::Custom,
            sines: terms
                .iter()
                .map(|&(axis, amplitude, omega, phase)| Sine {
                    axis,
                    amplitude,
                    omega,
                    phase,
                })
                .collect(),
            ..Default::default()
        });
        assert!(d.groups.len() >= 2);
        for k in 0..2000 {
            let t = k as f64 * 0.0137;
            let mut e = [0.0; 3];
            for &(axis, a, w, p) in &terms {
                e[axis.index()] += a * (w * t + p).sin();
            }
            let err = (d.at(t) - V3::from(e)).amax();
            assert!(err < 1e-13, "t = {t}: error {err}");
        }
    }

    #[test]
    fn eq74_steps_switch_at_their_times() {
        let d = of(DisturbanceKind::Eq74);
        assert_eq!(d.at(0.0), V3::new(0.5, -0.5, 1.0));
        assert_eq!(d.at(5.999), V3::new(0.5, -0.5, 1.0));
        assert_eq!(d.at(6.0), V3::new(1.0, -1.0, -1.0));
        assert_eq!(d.at(14.0), V3::new(1.5, -1.5, -3.5));
        assert_eq!(d.bound(), V3::new(1.5, 1.5, 3.5));
        assert_eq!(of(DisturbanceKind::None).at(3.0), V3::zeros());
    }
}
