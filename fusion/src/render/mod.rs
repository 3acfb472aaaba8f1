//! "Which surface does this pixel see": the one renderer of floor plans.
//!
//! The world is a floor plane at z = 0 (z up) with vertical quads standing on
//! or above it (walls, the sides of furniture) and horizontal convex polygons
//! (tops of furniture). The simulator renders its ground-truth labels and its
//! camera images with it, and the fusion renders the estimated floor plan into
//! segmentation labels with it (docs/design.md §7.4), so both agree by construction.
//!
//! - [`Scene`] holds the surfaces; [`Scene::cast_brute`] is the reference ray
//!   cast (every surface tested).
//! - [`View`] is the fast cast for many rays from one origin (a camera centre):
//!   surfaces are binned by the azimuth interval they subtend from the origin
//!   ([`AngularIndex`]), sorted near to far, so a ray tests one or two
//!   surfaces and stops at the first one that cannot be beaten.
//! - [`render_labels`] renders a label image: 0 = floor, the surface's label
//!   (wall id 1..=254) for walls, 255 = unknown (nothing hit: ceiling, sky, or
//!   beyond the maximum distance). Nearest surface wins. One ray per pixel:
//!   the reference.
//! - [`render_walls_into`] renders the same labels scanline by scanline for
//!   walls standing on the floor (a floor plan): a row is a few spans whose
//!   ends are found with a multiply-add each, ~40x faster at 1920x1080.
//!
//! Frames: the world frame has z up and the floor at z = 0; camera poses are
//! `T_world_cam` mapping OpenCV camera coordinates (x right, y down, z forward)
//! into the world. Pixel coordinates are OpenCV's: integer values at pixel
//! centres.

mod angular;
mod labels;
mod raster;
mod scene;

pub use angular::{diamond_angle, AngularIndex};
pub use labels::{render_labels, render_labels_into, render_plan_labels, PixelRays, RenderOptions};
pub use raster::render_walls_into;
pub(crate) use raster::Linear;
pub use scene::{Cap, Hit, Scene, SceneError, Surface, VerticalQuad, View, FLOOR, UNKNOWN};
