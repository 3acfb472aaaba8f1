//! The floor plan (docs/design.md §7.2, §7.3): walls with stable ids, corners where
//! walls meet, and the closed floor region of the explored area. The
//! segmentation rendered from it is in `segmentation` ([`render_plan`]).
//!
//! The region is the union of what the LiDAR saw: each keyframe's scan, in
//! angular order around the robot, is a star-shaped polygon of free floor;
//! they are counted into a free-space grid and the outer boundary of the
//! component holding the first keyframe is traced and simplified. Walls bound
//! it because the scans end on them. Three rules make it the floor of the
//! rooms driven through rather than of every beam's reach:
//! - openings the robot did not pass through are closed, between two walls'
//!   ends or, at the mouth of a side corridor whose walls end staggered,
//!   straight across where the shorter one ends; slots under 0.2 m (two
//!   pieces of a wall offset by a recess) always;
//! - the floor hidden behind a convex corner of the room, which the free
//!   space seen beyond it encloses, is filled ([`PlanBuilder`]'s shadow
//!   fill, assuming the hidden wall turns at a right angle);
//! - the outline is moved onto the walls and closing edges it runs along
//!   (it is traced through the centres of the free cells next to them).
//!
//! Walls are long, straight and at the boundary of the free space. From the
//! wall map's confirmed walls the plan keeps those that
//! - are not seen through: clutter stands inside the room and the space
//!   behind it is seen free from elsewhere (a thin wall's other face, a
//!   parallel wall facing the other way just behind it, keeps it a wall);
//! - the robot did not drive through;
//! - lie on the outer boundary of the free space (islands inside it, the
//!   faces of furniture and boxes, are not walls of the room).
//!
//! Collinear pieces of a wall are joined across gaps nothing was seen
//! through (the shadow of a pillar).
//!
//! Corners are the intersections of walls that meet ([`find_corners`]), the
//! two ends of a step between parallel walls whose connecting wall the LiDAR
//! saw too little of to fit ([`find_steps`], kept when the connector lies on
//! the boundary of the free space), convex corners at wall ends the free
//! space wraps around, and corners hidden from the LiDAR (furniture standing
//! in them) where two walls' lines meet behind unseen extensions.

pub use super::segmentation::render_plan;
pub use super::segmentation::render_plan_per_pixel;
use crate::align::extrinsic::unmirror_point;
use crate::flood::flood_fill_4;
use crate::geometry::{Se2, Segment2};
use crate::lidar::corners::{find_corners, find_steps, CornerParams, Step};
use crate::lidar::wall_map::{Wall, WallMap};
use nalgebra::{Point2, Vector2};
use serde::Serialize;
use std::collections::HashSet;

mod builder;
mod grid;
mod openings;
mod shadows;
mod snap;

use crate::geometry::{line_crossing, simplify_closed};
pub use builder::PlanBuilder;
use grid::{FreeGrid, PathCells};
use openings::{closed_openings, is_twin};
use shadows::{
    ConvexEnd, HIDDEN_CORNER_OVERLAP, HIDDEN_CORNER_REACH, SHADOW_BODY, SHADOW_DEPTH, SHADOW_WIDTH,
};
use snap::snap_to_edges;

/// Floor plan extraction parameters.
#[derive(Debug, Clone)]
pub struct PlanParams {
    /// Walls need this many supporting keyframes to enter the plan.
    pub min_wall_support: u32,
    /// Walls shorter than this (m) are left out of the plan.
    pub min_wall_length: f64,
    /// Corner detection.
    pub corners: CornerParams,
    /// Free-space grid cell (m).
    pub cell: f64,
    /// Returns beyond this range (m) do not extend the region (glass, openings).
    pub max_range: f64,
    /// Douglas-Peucker tolerance for the region outline (m).
    pub simplify: f64,
    /// Maximum region vertices (the IPC message holds 1024).
    pub max_region_vertices: usize,
    /// Openings between wall ends up to this width (m) that the robot did not
    /// pass through close the region (a doorway into a room it only looked into).
    pub max_opening: f64,
    /// Fill the floor hidden behind convex corners of the room where seen
    /// floor encloses it (a room seen only past a corridor's corner).
    pub fill_shadows: bool,
    /// How far behind a wall (m, along its normal, away from the free space
    /// it was seen from) the space is probed: a wall is at the boundary of
    /// the free space, clutter stands inside it and is seen around.
    pub see_through_depth: f64,
    /// A probe counts as seen through when at least this many scans saw it free.
    pub see_through_scans: u16,
    /// Walls seen through over more than this share of their length are
    /// clutter (furniture, boxes, a moved bin), not walls.
    pub max_see_through: f64,
    /// A parallel wall facing the other way within this distance behind a
    /// wall is its other face (a thin wall between two explored spaces), so
    /// free space behind it does not make it clutter (m).
    pub twin_distance: f64,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            min_wall_support: 2,
            min_wall_length: 0.3,
            // Walls of a real scan often stop short of their corner (dark
            // corners, occlusion by clutter): allow a wider gap than the
            // per-scan default.
            corners: CornerParams {
                max_gap: 0.8,
                ..CornerParams::default()
            },
            cell: 0.05,
            max_range: 8.0,
            simplify: 0.05,
            max_region_vertices: 1024,
            max_opening: 2.5,
            fill_shadows: true,
            see_through_depth: 0.2,
            see_through_scans: 2,
            max_see_through: 0.5,
            twin_distance: 0.35,
        }
    }
}

/// A wall of the floor plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlanWall {
    /// Stable id 1..=254 (also its segmentation label).
    pub id: u32,
    /// Endpoints in the world frame (m).
    pub segment: Segment2,
    /// Keyframes that observed it.
    pub support: u32,
}

/// The floor plan in the world frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FloorPlan {
    /// Walls.
    pub walls: Vec<PlanWall>,
    /// Corners (m).
    pub corners: Vec<Point2<f64>>,
    /// Closed polygon of the explored floor (m), last vertex joins the first.
    pub region: Vec<Point2<f64>>,
}

/// The segmentation label of what is seen beyond the mapped walls (through
/// an opening, above the horizon): a wall of no mapped plane. Wall planes
/// are labelled 1..=253.
pub const BEYOND_LABEL: u8 = 254;

/// A wall is on the boundary of the free space where the region's outline
/// passes within this distance of it (m)...
const BOUNDARY_REACH: f64 = 0.2;
/// ... along at least this share of its length ...
const BOUNDARY_SHARE: f64 = 0.3;
/// ... or at least this length (m).
const BOUNDARY_LENGTH: f64 = 1.0;

/// Collinear pieces of a wall at most this far apart (m) are joined across
/// a gap nothing was seen through.
const BRIDGE_GAP: f64 = 1.5;

/// A gap between wall ends with a wall behind it closer than this (m) is an
/// alcove of the room, not an opening to close.
const MAX_ALCOVE_DEPTH: f64 = 1.5;

/// Walls closer than this in direction (rad) may lie on one plane.
const PLANE_ANGLE: f64 = 0.087;
/// Walls on one plane are at most this far apart across (m): a door or a
/// radiator recessed into a wall is part of the wall's plane.
const PLANE_OFFSET: f64 = 0.25;
/// ... and leave at most this gap along the plane between them (m).
const PLANE_GAP: f64 = 1.2;

impl FloorPlan {
    /// The walls as the segmentation labels them (`(label, footprint)`, for
    /// [`crate::render::render_plan_labels`]): walls on one plane (parallel,
    /// at most `PLANE_OFFSET` apart across, `PLANE_GAP` along) carry the label
    /// of the oldest of them, the plane's id, so a wall plane with a recess
    /// is one plane as in the ground truth of the paper's data; the short
    /// step between two offset pieces of a plane is added with the plane's
    /// label so no floor shows through between them.
    pub fn label_walls(&self) -> Vec<(u8, Segment2)> {
        let n = self.walls.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut steps: Vec<(usize, Segment2)> = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&self.walls[i].segment, &self.walls[j].segment);
                let Some(step) = plane_step(a, b) else {
                    continue;
                };
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
                if let Some(s) = step {
                    steps.push((i, s));
                }
            }
        }
        // The label of a plane: its oldest (smallest) wall id.
        let mut label = vec![u32::MAX; n];
        for i in 0..n {
            let r = root(&mut parent, i);
            label[r] = label[r].min(self.walls[i].id);
        }
        let of =
            |p: &mut [usize], i: usize| label[root(p, i)].clamp(1, BEYOND_LABEL as u32 - 1) as u8;
        let mut out: Vec<(u8, Segment2)> = (0..n)
            .map(|i| (of(&mut parent, i), self.walls[i].segment))
            .collect();
        for (i, s) in steps {
            out.push((of(&mut parent, i), s));
        }
        out
    }
}

/// Whether two walls lie on one plane (`None` if not); with the step between
/// them when they are offset across it.
fn plane_step(a: &Segment2, b: &Segment2) -> Option<Option<Segment2>> {
    if a.length() < 1e-6 || b.length() < 1e-6 {
        return None;
    }
    let da = a.direction();
    if da.dot(&b.direction()).abs() < PLANE_ANGLE.cos() {
        return None;
    }
    let normal = nalgebra::Vector2::new(-da.y, da.x);
    let across = |p: &Point2<f64>| normal.dot(&(p - a.a));
    let offset = 0.5 * (across(&b.a) + across(&b.b));
    if offset.abs() > PLANE_OFFSET {
        return None;
    }
    let along = |p: &Point2<f64>| da.dot(&(p - a.a));
    let (a0, a1) = (0.0, a.length());
    let (b0, b1) = (along(&b.a).min(along(&b.b)), along(&b.a).max(along(&b.b)));
    let gap = (b0 - a1).max(a0 - b1);
    if gap > PLANE_GAP {
        return None;
    }
    if offset.abs() < 0.04 {
        return Some(None);
    }
    // The step joins the facing ends: a's end towards b, b's end towards a.
    let (b_lo, b_hi) = if along(&b.a) <= along(&b.b) {
        (b.a, b.b)
    } else {
        (b.b, b.a)
    };
    let (pa, pb) = if b0 + b1 > a0 + a1 {
        (a.b, b_lo)
    } else {
        (a.a, b_hi)
    };
    Some(Some(Segment2::new(pa, pb)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::polygon_area;

    #[test]
    fn a_recessed_piece_of_a_wall_is_on_its_plane() {
        let wall = |id, a: (f64, f64), b: (f64, f64)| PlanWall {
            id,
            segment: Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1)),
            support: 5,
        };
        let plan = FloorPlan {
            walls: vec![
                // A wall at x = 1 with a piece recessed 0.17 m (a door), and
                // the wall across the corridor.
                wall(3, (1.0, 0.0), (1.0, 5.5)),
                wall(9, (0.83, 5.5), (0.83, 7.4)),
                wall(4, (3.4, 0.0), (3.4, 7.4)),
            ],
            ..FloorPlan::default()
        };
        let labels = plan.label_walls();
        assert_eq!(labels[0].0, 3);
        assert_eq!(labels[1].0, 3, "the recessed piece takes the plane's id");
        assert_eq!(labels[2].0, 4);
        // The step between the two pieces closes the gap with the plane's label.
        assert_eq!(labels.len(), 4);
        let (l, step) = labels[3];
        assert_eq!(l, 3);
        assert!((step.length() - 0.17).abs() < 1e-9, "{step:?}");
    }

    #[test]
    fn the_path_of_a_loop_driven_again_does_not_grow() {
        // A 3 m x 2 m rectangle driven ten times, keyframes 0.13 m apart,
        // each lap a little off the last (noise below a cell).
        let corners = [(0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (0.0, 2.0), (0.0, 0.0)];
        let mut path = PathCells::new(0.05);
        let mut sizes = Vec::new();
        for lap in 0..10 {
            let jitter = 0.004 * f64::from(lap % 3);
            for c in corners.windows(2) {
                let a: Point2<f64> = Point2::new(c[0].0, c[0].1);
                let b: Point2<f64> = Point2::new(c[1].0, c[1].1);
                let n = ((b - a).norm() / 0.13).ceil() as usize;
                for k in 0..n {
                    let p = a + (b - a) * (k as f64 / n as f64);
                    path.push(&Point2::new(p.x + 0.011 + jitter, p.y + 0.013 + jitter));
                }
            }
            sizes.push(path.order.len());
        }
        // About one step per cell of the 10 m perimeter.
        assert!((190..=260).contains(&sizes[0]), "{sizes:?}");
        assert!(sizes[9] <= sizes[0] + 10, "{sizes:?}");
        // Crossings: a doorway across the bottom edge is crossed, a wall
        // inside the loop and one outside it are not.
        let seg = |a: (f64, f64), b: (f64, f64)| {
            Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1))
        };
        assert!(path.crosses(&seg((1.5, -0.4), (1.5, 0.4))));
        assert!(path.crosses(&seg((2.6, 1.0), (3.4, 1.2))));
        assert!(!path.crosses(&seg((1.0, 0.5), (2.0, 1.5))));
        assert!(!path.crosses(&seg((-0.5, -0.5), (3.5, -0.5))));
    }

    #[test]
    fn region_of_a_square_room() {
        // A robot at the centre of a 4 m x 4 m room sees its walls.
        let mut pts = Vec::new();
        for k in 0..720 {
            let a = k as f64 * std::f64::consts::TAU / 720.0;
            let (s, c) = a.sin_cos();
            let r = (2.0 / c.abs()).min(2.0 / s.abs());
            pts.push(Point2::new(r * c, r * s));
        }
        let mut b = PlanBuilder::new(PlanParams::default());
        b.add_scan(&Se2::identity(), &pts);
        let plan = b.plan(&WallMap::new(Default::default()), false);
        let area = polygon_area(&plan.region);
        assert!((area - 16.0).abs() < 0.5, "area {area}");
        assert!(plan.region.len() <= 40, "{} vertices", plan.region.len());
    }
}
