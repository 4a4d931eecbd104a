//! Fixed-size, `#[repr(C)]` state blocks exchanged between Flotilla's processes over
//! iceoryx2 shared memory, their common [`Header`], and the service names.
//!
//! Every block carries [`LAYOUT_VERSION`] in its iceoryx2 type name, so processes built
//! from different layouts refuse to connect instead of misreading memory.
//! Blocks are plain data: no pointers, no heap, no tuples.

pub use iceoryx2::prelude::ZeroCopySend;

/// Version of the block layout; part of every iceoryx2 type name below.
pub const LAYOUT_VERSION: u32 = 1;

/// Largest fleet a block can describe; configurations with more vessels are refused.
pub const MAX_VESSELS: usize = 128;

pub use flotilla_runtime::block::{
    Header, Message, PlainData, StatusBlock, UsedPrefix, FLAG_NUMERIC_ERROR, FLAG_SAFE_OUTPUT,
    FLAG_STALE_INPUT, FLAG_VALID,
};

/// Header flag: the plant applies the fail-safe for this vessel (commands are stale).
pub const FLAG_FAILSAFE: u32 = 1 << 3;

/// True state of one vessel as published by the plant.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::PlantVessel::v1")]
pub struct PlantVessel {
    /// Pose eta = [x, y, psi] (psi unwrapped), eq 1.
    pub eta: [f64; 3],
    /// Body velocity nu = [u, v, r].
    pub nu: [f64; 3],
    /// Command the plant applied over the step that ended at this block's time.
    pub tau_applied: [f64; 3],
    /// True environmental disturbance at this block's time (for logs and metrics only).
    pub tau_d: [f64; 3],
}

flotilla_runtime::message!(ControllerStateBlock, ObserverStateBlock);

impl Message for PlantBlock {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn digest(&self, d: &mut flotilla_runtime::block::Digest) {
        d.header(&self.header);
        d.value(&self.n);
        let n = (self.n as usize).min(MAX_VESSELS);
        // PlantVessel is 12 f64s: no padding.
        d.slice(&self.vessel_flags[..n]);
        d.slice(&self.vessels[..n]);
    }
    fn used_prefix(&self) -> Option<UsedPrefix<Self>> {
        // Entries at and beyond `n` are zero (the plant writes only its vessels).
        let n = (self.n as usize).min(MAX_VESSELS);
        Some(UsedPrefix::of(
            core::mem::offset_of!(PlantBlock, vessels) + n * core::mem::size_of::<PlantVessel>(),
        ))
    }
}

impl Message for SensorBlock {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn digest(&self, d: &mut flotilla_runtime::block::Digest) {
        d.header(&self.header);
        d.value(&self.n);
        // SensorVessel is 6 f64s: no padding.
        d.slice(&self.vessels[..(self.n as usize).min(MAX_VESSELS)]);
    }
    fn used_prefix(&self) -> Option<UsedPrefix<Self>> {
        let n = (self.n as usize).min(MAX_VESSELS);
        Some(UsedPrefix::of(
            core::mem::offset_of!(SensorBlock, vessels) + n * core::mem::size_of::<SensorVessel>(),
        ))
    }
}

impl Message for CommandBlock {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn digest(&self, d: &mut flotilla_runtime::block::Digest) {
        d.header(&self.header);
        d.value(&self.vessel);
        // `tau` to `theta_norm`: six consecutive [f64; 3] fields (repr(C), no padding
        // between them, checked below), fed in place as one piece.
        const TAU: usize = core::mem::offset_of!(CommandBlock, tau);
        const _: () = assert!(core::mem::offset_of!(CommandBlock, theta_norm) == TAU + 5 * 24);
        // SAFETY: the 18 f64s from `tau` on lie inside `self` (the assertion above).
        let six: &[f64] = unsafe {
            core::slice::from_raw_parts((self as *const Self as *const u8).add(TAU).cast(), 18)
        };
        d.slice(six);
    }
}

impl Message for DisturbanceBlock {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn digest(&self, d: &mut flotilla_runtime::block::Digest) {
        d.header(&self.header);
        // The bytes of `(vessel as u64, tau_d_hat)`, fed word by word from the block.
        d.words([self.vessel as u64]);
        d.slice(&self.tau_d_hat);
    }
}

/// The plant's block: every vessel's true state at time `header.t`.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("flotilla::PlantBlock::v1")]
pub struct PlantBlock {
    /// Common header.
    pub header: Header,
    /// Number of valid entries in `vessels`.
    pub n: u32,
    /// Per-vessel flags (`FLAG_FAILSAFE` when the plant applies the fail-safe).
    pub vessel_flags: [u32; MAX_VESSELS],
    /// Per-vessel state; entries at and beyond `n` are zero.
    pub vessels: [PlantVessel; MAX_VESSELS],
}

/// What the sensor/HGO task publishes for one vessel.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::SensorVessel::v1")]
pub struct SensorVessel {
    /// Measured pose [x, y, psi] (psi unwrapped).
    pub eta: [f64; 3],
    /// High-gain observer's body-velocity estimate, eq 24.
    pub nu_hat: [f64; 3],
}

/// The sensor/HGO block: every vessel's measured pose and velocity estimate.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("flotilla::SensorBlock::v1")]
pub struct SensorBlock {
    /// Common header.
    pub header: Header,
    /// Number of valid entries in `vessels`.
    pub n: u32,
    /// Per-vessel measurement and estimate.
    pub vessels: [SensorVessel; MAX_VESSELS],
}

/// A controller's output for its vessel, with the quantities the logs need.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::CommandBlock::v1")]
pub struct CommandBlock {
    /// Common header.
    pub header: Header,
    /// Vessel index.
    pub vessel: u32,
    /// Commanded force and moment tau = [tau_u, tau_v, tau_r], eq 46.
    pub tau: [f64; 3],
    /// Desired pose eta_d (leader pose plus formation offset).
    pub eta_d: [f64; 3],
    /// Tracking error z_1 = eta - eta_d (heading wrapped to (-pi, pi]).
    pub z: [f64; 3],
    /// Lower bound of each error component, eq 53.
    pub lo: [f64; 3],
    /// Upper bound of each error component, eq 53.
    pub hi: [f64; 3],
    /// Frobenius norm of the RBF weights per output axis (Fig 11).
    pub theta_norm: [f64; 3],
}

/// A disturbance observer's output for its vessel.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::DisturbanceBlock::v1")]
pub struct DisturbanceBlock {
    /// Common header.
    pub header: Header,
    /// Vessel index.
    pub vessel: u32,
    /// Disturbance estimate tau_d_hat, eq 58 (with the K3 term of eq 61).
    pub tau_d_hat: [f64; 3],
}

impl Default for PlantBlock {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n: 0,
            vessel_flags: [0; MAX_VESSELS],
            vessels: [PlantVessel::default(); MAX_VESSELS],
        }
    }
}

impl Default for SensorBlock {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n: 0,
            vessels: [SensorVessel::default(); MAX_VESSELS],
        }
    }
}

/// Largest RBF network a controller state block can carry (8 centres per input).
pub const MAX_RBF_NODES: usize = 512;

/// A controller's internal state, published every cycle so that a restarted controller
/// resumes where the killed one stopped (DSC filter, RBF weights, last safe command).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("flotilla::ControllerStateBlock::v1")]
pub struct ControllerStateBlock {
    /// Common header (`seq` continues the controller's command sequence).
    pub header: Header,
    /// Vessel index.
    pub vessel: u32,
    /// 1 once the controller has stepped.
    pub started: u32,
    /// Filtered virtual control P_F (eq 25).
    pub pf: [f64; 3],
    /// Last finite command.
    pub last_tau: [f64; 3],
    /// Time of the last input (s); NaN before the first.
    pub last_t: f64,
    /// Number of valid rows in `weights`.
    pub nodes: u32,
    /// RBF weights theta_hat, one row per node.
    pub weights: [[f64; 3]; MAX_RBF_NODES],
}

impl Default for ControllerStateBlock {
    fn default() -> Self {
        Self {
            header: Header::default(),
            vessel: 0,
            started: 0,
            pf: [0.0; 3],
            last_tau: [0.0; 3],
            last_t: f64::NAN,
            nodes: 0,
            weights: [[0.0; 3]; MAX_RBF_NODES],
        }
    }
}

/// A disturbance observer's internal state, published every cycle for resumption.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::ObserverStateBlock::v1")]
pub struct ObserverStateBlock {
    /// Common header (`seq` continues the observer's sequence).
    pub header: Header,
    /// Vessel index.
    pub vessel: u32,
    /// 1 once the observer has stepped.
    pub started: u32,
    /// Phi of eq 57.
    pub phi: [f64; 3],
    /// Velocity estimate of the last step.
    pub prev_nu: [f64; 3],
    /// Estimate of the last step.
    pub prev_est: [f64; 3],
    /// Time of the last input (s); NaN before the first.
    pub last_t: f64,
}

// SAFETY: both are repr(C) structs of u32, u64, f64 and arrays of them.
unsafe impl PlainData for ControllerStateBlock {}
// SAFETY: integers, floats and arrays of them (the header included), `#[repr(C)]`.
unsafe impl PlainData for PlantBlock {}
// SAFETY: as PlantBlock.
unsafe impl PlainData for SensorBlock {}
// SAFETY: as above.
unsafe impl PlainData for ObserverStateBlock {}

mod shape;
pub use shape::{LeaderBlock, UplinkBlock, VesselSensorBlock, VesselStateBlock};

/// Service names of the process graph, relative to the run's prefix.
pub mod service {
    /// The plant's state block.
    pub const PLANT: &str = "plant";
    /// The sensor/HGO block.
    pub const SENSOR: &str = "sensor";

    /// The command block of vessel `i`.
    pub fn command(i: usize) -> String {
        format!("command/{i}")
    }

    /// The state block of the task named `task` (controllers and observers).
    pub fn state(task: &str) -> String {
        format!("state/{task}")
    }

    /// The status block of the task named `task`.
    pub fn status(task: &str) -> String {
        format!("status/{task}")
    }

    /// The wake event of the task named `task` (lockstep executor).
    pub fn wake(task: &str) -> String {
        format!("wake/{task}")
    }

    /// The disturbance-estimate block of vessel `i`.
    pub fn disturbance(i: usize) -> String {
        format!("disturbance/{i}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_carry_the_layout_version() {
        // SAFETY: type_name only returns a static string.
        let names = unsafe {
            [
                <PlantBlock as ZeroCopySend>::type_name(),
                <SensorBlock as ZeroCopySend>::type_name(),
                <CommandBlock as ZeroCopySend>::type_name(),
                <DisturbanceBlock as ZeroCopySend>::type_name(),
                <StatusBlock as ZeroCopySend>::type_name(),
            ]
        };
        for n in names {
            assert!(n.ends_with(&format!("::v{LAYOUT_VERSION}")), "{n}");
        }
    }

    #[test]
    fn state_blocks_round_trip_through_a_state_blob_and_refuse_other_types() {
        let mut b = ObserverStateBlock {
            vessel: 3,
            started: 1,
            phi: [1.0, -2.0, 0.5],
            ..Default::default()
        };
        b.header.seq = 42;
        let mut blob = flotilla_runtime::block::StateBlob::default();
        assert!(blob.put(&b));
        assert_eq!(blob.get::<ObserverStateBlock>(), Some(b));
        assert!(blob.get::<ControllerStateBlock>().is_none(), "another type");
        assert!(
            blob.put(&ControllerStateBlock::default()),
            "the largest state fits"
        );
    }

    #[test]
    fn a_fleet_blocks_used_prefix_holds_its_vessels_and_nothing_else_is_set() {
        let mut p = PlantBlock {
            n: 5,
            ..Default::default()
        };
        p.header.seq = 9;
        for i in 0..5 {
            p.vessel_flags[i] = FLAG_FAILSAFE;
            p.vessels[i].eta = [i as f64 + 1.0, 2.0, 3.0];
            p.vessels[i].tau_applied = [-1.0; 3];
        }
        // A copy of only the prefix into a zeroed block (what a fresh shared-memory
        // sample holds) gives the same block.
        let used = p.used_prefix().unwrap().len();
        assert_eq!(used, 568 + 5 * 96);
        let mut q = PlantBlock::default();
        // SAFETY: `used` is within both blocks, and a byte copy of plain data.
        unsafe {
            core::ptr::copy_nonoverlapping(
                &p as *const PlantBlock as *const u8,
                &mut q as *mut PlantBlock as *mut u8,
                used,
            )
        };
        assert_eq!((q.header, q.n), (p.header, p.n));
        assert_eq!(q.vessel_flags, p.vessel_flags);
        assert_eq!(q.vessels, p.vessels);
        let mut s = SensorBlock {
            n: 128,
            ..Default::default()
        };
        s.vessels[127].eta = [1.0; 3];
        assert_eq!(
            s.used_prefix().unwrap().len(),
            core::mem::size_of::<SensorBlock>(),
            "a full fleet uses the whole block"
        );
        s.n = u32::MAX;
        assert_eq!(
            s.used_prefix().unwrap().len(),
            core::mem::size_of::<SensorBlock>()
        );
    }

    #[test]
    fn blocks_have_fixed_sizes() {
        assert_eq!(core::mem::size_of::<Header>(), 48);
        assert_eq!(core::mem::size_of::<PlantVessel>(), 96);
        assert_eq!(core::mem::size_of::<CommandBlock>(), 48 + 8 + 18 * 8);
    }
}
