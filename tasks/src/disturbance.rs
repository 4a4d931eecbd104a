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
        Self { sines, steps }
    }

    /// tau_d(t).
    #[inline]
    pub fn at(&self, t: f64) -> V3 {
        let mut d = [0.0; 3];
        for s in &self.sines {
            d[s.axis.index()] += s.amplitude * (s.omega * t + s.phase).sin();
        }
        for s in &self.steps {
            if t >= s.time {
                d[s.axis.index()] += s.amplitude;
            }
        }
        V3::from(d)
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
