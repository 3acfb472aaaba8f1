//! Label images: the floor plan rendered as vertical walls on a floor.

use super::scene::{Scene, SceneError, UNKNOWN};
use crate::camera::Intrinsics;
use crate::geometry::Segment2;
use nalgebra::{Isometry3, Point3, Vector3};

/// Options of [`render_labels`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Surfaces farther than this (metres, along the ray) are labelled
    /// unknown (255); infinity keeps everything, e.g. floor seen through a
    /// doorway out to the horizon.
    pub max_distance: f64,
    /// The label of a ray that hits nothing (255, unknown, by default). With
    /// an infinite `max_distance` only rays above the horizon miss: in a
    /// floor plan they leave the mapped walls through an opening, and what
    /// they see is a wall beyond the map, so a floor plan's segmentation can
    /// label them as such (ground truth of simulated scenes keeps them unknown).
    pub miss_label: u8,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            max_distance: f64::INFINITY,
            miss_label: UNKNOWN,
        }
    }
}

/// World-frame ray directions of the pixels of one camera pose: the ray of
/// pixel (u, v) (OpenCV pixel coordinates, integers at pixel centres) is
/// `R_world_cam K^-1 (u, v, 1)^T`, affine in u and v, so it costs three
/// multiply-adds per pixel.
#[derive(Debug, Clone, Copy)]
pub struct PixelRays {
    /// The camera centre in the world.
    pub origin: Point3<f64>,
    base: Vector3<f64>,
    du: Vector3<f64>,
    dv: Vector3<f64>,
}

impl PixelRays {
    /// Rays of camera `intr` at pose `t_world_cam`.
    pub fn new(intr: &Intrinsics, t_world_cam: &Isometry3<f64>) -> Self {
        let r = t_world_cam.rotation.to_rotation_matrix();
        let m = r.matrix() * intr.k_inv();
        Self {
            origin: Point3::from(t_world_cam.translation.vector),
            base: m.column(2).into_owned(),
            du: m.column(0).into_owned(),
            dv: m.column(1).into_owned(),
        }
    }

    /// Direction (not unit length; camera-frame z component 1) of pixel (u, v).
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        self.base + self.du * u + self.dv * v
    }

    /// The affine map of the rays: `(base, du, dv)`, the ray of pixel (u, v)
    /// being `base + u du + v dv`. Anything linear in the ray is then
    /// `x0 + u xu + v xv` with three dot products per frame.
    #[inline]
    pub fn basis(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        (self.base, self.du, self.dv)
    }

    /// Direction of row `v`'s pixel at u = 0 and the per-column step.
    #[inline]
    pub fn row(&self, v: f64) -> (Vector3<f64>, Vector3<f64>) {
        (self.base + self.dv * v, self.du)
    }
}

/// Renders the label image of `scene` seen by camera `intr` at `t_world_cam`:
/// row-major `width x height` bytes, floor 0, the surface's label, or 255
/// (see the module doc). One ray per pixel centre, nearest surface wins.
pub fn render_labels(
    scene: &Scene,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Vec<u8> {
    let mut out = vec![UNKNOWN; intr.width as usize * intr.height as usize];
    render_labels_into(scene, intr, t_world_cam, opts, &mut out);
    out
}

/// [`render_labels`] into a caller's buffer (reused across frames).
///
/// # Panics
/// If `out.len()` is not `width * height`.
pub fn render_labels_into(
    scene: &Scene,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
    opts: &RenderOptions,
    out: &mut [u8],
) {
    let (w, h) = (intr.width as usize, intr.height as usize);
    assert_eq!(out.len(), w * h, "label buffer must be width * height");
    let rays = PixelRays::new(intr, t_world_cam);
    let view = scene.view(rays.origin);
    for (v, row) in out.chunks_exact_mut(w).enumerate() {
        let (mut d, step) = rays.row(v as f64);
        for px in row.iter_mut() {
            *px = view
                .cast(d, opts.max_distance)
                .map_or(opts.miss_label, |hit| hit.label);
            d += step;
        }
    }
}

/// A floor plan's labels in one call: walls `(id 1..=254, footprint)` in the
/// world frame from `z_bottom` to `z_top` metres, rendered scanline by
/// scanline ([`super::render_walls_into`]; the labels of [`render_labels`]).
/// Building the scene costs microseconds; keep a [`Scene`] yourself when
/// rendering many frames.
pub fn render_plan_labels(
    walls: &[(u8, Segment2)],
    z_bottom: f64,
    z_top: f64,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Result<Vec<u8>, SceneError> {
    let scene = Scene::from_walls(walls, z_bottom, z_top)?;
    let mut out = vec![UNKNOWN; intr.width as usize * intr.height as usize];
    super::render_walls_into(&scene, intr, t_world_cam, opts, &mut out, |_, _, _| {});
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::FLOOR;
    use nalgebra::{Matrix3, Point2, Rotation3, Translation3, UnitQuaternion};

    /// A camera at height `hc` looking along world +x, level.
    fn level_camera(hc: f64) -> Isometry3<f64> {
        // Columns: camera x (right) = world -y, camera y (down) = world -z, camera z = world x.
        let m = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Isometry3::from_parts(Translation3::new(0.0, 0.0, hc), r)
    }

    #[test]
    fn wall_bottom_row_matches_projection() {
        // A wall 3 m ahead, 2.5 m tall; camera 1 m up, level: the wall's foot is
        // at v = cy + fy * 1 / 3, its top at v = cy - fy * 1.5 / 3.
        let intr = Intrinsics::paper_dataset().scaled(480, 270);
        let wall = (
            7u8,
            Segment2::new(Point2::new(3.0, -10.0), Point2::new(3.0, 10.0)),
        );
        let labels = render_plan_labels(
            &[wall],
            0.0,
            2.5,
            &intr,
            &level_camera(1.0),
            &RenderOptions::default(),
        )
        .expect("valid");
        let foot = intr.cy + intr.fy / 3.0;
        let top = intr.cy - intr.fy * 1.5 / 3.0;
        let col = 240usize;
        for v in 0..270usize {
            let l = labels[v * 480 + col];
            let vf = v as f64;
            if vf > foot + 0.5 {
                assert_eq!(l, FLOOR, "row {v}");
            } else if vf < foot - 0.5 && vf > top + 0.5 {
                assert_eq!(l, 7, "row {v}");
            } else if vf < top - 0.5 {
                assert_eq!(l, UNKNOWN, "row {v}");
            }
        }
    }

    #[test]
    fn max_distance_makes_far_floor_unknown() {
        let intr = Intrinsics::paper_dataset().scaled(192, 108);
        let scene = Scene::from_walls(&[], 0.0, 2.5).expect("empty is valid");
        let opts = RenderOptions {
            max_distance: 5.0,
            ..RenderOptions::default()
        };
        let labels = render_labels(&scene, &intr, &level_camera(1.0), &opts);
        // Bottom row sees floor about 1.5 m away; just below the horizon is far.
        assert_eq!(labels[107 * 192 + 96], FLOOR);
        let horizon = intr.cy.round() as usize + 2;
        assert_eq!(labels[horizon * 192 + 96], UNKNOWN);
        // Above the horizon nothing is hit: the miss label.
        let sky = RenderOptions {
            miss_label: 77,
            ..RenderOptions::default()
        };
        let labels = render_labels(&scene, &intr, &level_camera(1.0), &sky);
        assert_eq!(labels[96], 77);
        assert_eq!(labels[107 * 192 + 96], FLOOR);
    }
}
