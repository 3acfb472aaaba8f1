//! Incremental measurement decoders, fed bytes in arbitrary chunks: standard
//! nodes (0x81), legacy express capsules (0x82), ultra capsules (0x84, with the
//! optical angle compensation) and dense capsules (0x85) (docs/design.md §3.3),
//! each in its own module ([`standard`], [`capsule`] with one file per capsule
//! format). Revolution assembly (§3.4) is in `super::revolution`; the
//! device-side encoders live with the emulator, in the
//! `layoutd-rplidar-emulator` crate.
//!
//! The fixed-point arithmetic follows the Slamtec SDK bit for bit so that the
//! doc's golden vectors reproduce exactly. Beyond the SDK, the decoders:
//! - keep the bytes of a capsule that fails its checksum and resume the search
//!   for the next sync *inside* them (the SDK skips the whole block, so a false
//!   sync can swallow a real capsule);
//! - decode a capsule only against its immediate successor: a pair across a
//!   gap (skipped bytes, a failed capsule, or start angles that are not one
//!   capsule's angular step apart at the measured rotation speed) is
//!   discarded and counted, never interpolated;
//! - lock onto standard nodes only after several consecutive plausible nodes,
//!   since their framing bits alone pass a random window one time in four.
//!
//! Angles stay in the device's clockwise q6 degrees here (`angle_q6`, in
//! [0, 360*64)); [`Node::angle_ccw_rad`] gives the REP 103 angle the scan
//! messages carry.

pub mod capsule;
pub mod standard;

pub use capsule::{
    capsule_checksum, capsule_start, ultra_compensation_q16, varbitscale_decode, CapsuleDecoder,
    CapsuleKind,
};
pub use standard::{parse_standard_node, StandardDecoder};

use super::protocol::ans;

/// One revolution in q6 degrees.
pub const FULL_Q6: i64 = 360 * 64;
/// The quality the SDK synthesises for capsule formats (`0x2F << 2`).
pub const CAPSULE_QUALITY: u8 = 0x2F << 2;
/// Nodes kept per revolution at most (the SDK's cap).
pub const MAX_REVOLUTION_NODES: usize = 8192;

/// One decoded measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Node {
    /// Clockwise angle in q6 degrees (1/64 deg), in [0, 23040).
    pub angle_q6: u16,
    /// Distance in q2 millimetres (1/4 mm); 0 = no return.
    pub dist_q2: u32,
    /// Quality, 0-255 (capsule formats: 188 for a return, 0 otherwise).
    pub quality: u8,
    /// First node of a new revolution.
    pub sync: bool,
}

impl Node {
    /// Clockwise angle, degrees.
    pub fn angle_cw_deg(&self) -> f64 {
        self.angle_q6 as f64 / 64.0
    }

    /// Counter-clockwise angle seen from above (REP 103), radians in [0, 2pi):
    /// angle_ccw = (2pi - angle_cw) mod 2pi.
    pub fn angle_ccw_rad(&self) -> f32 {
        cw_q6_to_ccw_rad(self.angle_q6)
    }

    /// Range, metres (0 = no return).
    pub fn range_m(&self) -> f32 {
        (self.dist_q2 as f64 / 4000.0) as f32
    }

    /// Distance, millimetres.
    pub fn dist_mm(&self) -> f64 {
        self.dist_q2 as f64 / 4.0
    }
}

/// Converts a clockwise q6-degree angle to a counter-clockwise angle in
/// radians, in [0, 2pi) also after rounding to f32.
pub fn cw_q6_to_ccw_rad(angle_q6: u16) -> f32 {
    let q = (angle_q6 as i64).rem_euclid(FULL_Q6);
    let ccw_q6 = (FULL_Q6 - q) % FULL_Q6;
    let r = (ccw_q6 as f64 * (std::f64::consts::TAU / FULL_Q6 as f64)) as f32;
    // The largest ccw_q6 is 23039 (2pi - 0.00027 rad), far from rounding up to 2pi in f32.
    if r >= std::f32::consts::TAU {
        0.0
    } else {
        r
    }
}

/// What a decoder produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A measurement.
    Node(Node),
    /// Samples were lost here (approximate count); the revolution continues
    /// with a hole, never with invented samples.
    Gap {
        /// Estimated samples lost.
        lost: u32,
    },
    /// The device restarted its angle chain (capsule S bit): throw the partial
    /// revolution away.
    Restart,
}

/// Counters a decoder keeps (exposed for diagnostics and in scan headers).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Bytes fed.
    pub bytes: u64,
    /// Bytes skipped while (re)synchronising.
    pub skipped_bytes: u64,
    /// Packets whose framing matched but whose checksum failed.
    pub checksum_failures: u64,
    /// Valid packets.
    pub packets: u64,
    /// Valid packets dropped because their neighbour was lost or implausible.
    pub dropped_packets: u64,
    /// Packets rejected as implausible (angle step, out-of-range angle).
    pub implausible: u64,
    /// Restart (S) flags seen.
    pub restarts: u64,
    /// Nodes emitted.
    pub nodes: u64,
    /// Capsule pairs discarded because their start angles are not one
    /// capsule's angular step apart (a capsule between them was lost, or one
    /// of them is not the device's): the earlier capsule is never decoded
    /// against a capsule that is not its immediate successor.
    pub continuity_breaks: u64,
    /// Capsules the device sent that never arrived whole, counted from the
    /// start-angle steps (k steps between two received capsules = k - 1 lost).
    pub vanished_packets: u64,
    /// Times the angular-step reference was re-acquired (it had locked onto a
    /// multiple of the true step, or the motor speed changed).
    pub relocks: u64,
}

/// Where a received packet sits on the device's sample clock: the index of its
/// first sample (counted as the events count them: every node and every lost
/// sample of a [`Event::Gap`] advances it by one) and an epoch that changes
/// whenever the count may have slipped against the device (start, restart
/// flag, a loss too long to count from the angles). The session's timestamp
/// filter fits arrival times against these indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketMark {
    /// Sample index of the packet's first sample.
    pub first_sample: u64,
    /// Changes when the index lost its relation to the device's clock.
    pub epoch: u32,
}

/// An incremental decoder for one measurement format.
pub trait Decoder: Send {
    /// The answer type this decoder handles (`ans::*`).
    fn answer_type(&self) -> u8;
    /// Bytes per packet.
    fn packet_len(&self) -> usize;
    /// Samples per packet.
    fn samples_per_packet(&self) -> usize;
    /// Feeds bytes (any chunking) and appends the resulting events.
    fn push(&mut self, data: &[u8], out: &mut Vec<Event>);
    /// Counters so far.
    fn stats(&self) -> DecodeStats;
    /// Forgets all state (after a new scan command); keeps the counters.
    fn reset(&mut self);
    /// Moves the marks of the packets received since the last call to `out`
    /// (in arrival order).
    fn take_marks(&mut self, out: &mut Vec<PacketMark>);
}

/// The decoder for a descriptor's answer type, or `None` if unsupported.
/// `us_per_sample` feeds the dense format's discontinuity guard (0 disables it).
pub fn decoder_for(answer_type: u8, us_per_sample: f64) -> Option<Box<dyn Decoder>> {
    match answer_type {
        ans::MEASUREMENT => Some(Box::new(StandardDecoder::new())),
        ans::CAPSULED => Some(Box::new(CapsuleDecoder::new(
            CapsuleKind::Express,
            us_per_sample,
        ))),
        ans::CAPSULED_ULTRA => Some(Box::new(CapsuleDecoder::new(
            CapsuleKind::Ultra,
            us_per_sample,
        ))),
        ans::DENSE_CAPSULED => Some(Box::new(CapsuleDecoder::new(
            CapsuleKind::Dense,
            us_per_sample,
        ))),
        _ => None,
    }
}

pub(crate) fn wrap_q6(a: i64) -> u16 {
    a.rem_euclid(FULL_Q6) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ccw_conversion() {
        assert_eq!(cw_q6_to_ccw_rad(0), 0.0);
        let a = cw_q6_to_ccw_rad(90 * 64);
        assert!((a - 3.0 * std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        let a = cw_q6_to_ccw_rad(1);
        assert!(a < std::f32::consts::TAU && a > std::f32::consts::TAU - 0.001);
    }
}
