//! The blocks of the fleet's deployment shape (issue 18, `[deployment] shape = "vessels"`):
//! the leader's broadcast, and the per-vessel state, measurement and uplink blocks that
//! link the sea host to each vessel's host instead of the 128-vessel fleet blocks.
//!
//! Every field is a `u32` pair, a `u64` or an `f64`: no implicit padding, so the default
//! digest (the block's bytes without its clock stamps) is a function of its values.

use crate::{
    CommandBlock, DisturbanceBlock, Header, Message, PlainData, PlantVessel, SensorVessel,
    ZeroCopySend,
};

/// The leader's state eta_0 with its first two time derivatives at the block's time
/// `header.t`, as the leader's task broadcasts it (the reference of eqs 20-25).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::LeaderBlock::v1")]
pub struct LeaderBlock {
    /// Common header (`t`: the time eta_0 is of).
    pub header: Header,
    /// eta_0 = [x, y, psi] (psi unwrapped).
    pub eta: [f64; 3],
    /// d eta_0 / dt.
    pub deta: [f64; 3],
    /// d^2 eta_0 / dt^2.
    pub ddeta: [f64; 3],
}

/// One vessel's true state, as the sea host's port task of that vessel takes it from the
/// plant's fleet block.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::VesselStateBlock::v1")]
pub struct VesselStateBlock {
    /// Common header (`t`, `step`: the plant block's).
    pub header: Header,
    /// Vessel index.
    pub vessel: u32,
    /// The plant's per-vessel flags (`FLAG_FAILSAFE`).
    pub vessel_flags: u32,
    /// The vessel's state: pose, velocity, applied command, true disturbance.
    pub state: PlantVessel,
}

/// One vessel's measured pose and HGO velocity estimate (eq 24), from its own sensor.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::VesselSensorBlock::v1")]
pub struct VesselSensorBlock {
    /// Common header.
    pub header: Header,
    /// Vessel index.
    pub vessel: u32,
    /// Unused (keeps the layout free of padding).
    pub reserved: u32,
    /// Measurement and estimate.
    pub state: SensorVessel,
}

/// What a vessel's host sends back to the sea host for the recorder: its measurement,
/// its disturbance estimate and its command of one step, as they arrived at the sea.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::UplinkBlock::v1")]
pub struct UplinkBlock {
    /// Common header.
    pub header: Header,
    /// The vessel's sensor block.
    pub sensor: VesselSensorBlock,
    /// Its disturbance observer's block.
    pub dist: DisturbanceBlock,
    /// Its controller's block.
    pub command: CommandBlock,
}

flotilla_runtime::message!(LeaderBlock, VesselStateBlock, VesselSensorBlock);

impl Message for UplinkBlock {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn digest(&self, d: &mut flotilla_runtime::block::Digest) {
        // The nested blocks hold padding (a u32 before their f64s): by value, never bytes.
        d.header(&self.header);
        self.sensor.digest(d);
        self.dist.digest(d);
        self.command.digest(d);
    }
}

// SAFETY: repr(C) structs of u32 pairs, u64 and f64 and arrays of them, no padding.
unsafe impl PlainData for LeaderBlock {}
// SAFETY: as above.
unsafe impl PlainData for VesselStateBlock {}
// SAFETY: as above.
unsafe impl PlainData for VesselSensorBlock {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shape_blocks_have_no_padding_and_carry_the_layout_version() {
        use core::mem::size_of;
        assert_eq!(size_of::<LeaderBlock>(), 48 + 9 * 8);
        assert_eq!(
            size_of::<VesselStateBlock>(),
            48 + 8 + size_of::<PlantVessel>()
        );
        assert_eq!(
            size_of::<VesselSensorBlock>(),
            48 + 8 + size_of::<SensorVessel>()
        );
        // SAFETY: type_name only returns a static string.
        let names = unsafe {
            [
                <LeaderBlock as ZeroCopySend>::type_name(),
                <VesselStateBlock as ZeroCopySend>::type_name(),
                <VesselSensorBlock as ZeroCopySend>::type_name(),
                <UplinkBlock as ZeroCopySend>::type_name(),
            ]
        };
        for n in names {
            assert!(n.ends_with(&format!("::v{}", crate::LAYOUT_VERSION)), "{n}");
        }
    }

    #[test]
    fn an_uplinks_digest_ignores_padding_and_clock_stamps() {
        let mut a = UplinkBlock::default();
        a.command.tau = [1.0, 2.0, 3.0];
        a.dist.tau_d_hat = [0.5; 3];
        let mut b = a;
        b.command.header.publish_ns = 99;
        let digest = |u: &UplinkBlock| {
            let mut d = flotilla_runtime::block::Digest::new();
            u.digest(&mut d);
            d.finish()
        };
        assert_eq!(digest(&a), digest(&b));
        b.command.tau[2] = 4.0;
        assert_ne!(digest(&a), digest(&b));
    }
}
