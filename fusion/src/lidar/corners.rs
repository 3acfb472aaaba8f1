//! Corners where walls meet: the intersection of two non-parallel walls'
//! lines, kept when it lies near both walls and at an end of at least one
//! (an L corner or a T junction; two walls that merely cross far from their
//! ends do not meet). These are the "LiDAR corners" the paper's earlier method
//! matched against image line intersections and the wall intersections its
//! floor-plan RMSE is measured on.

use super::wall_map::Wall;
use nalgebra::Point2;

/// Parameters of [`find_corners`].
#[derive(Debug, Clone, PartialEq)]
pub struct CornerParams {
    /// Minimum angle between the two walls (rad).
    pub min_angle: f64,
    /// Maximum distance from the intersection to each wall segment (m): how
    /// far a wall may stop short of the corner (occlusion, a dark corner).
    pub max_gap: f64,
}

impl Default for CornerParams {
    fn default() -> Self {
        Self {
            min_angle: 30f64.to_radians(),
            max_gap: 0.4,
        }
    }
}

/// A corner of the floor plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Intersection point, map frame.
    pub point: Point2<f64>,
    /// Ids of the two walls, smaller first.
    pub walls: [u32; 2],
    /// Angle between the walls' lines, in (0, pi/2] (rad).
    pub angle: f64,
}

/// Corners between every pair of walls that meet.
pub fn find_corners<'a>(
    walls: impl IntoIterator<Item = &'a Wall>,
    params: &CornerParams,
) -> Vec<Corner> {
    let walls: Vec<&Wall> = walls.into_iter().collect();
    let mut out = Vec::new();
    for (i, a) in walls.iter().enumerate() {
        for b in walls.iter().skip(i + 1) {
            let cross = a.normal.x * b.normal.y - a.normal.y * b.normal.x;
            let angle = cross.abs().min(1.0).asin();
            if angle < params.min_angle {
                continue;
            }
            // Solve n_a . x = o_a, n_b . x = o_b.
            let x = (a.offset * b.normal.y - b.offset * a.normal.y) / cross;
            let y = (a.normal.x * b.offset - b.normal.x * a.offset) / cross;
            let p = Point2::new(x, y);
            if a.segment.distance_to(p) > params.max_gap
                || b.segment.distance_to(p) > params.max_gap
            {
                continue;
            }
            let end =
                |w: &Wall| (p - w.segment.a).norm().min((p - w.segment.b).norm()) <= params.max_gap;
            if !(end(a) || end(b)) {
                continue;
            }
            out.push(Corner {
                point: p,
                walls: [a.id.min(b.id), a.id.max(b.id)],
                angle,
            });
        }
    }
    out
}
