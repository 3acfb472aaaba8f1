//! The camera: textured 8-bit gray frames of the world.
//!
//! Each pixel centre's ray is cast with the fusion's [`View`] (the same cast
//! that makes the ground-truth labels, so image and labels agree), shaded by
//! the surface's mipmapped texture. Pixels at surface edges (a neighbour sees
//! another surface) are re-rendered with n x n samples and averaged: that is
//! the anti-aliasing of silhouettes and wall-floor boundaries. Then exposure,
//! vignetting and sensor noise (read noise plus shot noise) are applied.

use crate::noise::{gaussian, mix_seed, splitmix64};
use crate::scenario::CameraSpec;
use crate::world::World;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::render::{PixelRays, Surface, View};
use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// An 8-bit gray image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Exposure time, ns.
    pub t_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major pixels, stride = width.
    pub pixels: Vec<u8>,
}

/// Settings of one render.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Exposure {
    /// Gain on albedo (1 = albedo 1 maps to 255).
    pub gain: f32,
    /// Seed of the sensor noise of this frame.
    pub noise_seed: u64,
}

const NOISE_TABLE: usize = 4096;

/// Shades one ray: (linear intensity 0..~1, surface id for edge detection).
#[inline]
fn shade(world: &World, view: &View<'_>, d: Vector3<f64>, pix_angle: f64) -> (f32, u16) {
    let nq = world.scene.quads().len();
    match view.cast(d, f64::INFINITY) {
        Some(hit) => {
            // Footprint of a pixel on the surface: distance * pixel angle /
            // cos(incidence) = t |d|^2 pix_angle / |d . n|, one division (f32:
            // only the mip level depends on it). |d| is 1..1.4 (camera z = 1),
            // so clamping |d . n| at 0.05 caps grazing footprints near 20x.
            let d2 = (d.x * d.x + d.y * d.y + d.z * d.z) as f32;
            let base = hit.t as f32 * d2 * pix_angle as f32;
            let p = hit.point;
            match hit.surface {
                Surface::Floor => {
                    let fp = base / (d.z.abs() as f32).max(0.05);
                    (world.textures[0].sample(p.x, p.y, fp as f64), 1)
                }
                Surface::Quad(i) => {
                    let look = &world.looks[i];
                    let dn = (d.x * look.normal.x + d.y * look.normal.y).abs() as f32;
                    let fp = base / dn.max(0.05);
                    let s = look.s0 + hit.u * look.len;
                    let v = world.textures[look.material].sample(s, p.z, fp as f64);
                    (v * look.shade, 2 + i as u16)
                }
                Surface::Cap(j) => {
                    let look = &world.looks[nq + j];
                    let fp = base / (d.z.abs() as f32).max(0.05);
                    let v = world.textures[look.material].sample(p.x, p.y, fp as f64);
                    (v * look.shade, 2 + (nq + j) as u16)
                }
            }
        }
        // The plain ceiling (or, below the horizon with no floor, darkness).
        None => (
            if d.z > 0.0 {
                world.ceiling_brightness
            } else {
                0.2
            },
            0,
        ),
    }
}

/// Standard normal samples indexed by hash bits.
fn noise_table(seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(seed, 0, 0x7ab1e));
    (0..NOISE_TABLE)
        .map(|_| gaussian(&mut rng) as f32)
        .collect()
}

/// Renders a frame of `world` from camera pose `t_world_cam`.
pub(crate) fn render(
    world: &World,
    spec: &CameraSpec,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
    exposure: Exposure,
    t_ns: u64,
) -> Frame {
    let (w, h) = (intr.width as usize, intr.height as usize);
    let rays = PixelRays::new(intr, t_world_cam);
    let view = world.scene.view(rays.origin);
    let pix_angle = 1.0 / intr.fx.min(intr.fy);
    let n = spec.supersample.max(1) as usize;
    let table = noise_table(exposure.noise_seed);
    let sigma: Vec<f32> = (0..256)
        .map(|dn| {
            ((spec.noise_sigma * spec.noise_sigma) + spec.shot_noise * dn as f64).sqrt() as f32
        })
        .collect();
    let vig = spec.vignetting as f32;
    let half_w = (w as f32 / 2.0).max(1.0);
    let half_h = (h as f32 / 2.0).max(1.0);
    let diag2 = half_w * half_w + half_h * half_h;
    let vx: Vec<f32> = (0..w)
        .map(|x| (x as f32 - intr.cx as f32).powi(2) / diag2)
        .collect();
    let mut val = vec![0f32; w * h];
    let mut prim = vec![0u16; w * h];
    let mut pixels = vec![0u8; w * h];
    let inv = 1.0 / (n * n) as f32;
    // Row y is shaded, then row y - 1 (whose neighbours are all known now)
    // is anti-aliased and exposed while it is still in cache.
    for y in 0..=h {
        if y < h {
            let (mut d, step) = rays.row(y as f64);
            let row = y * w;
            for x in 0..w {
                let (v, p) = shade(world, &view, d, pix_angle);
                val[row + x] = v;
                prim[row + x] = p;
                d += step;
            }
        }
        if y == 0 {
            continue;
        }
        let r = y - 1;
        let row = r * w;
        let ry = (r as f32 - intr.cy as f32).powi(2) / diag2;
        let row_seed = splitmix64(exposure.noise_seed ^ (r as u64).wrapping_mul(0x9e37_79b9));
        let mut hsh = 0u64;
        for x in 0..w {
            let i = row + x;
            let p = prim[i];
            if n > 1 {
                let edge = (x > 0 && prim[i - 1] != p)
                    || (x + 1 < w && prim[i + 1] != p)
                    || (r > 0 && prim[i - w] != p)
                    || (r + 1 < h && prim[i + w] != p);
                if edge {
                    let mut acc = 0.0f32;
                    for sy in 0..n {
                        for sx in 0..n {
                            let u = x as f64 + (sx as f64 + 0.5) / n as f64 - 0.5;
                            let v = r as f64 + (sy as f64 + 0.5) / n as f64 - 0.5;
                            acc += shade(world, &view, rays.ray(u, v), pix_angle).0;
                        }
                    }
                    val[i] = acc * inv;
                }
            }
            let g = exposure.gain * (1.0 - vig * (vx[x] + ry));
            let dn = (val[i] * g * 255.0).clamp(0.0, 255.0);
            // One hash gives the noise of four pixels (16 bits each).
            if x % 4 == 0 {
                hsh = splitmix64(row_seed ^ x as u64);
            }
            let z = table[((hsh >> ((x % 4) * 16)) as usize) & (NOISE_TABLE - 1)];
            let out = dn + sigma[dn as usize] * z;
            // Saturating cast after +0.5: rounding without a libm call.
            pixels[i] = (out + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    Frame {
        t_ns,
        width: intr.width,
        height: intr.height,
        pixels,
    }
}
