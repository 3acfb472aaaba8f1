//! Procedural surface textures, baked once per world into mipmapped tiles.
//!
//! A texture covers a periodic patch of `period_s x period_t` metres (a whole
//! number of tiles or bricks, so it repeats seamlessly) with 1024 x 1024
//! texels of about 2 mm. The camera samples it bilinearly at the mip level
//! that matches the pixel's footprint on the surface, which is what keeps far
//! floor tiles from aliasing (anti-aliasing inside surfaces; surface edges are
//! supersampled by the camera).

use crate::scenario::{MaterialKind, MaterialSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const LOG2_SIZE: u32 = 10;
const SIZE: usize = 1 << LOG2_SIZE;

/// A baked, mipmapped, periodic gray texture (albedo 0..1 stored as u8:
/// half the cache footprint of u16, and the sensor noise dithers the steps).
#[derive(Debug, Clone)]
pub struct Texture {
    /// All mip levels back to back, level 0 first.
    data: Vec<u8>,
    /// Start of each level in `data`.
    offsets: [usize; LOG2_SIZE as usize + 1],
    inv_texel_s: f64,
    inv_texel_t: f64,
    inv_texel: f64,
}

/// Tileable value noise on an `n x n` lattice over the unit square.
struct ValueNoise {
    n: usize,
    v: Vec<f32>,
}

impl ValueNoise {
    fn new(n: usize, rng: &mut ChaCha8Rng) -> Self {
        Self {
            n,
            v: (0..n * n).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
        }
    }

    /// Smooth noise at (x, y) in [0, 1)^2, periodic.
    fn at(&self, x: f64, y: f64) -> f32 {
        let fx = x * self.n as f64;
        let fy = y * self.n as f64;
        let (ix, iy) = (fx.floor(), fy.floor());
        let (tx, ty) = ((fx - ix) as f32, (fy - iy) as f32);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let n = self.n as i64;
        let x0 = (ix as i64).rem_euclid(n) as usize;
        let y0 = (iy as i64).rem_euclid(n) as usize;
        let x1 = (x0 + 1) % self.n;
        let y1 = (y0 + 1) % self.n;
        let g = |x: usize, y: usize| self.v[y * self.n + x];
        let a = g(x0, y0) + (g(x1, y0) - g(x0, y0)) * sx;
        let b = g(x0, y1) + (g(x1, y1) - g(x0, y1)) * sx;
        a + (b - a) * sy
    }
}

/// Whole number of `unit`s closest to `target` metres (at least 1), in metres.
fn period(unit: f64, target: f64) -> f64 {
    unit * (target / unit).round().max(1.0)
}

impl Texture {
    /// Bakes a material with its own random stream.
    pub fn bake(m: &MaterialSpec, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = m.contrast as f32;
        let low = ValueNoise::new(4, &mut rng);
        let mid = ValueNoise::new(32, &mut rng);
        let fine = ValueNoise::new(256, &mut rng);
        let grain = ValueNoise::new(512, &mut rng);
        let (ps, pt);
        let mut base = vec![0f32; SIZE * SIZE];
        match m.kind {
            MaterialKind::Tiles => {
                ps = period(m.scale_m, 2.0);
                pt = ps;
                let per = (ps / m.scale_m).round() as usize;
                let tile_gain: Vec<f32> = (0..per * per)
                    .map(|_| rng.random_range(-1.0f32..1.0))
                    .collect();
                let grout = (0.006 / ps * SIZE as f64).max(1.5);
                let tile_px = SIZE as f64 / per as f64;
                for y in 0..SIZE {
                    for x in 0..SIZE {
                        let (u, v) = (x as f64 / SIZE as f64, y as f64 / SIZE as f64);
                        let tx = (x as f64 / tile_px) as usize;
                        let ty = (y as f64 / tile_px) as usize;
                        let gx = x as f64 - tx as f64 * tile_px;
                        let gy = y as f64 - ty as f64 * tile_px;
                        let in_grout = gx < grout || gy < grout;
                        let speck = rng.random_range(-1.0f32..1.0);
                        let mut val = if in_grout {
                            1.0 - 0.9 * c - 0.1
                        } else {
                            1.0 + 0.5 * c * tile_gain[ty * per + tx]
                                + 0.35 * c * mid.at(u, v)
                                + 0.3 * c * fine.at(u, v)
                        };
                        val += 0.12 * c * speck;
                        base[y * SIZE + x] = val;
                    }
                }
            }
            MaterialKind::Bricks => {
                let len = m.scale_m;
                let course = len * 0.32;
                ps = period(len, 2.0);
                pt = period(course, 2.0);
                let nb = (ps / len).round() as usize;
                let nc = (pt / course).round() as usize;
                let gains: Vec<f32> = (0..nb * nc)
                    .map(|_| rng.random_range(-1.0f32..1.0))
                    .collect();
                let mortar_s = 0.01 / ps * SIZE as f64;
                let mortar_t = 0.01 / pt * SIZE as f64;
                let (bw, bh) = (SIZE as f64 / nb as f64, SIZE as f64 / nc as f64);
                for y in 0..SIZE {
                    let row = (y as f64 / bh) as usize;
                    let shift = if row % 2 == 1 { bw * 0.5 } else { 0.0 };
                    for x in 0..SIZE {
                        let xs = (x as f64 + shift) % SIZE as f64;
                        let col = (xs / bw) as usize % nb;
                        let gx = xs - (xs / bw).floor() * bw;
                        let gy = y as f64 - row as f64 * bh;
                        let (u, v) = (x as f64 / SIZE as f64, y as f64 / SIZE as f64);
                        let mortar = gx < mortar_s || gy < mortar_t;
                        let speck = rng.random_range(-1.0f32..1.0);
                        let mut val = if mortar {
                            1.0 + 0.6 * c
                        } else {
                            1.0 - 0.15 * c
                                + 0.45 * c * gains[row * nb + col]
                                + 0.35 * c * fine.at(u, v)
                        };
                        val += 0.15 * c * speck;
                        base[y * SIZE + x] = val;
                    }
                }
            }
            MaterialKind::Carpet | MaterialKind::Concrete | MaterialKind::Paint => {
                ps = 2.048;
                pt = 2.048;
                for y in 0..SIZE {
                    for x in 0..SIZE {
                        let (u, v) = (x as f64 / SIZE as f64, y as f64 / SIZE as f64);
                        let speck = rng.random_range(-1.0f32..1.0);
                        let val = match m.kind {
                            MaterialKind::Carpet => {
                                1.0 + c
                                    * (0.45 * grain.at(u, v)
                                        + 0.35 * fine.at(u, v)
                                        + 0.25 * mid.at(u, v)
                                        + 0.3 * speck)
                            }
                            MaterialKind::Concrete => {
                                let blot = mid.at(u * 1.0, v * 1.0);
                                1.0 + c * (0.5 * blot + 0.4 * fine.at(u, v) + 0.25 * speck)
                                    - if fine.at(v, u) > 0.8 { 0.4 * c } else { 0.0 }
                            }
                            _ => 1.0 + c * (0.5 * mid.at(u, v) + 0.2 * speck),
                        };
                        base[y * SIZE + x] = val;
                    }
                }
            }
        }
        let var = m.variation as f32;
        let b = m.brightness as f32;
        let level0: Vec<u8> = base
            .iter()
            .enumerate()
            .map(|(i, &val)| {
                let (x, y) = (i % SIZE, i / SIZE);
                let lf = low.at(x as f64 / SIZE as f64, y as f64 / SIZE as f64);
                let a = (b * val * (1.0 + var * lf)).clamp(0.0, 1.0);
                (a * 255.0 + 0.5) as u8
            })
            .collect();
        let mut levels = vec![level0];
        let mut size = SIZE;
        while size > 1 {
            let prev = levels.last().expect("at least one level");
            let half = size / 2;
            let mut next = vec![0u8; half * half];
            for y in 0..half {
                for x in 0..half {
                    let s = prev[2 * y * size + 2 * x] as u32
                        + prev[2 * y * size + 2 * x + 1] as u32
                        + prev[(2 * y + 1) * size + 2 * x] as u32
                        + prev[(2 * y + 1) * size + 2 * x + 1] as u32;
                    next[y * half + x] = ((s + 2) / 4) as u8;
                }
            }
            levels.push(next);
            size = half;
        }
        let (ts, tt) = (ps / SIZE as f64, pt / SIZE as f64);
        let mut offsets = [0usize; LOG2_SIZE as usize + 1];
        let mut data = Vec::with_capacity(SIZE * SIZE * 4 / 3 + 1);
        for (k, l) in levels.iter().enumerate() {
            offsets[k] = data.len();
            data.extend_from_slice(l);
        }
        Self {
            data,
            offsets,
            inv_texel_s: 1.0 / ts,
            inv_texel_t: 1.0 / tt,
            inv_texel: 1.0 / ts.max(tt),
        }
    }

    /// Albedo at surface coordinates (s, t) metres for a pixel footprint of
    /// `footprint` metres on the surface.
    #[inline(always)]
    pub fn sample(&self, s: f64, t: f64, footprint: f64) -> f32 {
        let ratio = footprint * self.inv_texel;
        let level = if ratio <= 1.0 {
            0
        } else {
            // floor(log2(ratio)) from the exponent bits: no libm call per pixel.
            (((ratio.to_bits() >> 52) & 0x7ff) as i64 - 1023).clamp(0, LOG2_SIZE as i64) as u32
        };
        let log_size = LOG2_SIZE - level;
        let mask = (1i64 << log_size) - 1;
        // 2^-level, exactly.
        let scale = f64::from_bits(((1023 - level) as u64) << 52);
        let x = s * self.inv_texel_s * scale - 0.5;
        let y = t * self.inv_texel_t * scale - 0.5;
        let (xi, yi) = (fast_floor(x), fast_floor(y));
        let (fx, fy) = ((x - xi as f64) as f32, (y - yi as f64) as f32);
        let (x0, y0) = (xi & mask, yi & mask);
        let (x1, y1) = ((x0 + 1) & mask, (y0 + 1) & mask);
        let tex = &self.data[self.offsets[level as usize]..];
        let g = |xx: i64, yy: i64| tex[((yy as usize) << log_size) + xx as usize] as f32;
        let a = g(x0, y0) + (g(x1, y0) - g(x0, y0)) * fx;
        let b = g(x0, y1) + (g(x1, y1) - g(x0, y1)) * fx;
        (a + (b - a) * fy) * (1.0 / 255.0)
    }
}

/// `floor` without a libm call (the baseline x86-64 target has no SSE4.1
/// `roundsd`, so `f64::floor` is a function call per pixel).
#[inline]
fn fast_floor(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x {
        i - 1
    } else {
        i
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_are_periodic_and_in_range() {
        for kind in [
            MaterialKind::Tiles,
            MaterialKind::Bricks,
            MaterialKind::Carpet,
            MaterialKind::Paint,
            MaterialKind::Concrete,
        ] {
            let m = MaterialSpec {
                kind,
                brightness: 0.6,
                contrast: 0.4,
                scale_m: 0.25,
                variation: 0.2,
            };
            let t = Texture::bake(&m, 3);
            let p = 1.0 / t.inv_texel_s * SIZE as f64;
            for k in 0..50 {
                let s = k as f64 * 0.0371;
                let a = t.sample(s, 0.3, 0.001);
                let b = t.sample(s + p, 0.3, 0.001);
                assert!((a - b).abs() < 1e-3, "{kind:?} not periodic");
                assert!((0.0..=1.0).contains(&a));
            }
            // The coarsest level is the mean.
            let mean = t.sample(0.1, 0.1, 100.0);
            assert!((mean - 0.6).abs() < 0.15, "{kind:?} mean {mean}");
        }
    }
}
