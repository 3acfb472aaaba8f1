//! A floor plan's self-check, without ground truth (docs/design.md §9.5).
//!
//! Drift along a corridor that the LiDAR cannot pin down bends the plan: a
//! wall that is straight comes out as pieces whose offsets wander, and the
//! two sides of a corridor of constant width come out with a varying
//! distance between them. Both show in the plan alone. Walls are put on the
//! plan's two principal (Manhattan) axes, chained into wall lines (pieces
//! on one axis whose offsets differ by little from their neighbour's, so a
//! slow bend stays one line and shows as its bow), and the long lines are
//! measured: their bow (largest distance of a piece's endpoint from the
//! line fitted to all of them), their angle to the axis, and the spread of
//! the distance to the opposite line.

use crate::geometry::Segment2;
use nalgebra::{Point2, Vector2};
use serde::Serialize;

/// Settings of the self-check.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanCheckParams {
    /// A wall within this angle of an axis belongs to it, rad.
    pub axis_tolerance_rad: f64,
    /// Neighbouring pieces of one wall line differ in offset by at most this, m.
    pub chain_offset_m: f64,
    /// and leave at most this gap along the axis, m.
    pub chain_gap_m: f64,
    /// A wall line is measured when it spans at least this, m.
    pub min_span_m: f64,
    /// Opposite lines of a corridor are this far apart at least, m.
    pub min_width_m: f64,
    /// and at most this, m.
    pub max_width_m: f64,
}

impl Default for PlanCheckParams {
    fn default() -> Self {
        Self {
            axis_tolerance_rad: 20f64.to_radians(),
            chain_offset_m: 0.3,
            chain_gap_m: 5.0,
            min_span_m: 5.0,
            min_width_m: 0.8,
            max_width_m: 6.0,
        }
    }
}

/// One long wall line of the plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WallLine {
    /// 0: along the principal axis; 1: across it.
    pub axis: u8,
    /// Mean offset across its axis, m (in the principal frame).
    pub offset_m: f64,
    /// Extent along its axis, m.
    pub span_m: f64,
    /// Pieces (plan walls) in it.
    pub pieces: usize,
    /// Largest distance of a piece's endpoint from the line fitted to all
    /// of them, m: 0 for a straight wall.
    pub bow_m: f64,
    /// Angle of the fitted line to its axis, deg.
    pub angle_deg: f64,
}

/// The self-check of one plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanCheck {
    /// Walls in the plan.
    pub walls: usize,
    /// Their total length, m.
    pub wall_length_m: f64,
    /// Direction of the principal axis in the plan's frame, rad.
    pub axis_rad: f64,
    /// Extent of the walls along the principal axis, m.
    pub span_along_m: f64,
    /// Extent across it, m.
    pub span_across_m: f64,
    /// Length-weighted RMS angle of the walls on an axis to it, deg.
    pub off_axis_rms_deg: f64,
    /// Share of the wall length on neither axis.
    pub off_axis_share: f64,
    /// The long wall lines, longest first.
    pub lines: Vec<WallLine>,
    /// The largest bow among them, m.
    pub max_bow_m: Option<f64>,
    /// The largest spread (max - min) of the distance between a long line
    /// and the opposite one, m: 0 for parallel sides.
    pub max_width_spread_m: Option<f64>,
    /// Length of the robot's path, m, when given.
    pub path_length_m: Option<f64>,
}

/// A piece in the principal frame: along-axis range and offsets at its ends.
#[derive(Debug, Clone, Copy)]
struct Piece {
    u0: f64,
    u1: f64,
    v0: f64,
    v1: f64,
}

impl Piece {
    fn offset(&self) -> f64 {
        0.5 * (self.v0 + self.v1)
    }
    /// Offset at `u`, if `u` is within the piece.
    fn offset_at(&self, u: f64) -> Option<f64> {
        if u < self.u0 || u > self.u1 || self.u1 - self.u0 < 1e-9 {
            return None;
        }
        Some(self.v0 + (self.v1 - self.v0) * (u - self.u0) / (self.u1 - self.u0))
    }
}

/// The self-check of `walls`, with the robot's `path` (poses' positions in
/// order) for its length.
pub fn check_plan(walls: &[Segment2], path: &[Point2<f64>], p: &PlanCheckParams) -> PlanCheck {
    // The principal axes: the length-weighted mean of 4 theta (walls at 90
    // degrees to each other vote alike); of the two, the principal one is
    // the one the walls extend farther along.
    let (s, c) = walls.iter().fold((0.0, 0.0), |(s, c), w| {
        let d = w.b - w.a;
        let th = d.y.atan2(d.x);
        let l = d.norm();
        (s + l * (4.0 * th).sin(), c + l * (4.0 * th).cos())
    });
    let axis = 0.25 * s.atan2(c);
    let first = check_along(walls, path, p, axis);
    if first.span_across_m > first.span_along_m {
        check_along(walls, path, p, axis + std::f64::consts::FRAC_PI_2)
    } else {
        first
    }
}

/// [`check_plan`] with the principal axis given.
fn check_along(
    walls: &[Segment2],
    path: &[Point2<f64>],
    p: &PlanCheckParams,
    axis: f64,
) -> PlanCheck {
    let path_length_m =
        (path.len() >= 2).then(|| path.windows(2).map(|w| (w[1] - w[0]).norm()).sum());
    let total: f64 = walls.iter().map(|w| (w.b - w.a).norm()).sum();
    let (ca, sa) = (axis.cos(), axis.sin());
    let to_frame = |q: &Point2<f64>| Vector2::new(ca * q.x + sa * q.y, -sa * q.x + ca * q.y);
    let mut along = (f64::INFINITY, f64::NEG_INFINITY);
    let mut across = (f64::INFINITY, f64::NEG_INFINITY);
    let mut families: [Vec<Piece>; 2] = [Vec::new(), Vec::new()];
    let (mut dev2, mut on_axis, mut off_axis) = (0.0, 0.0, 0.0);
    for w in walls {
        let (a, b) = (to_frame(&w.a), to_frame(&w.b));
        for q in [a, b] {
            along = (along.0.min(q.x), along.1.max(q.x));
            across = (across.0.min(q.y), across.1.max(q.y));
        }
        let d = b - a;
        let l = d.norm();
        if l < 1e-9 {
            continue;
        }
        // Angle to the nearest axis, in (-pi/4, pi/4].
        let th = d.y.atan2(d.x);
        let k = (th / std::f64::consts::FRAC_PI_2).round();
        let dev = th - k * std::f64::consts::FRAC_PI_2;
        if dev.abs() > p.axis_tolerance_rad {
            off_axis += l;
            continue;
        }
        on_axis += l;
        dev2 += l * dev * dev;
        let fam = (k.rem_euclid(2.0)) as usize;
        // Along-axis coordinate u and offset v in the family's frame.
        let uv = |q: Vector2<f64>| if fam == 0 { (q.x, q.y) } else { (q.y, -q.x) };
        let ((ua, va), (ub, vb)) = (uv(a), uv(b));
        families[fam].push(if ua <= ub {
            Piece {
                u0: ua,
                u1: ub,
                v0: va,
                v1: vb,
            }
        } else {
            Piece {
                u0: ub,
                u1: ua,
                v0: vb,
                v1: va,
            }
        });
    }
    let mut lines: Vec<(WallLine, Vec<Piece>)> = Vec::new();
    for (fam, pieces) in families.iter_mut().enumerate() {
        pieces.sort_by(|x, y| x.u0.total_cmp(&y.u0));
        // Chains: each piece joins the chain whose last piece is nearest in
        // offset (within `chain_offset_m`) and not farther than
        // `chain_gap_m` behind it along the axis.
        let mut chains: Vec<Vec<Piece>> = Vec::new();
        for pc in pieces.iter() {
            let best = chains
                .iter()
                .enumerate()
                .filter_map(|(i, ch)| {
                    let last = ch.last()?;
                    let end = ch.iter().map(|q| q.u1).fold(f64::NEG_INFINITY, f64::max);
                    let dv = (last.offset() - pc.offset()).abs();
                    (dv <= p.chain_offset_m && pc.u0 - end <= p.chain_gap_m).then_some((i, dv))
                })
                .min_by(|x, y| x.1.total_cmp(&y.1));
            match best {
                Some((i, _)) => chains[i].push(*pc),
                None => chains.push(vec![*pc]),
            }
        }
        for ch in chains {
            let u0 = ch.iter().map(|q| q.u0).fold(f64::INFINITY, f64::min);
            let u1 = ch.iter().map(|q| q.u1).fold(f64::NEG_INFINITY, f64::max);
            if u1 - u0 < p.min_span_m {
                continue;
            }
            let (bow, angle) = fit_line(&ch);
            let len: f64 = ch.iter().map(|q| q.u1 - q.u0).sum();
            let offset = ch.iter().map(|q| q.offset() * (q.u1 - q.u0)).sum::<f64>() / len.max(1e-9);
            lines.push((
                WallLine {
                    axis: fam as u8,
                    offset_m: offset,
                    span_m: u1 - u0,
                    pieces: ch.len(),
                    bow_m: bow,
                    angle_deg: angle.to_degrees(),
                },
                ch,
            ));
        }
    }
    lines.sort_by(|x, y| y.0.span_m.total_cmp(&x.0.span_m));
    // The opposite side of each long line: the long line of its axis with
    // the longest overlap at a corridor's width; the spread of the distance
    // sampled at every piece endpoint of the first within the overlap.
    let mut max_spread: Option<f64> = None;
    for (i, (la, pa)) in lines.iter().enumerate() {
        let mut best: Option<(f64, f64)> = None; // (overlap, spread)
        for (j, (lb, pb)) in lines.iter().enumerate() {
            let dw = (la.offset_m - lb.offset_m).abs();
            if i == j || la.axis != lb.axis || dw < p.min_width_m || dw > p.max_width_m {
                continue;
            }
            let mut widths = Vec::new();
            for q in pa {
                for (u, v) in [(q.u0, q.v0), (q.u1, q.v1)] {
                    if let Some(vb) = pb.iter().find_map(|r| r.offset_at(u)) {
                        widths.push((v - vb).abs());
                    }
                }
            }
            if widths.len() < 2 {
                continue;
            }
            let lo = widths.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = widths.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let overlap = widths.len() as f64;
            if best.is_none_or(|(o, _)| overlap > o) {
                best = Some((overlap, hi - lo));
            }
        }
        if let Some((_, spread)) = best {
            max_spread = Some(max_spread.map_or(spread, |m: f64| m.max(spread)));
        }
    }
    let lines: Vec<WallLine> = lines.into_iter().map(|(l, _)| l).collect();
    let finite = |r: (f64, f64)| if r.1 >= r.0 { r.1 - r.0 } else { 0.0 };
    PlanCheck {
        walls: walls.len(),
        wall_length_m: total,
        axis_rad: axis,
        span_along_m: finite(along),
        span_across_m: finite(across),
        off_axis_rms_deg: if on_axis > 0.0 {
            (dev2 / on_axis).sqrt().to_degrees()
        } else {
            0.0
        },
        off_axis_share: if total > 0.0 { off_axis / total } else { 0.0 },
        max_bow_m: lines.iter().map(|l| l.bow_m).reduce(f64::max),
        max_width_spread_m: max_spread,
        lines,
        path_length_m,
    }
}

/// The line fitted to a chain's endpoints (least squares of the offset on
/// the along-axis coordinate, each piece weighted by its length): the
/// largest endpoint distance from it and its angle.
fn fit_line(ch: &[Piece]) -> (f64, f64) {
    let (mut sw, mut su, mut sv, mut suu, mut suv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for q in ch {
        let w = (q.u1 - q.u0).max(1e-3);
        for (u, v) in [(q.u0, q.v0), (q.u1, q.v1)] {
            sw += w;
            su += w * u;
            sv += w * v;
            suu += w * u * u;
            suv += w * u * v;
        }
    }
    let det = sw * suu - su * su;
    let slope = if det.abs() > 1e-12 {
        (sw * suv - su * sv) / det
    } else {
        0.0
    };
    let icpt = (sv - slope * su) / sw.max(1e-12);
    let norm = (1.0 + slope * slope).sqrt();
    let bow = ch
        .iter()
        .flat_map(|q| [(q.u0, q.v0), (q.u1, q.v1)])
        .map(|(u, v)| (v - slope * u - icpt).abs() / norm)
        .fold(0.0, f64::max);
    (bow, slope.atan())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(a: (f64, f64), b: (f64, f64)) -> Segment2 {
        Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1))
    }

    /// A 30 m corridor 2 m wide, its walls in 3 m pieces, turned by `yaw`,
    /// with the left wall bent by `bend` m at its far end.
    fn corridor(yaw: f64, bend: f64) -> Vec<Segment2> {
        let (c, s) = (yaw.cos(), yaw.sin());
        let r = |x: f64, y: f64| (c * x - s * y, s * x + c * y);
        let mut w = Vec::new();
        for k in 0..10 {
            let (x0, x1) = (3.0 * k as f64, 3.0 * k as f64 + 2.8);
            w.push(seg(r(x0, -1.0), r(x1, -1.0)));
            let y = |x: f64| 1.0 + bend * (x / 30.0).powi(2);
            w.push(seg(r(x0, y(x0)), r(x1, y(x1))));
        }
        w.push(seg(r(0.0, -1.0), r(0.0, 1.0)));
        w
    }

    #[test]
    fn a_straight_corridor_is_straight_and_parallel() {
        let path: Vec<_> = (0..=30).map(|x| Point2::new(x as f64, 0.0)).collect();
        let c = check_plan(&corridor(0.4, 0.0), &path, &PlanCheckParams::default());
        assert!((c.axis_rad - 0.4).abs() < 1e-6, "{}", c.axis_rad);
        // Turned by 90 degrees more, the principal axis follows the corridor.
        let c90 = check_plan(
            &corridor(0.4 + 1.6, 0.0),
            &path,
            &PlanCheckParams::default(),
        );
        assert!(
            (c90.span_along_m - 29.8).abs() < 0.01,
            "{}",
            c90.span_along_m
        );
        assert!((c.span_along_m - 29.8).abs() < 0.01, "{}", c.span_along_m);
        assert_eq!(c.lines.len(), 2, "{:?}", c.lines);
        assert!(c.max_bow_m.is_some_and(|b| b < 1e-6));
        assert!(c.max_width_spread_m.is_some_and(|s| s < 1e-6));
        assert!(c.off_axis_rms_deg < 1e-6);
        assert!((c.path_length_m.unwrap_or(0.0) - 30.0).abs() < 1e-9);
    }

    #[test]
    fn a_bent_wall_shows_as_bow_and_width_spread() {
        let c = check_plan(&corridor(-1.0, 0.6), &[], &PlanCheckParams::default());
        // The bent wall stays one line (its pieces step by at most 0.12 m).
        assert_eq!(c.lines.len(), 2, "{:?}", c.lines);
        let bow = c.max_bow_m.unwrap_or(0.0);
        assert!(bow > 0.05 && bow < 0.6, "bow {bow}");
        let spread = c.max_width_spread_m.unwrap_or(0.0);
        assert!(
            (spread - 0.6 * (29.8f64 / 30.0).powi(2)).abs() < 0.01,
            "spread {spread}"
        );
        assert!(c.path_length_m.is_none());
    }
}
