//! Openings the robot did not pass through, closed between walls' ends.

use super::*;

/// Whether `b` is the other face of the thin wall `a`: parallel, facing the
/// other way, behind `a` within `max_distance`, overlapping along it.
pub(super) fn is_twin(a: &Wall, b: &Wall, max_distance: f64) -> bool {
    if a.normal.dot(&b.normal) > -15f64.to_radians().cos() {
        return false;
    }
    let mid = Point2::from((b.segment.a.coords + b.segment.b.coords) * 0.5);
    let behind = a.normal.dot(&mid.coords) - a.offset;
    if !(0.0..=max_distance).contains(&behind) {
        return false;
    }
    let dir = a.segment.direction();
    let (a0, a1) = (dir.dot(&a.segment.a.coords), dir.dot(&a.segment.b.coords));
    let (b0, b1) = (dir.dot(&b.segment.a.coords), dir.dot(&b.segment.b.coords));
    a0.max(a1).min(b0.max(b1)) - a0.min(a1).max(b0.min(b1)) > 0.0
}

/// Wall ends closer than this (m) are a slot no one passes through (two
/// pieces of a wall offset by a recess, a door frame): closed without the
/// opening tests, so beams through the slot do not leak the region.
pub(super) const SLOT_WIDTH: f64 = 0.2;

/// The foot on wall `b` of the perpendicular from the end `p` of wall `a`,
/// when the two walls are parallel and face each other and the foot lies
/// within `b`: `b` reaches further than `a` there, and the opening between
/// them (the mouth of a side corridor, one wall longer than the other) is
/// where `a` ends, straight across. An edge from `p` to an end of `b`
/// instead would leave the triangle between them in the region.
pub(super) fn jamb_foot(a: &Wall, p: Point2<f64>, b: &Wall) -> Option<Point2<f64>> {
    if a.normal.dot(&b.normal) > -(10f64.to_radians().cos()) {
        return None;
    }
    let d = b.segment.direction();
    let t = d.dot(&(p - b.segment.a));
    (t > 0.05 && t < b.segment.length() - 0.05).then(|| b.segment.a + d * t)
}

/// Openings to close, narrowest first, no wider than `max_width`, that the
/// robot's path does not cross: edges between the ends of two different
/// walls (each end used once), and edges from a wall's end straight across
/// onto a facing parallel wall that reaches further ([`jamb_foot`]; only the
/// end is used). Slots narrower than [`SLOT_WIDTH`] are always closed.
pub(super) fn closed_openings(walls: &[Wall], path: &PathCells, max_width: f64) -> Vec<Segment2> {
    let ends: Vec<(usize, Point2<f64>)> = walls
        .iter()
        .enumerate()
        .flat_map(|(i, w)| [(i, w.segment.a), (i, w.segment.b)])
        .collect();
    // (width, end, other end if any, edge)
    let mut pairs: Vec<(f64, usize, Option<usize>, Segment2)> = Vec::new();
    for (x, (wi, p)) in ends.iter().enumerate() {
        for (y, (wj, q)) in ends.iter().enumerate().skip(x + 1) {
            let d = (p - q).norm();
            if wi != wj && d <= max_width {
                pairs.push((d, x, Some(y), Segment2::new(*p, *q)));
            }
        }
        for (j, b) in walls.iter().enumerate() {
            if j == *wi {
                continue;
            }
            if let Some(f) = jamb_foot(&walls[*wi], *p, b) {
                let d = (f - p).norm();
                if d <= max_width {
                    pairs.push((d, x, None, Segment2::new(*p, f)));
                }
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut used = vec![false; ends.len()];
    let mut out = Vec::new();
    for (d, x, y, gap) in pairs {
        if used[x] || y.is_some_and(|y| used[y]) {
            continue;
        }
        let take = |used: &mut [bool]| {
            used[x] = true;
            if let Some(y) = y {
                used[y] = true;
            }
        };
        if d < SLOT_WIDTH {
            take(&mut used);
            out.push(gap);
            continue;
        }
        let crossed = path.crosses(&gap);
        // A wall across the back of the gap, close behind it, makes it an
        // alcove or a recess of the room, not an opening.
        // (A jamb edge is between facing walls: no back.)
        let behind = walls[ends[x].0].normal
            + y.map_or(-walls[ends[x].0].normal, |y| walls[ends[y].0].normal);
        let gd = gap.direction();
        let alcove = behind.norm() > 1e-6
            && walls.iter().enumerate().any(|(k, w)| {
                if k == ends[x].0
                    || y.is_some_and(|y| k == ends[y].0)
                    || w.segment.direction().dot(&gd).abs() < 15f64.to_radians().cos()
                {
                    return false;
                }
                let mid = Point2::from((w.segment.a.coords + w.segment.b.coords) * 0.5);
                let t = gd.dot(&(mid - gap.a));
                let depth = (mid - gap.a - gd * t).dot(&behind.normalize());
                t > 0.0 && t < gap.length() && depth > 0.1 && depth < MAX_ALCOVE_DEPTH
            });
        if !crossed && !alcove {
            take(&mut used);
            out.push(gap);
        }
    }
    out
}
