//! Dense capsules (0x85, docs/design.md §3.3): 40 raw distances at interpolated angles,
//! the revolution start on the rising edge of the crossing test.

use super::super::wrap_q6;
use super::{Cached, CapsuleDecoder, Event, Node, CAPSULE_QUALITY, FULL_Q16};

impl CapsuleDecoder {
    pub(super) fn emit_dense(&mut self, cur: &Cached, next_q6: u16, out: &mut Vec<Event>) {
        let cur_q8 = (cur.start_q6 as i64) << 2;
        let next_q8 = (next_q6 as i64) << 2;
        let delta_q8 = (next_q8 - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = (delta_q8 << 8) / 40;
        let mut raw_q16 = cur_q8 << 8;
        let end_q16 = (cur_q8 + delta_q8) << 8;
        if self.gap_crossing(raw_q16) {
            // The rising edge fell into the gap: the first sample starts the revolution.
            self.dense_prev_candidate = false;
            self.dense_force_sync = true;
        }
        let b = &cur.bytes;
        for k in 0..40 {
            let o = 4 + 2 * k;
            let d = u16::from_le_bytes([b[o], b[o + 1]]) as u32;
            let candidate = (raw_q16 + inc_q16).rem_euclid(FULL_Q16) < 2 * inc_q16;
            let sync = (candidate && !self.dense_prev_candidate)
                || std::mem::take(&mut self.dense_force_sync);
            self.dense_prev_candidate = candidate;
            let angle_q6 = raw_q16 >> 10;
            raw_q16 += inc_q16;
            let dist_q2 = d << 2;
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
        self.last_end_q16 = Some(end_q16.rem_euclid(FULL_Q16));
    }
}
