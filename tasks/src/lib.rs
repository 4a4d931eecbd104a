//! The paper's algorithms as pure, deterministic code: the vessel model and plant, the
//! environmental disturbances, the leader's reference, the high-gain observer, the
//! controller (DSC, barrier Lyapunov function, finite-time terms, RBF network), the
//! terminal sliding-mode disturbance observer, and the control metrics.
//!
//! Nothing here knows about processes, clocks or I/O; nothing allocates per step.
//! Equation numbers refer to `formation-control-paper.txt`.

pub mod controller;
pub mod convergence;
pub mod disturbance;
pub mod hgo;
pub mod math;
pub mod metrics;
pub mod params;
pub mod plant;
pub mod rbf;
pub mod recovery;
pub mod reference;
pub mod roles;
pub mod sea;
pub mod shape;
pub mod truth;
pub mod tsmdo;
pub mod vessel;

pub use nalgebra::Vector3;

/// Shorthand for a 3-vector of f64 (pose, velocity, force).
pub type V3 = Vector3<f64>;
