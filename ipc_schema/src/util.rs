//! Small helpers every process needs with the messages: the CLOCK_MONOTONIC
//! stamp the headers carry, and the payload checksum `layoutctl echo` prints.

/// CLOCK_MONOTONIC now, in ns (the clock of every `*_ns` stamp in the schema).
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) cannot fail");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_REALTIME - CLOCK_MONOTONIC now, in ns: the `mono_to_unix_ns` of
/// the pose and status messages (`unix_ns = stamp_ns + offset`). The
/// realtime clock is read between two monotonic readings and compared with
/// their midpoint, so the offset is good to half the (sub-microsecond)
/// interval; it changes when the system clock is stepped or slewed, which
/// is why it is measured at every publish.
pub fn mono_to_unix_ns() -> i64 {
    let read = |clock| {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; both clocks exist on Linux.
        let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
        debug_assert_eq!(rc, 0, "clock_gettime cannot fail");
        i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
    };
    let m1 = read(libc::CLOCK_MONOTONIC);
    let r = read(libc::CLOCK_REALTIME);
    let m2 = read(libc::CLOCK_MONOTONIC);
    (r - (m1 + m2) / 2) as i64
}

/// 64-bit FNV-1a of `bytes`: the pixel checksum printed for frames and labels
/// (cheap, dependency-free and easy to recompute in C or Python).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h = OFFSET;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(PRIME);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_reference_vectors() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn mono_to_unix_matches_the_system_time() {
        let off = mono_to_unix_ns();
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i64)
            .unwrap_or(0);
        let est = monotonic_now_ns() as i64 + off;
        // Both read the realtime clock; 50 ms covers any scheduling delay.
        assert!((est - unix).abs() < 50_000_000, "{est} vs {unix}");
    }

    #[test]
    fn monotonic_advances() {
        let a = monotonic_now_ns();
        let b = monotonic_now_ns();
        assert!(b >= a && a > 0);
    }
}
