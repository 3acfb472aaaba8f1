//! Legacy express capsules (0x82, docs/design.md §3.3): 32 samples, each with a
//! 6-bit d-theta subtracted from the interpolated angle (unsigned: the SDK's rule).

use super::super::wrap_q6;
use super::{Cached, CapsuleDecoder, Event, Node, CAPSULE_QUALITY, FULL_Q16};

impl CapsuleDecoder {
    pub(super) fn emit_express(&mut self, cur: &Cached, next_q6: u16, out: &mut Vec<Event>) {
        let cur_q8 = (cur.start_q6 as i64) << 2;
        let next_q8 = (next_q6 as i64) << 2;
        let delta_q8 = (next_q8 - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = delta_q8 << 3;
        let mut raw_q16 = cur_q8 << 8;
        let end_q16 = (cur_q8 + delta_q8) << 8;
        let mut gap_sync = self.gap_crossing(raw_q16);
        let b = &cur.bytes;
        let mut k = 0;
        for cabin in 0..16 {
            let o = 4 + cabin * 5;
            let w1 = u16::from_le_bytes([b[o], b[o + 1]]) as u32;
            let w2 = u16::from_le_bytes([b[o + 2], b[o + 3]]) as u32;
            let nib = b[o + 4] as u32;
            let samples = [
                (w1 & 0xFFFC, ((w1 & 3) << 4) | (nib & 0x0F)),
                (w2 & 0xFFFC, ((w2 & 3) << 4) | (nib >> 4)),
            ];
            for (dist_q2, dtheta_q3) in samples {
                let next = if k == 31 { end_q16 } else { raw_q16 + inc_q16 };
                let sync = Self::crosses(raw_q16, next) || std::mem::take(&mut gap_sync);
                k += 1;
                let angle_q6 = (raw_q16 - ((dtheta_q3 as i64) << 13)) >> 10;
                raw_q16 += inc_q16;
                self.emit(
                    Node {
                        angle_q6: wrap_q6(angle_q6),
                        dist_q2,
                        quality: if dist_q2 != 0 { CAPSULE_QUALITY } else { 0 },
                        sync,
                    },
                    out,
                );
            }
        }
        self.last_end_q16 = Some(end_q16.rem_euclid(FULL_Q16));
    }
}
