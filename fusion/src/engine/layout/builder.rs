//! The plan builder: accumulates keyframes' free space and builds floor plans.

use super::*;

/// Accumulates free space and builds floor plans.
#[derive(Debug, Clone)]
pub struct PlanBuilder {
    pub(super) params: PlanParams,
    pub(super) grid: FreeGrid,
    pub(super) first: Option<Point2<f64>>,
    pub(super) path: PathCells,
}

impl PlanBuilder {
    /// An empty builder.
    pub fn new(params: PlanParams) -> Self {
        let grid = FreeGrid::new(params.cell);
        let path = PathCells::new(params.cell);
        Self {
            params,
            grid,
            first: None,
            path,
        }
    }

    /// Extends the robot's path to a keyframe whose scan is not added (a
    /// rebuild after a loop closure keeps the scans of new places only; the
    /// path must still follow every keyframe, or it would cut across walls).
    pub fn add_path(&mut self, pose: &Se2) {
        let origin = Point2::new(pose.x, pose.y);
        self.first.get_or_insert(origin);
        self.path.push(&origin);
    }

    /// Adds a keyframe scan (points in the LiDAR frame, pose in the map).
    pub fn add_scan(&mut self, pose: &Se2, points: &[Point2<f64>]) {
        self.add_path(pose);
        let origin = Point2::new(pose.x, pose.y);
        let mut pts: Vec<(f64, Point2<f64>)> = points
            .iter()
            .filter(|p| p.coords.norm() <= self.params.max_range && p.coords.norm() > 0.05)
            .map(|p| (p.y.atan2(p.x), pose.apply(*p)))
            .collect();
        if pts.len() < 3 {
            return;
        }
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut poly = Vec::with_capacity(pts.len() + 1);
        // Angular gaps wider than 10 degrees go back through the robot so no
        // unseen floor is claimed.
        for (k, (a, p)) in pts.iter().enumerate() {
            let prev = if k == 0 {
                pts[pts.len() - 1].0 - std::f64::consts::TAU
            } else {
                pts[k - 1].0
            };
            if a - prev > 10f64.to_radians() {
                poly.push(origin);
            }
            poly.push(*p);
        }
        self.grid.fill_polygon(&poly);
    }

    /// Whether the robot's path crosses `wall` (world frame; `mirrored` as
    /// for [`Self::plan`]). A wall cannot stand where the robot drove: such a
    /// segment is a bad merge or an outlier line in the map.
    pub fn path_crosses(&self, wall: &Segment2, mirrored: bool) -> bool {
        // Un-mirroring is its own inverse: the wall back in the map frame.
        self.path.crosses(&Segment2::new(
            unmirror_point(wall.a, mirrored),
            unmirror_point(wall.b, mirrored),
        ))
    }

    /// Per probe along `w` (5 cm apart), whether the space behind it was seen
    /// free by enough scans.
    pub(super) fn see_through(&self, w: &Wall) -> Vec<bool> {
        let len = w.segment.length();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        let d = self.params.see_through_depth;
        (0..n)
            .map(|i| {
                let t = (i as f64 + 0.5) / n as f64;
                let p = w.segment.a + (w.segment.b - w.segment.a) * t;
                [d, d + 0.1].iter().any(|k| {
                    self.grid.count_at(&(p + w.normal * *k)) >= self.params.see_through_scans
                })
            })
            .collect()
    }

    /// The walls of the plan: confirmed, long enough, not clutter (seen
    /// through, i.e. with free space on both sides, and no other face behind
    /// it).
    pub(super) fn plan_walls(&self, walls: &WallMap) -> Vec<Wall> {
        let candidates: Vec<&Wall> = walls
            .confirmed(self.params.min_wall_support)
            .filter(|w| w.segment.length() >= self.params.min_wall_length)
            .collect();
        candidates
            .iter()
            .filter(|w| {
                candidates
                    .iter()
                    .any(|o| is_twin(w, o, self.params.twin_distance))
                    || {
                        let probes = self.see_through(w);
                        let through = probes.iter().filter(|s| **s).count();
                        through as f64 <= self.params.max_see_through * probes.len() as f64
                    }
            })
            .map(|w| (*w).clone())
            .collect()
    }

    /// Steps between parallel walls whose connector lies on the boundary of
    /// the free space: seen free on one side only, and not driven through.
    pub(super) fn boundary_steps(&self, walls: &[Wall]) -> Vec<Step> {
        find_steps(walls.iter(), &self.params.corners)
            .into_iter()
            .filter(|s| {
                let c = &s.connector;
                let len = c.length();
                if len < 1e-6 {
                    return false;
                }
                let d = (c.b - c.a) / len;
                let n = nalgebra::Vector2::new(-d.y, d.x);
                let m = Point2::from((c.a.coords + c.b.coords) * 0.5);
                let probe =
                    |k: f64| self.grid.count_at(&(m + n * k)) >= self.params.see_through_scans;
                let depth = self.params.see_through_depth;
                probe(depth) != probe(-depth) && !self.path.crosses(c)
            })
            .collect()
    }

    /// Joins collinear pieces of a wall across gaps the LiDAR saw nothing
    /// through (the wall behind a pillar or a box, seen from one side only):
    /// a gap with free space seen behind it is an opening and stays open, as
    /// does one the robot drove through. The older piece is extended.
    pub(super) fn bridge_shadows(&self, walls: &mut [Wall]) {
        let d = self.params.see_through_depth;
        let free = |p: Point2<f64>| self.grid.count_at(&p) >= self.params.see_through_scans;
        for i in 0..walls.len() {
            for j in 0..walls.len() {
                if i == j || walls[i].id > walls[j].id {
                    continue;
                }
                let (a, b) = (&walls[i], &walls[j]);
                if a.normal.dot(&b.normal) < 5f64.to_radians().cos() {
                    continue;
                }
                let n = a.normal;
                let across = 0.5 * (n.dot(&b.segment.a.coords) + n.dot(&b.segment.b.coords));
                if (across - a.offset).abs() > 0.05 {
                    continue;
                }
                let dir = a.segment.direction();
                let span = |w: &Wall| {
                    let (s, e) = (dir.dot(&w.segment.a.coords), dir.dot(&w.segment.b.coords));
                    (s.min(e), s.max(e))
                };
                let ((a0, a1), (b0, b1)) = (span(a), span(b));
                let (from, to) = if b0 >= a1 {
                    (a1, b0)
                } else if a0 >= b1 {
                    (b1, a0)
                } else {
                    continue;
                };
                if to - from > BRIDGE_GAP {
                    continue;
                }
                let at = |t: f64| Point2::from(n * a.offset + dir * t);
                let gap = Segment2::new(at(from), at(to));
                let m = Point2::from((gap.a.coords + gap.b.coords) * 0.5);
                let seen_through = free(m + n * d) || free(m + n * (d + 0.1));
                let driven = self.path.crosses(&gap);
                if seen_through || driven {
                    continue;
                }
                let (lo, hi) = (a0.min(b0), a1.max(b1));
                walls[i] = walls[i].with_extent(Segment2::new(at(lo), at(hi)));
            }
        }
    }

    /// Corners of the room hidden from the LiDAR (furniture standing in
    /// them): two walls at an angle whose lines meet beyond both their ends,
    /// within `HIDDEN_CORNER_REACH`, with each wall on the other's free side
    /// (a corner seen from inside the room), where nothing was seen free
    /// behind either extension and the robot did not drive across it. Were
    /// the walls not there, the scans would have seen through the extensions
    /// from the room.
    pub(super) fn hidden_corners(
        &self,
        walls: &[Wall],
        corners: &[Point2<f64>],
    ) -> Vec<Point2<f64>> {
        let free = |p: Point2<f64>| self.grid.count_at(&p) >= self.params.see_through_scans;
        // Nothing seen free behind the extension (at the see-through depth,
        // as for `see_through`: the cells on a wall's own line hold the
        // scans' noise), its last 0.1 m before the crossing aside.
        let depth = self.params.see_through_depth;
        let clear = |from: Point2<f64>, to: Point2<f64>, behind: Vector2<f64>| {
            let len = (to - from).norm();
            let n = (len / 0.05).ceil() as usize;
            let seg = Segment2::new(from, to);
            (0..=n)
                .map(|k| k as f64 * len / n.max(1) as f64)
                .filter(|t| *t < len - 0.1)
                .all(|t| !free(from + (to - from) * (t / len.max(1e-9)) + behind * depth))
                && !self.path.crosses(&seg)
        };
        let mut found = Vec::new();
        for (i, a) in walls.iter().enumerate() {
            for b in walls.iter().skip(i + 1) {
                if a.normal.dot(&b.normal).abs() > 60f64.to_radians().cos() {
                    continue;
                }
                let Some(c) = line_crossing(&a.segment, &b.segment) else {
                    continue;
                };
                // Each wall on the other's free side (behind its normal's tail).
                let mid = |w: &Wall| Point2::from((w.segment.a.coords + w.segment.b.coords) * 0.5);
                if a.normal.dot(&mid(b).coords) - a.offset > 0.0
                    || b.normal.dot(&mid(a).coords) - b.offset > 0.0
                {
                    continue;
                }
                // The end of each wall towards the crossing, which lies beyond it.
                // (A wall may already reach it, up to `HIDDEN_CORNER_OVERLAP`.)
                let toward = |w: &Wall| -> Option<Point2<f64>> {
                    let d = w.segment.direction();
                    let t = d.dot(&(c - w.segment.a));
                    let len = w.segment.length();
                    if t > len - HIDDEN_CORNER_OVERLAP {
                        Some(w.segment.b)
                    } else if t < HIDDEN_CORNER_OVERLAP {
                        Some(w.segment.a)
                    } else {
                        None
                    }
                };
                let (Some(ea), Some(eb)) = (toward(a), toward(b)) else {
                    continue;
                };
                let (la, lb) = ((c - ea).norm(), (c - eb).norm());
                if la > HIDDEN_CORNER_REACH || lb > HIDDEN_CORNER_REACH {
                    continue;
                }
                if clear(ea, c, a.normal) && clear(eb, c, b.normal) {
                    found.push((la + lb, c, ea, eb));
                }
            }
        }
        // Shortest completions first; a wall end already at a corner (found,
        // or completed here) is not extended past it: beyond that corner the
        // wall's line runs outside the room, unseen for that reason alone.
        found.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut out: Vec<Point2<f64>> = Vec::new();
        for (len, c, ea, eb) in found {
            let cornered = |e: &Point2<f64>| {
                (c - e).norm() > 0.15
                    && corners
                        .iter()
                        .chain(out.iter())
                        .any(|k| (k - e).norm() < 0.15)
            };
            if len > 0.0 && (cornered(&ea) || cornered(&eb)) {
                continue;
            }
            out.push(c);
        }
        out
    }

    /// Convex corners at wall ends the boundary turns around: where the free
    /// space continues beyond a wall's end along its line and wraps behind
    /// it, while behind the wall just before its end is not free (the wall
    /// has a body there). The wall the boundary turns onto is not mapped
    /// (seen only edge-on), but the turn is. A wall end with another wall
    /// continuing on its line within `max_opening` is a doorway's jamb, not a
    /// corner; ends near a corner already found are skipped.
    pub(super) fn convex_ends(&self, walls: &[Wall], corners: &[Point2<f64>]) -> Vec<ConvexEnd> {
        let d = self.params.see_through_depth;
        let free = |p: Point2<f64>| self.grid.count_at(&p) >= self.params.see_through_scans;
        let mut out: Vec<ConvexEnd> = Vec::new();
        for w in walls.iter().filter(|w| w.segment.length() >= 0.5) {
            let u_ab = w.segment.direction();
            for (e, u) in [(w.segment.a, -u_ab), (w.segment.b, u_ab)] {
                if corners
                    .iter()
                    .chain(out.iter().map(|c| &c.point))
                    .any(|c| (c - e).norm() < 0.3)
                {
                    continue;
                }
                let n = w.normal;
                let turns = free(e + u * d)
                    && free(e + u * d + n * d)
                    && !free(e - u * d + n * d)
                    && !free(e - u * d + n * (d + 0.1));
                if !turns {
                    continue;
                }
                let jamb = walls.iter().any(|o| {
                    o.id != w.id
                        && o.normal.dot(&n) > 10f64.to_radians().cos()
                        && (n.dot(&o.segment.a.coords) - w.offset).abs() < 0.15
                        && [o.segment.a, o.segment.b].iter().any(|q| {
                            let t = u.dot(&(q - e));
                            t > 0.0 && t < self.params.max_opening
                        })
                });
                if !jamb {
                    out.push(ConvexEnd {
                        point: e,
                        along: u,
                        behind: n,
                    });
                }
            }
        }
        out
    }

    /// The outer boundary (cell centres, unsimplified) of the free space
    /// connected to the first keyframe, bounded by `walls` (and the openings
    /// between them closed, with `close_openings`), with the floor hidden
    /// behind each of `shadows` added ([`Self::fill_shadow`]). Also returns
    /// the closing edges of the openings.
    pub(super) fn outline(
        &self,
        walls: &[Wall],
        close_openings: bool,
        shadows: &[ConvexEnd],
    ) -> Option<(Vec<Point2<f64>>, Vec<Segment2>)> {
        let f = self.first?;
        let mut grid = self.grid.clone();
        let closures = if close_openings {
            closed_openings(walls, &self.path, self.params.max_opening)
        } else {
            Vec::new()
        };
        // The walls and closing edges alone, as 0 cells on a grid of 1s: the
        // shadow fill must not run through them.
        let mut barrier = grid.clone();
        barrier.data.iter_mut().for_each(|c| *c = 1);
        for s in walls.iter().map(|w| &w.segment).chain(closures.iter()) {
            barrier.block_line(&s.a, &s.b);
        }
        if self.params.fill_shadows {
            for end in shadows {
                self.fill_shadow(&mut grid, &barrier, end);
            }
        }
        for s in walls.iter().map(|w| &w.segment).chain(closures.iter()) {
            grid.block_line(&s.a, &s.b);
        }
        // Where the robot drove is free, whatever a (possibly misplaced)
        // wall says: this also keeps every visited part connected to the start.
        for step in self.path.segments() {
            grid.line(&step.a, &step.b, true);
        }
        let (cx, cy) = grid.cell_of(&f);
        grid.set(cx - grid.x0, cy - grid.y0);
        Some((grid.outline((cx - grid.x0, cy - grid.y0)), closures))
    }

    /// Adds to `grid` the floor hidden behind a convex wall end: the corner
    /// of the room the wall turns at occludes the floor just past it, so the
    /// scans leave a shadow there that the free space seen further away
    /// encloses (a room beside a corridor, seen only past the corridor's
    /// corner). Assuming the hidden wall runs on from the corner at a right
    /// angle (indoor walls mostly do), the cells between that line and the
    /// free space seen beyond it are floor. Column by column away from the
    /// corner (up to `SHADOW_WIDTH`), cells are walked from the hidden line
    /// along the wall's direction until seen free floor (at most
    /// `SHADOW_DEPTH`); a column that meets a wall or a closed opening (a
    /// cell of `barrier` at 0) first, or that finds no free floor, ends the
    /// fill: the shadow is filled only where observed floor bounds it, never
    /// out into space nothing was seen in.
    pub(super) fn fill_shadow(&self, grid: &mut FreeGrid, barrier: &FreeGrid, end: &ConvexEnd) {
        // Half-cell steps, so no cell is skipped.
        let step = 0.5 * grid.cell;
        // Seen floor, by more than a stray beam.
        let seen = |g: &FreeGrid, p: &Point2<f64>| g.count_at(p) >= self.params.see_through_scans;
        let open = |p: &Point2<f64>| {
            let (x, y) = barrier.cell_of(p);
            let (gx, gy) = (x - barrier.x0, y - barrier.y0);
            gx < 0
                || gy < 0
                || gx as usize >= barrier.w
                || gy as usize >= barrier.h
                || barrier.data[gy as usize * barrier.w + gx as usize] != 0
        };
        let columns = (SHADOW_WIDTH / step).ceil() as usize;
        let depth = (SHADOW_DEPTH / step).ceil() as usize;
        let mut walked: Vec<Point2<f64>> = Vec::new();
        for k in 1..=columns {
            let across = k as f64 * step;
            // The first columns run along the wall's body, where the scans'
            // noise about its fitted line and its own raster leave stray
            // cells: they are filled where they can be but end nothing.
            let body = across < SHADOW_BODY;
            let base = end.point + end.behind * across + end.along * step;
            // Floor seen before the hidden line (beyond the noise of the
            // wall's fit): no wall runs there.
            if seen(grid, &(base - end.along * (SHADOW_BODY + step))) {
                if body {
                    continue;
                }
                break;
            }
            walked.clear();
            let mut bounded = false;
            for t in 0..depth {
                let p = base + end.along * (t as f64 * step);
                if !open(&p) {
                    break;
                }
                if seen(grid, &p) {
                    bounded = true;
                    break;
                }
                walked.push(p);
            }
            if !bounded {
                if body {
                    continue;
                }
                break;
            }
            for p in &walked {
                let (x, y) = grid.cell_of(p);
                grid.mark(x, y, true);
            }
        }
    }

    /// Cells of the free grid within `BOUNDARY_REACH` of an outline point.
    pub(super) fn near_outline(&self, outline: &[Point2<f64>]) -> Vec<bool> {
        let g = &self.grid;
        let mut near = vec![false; g.w * g.h];
        let k = (BOUNDARY_REACH / g.cell).ceil() as i64;
        for p in outline {
            let (cx, cy) = g.cell_of(p);
            let (gx, gy) = (cx - g.x0, cy - g.y0);
            for y in (gy - k).max(0)..=(gy + k).min(g.h as i64 - 1) {
                for x in (gx - k).max(0)..=(gx + k).min(g.w as i64 - 1) {
                    near[y as usize * g.w + x as usize] = true;
                }
            }
        }
        near
    }

    /// Whether a wall lies on the outer boundary of the free space: at least
    /// `BOUNDARY_SHARE` of it, or `BOUNDARY_LENGTH` metres, near the outline.
    pub(super) fn on_boundary(&self, w: &Wall, near: &[bool]) -> bool {
        let g = &self.grid;
        let len = w.segment.length();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        let hits = (0..n)
            .filter(|i| {
                let t = (*i as f64 + 0.5) / n as f64;
                let p = w.segment.a + (w.segment.b - w.segment.a) * t;
                let (cx, cy) = g.cell_of(&p);
                let (gx, gy) = (cx - g.x0, cy - g.y0);
                gx >= 0
                    && gy >= 0
                    && (gx as usize) < g.w
                    && (gy as usize) < g.h
                    && near[gy as usize * g.w + gx as usize]
            })
            .count();
        hits as f64 >= BOUNDARY_SHARE * n as f64 || hits as f64 * len / n as f64 >= BOUNDARY_LENGTH
    }

    /// The floor plan of a wall map in the world frame.
    pub fn plan(&self, walls: &WallMap, mirrored: bool) -> FloorPlan {
        let mut chosen = self.plan_walls(walls);
        // A wall cannot stand where the robot drove (a bad merge or an
        // outlier line); it would also occlude everything behind it.
        chosen.retain(|w| !self.path.crosses(&w.segment));
        // Walls away from the outer boundary of the free space are islands
        // inside it (the faces of furniture and boxes), not walls of the room.
        if let Some((outline, _)) = self.outline(&chosen, false, &[]) {
            let near = self.near_outline(&outline);
            chosen.retain(|w| self.on_boundary(w, &near));
        }
        self.bridge_shadows(&mut chosen);
        let mut corner_points: Vec<Point2<f64>> = find_corners(chosen.iter(), &self.params.corners)
            .into_iter()
            .map(|c| c.point)
            .collect();
        for step in self.boundary_steps(&chosen) {
            for p in [step.connector.a, step.connector.b] {
                if !corner_points.iter().any(|c| (c - p).norm() < 0.1) {
                    corner_points.push(p);
                }
            }
        }
        for c in self.hidden_corners(&chosen, &corner_points) {
            if !corner_points.iter().any(|p| (p - c).norm() < 0.3) {
                corner_points.push(c);
            }
        }
        let ends = self.convex_ends(&chosen, &corner_points);
        corner_points.extend(ends.iter().map(|e| e.point));
        let corners = corner_points
            .into_iter()
            .map(|c| unmirror_point(c, mirrored))
            .collect();
        let plan_walls = chosen
            .iter()
            .map(|w| PlanWall {
                id: w.id,
                segment: Segment2::new(
                    unmirror_point(w.segment.a, mirrored),
                    unmirror_point(w.segment.b, mirrored),
                ),
                support: w.support,
            })
            .collect();
        let region = match self.outline(&chosen, true, &ends) {
            Some((outline, closures)) => {
                let edges: Vec<(Segment2, Option<Vector2<f64>>)> = chosen
                    .iter()
                    .map(|w| (w.segment, Some(w.normal)))
                    .chain(closures.into_iter().map(|c| (c, None)))
                    .collect();
                let outline = snap_to_edges(&outline, &edges);
                let mut tol = self.params.simplify;
                let mut r = simplify_closed(&outline, tol);
                while r.len() > self.params.max_region_vertices {
                    tol *= 1.5;
                    r = simplify_closed(&outline, tol);
                }
                r.into_iter().map(|p| unmirror_point(p, mirrored)).collect()
            }
            None => Vec::new(),
        };
        FloorPlan {
            walls: plan_walls,
            corners,
            region,
        }
    }
}
