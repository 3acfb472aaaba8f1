//! Surfaces of a vertical-walls-on-a-floor world and the ray cast against them.

use super::angular::{convex_contains, AngularIndex};
use crate::geometry::Segment2;
use nalgebra::{Point2, Point3, Vector2, Vector3};
use thiserror::Error;

/// Label of the floor.
pub const FLOOR: u8 = 0;
/// Label of "nothing known": no surface hit, or beyond the maximum distance.
pub const UNKNOWN: u8 = 255;

/// Bins of a [`View`]'s azimuth index: ~0.35 degrees each.
const VIEW_BINS: usize = 1024;

/// A vertical rectangle standing on the segment `seg` from `z_min` to `z_max`
/// (a wall, or one side of a box).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalQuad {
    /// Label written for pixels that see it (wall id 1..=254, or 255).
    pub label: u8,
    /// Footprint on the floor plane.
    pub seg: Segment2,
    /// Bottom edge height, metres.
    pub z_min: f64,
    /// Top edge height, metres.
    pub z_max: f64,
}

/// A horizontal convex polygon at height `z` (the top of a box).
#[derive(Debug, Clone, PartialEq)]
pub struct Cap {
    /// Label written for pixels that see it.
    pub label: u8,
    /// Convex polygon vertices in order (either orientation).
    pub vertices: Vec<Point2<f64>>,
    /// Height, metres.
    pub z: f64,
}

/// Why a scene was refused.
#[derive(Debug, Error, PartialEq)]
pub enum SceneError {
    /// Label 0 is the floor's.
    #[error("surface {index}: label 0 is reserved for the floor")]
    FloorLabel {
        /// Index of the surface.
        index: usize,
    },
    /// A coordinate or height is NaN or infinite.
    #[error("surface {index}: non-finite coordinate")]
    NonFinite {
        /// Index of the surface.
        index: usize,
    },
    /// Zero-length wall.
    #[error("quad {index}: zero-length footprint")]
    Degenerate {
        /// Index of the quad.
        index: usize,
    },
    /// `z_max` below `z_min`.
    #[error("quad {index}: z_max {z_max} below z_min {z_min}")]
    Heights {
        /// Index of the quad.
        index: usize,
        /// Bottom.
        z_min: f64,
        /// Top.
        z_max: f64,
    },
    /// A cap with fewer than 3 vertices or not convex.
    #[error("cap {index}: needs a convex polygon of at least 3 vertices")]
    BadCap {
        /// Index of the cap.
        index: usize,
    },
}

/// Which surface a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// The floor plane z = 0.
    Floor,
    /// `quads[i]`.
    Quad(usize),
    /// `caps[i]`.
    Cap(usize),
}

/// The first surface along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The surface.
    pub surface: Surface,
    /// Its label.
    pub label: u8,
    /// Ray parameter: `point = origin + t * dir`.
    pub t: f64,
    /// Hit point in the world frame.
    pub point: Point3<f64>,
    /// Euclidean distance from the origin, metres.
    pub distance: f64,
    /// For a quad: position along its segment from `a` (0) to `b` (1).
    pub u: f64,
}

/// The surfaces of a world: an infinite floor at z = 0, vertical quads, caps.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    quads: Vec<VerticalQuad>,
    caps: Vec<Cap>,
}

fn finite2(p: &Point2<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite()
}

impl Scene {
    /// Checks and stores the surfaces.
    pub fn new(quads: Vec<VerticalQuad>, caps: Vec<Cap>) -> Result<Self, SceneError> {
        for (index, q) in quads.iter().enumerate() {
            if q.label == FLOOR {
                return Err(SceneError::FloorLabel { index });
            }
            if !(finite2(&q.seg.a)
                && finite2(&q.seg.b)
                && q.z_min.is_finite()
                && q.z_max.is_finite())
            {
                return Err(SceneError::NonFinite { index });
            }
            if q.seg.length() <= 1e-9 {
                return Err(SceneError::Degenerate { index });
            }
            if q.z_max < q.z_min {
                return Err(SceneError::Heights {
                    index,
                    z_min: q.z_min,
                    z_max: q.z_max,
                });
            }
        }
        for (index, c) in caps.iter().enumerate() {
            if c.label == FLOOR {
                return Err(SceneError::FloorLabel { index });
            }
            if !(c.z.is_finite() && c.vertices.iter().all(finite2)) {
                return Err(SceneError::NonFinite { index });
            }
            if c.vertices.len() < 3 || !is_convex(&c.vertices) {
                return Err(SceneError::BadCap { index });
            }
        }
        Ok(Self { quads, caps })
    }

    /// A floor plan as walls: `(id, footprint)` pairs from `z_bottom` to `z_top`.
    pub fn from_walls(
        walls: &[(u8, Segment2)],
        z_bottom: f64,
        z_top: f64,
    ) -> Result<Self, SceneError> {
        Self::new(
            walls
                .iter()
                .map(|&(label, seg)| VerticalQuad {
                    label,
                    seg,
                    z_min: z_bottom,
                    z_max: z_top,
                })
                .collect(),
            Vec::new(),
        )
    }

    /// The vertical quads.
    pub fn quads(&self) -> &[VerticalQuad] {
        &self.quads
    }

    /// The caps.
    pub fn caps(&self) -> &[Cap] {
        &self.caps
    }

    /// Reference ray cast: tests every surface. `dir` need not be unit length;
    /// hits farther than `max_distance` (metres) count as no hit.
    pub fn cast_brute(
        &self,
        origin: Point3<f64>,
        dir: Vector3<f64>,
        max_distance: f64,
    ) -> Option<Hit> {
        let mut best = Best::floor(origin, dir);
        for i in 0..self.quads.len() {
            self.test_quad(i, origin, dir, &mut best);
        }
        for i in 0..self.caps.len() {
            self.test_cap(i, origin, dir, &mut best);
        }
        best.finish(self, origin, dir, max_distance)
    }

    /// A fast caster for rays from `origin` (see [`View`]).
    pub fn view(&self, origin: Point3<f64>) -> View<'_> {
        let o2 = Point2::new(origin.x, origin.y);
        let footprints = self
            .quads
            .iter()
            .map(|q| vec![q.seg.a, q.seg.b])
            .chain(self.caps.iter().map(|c| c.vertices.clone()));
        let index = AngularIndex::build(o2, 0.0, VIEW_BINS, footprints);
        let overhead = (0..self.caps.len())
            .filter(|&i| convex_contains(&self.caps[i].vertices, o2))
            .collect();
        View {
            scene: self,
            origin,
            index,
            overhead,
        }
    }

    #[inline]
    fn test_quad(&self, i: usize, o: Point3<f64>, d: Vector3<f64>, best: &mut Best) {
        let q = &self.quads[i];
        let e = q.seg.b - q.seg.a;
        let den = d.x * e.y - d.y * e.x;
        if den == 0.0 {
            return;
        }
        let ax = q.seg.a.x - o.x;
        let ay = q.seg.a.y - o.y;
        let t = (ax * e.y - ay * e.x) / den;
        if !(t > 1e-12 && t < best.t) {
            return;
        }
        let u = (ax * d.y - ay * d.x) / den;
        if !(0.0..=1.0).contains(&u) {
            return;
        }
        let z = o.z + t * d.z;
        if z < q.z_min || z > q.z_max {
            return;
        }
        *best = Best {
            t,
            surface: Some(Surface::Quad(i)),
            u,
        };
    }

    #[inline]
    fn test_cap(&self, i: usize, o: Point3<f64>, d: Vector3<f64>, best: &mut Best) {
        let c = &self.caps[i];
        if d.z == 0.0 {
            return;
        }
        let t = (c.z - o.z) / d.z;
        if !(t > 1e-12 && t < best.t) {
            return;
        }
        let p = Point2::new(o.x + t * d.x, o.y + t * d.y);
        if convex_contains(&c.vertices, p) {
            *best = Best {
                t,
                surface: Some(Surface::Cap(i)),
                u: 0.0,
            };
        }
    }

    fn label_of(&self, s: Surface) -> u8 {
        match s {
            Surface::Floor => FLOOR,
            Surface::Quad(i) => self.quads[i].label,
            Surface::Cap(i) => self.caps[i].label,
        }
    }
}

/// Running nearest hit of one ray.
struct Best {
    t: f64,
    surface: Option<Surface>,
    u: f64,
}

impl Best {
    /// Starts with the floor plane (if the ray goes down from above it).
    #[inline]
    fn floor(o: Point3<f64>, d: Vector3<f64>) -> Self {
        if d.z < 0.0 && o.z > 0.0 {
            Best {
                t: -o.z / d.z,
                surface: Some(Surface::Floor),
                u: 0.0,
            }
        } else {
            Best {
                t: f64::INFINITY,
                surface: None,
                u: 0.0,
            }
        }
    }

    #[inline]
    fn finish(
        self,
        scene: &Scene,
        o: Point3<f64>,
        d: Vector3<f64>,
        max_distance: f64,
    ) -> Option<Hit> {
        let surface = self.surface?;
        // Compared squared: callers that only need labels never pay the sqrt.
        if max_distance.is_finite()
            && self.t * self.t * d.norm_squared() > max_distance * max_distance
        {
            return None;
        }
        let distance = self.t * d.norm();
        Some(Hit {
            surface,
            label: scene.label_of(surface),
            t: self.t,
            point: o + d * self.t,
            distance,
            u: self.u,
        })
    }
}

fn is_convex(v: &[Point2<f64>]) -> bool {
    let n = v.len();
    let (mut pos, mut neg) = (false, false);
    for i in 0..n {
        let a = v[i];
        let b = v[(i + 1) % n];
        let c = v[(i + 2) % n];
        let cr = (b - a).perp(&(c - b));
        pos |= cr > 1e-12;
        neg |= cr < -1e-12;
    }
    !(pos && neg) && (pos || neg)
}

/// A fast ray caster for one origin: surfaces binned by the azimuth they
/// subtend from the origin, nearest first. Gives exactly the hit of
/// [`Scene::cast_brute`] (tested), at a cost of one or two surface tests per
/// ray in a typical room.
#[derive(Debug, Clone)]
pub struct View<'a> {
    scene: &'a Scene,
    origin: Point3<f64>,
    index: AngularIndex,
    overhead: Vec<usize>,
}

impl View<'_> {
    /// The common origin of the rays.
    pub fn origin(&self) -> Point3<f64> {
        self.origin
    }

    /// The first surface along `origin + t dir`, t > 0; hits beyond
    /// `max_distance` metres count as none.
    #[inline]
    pub fn cast(&self, dir: Vector3<f64>, max_distance: f64) -> Option<Hit> {
        let o = self.origin;
        let scene = self.scene;
        let mut best = Best::floor(o, dir);
        let h2 = dir.x * dir.x + dir.y * dir.y;
        if h2 > 1e-24 {
            let nq = scene.quads.len();
            for &item in self.index.candidates(Vector2::new(dir.x, dir.y)) {
                let rho = self.index.rho(item);
                // The hit's horizontal distance is t |dir_xy| >= rho.
                if rho * rho >= best.t * best.t * h2 {
                    break;
                }
                let i = item as usize;
                if i < nq {
                    scene.test_quad(i, o, dir, &mut best);
                } else {
                    scene.test_cap(i - nq, o, dir, &mut best);
                }
            }
        } else {
            for &i in &self.overhead {
                scene.test_cap(i, o, dir, &mut best);
            }
        }
        best.finish(scene, o, dir, max_distance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_scene(rng: &mut ChaCha8Rng) -> Scene {
        let mut quads = Vec::new();
        for k in 0..40 {
            let a = Point2::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
            let b = a + Vector2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
            let z0 = if k % 3 == 0 {
                rng.random_range(0.0..0.5)
            } else {
                0.0
            };
            quads.push(VerticalQuad {
                label: 1 + (k as u8 % 200),
                seg: Segment2::new(a, b),
                z_min: z0,
                z_max: z0 + rng.random_range(0.3..3.0),
            });
        }
        let mut caps = Vec::new();
        for _ in 0..5 {
            let c = Point2::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
            let (w, h) = (rng.random_range(0.2..1.0), rng.random_range(0.2..1.0));
            caps.push(Cap {
                label: UNKNOWN,
                vertices: vec![
                    c + Vector2::new(-w, -h),
                    c + Vector2::new(w, -h),
                    c + Vector2::new(w, h),
                    c + Vector2::new(-w, h),
                ],
                z: rng.random_range(0.2..1.5),
            });
        }
        Scene::new(quads, caps).expect("valid scene")
    }

    #[test]
    fn view_equals_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..5 {
            let scene = random_scene(&mut rng);
            let o = Point3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(0.2..2.0),
            );
            let view = scene.view(o);
            for _ in 0..20000 {
                let d = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                let a = scene.cast_brute(o, d, 30.0);
                let b = view.cast(d, 30.0);
                match (a, b) {
                    (None, None) => {}
                    (Some(a), Some(b)) => {
                        assert_eq!(a.surface, b.surface);
                        assert!((a.t - b.t).abs() < 1e-12);
                    }
                    _ => panic!("brute {a:?} view {b:?}"),
                }
            }
        }
    }

    #[test]
    fn nearest_surface_wins() {
        let w = |id, x: f64| (id, Segment2::new(Point2::new(x, -5.0), Point2::new(x, 5.0)));
        let scene = Scene::from_walls(&[w(2, 4.0), w(1, 2.0)], 0.0, 2.5).expect("valid");
        let o = Point3::new(0.0, 0.0, 1.0);
        let hit = scene
            .view(o)
            .cast(Vector3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hit");
        assert_eq!(hit.label, 1);
        assert!((hit.distance - 2.0).abs() < 1e-12);
        // Looking down steeply: the floor at 1 m comes first.
        let hit = scene
            .view(o)
            .cast(Vector3::new(1.0, 0.0, -1.0), 100.0)
            .expect("hit");
        assert_eq!(hit.surface, Surface::Floor);
        // Above the walls: nothing.
        assert!(scene
            .view(o)
            .cast(Vector3::new(1.0, 0.0, 1.0), 100.0)
            .is_none());
    }

    #[test]
    fn bad_surfaces_are_refused() {
        let s = Segment2::new(Point2::new(0.0, 0.0), Point2::new(1.0, 0.0));
        assert_eq!(
            Scene::from_walls(&[(0, s)], 0.0, 1.0).unwrap_err(),
            SceneError::FloorLabel { index: 0 }
        );
        assert!(matches!(
            Scene::from_walls(&[(3, s)], 1.0, 0.0),
            Err(SceneError::Heights { .. })
        ));
        let z = Segment2::new(Point2::new(1.0, 1.0), Point2::new(1.0, 1.0));
        assert_eq!(
            Scene::from_walls(&[(3, z)], 0.0, 1.0).unwrap_err(),
            SceneError::Degenerate { index: 0 }
        );
    }
}
