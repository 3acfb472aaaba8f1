//! The device side of the measurement formats: the encoders that are the
//! inverse of the driver's decoders (`layoutd_drivers::rplidar::decode`),
//! with the same fixed-point conventions, so that the angle a sample is
//! measured at is exactly the angle the driver computes for it.

use layoutd_drivers::rplidar::decode::capsule_checksum;

/// Encodes a standard node (docs/design.md §3.3). `quality6` is the 6-bit quality.
pub fn encode_standard_node(angle_q6: u16, dist_q2: u16, quality6: u8, sync: bool) -> [u8; 5] {
    let s = sync as u8;
    let b0 = ((quality6 & 0x3F) << 2) | ((1 - s) << 1) | s;
    let a = ((angle_q6 & 0x7FFF) << 1) | 1;
    let a = a.to_le_bytes();
    let d = dist_q2.to_le_bytes();
    [b0, a[0], a[1], d[0], d[1]]
}

/// Writes the sync nibbles and checksum into bytes 0-1 of a capsule whose
/// bytes 2.. are filled in.
pub fn seal_capsule(capsule: &mut [u8]) {
    let cs = capsule_checksum(capsule);
    capsule[0] = 0xA0 | (cs & 0x0F);
    capsule[1] = 0x50 | (cs >> 4);
}

/// Encodes a distance (mm) to the nearest 12-bit variable-bit-scale major
/// code and its level (docs/design.md §3.3). Distances beyond 28656 mm saturate.
pub fn varbitscale_encode(mm: u32) -> (u32, u32) {
    const TABLE: [(u32, u32, u32); 5] = [
        (3328, 16384, 4),
        (1792, 4096, 3),
        (1280, 2048, 2),
        (512, 512, 1),
        (0, 0, 0),
    ];
    for (thr, base, lvl) in TABLE {
        if mm >= base {
            let step = 1u32 << lvl;
            let code = thr + (mm - base + step / 2) / step;
            let max = if thr == 3328 {
                4095
            } else {
                next_threshold(thr) - 1
            };
            return (code.min(max), lvl);
        }
    }
    (mm, 0)
}

fn next_threshold(thr: u32) -> u32 {
    match thr {
        0 => 512,
        512 => 1280,
        1280 => 1792,
        1792 => 3328,
        _ => 4096,
    }
}
