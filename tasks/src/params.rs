//! Parameters of every algorithm, as read from the TOML configuration.
//!
//! Defaults reproduce the paper's section 5 setup with the working gain set documented in
//! `docs/paper-interpretation.md`. Every struct refuses unknown keys.

use serde::{Deserialize, Serialize};

/// Vessel model of eq 3/4 (CyberShip II by default: Skjetne, Smogeli and Fossen, 2004).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VesselParams {
    /// Diagonal inertia [m11, m22, m33] (kg, kg, kg m^2).
    pub m: [f64; 3],
    /// Surge damping d11 = d11[0] + d11[1] |u| + d11[2] u^2.
    pub d11: [f64; 3],
    /// Sway damping d22 = d22[0] + d22[1] |v| + d22[2] |r|.
    pub d22: [f64; 3],
    /// Yaw damping d33 = d33[0] + d33[1] |v| + d33[2] |r|.
    pub d33: [f64; 3],
}

impl Default for VesselParams {
    fn default() -> Self {
        Self {
            m: [25.8, 33.8, 2.76],
            d11: [0.72253, 1.32742, 5.86643],
            d22: [0.88965, 36.47287, 0.805],
            d33: [1.9, -0.08, 0.75],
        }
    }
}

/// Direction of travel on the leader's circle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Counter-clockwise (left turn, psi increasing).
    Ccw,
    /// Clockwise (right turn, psi decreasing).
    Cw,
}

/// The leader's circular trajectory eta_0(t).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceParams {
    /// Circle radius (m); the paper's 12 m.
    pub radius: f64,
    /// Leader speed along the circle (m/s); not given by the paper.
    pub speed: f64,
    /// Leader pose at t = 0 [x, y, psi]; the paper's eta_0 = [2, -8, -1.5].
    /// Ignored when `centre` is set.
    pub start: [f64; 3],
    /// Optional circle centre [x, y]; the leader then starts at polar angle
    /// `start_angle` around it, heading along the tangent.
    pub centre: Option<[f64; 2]>,
    /// Polar angle (rad) of the start point around `centre`.
    pub start_angle: f64,
    /// Direction of travel.
    pub direction: Direction,
    /// Which heading each follower is asked to hold (the leader's, as in the paper, or
    /// its own path's tangent).
    pub formation_heading: FormationHeading,
}

/// The desired heading of a follower on the formation (`reference.formation_heading`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FormationHeading {
    /// The leader's heading psi_0(t) (the paper: eta_d = eta_0 + offset, the heading
    /// unchanged). On a turn, a follower offset sideways then moves along a circle of
    /// another radius while pointing along the leader's tangent: it crabs.
    #[default]
    Leader,
    /// The tangent of the follower's own desired path, atan2(y_d', x_d'), taken on the
    /// branch nearest the leader's heading (a departure from the paper, off by default).
    Tangent,
}

impl Default for ReferenceParams {
    fn default() -> Self {
        Self {
            radius: 12.0,
            speed: 1.0,
            start: [2.0, -8.0, -1.5],
            centre: None,
            start_angle: 0.0,
            direction: Direction::Ccw,
            formation_heading: FormationHeading::Leader,
        }
    }
}

/// The time-varying error bounds of eq 53, per error component [x, y, psi].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoundParams {
    /// Upper bound at t = 0 (beta-bar_0).
    pub hi0: [f64; 3],
    /// Upper bound as t -> infinity (beta-bar_inf).
    pub hi_inf: [f64; 3],
    /// Lower bound at t = 0 (negative, beta-underbar_0).
    pub lo0: [f64; 3],
    /// Lower bound as t -> infinity (negative).
    pub lo_inf: [f64; 3],
    /// Exponential rate k (1/s).
    pub rate: f64,
}

impl Default for BoundParams {
    fn default() -> Self {
        Self {
            hi0: [1.0; 3],
            hi_inf: [0.05; 3],
            lo0: [-1.0; 3],
            lo_inf: [-0.05; 3],
            rate: 2.0,
        }
    }
}

/// How the barrier-Lyapunov virtual control is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlfForm {
    /// Transformed error xi = z / beta(t) (eqs 55-56) with the beta-dot / beta term.
    Transformed,
    /// Eq 36 as printed: the gain multiplied by (beta^2 - z^2).
    Literal,
}

/// RBF network of eq 17 with the sigma-modification update of eq 45.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RbfParams {
    /// Centres along the surge-velocity input (m/s); the grid is the product of the three lists.
    pub centres_u: Vec<f64>,
    /// Centres along the sway-velocity input (m/s).
    pub centres_v: Vec<f64>,
    /// Centres along the yaw-rate input (rad/s).
    pub centres_r: Vec<f64>,
    /// Width c of exp(-||nu - mu||^2 / c).
    pub width: f64,
    /// Learning rate gamma of eq 45, per output axis.
    pub gamma: [f64; 3],
    /// Sigma-modification delta of eq 45.
    pub sigma: f64,
    /// Prior weight theta_0 per output axis (every node starts and leaks towards it).
    pub theta0: [f64; 3],
}

impl Default for RbfParams {
    fn default() -> Self {
        Self {
            centres_u: vec![-1.0, 0.0, 1.0],
            centres_v: vec![-0.5, 0.0, 0.5],
            centres_r: vec![-1.0, 0.0, 1.0],
            width: 1.0,
            gamma: [20.0, 20.0, 2.0],
            sigma: 0.01,
            theta0: [0.0; 3],
        }
    }
}

/// Controller gains (eqs 25, 36, 45, 46). Vectors are per axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
    /// c1 of eq 36, per world axis [x, y, psi] (1/s).
    pub c1: [f64; 3],
    /// c2 of eq 36 (finite-time term), per world axis.
    pub c2: [f64; 3],
    /// c3 of eq 46, per body axis [u, v, r].
    pub c3: [f64; 3],
    /// c4 of eq 46 (finite-time term), per body axis.
    pub c4: [f64; 3],
    /// Finite-time exponent alpha, 0.5 < alpha < 1.
    pub alpha: f64,
    /// DSC filter time constant alpha_i of eq 25 (s).
    pub filter_tau: f64,
    /// Form of the barrier virtual control.
    pub blf_form: BlfForm,
    /// Gain on the barrier coupling term J^T dV1/dz of eq 46.
    pub coupling_gain: f64,
    /// Add the nominal model's M P_F' + C(nu_hat) P_F + D(nu_hat) P_F to eq 46.
    pub model_feedforward: bool,
    /// Actuator limits |tau_j| <= tau_max[j] (N, N, N m).
    pub tau_max: [f64; 3],
    /// The RBF network.
    pub rbf: RbfParams,
    /// What happens while a command is saturated: anti-windup and a rate limit.
    pub saturation: SaturationParams,
}

/// Anti-windup of the adaptive law (eq 45) and the DSC filter (eq 25) on an axis whose
/// command was limited (`controller.saturation.anti_windup`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AntiWindup {
    /// The command is only clamped; the network and the filter integrate as if it were
    /// applied (the paper).
    #[default]
    Off,
    /// On an axis whose command was limited, the RBF weights and P_F hold for the step.
    Freeze,
    /// On such an axis, each holds only when its step would drive the command further
    /// into the limit (conditional integration): the weights when z2_j pushes f_hat_j
    /// that way, P_F_j when its change raises c3_j P_F_j that way.
    Conditional,
}

/// Saturation handling of the commands of eq 46 (`[controller.saturation]`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SaturationParams {
    /// Anti-windup while a command is limited (by `tau_max` or the rate limit).
    pub anti_windup: AntiWindup,
    /// Largest change of each command per second [u, v, r] (N/s, N/s, N m/s); 0 leaves
    /// that axis without a rate limit (the default: none).
    pub rate_limit: [f64; 3],
}

/// Recovery after a gap in a task's logical time (`[recovery]`): what the controller and
/// the disturbance observer do when the time since their previous input exceeds
/// `gap_steps` control steps (a stalled machine, a frozen process). The test uses only
/// the blocks' times, never a clock, so every executor takes the same decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryParams {
    /// Apply the policy (off by default: a gap is integrated over like any interval).
    pub enabled: bool,
    /// An interval longer than this many nominal steps (by more than half a step, so
    /// that the rounding of logical times never counts) is a gap.
    pub gap_steps: u32,
    /// The observer skips the gap: Phi is shifted by the velocity change over it, so the
    /// sliding variable Xi, and so the estimate, resumes from its value before the gap
    /// (instead of integrating eq 57 across an interval it did not observe).
    pub observer_reinit: bool,
    /// With `observer_reinit`: nominal steps of input time after a gap during which the
    /// observer holds its estimate (Phi follows the velocity estimate, Xi stays) while the HGO re-converges
    /// to the moved vessel (its time constant is about `hgo.m`), instead of reading the
    /// HGO's transient as a disturbance.
    pub observer_hold_cycles: u32,
    /// The controller restarts its DSC filter (P_F = P, as eq 25 at t = 0) and takes the
    /// RBF step of eq 45 over one nominal step instead of the gap.
    pub controller_restart: bool,
    /// Cycles after a gap during which the controller's commands are rate-limited to
    /// `ramp_rate` (0: none).
    pub ramp_cycles: u32,
    /// The rate limit of the ramp, per axis [u, v, r] (N/s, N/s, N m/s).
    pub ramp_rate: [f64; 3],
}

impl Default for RecoveryParams {
    fn default() -> Self {
        Self {
            enabled: false,
            gap_steps: 20,
            observer_reinit: true,
            observer_hold_cycles: 50,
            controller_restart: true,
            ramp_cycles: 0,
            ramp_rate: [20_000.0, 20_000.0, 5_000.0],
        }
    }
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self {
            c1: [2.0, 2.0, 2.0],
            c2: [0.5, 0.5, 0.5],
            c3: [260.0, 340.0, 28.0],
            c4: [10.0, 10.0, 1.0],
            alpha: 0.85,
            filter_tau: 0.005,
            blf_form: BlfForm::Transformed,
            coupling_gain: 1.0,
            model_feedforward: false,
            tau_max: [200.0, 200.0, 50.0],
            rbf: RbfParams::default(),
            saturation: SaturationParams::default(),
        }
    }
}

/// High-gain observer of eqs 20-22.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HgoParams {
    /// Small constant m of eq 20 (s); bandwidth about 1/m for m1 = 2.
    pub m: f64,
    /// Damping constant m1 of eq 20 (2 = critically damped).
    pub m1: f64,
    /// Saturation bound B of eq 21 on the world-frame velocity estimate, per axis.
    pub bound: [f64; 3],
    /// Standard deviation of position/heading measurement noise, per axis (0 = none).
    pub noise_std: [f64; 3],
    /// Seed of the deterministic noise generator.
    pub seed: u64,
}

impl Default for HgoParams {
    fn default() -> Self {
        Self {
            m: 0.01,
            m1: 2.0,
            bound: [3.0, 3.0, 3.0],
            noise_std: [0.0; 3],
            seed: 1,
        }
    }
}

/// Terminal sliding-mode disturbance observer of eqs 57-58 and 61. Vectors are per body axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverParams {
    /// K1 (linear gain).
    pub k1: [f64; 3],
    /// K2 (smoothed sign gain).
    pub k2: [f64; 3],
    /// K3 (terminal |Xi|^(p/q) gain of eq 61).
    pub k3: [f64; 3],
    /// Exponent numerator p (p < q, both odd in the paper's convention).
    pub p: f64,
    /// Exponent denominator q.
    pub q: f64,
    /// Smoothing width epsilon of Xi / (|Xi| + epsilon).
    pub epsilon: f64,
}

impl Default for ObserverParams {
    fn default() -> Self {
        Self {
            k1: [930.0, 1250.0, 100.0],
            k2: [5.0, 5.0, 1.0],
            k3: [20.0, 20.0, 2.0],
            p: 3.0,
            q: 5.0,
            epsilon: 0.05,
        }
    }
}

/// Tolerances that define the reported metrics (see docs/paper-interpretation.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricParams {
    /// An error component is settled once |z| stays at or below this band (m, rad).
    pub settle_band: f64,
    /// The HGO has converged once |nu_hat - nu| stays at or below this (m/s, rad/s).
    pub hgo_tolerance: f64,
    /// The DO has converged once |tau_d_hat - tau_d| stays at or below this (N, N m).
    pub do_tolerance: f64,
    /// Per-axis band of the DO error [u, v, r] (N, N, N m): f beta_inf c1 c3 with f = 0.2
    /// (docs/paper-interpretation.md 11a).
    pub do_band: [f64; 3],
    /// Per-axis band of the HGO error [u, v, r] (m/s, m/s, rad/s): f beta_inf c1.
    pub hgo_band: [f64; 3],
    /// Widens the DO band to this fraction of the disturbance bound of the axis (0: off).
    pub do_band_relative: f64,
    /// An observer has converged at t when in band over [t, t + dwell_s] (s).
    pub dwell_s: f64,
    /// A plant block published this much after its release (real time), or a gap in the
    /// plant's time this long, is a stall event (s; at least 1.5 steps are used).
    pub stall_s: f64,
}

impl Default for MetricParams {
    fn default() -> Self {
        Self {
            settle_band: 0.05,
            hgo_tolerance: 0.05,
            do_tolerance: 1.0,
            do_band: [5.2, 6.8, 0.56],
            hgo_band: [0.02, 0.02, 0.02],
            do_band_relative: 0.0,
            dwell_s: 0.05,
            stall_s: 0.02,
        }
    }
}

/// One vessel of the fleet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VesselSetup {
    /// Initial pose [x, y, psi]; initial velocity is zero.
    pub initial: [f64; 3],
    /// Formation offset [forward, left] in the leader's frame (m).
    pub offset: [f64; 2],
}
