//! Deterministic randomness: every random stream is seeded from the scenario
//! seed, the time it belongs to and a stream tag, so `scan_at(t)` and
//! `frame_at(t)` give the same bytes whatever was asked before.

use rand::Rng;

/// SplitMix64 finaliser: a fast, well-mixed 64-bit hash.
#[inline]
pub(crate) fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Seed of the stream `tag` at time `t_ns` of a scenario seeded `seed`.
pub(crate) fn mix_seed(seed: u64, t_ns: u64, tag: u64) -> u64 {
    splitmix64(splitmix64(seed ^ tag.rotate_left(32)) ^ t_ns)
}

/// A standard normal sample (Box-Muller).
pub(crate) fn gaussian<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
