//! The paper's evaluation metrics (section III), as pure functions.
//!
//! How each is computed (also in docs/design.md §9.2):
//! - Segmentation pixel accuracy: the ground truth (`segmentGT/gtN.png`, gray
//!   levels in steps of 50: 0 = floor, each wall plane its own level; edges
//!   anti-aliased) is snapped to the nearest level. *Floor/wall accuracy* is
//!   the share of pixels whose floor-or-wall class agrees. *Plane accuracy* is
//!   the share of pixels whose plane agrees after each predicted wall id is
//!   matched to the ground-truth level it overlaps most (one-to-one, greedily by
//!   overlap). Unknown predictions (255) count as wrong.
//!   The ground truth reuses its five wall levels: in one image two different
//!   walls may share a level (non-cluttered frame 106: the corridor's left
//!   wall and the far wall on the right are both 250), and a one-to-one
//!   match of ids to levels then scores one of them wrong however it is
//!   labelled. *Plane accuracy by region* ([`region_plane_accuracy`]) takes
//!   each 4-connected region of one level as a plane instead, and matches
//!   each predicted id to regions of a single level (one id may take several
//!   regions of its level: a wall cut in two by an occluder) and each region
//!   to one id, greedily by overlap. A plane split between two ids still
//!   loses the smaller part.
//! - Floor plan: the generated plan is registered to the ground-truth plan (a
//!   rigid 2D motion; the ground truth is in a frame of its own) by hypotheses
//!   from wall-to-wall matches scored by the truncated point-to-wall distance,
//!   refined by point-to-segment ICP.
//! - RMSE of wall intersections: over the ground-truth corners (shared
//!   endpoints of consecutive ground-truth segments that turn), the distance to
//!   the nearest generated corner after registration.
//! - F-score of the floor area, `2|A∩B| / (|A|+|B|)`, on a raster of the two
//!   closed regions after registration (default 2 cm cells). The ground-truth
//!   region is the polygon through its wall chains in file order, each gap
//!   (an opening) closed by a straight edge.

use crate::geometry::{Se2, Segment2};
use nalgebra::{Matrix2, Point2, Vector2};

/// Snaps a ground-truth gray level to its plane level (multiples of 50).
pub fn snap_gt_level(v: u8) -> u8 {
    (((v as u32 + 25) / 50) * 50).min(250) as u8
}

/// Segmentation scores for one image.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SegmentationScore {
    /// Share of pixels with the right floor-or-wall class.
    pub floor_wall_accuracy: f64,
    /// Share of pixels with the right plane after matching wall ids.
    pub plane_accuracy: f64,
    /// Pixels compared.
    pub pixels: usize,
}

/// Scores predicted labels (0 floor, 1..=254 wall id, 255 unknown) against a
/// ground-truth gray image of the same size.
pub fn score_segmentation(pred: &[u8], gt_gray: &[u8]) -> SegmentationScore {
    let n = pred.len().min(gt_gray.len());
    if n == 0 {
        return SegmentationScore::default();
    }
    let mut fw = 0usize;
    // overlap[pred id][gt level index]
    let mut overlap = vec![[0usize; 6]; 256];
    for (&p, &g) in pred.iter().zip(gt_gray.iter()).take(n) {
        let gl = snap_gt_level(g);
        let p_floor = p == 0;
        let g_floor = gl == 0;
        if p != 255 && p_floor == g_floor {
            fw += 1;
        }
        overlap[p as usize][(gl / 50) as usize] += 1;
    }
    // Greedy one-to-one matching of wall ids to wall levels by overlap.
    let mut pairs: Vec<(usize, usize, usize)> = Vec::new();
    for (id, row) in overlap.iter().enumerate().take(255).skip(1) {
        for (lvl, &c) in row.iter().enumerate().skip(1) {
            if c > 0 {
                pairs.push((c, id, lvl));
            }
        }
    }
    pairs.sort_unstable_by_key(|p| std::cmp::Reverse(p.0));
    let mut id_used = [false; 256];
    let mut lvl_used = [false; 6];
    let mut plane = overlap[0][0]; // floor predicted as floor
    for (c, id, lvl) in pairs {
        if !id_used[id] && !lvl_used[lvl] {
            id_used[id] = true;
            lvl_used[lvl] = true;
            plane += c;
        }
    }
    SegmentationScore {
        floor_wall_accuracy: fw as f64 / n as f64,
        plane_accuracy: plane as f64 / n as f64,
        pixels: n,
    }
}

/// Plane accuracy against the ground truth's wall regions (the module's
/// notes): `pred` holds labels (0 floor, 1..=254 wall id, 255 unknown) and
/// `gt_gray` the ground-truth gray image, both `width` pixels wide, row-major.
pub fn region_plane_accuracy(pred: &[u8], gt_gray: &[u8], width: usize) -> f64 {
    let n = pred.len().min(gt_gray.len());
    if n == 0 || width == 0 {
        return 0.0;
    }
    let level: Vec<u8> = gt_gray[..n].iter().map(|g| snap_gt_level(*g)).collect();
    // 4-connected regions of one wall level.
    const NONE: u32 = u32::MAX;
    let mut region = vec![NONE; n];
    let mut region_level: Vec<u8> = Vec::new();
    for start in 0..n {
        if level[start] == 0 || region[start] != NONE {
            continue;
        }
        let id = region_level.len() as u32;
        let l = level[start];
        region_level.push(l);
        let height = n.div_ceil(width);
        crate::flood::flood_fill_4(width, height, start, |j| {
            let take = j < n && region[j] == NONE && level[j] == l;
            if take {
                region[j] = id;
            }
            take
        });
    }
    let mut overlap: std::collections::HashMap<(u8, u32), usize> = Default::default();
    let mut correct = 0usize;
    for i in 0..n {
        let p = pred[i];
        if level[i] == 0 {
            correct += usize::from(p == 0);
        } else if p != 0 && p != 255 {
            *overlap.entry((p, region[i])).or_default() += 1;
        }
    }
    let mut pairs: Vec<((u8, u32), usize)> = overlap.into_iter().collect();
    // Largest overlap first; ties in a fixed order.
    pairs.sort_unstable_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut region_used = vec![false; region_level.len()];
    let mut id_level: [Option<u8>; 256] = [None; 256];
    for ((id, r), c) in pairs {
        let l = region_level[r as usize];
        if region_used[r as usize] || id_level[id as usize].is_some_and(|x| x != l) {
            continue;
        }
        region_used[r as usize] = true;
        id_level[id as usize] = Some(l);
        correct += c;
    }
    correct as f64 / n as f64
}

/// Least-squares rigid motion mapping `src[i]` onto `dst[i]` (2D Kabsch).
pub fn rigid_fit(src: &[Point2<f64>], dst: &[Point2<f64>]) -> Option<Se2> {
    let n = src.len().min(dst.len());
    if n < 2 {
        return None;
    }
    let cs = src
        .iter()
        .take(n)
        .fold(Vector2::zeros(), |a, p| a + p.coords)
        / n as f64;
    let cd = dst
        .iter()
        .take(n)
        .fold(Vector2::zeros(), |a, p| a + p.coords)
        / n as f64;
    let mut h = Matrix2::zeros();
    for (s, d) in src.iter().zip(dst.iter()).take(n) {
        h += (s.coords - cs) * (d.coords - cd).transpose();
    }
    // For 2D the optimal angle is atan2(sum cross, sum dot).
    let theta = (h[(0, 1)] - h[(1, 0)]).atan2(h[(0, 0)] + h[(1, 1)]);
    let r = Se2::new(0.0, 0.0, theta);
    let t = cd - r.apply(Point2::from(cs)).coords;
    Some(Se2::new(t.x, t.y, theta))
}

fn sample_walls(walls: &[Segment2], step: f64) -> Vec<Point2<f64>> {
    let mut out = Vec::new();
    for w in walls {
        let n = (w.length() / step).ceil().max(1.0) as usize;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            out.push(w.a + (w.b - w.a) * t);
        }
    }
    out
}

fn nearest_on(walls: &[Segment2], p: Point2<f64>) -> (f64, Point2<f64>) {
    let mut best = (f64::INFINITY, p);
    for w in walls {
        let d = w.b - w.a;
        let l2 = d.norm_squared();
        let t = if l2 > 0.0 {
            ((p - w.a).dot(&d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = w.a + d * t;
        let dist = (p - q).norm();
        if dist < best.0 {
            best = (dist, q);
        }
    }
    best
}

fn truncated_cost(points: &[Point2<f64>], t: &Se2, truth: &[Segment2], cap: f64) -> f64 {
    points
        .iter()
        .map(|p| nearest_on(truth, t.apply(*p)).0.min(cap).powi(2))
        .sum::<f64>()
        / points.len().max(1) as f64
}

/// Registers a generated plan to the ground truth: the rigid motion that maps
/// generated coordinates into the ground truth's frame.
pub fn register_plans(generated: &[Segment2], truth: &[Segment2]) -> Option<Se2> {
    let gen: Vec<Segment2> = generated
        .iter()
        .copied()
        .filter(|w| w.length() > 0.3)
        .collect();
    if gen.is_empty() || truth.is_empty() {
        return None;
    }
    let pts = sample_walls(&gen, 0.10);
    // Coarse sample for hypothesis scoring.
    let coarse: Vec<Point2<f64>> = pts
        .iter()
        .step_by(4.max(pts.len() / 150))
        .copied()
        .collect();
    let mut best: Option<(f64, Se2)> = None;
    for g in &gen {
        for w in truth.iter().filter(|w| w.length() > 0.3) {
            for flip in [false, true] {
                let (wa, wb) = if flip { (w.b, w.a) } else { (w.a, w.b) };
                let ang_g = (g.b - g.a).y.atan2((g.b - g.a).x);
                let ang_w = (wb - wa).y.atan2((wb - wa).x);
                let theta = ang_w - ang_g;
                let rot = Se2::new(0.0, 0.0, theta);
                // Anchor the midpoints and both endpoint pairs: the slide
                // along the wall is decided by the score.
                let anchors = [
                    (
                        Point2::from((g.a.coords + g.b.coords) * 0.5),
                        Point2::from((wa.coords + wb.coords) * 0.5),
                    ),
                    (g.a, wa),
                    (g.b, wb),
                ];
                for (ga, ta) in anchors {
                    let t = ta - rot.apply(ga);
                    let cand = Se2::new(t.x, t.y, theta);
                    let c = truncated_cost(&coarse, &cand, truth, 0.5);
                    if best.as_ref().is_none_or(|b| c < b.0) {
                        best = Some((c, cand));
                    }
                }
            }
        }
    }
    let (_, mut t) = best?;
    // Point-to-segment ICP refinement with a shrinking gate.
    for gate in [0.5, 0.3, 0.2, 0.1, 0.1, 0.05, 0.05] {
        let mut src = Vec::new();
        let mut dst = Vec::new();
        for p in &pts {
            let q = t.apply(*p);
            let (d, n) = nearest_on(truth, q);
            if d < gate {
                src.push(*p);
                dst.push(n);
            }
        }
        match rigid_fit(&src, &dst) {
            Some(n) if src.len() >= 10 => t = n,
            _ => break,
        }
    }
    Some(t)
}

/// Ground-truth corners: endpoints shared by consecutive segments that turn
/// (more than 20 degrees).
pub fn truth_corners(truth: &[Segment2]) -> Vec<Point2<f64>> {
    let mut out: Vec<Point2<f64>> = Vec::new();
    for (i, a) in truth.iter().enumerate() {
        for b in truth.iter().skip(i + 1) {
            for (pa, pb) in [(a.a, b.a), (a.a, b.b), (a.b, b.a), (a.b, b.b)] {
                if (pa - pb).norm() < 0.02 {
                    let c = a.direction().dot(&b.direction()).abs();
                    if c < 20f64.to_radians().cos() && !out.iter().any(|o| (o - pa).norm() < 0.02) {
                        out.push(pa);
                    }
                }
            }
        }
    }
    out
}

/// RMSE over `truth` corners of the distance to the nearest generated corner
/// mapped by `t`; `None` without corners.
pub fn corner_rmse(generated: &[Point2<f64>], truth: &[Point2<f64>], t: &Se2) -> Option<f64> {
    if generated.is_empty() || truth.is_empty() {
        return None;
    }
    let mapped: Vec<Point2<f64>> = generated.iter().map(|p| t.apply(*p)).collect();
    let sum: f64 = truth
        .iter()
        .map(|c| {
            mapped
                .iter()
                .map(|m| (m - c).norm_squared())
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    Some((sum / truth.len() as f64).sqrt())
}

/// The ground-truth floor region: the wall chains (runs of segments that
/// share endpoints) joined into one closed polygon, each gap (an opening)
/// closed by a straight edge. From the first chain, the next is the unused
/// chain, in either direction, whose start is nearest to the current end.
pub fn truth_region(truth: &[Segment2]) -> Vec<Point2<f64>> {
    const JOIN: f64 = 0.02;
    // Chains in file order.
    let mut chains: Vec<Vec<Point2<f64>>> = Vec::new();
    for s in truth {
        match chains.last_mut() {
            Some(c) if c.last().is_some_and(|l| (l - s.a).norm() < JOIN) => c.push(s.b),
            _ => chains.push(vec![s.a, s.b]),
        }
    }
    if chains.is_empty() {
        return Vec::new();
    }
    let mut used = vec![false; chains.len()];
    used[0] = true;
    let mut poly = chains[0].clone();
    for _ in 1..chains.len() {
        let Some(end) = poly.last().copied() else {
            break;
        };
        let mut best: Option<(f64, usize, bool)> = None;
        for (k, c) in chains.iter().enumerate() {
            if used[k] {
                continue;
            }
            for rev in [false, true] {
                let start = if rev { c[c.len() - 1] } else { c[0] };
                let d = (start - end).norm();
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, k, rev));
                }
            }
        }
        let Some((d, k, rev)) = best else { break };
        used[k] = true;
        let mut c = chains[k].clone();
        if rev {
            c.reverse();
        }
        let skip = usize::from(d < JOIN);
        poly.extend(c.into_iter().skip(skip));
    }
    if poly.len() > 1 && (poly[0] - poly[poly.len() - 1]).norm() < JOIN {
        poly.pop();
    }
    poly
}

/// Area of a simple polygon (shoelace), m^2.
pub fn polygon_area(poly: &[Point2<f64>]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let a = poly[i];
            let b = poly[(i + 1) % n];
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        .abs()
        * 0.5
}

fn inside(poly: &[Point2<f64>], p: Point2<f64>) -> bool {
    let mut c = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            c = !c;
        }
        j = i;
    }
    c
}

/// F-score `2|A∩B| / (|A|+|B|)` of two regions, `generated` mapped by `t`,
/// rasterised at `cell` metres. With `clip_to_truth`, only the ground truth's
/// bounding box is compared: a ground-truth plan often covers part of what the
/// robot explored, and floor outside it cannot be scored.
pub fn f_score(
    generated: &[Point2<f64>],
    truth: &[Point2<f64>],
    t: &Se2,
    cell: f64,
    clip_to_truth: bool,
) -> Option<f64> {
    if generated.len() < 3 || truth.len() < 3 || cell <= 0.0 {
        return None;
    }
    let gen: Vec<Point2<f64>> = generated.iter().map(|p| t.apply(*p)).collect();
    let all: Vec<&Point2<f64>> = if clip_to_truth {
        truth.iter().collect()
    } else {
        gen.iter().chain(truth.iter()).collect()
    };
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for p in all {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    let nx = ((x1 - x0) / cell).ceil() as usize;
    let ny = ((y1 - y0) / cell).ceil() as usize;
    if nx * ny > 50_000_000 {
        return None;
    }
    let (mut a, mut b, mut ab) = (0usize, 0usize, 0usize);
    for iy in 0..ny {
        for ix in 0..nx {
            let p = Point2::new(x0 + (ix as f64 + 0.5) * cell, y0 + (iy as f64 + 0.5) * cell);
            let ia = inside(&gen, p);
            let ib = inside(truth, p);
            a += ia as usize;
            b += ib as usize;
            ab += (ia && ib) as usize;
        }
    }
    (a + b > 0).then(|| 2.0 * ab as f64 / (a + b) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> Vec<Segment2> {
        let p = [
            (0.0, 0.0),
            (4.0, 0.0),
            (4.0, 3.0),
            (1.5, 3.0),
            (1.5, 5.0),
            (0.0, 5.0),
        ];
        (0..p.len())
            .map(|i| {
                let a = p[i];
                let b = p[(i + 1) % p.len()];
                Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1))
            })
            .collect()
    }

    #[test]
    fn registration_recovers_a_rigid_motion() {
        let truth = room();
        let m = Se2::new(2.0, -1.0, 1.1);
        let gen: Vec<Segment2> = truth.iter().map(|s| s.transformed(&m.inverse())).collect();
        let t = register_plans(&gen, &truth).expect("registers");
        for s in &gen {
            let q = t.apply(s.a);
            assert!(nearest_on(&truth, q).0 < 1e-3);
        }
        let corners = truth_corners(&truth);
        assert_eq!(corners.len(), 6);
        let gen_c: Vec<Point2<f64>> = corners.iter().map(|c| m.inverse().apply(*c)).collect();
        assert!(corner_rmse(&gen_c, &corners, &t).expect("rmse") < 1e-3);
        let region = truth_region(&truth);
        assert!((polygon_area(&region) - (4.0 * 3.0 + 1.5 * 2.0)).abs() < 1e-9);
        let gen_r: Vec<Point2<f64>> = region.iter().map(|c| m.inverse().apply(*c)).collect();
        assert!(f_score(&gen_r, &region, &t, 0.02, false).expect("f") > 0.99);
    }

    #[test]
    fn f_score_of_half_overlap() {
        let a = vec![
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 0.0),
            Point2::new(2.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        let b = vec![
            Point2::new(1.0, 0.0),
            Point2::new(3.0, 0.0),
            Point2::new(3.0, 1.0),
            Point2::new(1.0, 1.0),
        ];
        let f = f_score(&a, &b, &Se2::identity(), 0.01, false).expect("f");
        assert!((f - 0.5).abs() < 0.01, "{f}");
    }

    #[test]
    fn regions_of_one_level_are_separate_planes() {
        // 4 x 2 image. GT: two walls both at level 250 (left and right
        // columns) with a wall at 100 between them; floor on the bottom row.
        #[rustfmt::skip]
        let gt = [
            250u8, 100, 100, 250,
            0, 0, 0, 0,
        ];
        // Three ids for the three walls: all right by region, one lost by
        // level (250 cannot take both ids 4 and 9).
        #[rustfmt::skip]
        let pred = [
            4u8, 6, 6, 9,
            0, 0, 0, 255,
        ];
        let by_region = region_plane_accuracy(&pred, &gt, 4);
        assert!((by_region - 7.0 / 8.0).abs() < 1e-12, "{by_region}");
        let by_level = score_segmentation(&pred, &gt).plane_accuracy;
        assert!((by_level - 6.0 / 8.0).abs() < 1e-12, "{by_level}");
        // One id across both 250 regions (a wall cut by an occluder) takes
        // both; an id split over one region loses its smaller part.
        let pred = [4u8, 6, 6, 4, 0, 0, 0, 0];
        assert!((region_plane_accuracy(&pred, &gt, 4) - 1.0).abs() < 1e-12);
        let pred = [4u8, 6, 7, 4, 0, 0, 0, 0];
        assert!((region_plane_accuracy(&pred, &gt, 4) - 7.0 / 8.0).abs() < 1e-12);
    }

    #[test]
    fn segmentation_matches_ids_to_levels() {
        // GT: floor, wall level 50, wall level 150; prediction uses ids 7 and 3.
        let gt = [0u8, 0, 50, 52, 150, 150, 148, 0];
        let pred = [0u8, 0, 7, 7, 3, 3, 7, 255];
        let s = score_segmentation(&pred, &gt);
        assert!((s.floor_wall_accuracy - 7.0 / 8.0).abs() < 1e-12);
        assert!((s.plane_accuracy - 6.0 / 8.0).abs() < 1e-12);
    }
}
