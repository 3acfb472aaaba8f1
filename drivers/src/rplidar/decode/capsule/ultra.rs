//! Ultra capsules (0x84, docs/design.md §3.3): 32 cabins of a variable-bit-scale major
//! and two predicted distances, 96 samples, with the optical angle
//! compensation.

use super::super::wrap_q6;
use super::{Cached, CapsuleDecoder, Event, Node, CAPSULE_QUALITY, FULL_Q16};

/// Decodes a 12-bit variable-bit-scale major into (mm, scale level) (docs/design.md §3.3).
pub fn varbitscale_decode(s: u32) -> (u32, u32) {
    const TABLE: [(u32, u32, u32); 5] = [
        (3328, 16384, 4),
        (1792, 4096, 3),
        (1280, 2048, 2),
        (512, 512, 1),
        (0, 0, 0),
    ];
    for (thr, base, lvl) in TABLE {
        if s >= thr {
            return (base + ((s - thr) << lvl), lvl);
        }
    }
    (s, 0)
}

/// The SDK's optical angle compensation for ultra capsules, in q16 degrees,
/// for a distance in mm (docs/design.md §3.3 comp(d)).
pub fn ultra_compensation_q16(dist_mm: u32) -> i64 {
    let d_q2 = dist_mm as i64 * 4;
    let c: i64 = if d_q2 < 200 {
        8578
    } else {
        let k2 = 98361 / d_q2;
        9150 - 64 * k2 - (k2 * k2 * k2) / 98304
    };
    // The SDK's own (truncated) pi, kept for bit-exact angles.
    #[allow(clippy::approx_constant)]
    const SDK_PI: f64 = 3.14159265;
    (c as f64 * 180.0 / SDK_PI) as i64
}

/// Sign-extends a 10-bit field.
fn sext10(v: u32) -> i32 {
    ((v << 22) as i32) >> 22
}

impl CapsuleDecoder {
    pub(super) fn emit_ultra(
        &mut self,
        cur: &Cached,
        next: &[u8],
        next_q6: u16,
        out: &mut Vec<Event>,
    ) {
        let cur_q8 = (cur.start_q6 as i64) << 2;
        let next_q8 = (next_q6 as i64) << 2;
        let delta_q8 = (next_q8 - cur_q8).rem_euclid(360 << 8);
        let inc_q16 = (delta_q8 << 3) / 3;
        let mut raw_q16 = cur_q8 << 8;
        let end_q16 = (cur_q8 + delta_q8) << 8;
        let mut gap_sync = self.gap_crossing(raw_q16);
        let mut k = 0;
        let b = &cur.bytes;
        let cabin = |bytes: &[u8], j: usize| -> u32 {
            let o = 4 + 4 * j;
            u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]])
        };
        for j in 0..32 {
            let c = cabin(b, j);
            let next_major = if j == 31 {
                cabin(next, 0)
            } else {
                cabin(b, j + 1)
            } & 0xFFF;
            let (mj, lj) = varbitscale_decode(c & 0xFFF);
            let (mn, ln) = varbitscale_decode(next_major);
            let (base1, lvl1) = if mj == 0 && mn != 0 {
                (mn, ln)
            } else {
                (mj, lj)
            };
            let (base2, lvl2) = (mn, ln);
            let p1 = sext10((c >> 12) & 0x3FF);
            let p2 = sext10((c >> 22) & 0x3FF);
            let predict = |p: i32, base: u32, lvl: u32| -> u32 {
                if p == 511 || p == -512 {
                    return 0;
                }
                let v = (p as i64) * (1i64 << lvl) + base as i64;
                // A negative prediction is not a distance: treat it as no return.
                if v < 0 {
                    0
                } else {
                    v as u32
                }
            };
            let dists = [mj, predict(p1, base1, lvl1), predict(p2, base2, lvl2)];
            for d in dists {
                let next = if k == 95 { end_q16 } else { raw_q16 + inc_q16 };
                let sync = Self::crosses(raw_q16, next) || std::mem::take(&mut gap_sync);
                k += 1;
                let angle_q6 = (raw_q16 - ultra_compensation_q16(d)) >> 10;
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
        }
        self.last_end_q16 = Some(end_q16.rem_euclid(FULL_Q16));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_extension() {
        assert_eq!(sext10(0x1FF), 511);
        assert_eq!(sext10(0x200), -512);
        assert_eq!(sext10(0x3FD), -3);
    }

    #[test]
    fn ultra_compensation_table() {
        let deg = |mm| ultra_compensation_q16(mm) as f64 / 65536.0;
        assert!((deg(0) - 7.5).abs() < 0.01);
        assert!((deg(200) - 1.16).abs() < 0.01);
        assert!((deg(500) - 5.26).abs() < 0.01);
        assert!((deg(1000) - 6.66).abs() < 0.01);
        assert!((deg(2000) - 7.33).abs() < 0.01);
        assert!((deg(5000) - 7.78).abs() < 0.01);
        assert!((deg(10000) - 7.89).abs() < 0.01);
        assert!((deg(25000) - 8.00).abs() < 0.01);
    }
}
