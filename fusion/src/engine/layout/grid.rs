//! The free-space grid the scans are counted into and the cells of the
//! robot's path (what the opening and crossing tests run against).

use super::*;

/// A growable free-space raster: per cell, the number of keyframe scans
/// that saw it as free floor (saturating).
#[derive(Debug, Clone)]
pub(super) struct FreeGrid {
    pub(super) cell: f64,
    pub(super) x0: i64,
    pub(super) y0: i64,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) data: Vec<u16>,
}

impl FreeGrid {
    pub(super) fn new(cell: f64) -> Self {
        Self {
            cell,
            x0: 0,
            y0: 0,
            w: 0,
            h: 0,
            data: Vec::new(),
        }
    }

    pub(super) fn ensure(&mut self, xa: i64, ya: i64, xb: i64, yb: i64) {
        let (nx0, ny0) = if self.w == 0 {
            (xa, ya)
        } else {
            (self.x0.min(xa), self.y0.min(ya))
        };
        let (nx1, ny1) = if self.w == 0 {
            (xb, yb)
        } else {
            (
                (self.x0 + self.w as i64 - 1).max(xb),
                (self.y0 + self.h as i64 - 1).max(yb),
            )
        };
        let nw = (nx1 - nx0 + 1) as usize;
        let nh = (ny1 - ny0 + 1) as usize;
        if nw == self.w && nh == self.h && nx0 == self.x0 && ny0 == self.y0 {
            return;
        }
        // Grow with slack so repeated small growth stays cheap.
        let slack = 64;
        let (nx0, ny0) = (nx0 - slack, ny0 - slack);
        let (nw, nh) = (nw + 2 * slack as usize, nh + 2 * slack as usize);
        let mut data = vec![0u16; nw * nh];
        for y in 0..self.h {
            let sy = (self.y0 + y as i64 - ny0) as usize;
            let sx = (self.x0 - nx0) as usize;
            data[sy * nw + sx..sy * nw + sx + self.w]
                .copy_from_slice(&self.data[y * self.w..(y + 1) * self.w]);
        }
        self.x0 = nx0;
        self.y0 = ny0;
        self.w = nw;
        self.h = nh;
        self.data = data;
    }

    pub(super) fn cell_of(&self, p: &Point2<f64>) -> (i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        )
    }

    /// Counts one more scan for the cells whose centres lie inside `poly`
    /// (even-odd rule).
    pub(super) fn fill_polygon(&mut self, poly: &[Point2<f64>]) {
        if poly.len() < 3 {
            return;
        }
        let (mut xa, mut ya, mut xb, mut yb) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for p in poly {
            let (cx, cy) = self.cell_of(p);
            xa = xa.min(cx);
            ya = ya.min(cy);
            xb = xb.max(cx);
            yb = yb.max(cy);
        }
        self.ensure(xa, ya, xb, yb);
        let n = poly.len();
        let mut xs: Vec<f64> = Vec::new();
        for cy in ya..=yb {
            let y = (cy as f64 + 0.5) * self.cell;
            xs.clear();
            for i in 0..n {
                let a = poly[i];
                let b = poly[(i + 1) % n];
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
            xs.sort_by(f64::total_cmp);
            let row = (cy - self.y0) as usize * self.w;
            for pair in xs.chunks_exact(2) {
                let c0 = ((pair[0] / self.cell) - 0.5).ceil() as i64;
                let c1 = ((pair[1] / self.cell) - 0.5).floor() as i64;
                for cx in c0.max(self.x0)..=c1.min(self.x0 + self.w as i64 - 1) {
                    let c = &mut self.data[row + (cx - self.x0) as usize];
                    *c = c.saturating_add(1);
                }
            }
        }
    }

    pub(super) fn set(&mut self, x: i64, y: i64) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let c = &mut self.data[y as usize * self.w + x as usize];
            *c = (*c).max(1);
        }
    }

    /// Clears the cells along a segment, 8-connected, so no 4-connected
    /// flood crosses it.
    pub(super) fn block_line(&mut self, a: &Point2<f64>, b: &Point2<f64>) {
        self.line(a, b, false);
    }

    /// Sets (`free`) or clears the cells along a segment as a 4-connected run.
    pub(super) fn line(&mut self, a: &Point2<f64>, b: &Point2<f64>, free: bool) {
        let (ax, ay) = self.cell_of(a);
        let (bx, by) = self.cell_of(b);
        let n = (bx - ax).abs().max((by - ay).abs()).max(1);
        let mut prev: Option<(i64, i64)> = None;
        for k in 0..=n {
            let x = ax + ((bx - ax) * k + n / 2).div_euclid(n);
            let y = ay + ((by - ay) * k + n / 2).div_euclid(n);
            if let Some((px, py)) = prev {
                // A diagonal step leaves a 4-connected gap: close it.
                if px != x && py != y {
                    self.mark(x, py, free);
                }
            }
            self.mark(x, y, free);
            prev = Some((x, y));
        }
    }

    pub(super) fn mark(&mut self, x: i64, y: i64, free: bool) {
        let (gx, gy) = (x - self.x0, y - self.y0);
        if gx >= 0 && gy >= 0 && (gx as usize) < self.w && (gy as usize) < self.h {
            let c = &mut self.data[gy as usize * self.w + gx as usize];
            *c = if free { (*c).max(1) } else { 0 };
        }
    }

    /// Scans that saw the cell containing world point `p` as free.
    pub(super) fn count_at(&self, p: &Point2<f64>) -> u16 {
        let (cx, cy) = self.cell_of(p);
        let (gx, gy) = (cx - self.x0, cy - self.y0);
        if gx >= 0 && gy >= 0 && (gx as usize) < self.w && (gy as usize) < self.h {
            self.data[gy as usize * self.w + gx as usize]
        } else {
            0
        }
    }

    pub(super) fn get(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.w
            && (y as usize) < self.h
            && self.data[y as usize * self.w + x as usize] != 0
    }

    /// Outer boundary (cell centres, world metres) of the 4-connected
    /// component containing cell `seed` (grid-relative), by Moore tracing.
    pub(super) fn outline(&self, seed: (i64, i64)) -> Vec<Point2<f64>> {
        if !self.get(seed.0, seed.1) {
            return Vec::new();
        }
        // Flood fill the component; the trace starts at its first cell in
        // row-major order (lowest row, leftmost).
        let mut comp = vec![false; self.w * self.h];
        let seed_index = seed.1 as usize * self.w + seed.0 as usize;
        let mut first = seed_index;
        flood_fill_4(self.w, self.h, seed_index, |i| {
            let take = self.data[i] != 0 && !comp[i];
            if take {
                comp[i] = true;
                first = first.min(i);
            }
            take
        });
        let start = ((first % self.w) as i64, (first / self.w) as i64);
        let inside = |x: i64, y: i64| {
            x >= 0
                && y >= 0
                && (x as usize) < self.w
                && (y as usize) < self.h
                && comp[y as usize * self.w + x as usize]
        };
        // Moore neighbourhood, clockwise starting west.
        const DIRS: [(i64, i64); 8] = [
            (-1, 0),
            (-1, -1),
            (0, -1),
            (1, -1),
            (1, 0),
            (1, 1),
            (0, 1),
            (-1, 1),
        ];
        let mut out = Vec::new();
        let mut cur = start;
        let mut back = 0usize; // we entered `start` from the west (lowest row, leftmost)
        let limit = 4 * (self.w + self.h) * 8 + 16;
        for _ in 0..limit {
            out.push(Point2::new(
                ((self.x0 + cur.0) as f64 + 0.5) * self.cell,
                ((self.y0 + cur.1) as f64 + 0.5) * self.cell,
            ));
            let mut moved = false;
            for k in 1..=8 {
                let d = (back + k) % 8;
                let (nx, ny) = (cur.0 + DIRS[d].0, cur.1 + DIRS[d].1);
                if inside(nx, ny) {
                    back = (d + 4) % 8;
                    cur = (nx, ny);
                    moved = true;
                    break;
                }
            }
            if !moved || cur == start {
                break;
            }
        }
        out
    }
}

/// The robot's path as the steps it took between 4-adjacent cells of the
/// free-space grid: each keyframe's origin joined to the previous one by a
/// 4-connected run of cells, and only the steps between neighbouring cell
/// centres kept, each once. A loop driven again and again adds no step it
/// already holds, so the path's size grows with the area driven over, not
/// with the time driven (a polyline of every keyframe grew by a point per
/// keyframe and every crossing test scanned all of it). Crossings are tested
/// against the steps, which stay within a cell of the driven path.
#[derive(Debug, Clone)]
pub(super) struct PathCells {
    pub(super) cell: f64,
    /// `(x, y, horizontal)`: the step from cell `(x, y)` to `(x + 1, y)`
    /// when horizontal, else to `(x, y + 1)`.
    pub(super) steps: HashSet<(i64, i64, bool)>,
    /// The steps in the order first taken (deterministic iteration).
    pub(super) order: Vec<(i64, i64, bool)>,
    pub(super) last: Option<(i64, i64)>,
}

impl PathCells {
    pub(super) fn new(cell: f64) -> Self {
        Self {
            cell,
            steps: HashSet::new(),
            order: Vec::new(),
            last: None,
        }
    }

    pub(super) fn cell_of(&self, p: &Point2<f64>) -> (i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        )
    }

    pub(super) fn centre(&self, c: (i64, i64)) -> Point2<f64> {
        Point2::new(
            (c.0 as f64 + 0.5) * self.cell,
            (c.1 as f64 + 0.5) * self.cell,
        )
    }

    pub(super) fn step(&mut self, a: (i64, i64), b: (i64, i64)) {
        let key = if a.1 == b.1 {
            (a.0.min(b.0), a.1, true)
        } else {
            (a.0, a.1.min(b.1), false)
        };
        if self.steps.insert(key) {
            self.order.push(key);
        }
    }

    /// Extends the path to `p` (a keyframe's origin).
    pub(super) fn push(&mut self, p: &Point2<f64>) {
        let to = self.cell_of(p);
        let Some(from) = self.last.replace(to) else {
            return;
        };
        // The cells of the straight run from the previous origin, made
        // 4-connected as FreeGrid::line does.
        let n = (to.0 - from.0).abs().max((to.1 - from.1).abs());
        let mut prev = from;
        for k in 1..=n {
            let x = from.0 + ((to.0 - from.0) * k + n / 2).div_euclid(n);
            let y = from.1 + ((to.1 - from.1) * k + n / 2).div_euclid(n);
            if prev.0 != x && prev.1 != y {
                self.step(prev, (x, prev.1));
                prev = (x, prev.1);
            }
            if prev != (x, y) {
                self.step(prev, (x, y));
            }
            prev = (x, y);
        }
    }

    /// The steps as segments between cell centres (map frame).
    pub(super) fn segments(&self) -> impl Iterator<Item = Segment2> + '_ {
        self.order.iter().map(|&(x, y, h)| {
            let b = if h { (x + 1, y) } else { (x, y + 1) };
            Segment2::new(self.centre((x, y)), self.centre(b))
        })
    }

    /// Whether a step of the path crosses `s` (map frame). The steps are
    /// bounded by the area driven over (a few thousand for a room), so a
    /// scan with a bounding-box reject is cheap.
    pub(super) fn crosses(&self, s: &Segment2) -> bool {
        let (x0, x1) = (s.a.x.min(s.b.x), s.a.x.max(s.b.x));
        let (y0, y1) = (s.a.y.min(s.b.y), s.a.y.max(s.b.y));
        self.segments().any(|step| {
            step.a.x.max(step.b.x) >= x0
                && step.a.x.min(step.b.x) <= x1
                && step.a.y.max(step.b.y) >= y0
                && step.a.y.min(step.b.y) <= y1
                && segments_cross(s, &step)
        })
    }
}

pub(super) fn segments_cross(a: &Segment2, b: &Segment2) -> bool {
    let cross = |o: Point2<f64>, p: Point2<f64>, q: Point2<f64>| {
        (p.x - o.x) * (q.y - o.y) - (p.y - o.y) * (q.x - o.x)
    };
    let d1 = cross(a.a, a.b, b.a);
    let d2 = cross(a.a, a.b, b.b);
    let d3 = cross(b.a, b.b, a.a);
    let d4 = cross(b.a, b.b, a.b);
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}
