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
    /// Steps: two parallel walls facing the same way, offset across by
    /// `min_step..=max_step` (m), whose facing ends lie across from each
    /// other within `max_step_misalign` (m) along the walls, are joined by a
    /// wall between them (often too short or too oblique for the LiDAR to
    /// fit a line to: a notch, a pillar's face), with a corner at each end.
    pub min_step: f64,
    /// Largest step across (m).
    pub max_step: f64,
    /// Largest distance along the walls between the facing ends (m).
    pub max_step_misalign: f64,
}

impl Default for CornerParams {
    fn default() -> Self {
        Self {
            min_angle: 30f64.to_radians(),
            max_gap: 0.4,
            min_step: 0.25,
            max_step: 1.5,
            max_step_misalign: 0.3,
        }
    }
}

/// A step between two parallel walls (see [`CornerParams::min_step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The wall joining them, from the corner on the first wall to the one on
    /// the second.
    pub connector: crate::geometry::Segment2,
    /// Ids of the two walls, in the order of the connector's ends.
    pub walls: [u32; 2],
}

/// Steps between parallel walls facing the same way (see
/// [`CornerParams::min_step`]); the caller checks that a connector lies on
/// the boundary of the free space.
pub fn find_steps<'a>(
    walls: impl IntoIterator<Item = &'a Wall>,
    params: &CornerParams,
) -> Vec<Step> {
    let walls: Vec<&Wall> = walls.into_iter().collect();
    let mut out = Vec::new();
    for (i, a) in walls.iter().enumerate() {
        for b in walls.iter().skip(i + 1) {
            if a.normal.dot(&b.normal) < 10f64.to_radians().cos() {
                continue;
            }
            let n = a.normal;
            let across = 0.5 * (n.dot(&b.segment.a.coords) + n.dot(&b.segment.b.coords)) - a.offset;
            if across.abs() < params.min_step || across.abs() > params.max_step {
                continue;
            }
            let dir = nalgebra::Vector2::new(-n.y, n.x);
            let span = |w: &Wall| {
                let (s, e) = (dir.dot(&w.segment.a.coords), dir.dot(&w.segment.b.coords));
                (s.min(e), s.max(e))
            };
            let ((a0, a1), (b0, b1)) = (span(a), span(b));
            // Facing ends: a's end towards b and b's end towards a.
            let (ta, tb) = if b0 + b1 > a0 + a1 {
                (a1, b0)
            } else {
                (a0, b1)
            };
            if (ta - tb).abs() > params.max_step_misalign {
                continue;
            }
            let t = 0.5 * (ta + tb);
            let on = |w: &Wall| Point2::from(w.normal * w.offset + dir * t);
            out.push(Step {
                connector: crate::geometry::Segment2::new(on(a), on(b)),
                walls: [a.id, b.id],
            });
        }
    }
    out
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
