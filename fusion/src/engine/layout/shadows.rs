//! The floor hidden behind a convex corner of the room and corners hidden
//! from the LiDAR: the convex ends and the reach of the fill.

use super::*;

/// A wall end the free space wraps around (a convex corner of the room).
#[derive(Debug, Clone, Copy)]
pub(super) struct ConvexEnd {
    pub(super) point: Point2<f64>,
    /// Unit direction along the wall, towards and past the end.
    pub(super) along: Vector2<f64>,
    /// The wall's normal: from its free side into and behind it.
    pub(super) behind: Vector2<f64>,
}

/// How far from a convex corner (m, across the wall's line) its shadow is
/// filled ...
pub(super) const SHADOW_WIDTH: f64 = 5.0;
/// ... and how far past the corner (m, along it) seen floor must bound it.
pub(super) const SHADOW_DEPTH: f64 = 3.0;
/// The first this many metres across are the wall's own body.
pub(super) const SHADOW_BODY: f64 = 0.15;

/// Walls are extended at most this far (m) to a corner hidden from the
/// LiDAR ([`PlanBuilder::hidden_corners`]).
pub(super) const HIDDEN_CORNER_REACH: f64 = 3.0;
/// A wall running past the crossing by up to this much (m) still ends there.
pub(super) const HIDDEN_CORNER_OVERLAP: f64 = 0.05;
