//! Moving the traced outline onto the walls and closing edges it runs along.

use super::*;

/// Outline vertices within this distance (m) of a wall or a closing edge are
/// moved onto it.
pub(super) const SNAP_REACH: f64 = 0.125;

/// Moves the outline's vertices onto the wall lines and closing edges they
/// lie along. The outline runs through the centres of the free cells next to
/// a wall, half to one and a half cells inside it; on the wall itself the
/// region's area is unbiased. Only vertices on a wall's free side (its
/// `normal` points away from them) move onto it, so the free space seen
/// behind a thin wall is not folded onto its front; a vertex near two edges
/// that cross moves to their crossing (a corner).
pub(super) fn snap_to_edges(
    outline: &[Point2<f64>],
    edges: &[(Segment2, Option<Vector2<f64>>)],
) -> Vec<Point2<f64>> {
    outline
        .iter()
        .map(|v| {
            let near: Vec<&Segment2> = edges
                .iter()
                .filter(|(s, normal)| {
                    let d = s.direction();
                    let len = s.length();
                    if len < 1e-6 {
                        return false;
                    }
                    let t = d.dot(&(v - s.a));
                    let across = Vector2::new(-d.y, d.x).dot(&(v - s.a));
                    let front = normal.is_none_or(|n| n.dot(&(v - s.a)) <= 0.0);
                    t > -SNAP_REACH && t < len + SNAP_REACH && across.abs() <= SNAP_REACH && front
                })
                .map(|(s, _)| s)
                .collect();
            let project = |s: &Segment2| {
                let d = s.direction();
                s.a + d * d.dot(&(v - s.a))
            };
            match near.as_slice() {
                [] => *v,
                [s] => project(s),
                [s, rest @ ..] => rest
                    .iter()
                    .find_map(|o| {
                        line_crossing(s, o).filter(|x| (x - v).norm() <= 2.0 * SNAP_REACH)
                    })
                    .unwrap_or_else(|| project(s)),
            }
        })
        .collect()
}
