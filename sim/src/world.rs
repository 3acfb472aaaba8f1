//! The built world: wall pieces with ids, furniture, glass, baked textures and
//! the render scene shared with the fusion's label renderer.

use crate::scenario::{MaterialKind, MaterialSpec, ScenarioSpec};
use crate::texture::Texture;
use layoutd_fusion::geometry::Segment2;
use layoutd_fusion::render::{Cap, Scene, SceneError, VerticalQuad, UNKNOWN};
use nalgebra::{Point2, Vector2};

/// One straight piece of wall (a segment minus its openings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallPiece {
    /// Wall id 1..=254: one per polyline segment (pieces of a segment with a
    /// doorway share it, they are one plane).
    pub id: u8,
    /// Footprint in the world frame, metres.
    pub seg: Segment2,
    /// Height, metres.
    pub height: f64,
    /// Arc length along its polyline at `seg.a` (texture continuity).
    pub s0: f64,
    /// Index into the world's textures.
    pub material: usize,
}

/// Furniture box.
#[derive(Debug, Clone, PartialEq)]
pub struct Furniture {
    /// Footprint corners, counter-clockwise, world frame.
    pub corners: [Point2<f64>; 4],
    /// Height, metres.
    pub height: f64,
    /// Index into the world's textures.
    pub material: usize,
}

/// Glass pane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Glass {
    /// Footprint.
    pub seg: Segment2,
    /// Probability a LiDAR beam reflects.
    pub reflect_prob: f64,
}

/// What a LiDAR segment is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LidarKind {
    /// A wall (solid).
    Wall,
    /// A side of furniture reaching the scan plane (solid).
    Furniture,
    /// Glass: reflects with the given probability.
    Glass(f64),
}

/// How the camera shades a surface of the render scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SurfaceLook {
    pub material: usize,
    /// Arc length at the quad's `a` (walls), metres.
    pub s0: f64,
    /// Quad length, metres.
    pub len: f64,
    /// Constant shading factor (orientation to the light).
    pub shade: f32,
    /// Unit normal of a quad (zero for caps).
    pub normal: Vector2<f64>,
}

/// Everything static in a scenario.
#[derive(Debug)]
pub struct World {
    /// Wall pieces, in id order.
    pub walls: Vec<WallPiece>,
    /// Furniture.
    pub furniture: Vec<Furniture>,
    /// Glass.
    pub glass: Vec<Glass>,
    /// True corners: polyline vertices where two walls meet, world frame.
    pub corners: Vec<Point2<f64>>,
    /// The floor region polygon, world frame.
    pub region: Vec<Point2<f64>>,
    /// Height of the ceiling (the tallest wall), metres.
    pub ceiling_z: f64,
    /// Ceiling albedo.
    pub ceiling_brightness: f32,
    /// Textures; 0 is the floor.
    pub(crate) textures: Vec<Texture>,
    /// Render scene: walls (label = id), furniture sides and tops (255).
    pub scene: Scene,
    /// Shading of `scene.quads()` then `scene.caps()`.
    pub(crate) looks: Vec<SurfaceLook>,
    /// Segments the LiDAR can hit at its height.
    pub lidar_segments: Vec<(Segment2, LidarKind)>,
}

fn p2(a: [f64; 2]) -> Point2<f64> {
    Point2::new(a[0], a[1])
}

fn default_furniture() -> MaterialSpec {
    MaterialSpec {
        kind: MaterialKind::Concrete,
        brightness: 0.5,
        contrast: 0.3,
        scale_m: 0.2,
        variation: 0.1,
    }
}

fn shade_of(n: Vector2<f64>) -> f32 {
    let light = Vector2::new(0.6, 0.8);
    (0.72 + 0.28 * n.dot(&light).abs()) as f32
}

impl World {
    /// Builds the world of a validated scenario.
    pub fn build(spec: &ScenarioSpec) -> Result<Self, SceneError> {
        let w = &spec.world;
        let mut textures = vec![
            Texture::bake(&w.floor, spec.seed ^ 0xf100),
            Texture::bake(&w.wall_material, spec.seed ^ 0x3a11),
        ];
        let mut walls = Vec::new();
        let mut corners = Vec::new();
        let mut id: u8 = 0;
        for (pi, poly) in w.walls.iter().enumerate() {
            let material = match &poly.material {
                Some(m) => {
                    textures.push(Texture::bake(m, spec.seed ^ (0x1000 + pi as u64)));
                    textures.len() - 1
                }
                None => 1,
            };
            let height = poly.height_m.unwrap_or(w.wall_height_m);
            let n = poly.points.len();
            let nseg = if poly.closed { n } else { n - 1 };
            let mut s_acc = 0.0;
            // Whether each segment's end (resp. start) is solid wall.
            let mut solid_end = vec![true; nseg];
            let mut solid_start = vec![true; nseg];
            for j in 0..nseg {
                id += 1;
                let a = p2(poly.points[j]);
                let b = p2(poly.points[(j + 1) % n]);
                let len = (b - a).norm();
                let dir = (b - a) / len;
                let mut gaps: Vec<(f64, f64)> = poly
                    .openings
                    .iter()
                    .filter(|o| o.segment == j)
                    .map(|o| (o.from_m, o.to_m))
                    .collect();
                gaps.sort_by(|x, y| x.0.total_cmp(&y.0));
                let mut start = 0.0;
                for (g0, g1) in gaps {
                    if g0 > start + 1e-6 {
                        walls.push(WallPiece {
                            id,
                            seg: Segment2::new(a + dir * start, a + dir * g0),
                            height,
                            s0: s_acc + start,
                            material,
                        });
                    }
                    if g0 <= 1e-6 {
                        solid_start[j] = false;
                    }
                    if g1 >= len - 1e-6 {
                        solid_end[j] = false;
                    }
                    start = start.max(g1);
                }
                if start < len - 1e-6 {
                    walls.push(WallPiece {
                        id,
                        seg: Segment2::new(a + dir * start, b),
                        height,
                        s0: s_acc + start,
                        material,
                    });
                }
                s_acc += len;
            }
            // Corners: vertices joining two solid segment ends that turn.
            for (j, &end_solid) in solid_end.iter().enumerate() {
                let next = j + 1;
                if next >= nseg && !poly.closed {
                    break;
                }
                let next = next % nseg;
                let a = p2(poly.points[j]);
                let v = p2(poly.points[(j + 1) % n]);
                let c = p2(poly.points[(j + 2) % n]);
                let d1 = (v - a).normalize();
                let d2 = (c - v).normalize();
                let turn = d1.perp(&d2).atan2(d1.dot(&d2)).abs();
                if end_solid && solid_start[next] && turn > 5f64.to_radians() {
                    corners.push(v);
                }
            }
        }
        let mut furniture = Vec::new();
        for (bi, b) in w.clutter.iter().enumerate() {
            let material = {
                textures.push(Texture::bake(
                    &b.material.unwrap_or_else(default_furniture),
                    spec.seed ^ (0x2000 + bi as u64),
                ));
                textures.len() - 1
            };
            let (s, c) = b.yaw_deg.to_radians().sin_cos();
            let hx = Vector2::new(c, s) * (b.size[0] / 2.0);
            let hy = Vector2::new(-s, c) * (b.size[1] / 2.0);
            let o = p2(b.center);
            furniture.push(Furniture {
                corners: [o - hx - hy, o + hx - hy, o + hx + hy, o - hx + hy],
                height: b.size[2],
                material,
            });
        }
        let glass: Vec<Glass> = w
            .glass
            .iter()
            .map(|g| Glass {
                seg: Segment2::new(p2(g.a), p2(g.b)),
                reflect_prob: g.reflect_prob,
            })
            .collect();
        let region = match &w.region {
            Some(r) => r.iter().copied().map(p2).collect(),
            None => w
                .walls
                .iter()
                .find(|p| p.closed)
                .map(|p| p.points.iter().copied().map(p2).collect())
                .unwrap_or_default(),
        };

        // Render scene and shading table.
        let mut quads = Vec::new();
        let mut looks = Vec::new();
        for wp in &walls {
            let n = Vector2::new(-wp.seg.direction().y, wp.seg.direction().x);
            quads.push(VerticalQuad {
                label: wp.id,
                seg: wp.seg,
                z_min: 0.0,
                z_max: wp.height,
            });
            looks.push(SurfaceLook {
                material: wp.material,
                s0: wp.s0,
                len: wp.seg.length(),
                shade: shade_of(n),
                normal: n,
            });
        }
        let mut caps = Vec::new();
        let mut cap_looks = Vec::new();
        for f in &furniture {
            let mut s_acc = 0.0;
            for k in 0..4 {
                let seg = Segment2::new(f.corners[k], f.corners[(k + 1) % 4]);
                let n = Vector2::new(-seg.direction().y, seg.direction().x);
                quads.push(VerticalQuad {
                    label: UNKNOWN,
                    seg,
                    z_min: 0.0,
                    z_max: f.height,
                });
                looks.push(SurfaceLook {
                    material: f.material,
                    s0: s_acc,
                    len: seg.length(),
                    shade: shade_of(n) * 0.95,
                    normal: n,
                });
                s_acc += seg.length();
            }
            caps.push(Cap {
                label: UNKNOWN,
                vertices: f.corners.to_vec(),
                z: f.height,
            });
            cap_looks.push(SurfaceLook {
                material: f.material,
                s0: 0.0,
                len: 0.0,
                shade: 1.05,
                normal: Vector2::zeros(),
            });
        }
        looks.extend(cap_looks);
        let scene = Scene::new(quads, caps)?;

        let lh = spec.lidar.height_m;
        let mut lidar_segments: Vec<(Segment2, LidarKind)> = walls
            .iter()
            .filter(|w| w.height >= lh)
            .map(|w| (w.seg, LidarKind::Wall))
            .collect();
        for f in furniture.iter().filter(|f| f.height >= lh) {
            for k in 0..4 {
                lidar_segments.push((
                    Segment2::new(f.corners[k], f.corners[(k + 1) % 4]),
                    LidarKind::Furniture,
                ));
            }
        }
        for g in &glass {
            lidar_segments.push((g.seg, LidarKind::Glass(g.reflect_prob)));
        }
        let ceiling_z = walls
            .iter()
            .map(|w| w.height)
            .fold(w.wall_height_m, f64::max);
        Ok(Self {
            walls,
            furniture,
            glass,
            corners,
            region,
            ceiling_z,
            ceiling_brightness: w.ceiling_brightness as f32,
            textures,
            scene,
            looks,
            lidar_segments,
        })
    }

    /// The floor plan as `(id, footprint)` pairs (world frame), the input of
    /// [`layoutd_fusion::render::Scene::from_walls`].
    pub fn plan(&self) -> Vec<(u8, Segment2)> {
        self.walls.iter().map(|w| (w.id, w.seg)).collect()
    }
}
