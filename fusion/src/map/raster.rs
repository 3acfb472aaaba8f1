//! The map as a trinary occupancy image for navigation stacks: Nav2's
//! map_server pair (a binary PGM and its YAML), in memory (the caller
//! writes the files).
//!
//! Cells whose centre lies inside the floor region are free; cells outside
//! it within one cell of a wall are occupied (the walls bound the free
//! floor without eating into it); everything else is unknown. With
//! map_server's `negate: 0` a pixel `p` means occupancy `(255 - p) / 255`:
//! free 254 (occupancy 0.004 < `free_thresh` 0.25), occupied 0 (1.0 >
//! `occupied_thresh` 0.65), unknown 128 (0.498, between the two whatever
//! thresholds a reader uses; map_saver's 205 is 0.196, which a reader with
//! `free_thresh` 0.25 takes for free). The PGM's first row
//! is the map's top (largest y); `origin` is the pose of the lower-left
//! pixel's corner.

use crate::geometry::Segment2;
use nalgebra::Point2;
use std::fmt::Write as _;

/// PGM value of a free cell.
pub const FREE: u8 = 254;
/// PGM value of an occupied cell.
pub const OCCUPIED: u8 = 0;
/// PGM value of an unknown cell.
pub const UNKNOWN: u8 = 128;

/// A trinary occupancy raster, rows bottom (smallest y) first.
#[derive(Debug, Clone, PartialEq)]
pub struct Occupancy {
    /// World position of the lower-left corner of cell (0, 0), metres.
    pub origin: Point2<f64>,
    /// Cell size, metres.
    pub resolution: f64,
    /// Cells per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// PGM values ([`FREE`], [`OCCUPIED`], [`UNKNOWN`]), `width * height`,
    /// row 0 at the bottom.
    pub cells: Vec<u8>,
}

/// Why a map cannot be rasterised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RasterError {
    /// No region and no walls.
    #[error("the map is empty (no floor region, no walls): nothing to export")]
    Empty,
    /// The resolution is not a positive finite number.
    #[error("resolution {0} m: must be positive and finite")]
    Resolution(f64),
    /// The raster would be too large.
    #[error("{width} x {height} cells at {resolution} m is more than 100 M cells")]
    TooLarge {
        /// Cells per row.
        width: usize,
        /// Rows.
        height: usize,
        /// Cell size.
        resolution: f64,
    },
}

/// Whether `p` is inside the polygon (even-odd rule).
pub fn inside(poly: &[Point2<f64>], p: Point2<f64>) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + n - 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            c = !c;
        }
    }
    c
}

/// Rasterises the floor `region` and the `walls` (same frame) at
/// `resolution`, with `margin` metres of unknown around them.
pub fn occupancy(
    region: &[Point2<f64>],
    walls: &[Segment2],
    resolution: f64,
    margin: f64,
) -> Result<Occupancy, RasterError> {
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(RasterError::Resolution(resolution));
    }
    let pts = region
        .iter()
        .copied()
        .chain(walls.iter().flat_map(|s| [s.a, s.b]))
        .filter(|p| p.x.is_finite() && p.y.is_finite());
    let (mut lo, mut hi) = (
        Point2::new(f64::INFINITY, f64::INFINITY),
        Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in pts {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    if !lo.x.is_finite() {
        return Err(RasterError::Empty);
    }
    let margin = margin.max(resolution);
    // The origin on the resolution's grid, so exports of one map line up.
    let origin = Point2::new(
        ((lo.x - margin) / resolution).floor() * resolution,
        ((lo.y - margin) / resolution).floor() * resolution,
    );
    let width = ((hi.x + margin - origin.x) / resolution).ceil() as usize;
    let height = ((hi.y + margin - origin.y) / resolution).ceil() as usize;
    if width.saturating_mul(height) > 100_000_000 {
        return Err(RasterError::TooLarge {
            width,
            height,
            resolution,
        });
    }
    let mut cells = vec![UNKNOWN; width * height];
    let centre = |ix: usize, iy: usize| {
        Point2::new(
            origin.x + (ix as f64 + 0.5) * resolution,
            origin.y + (iy as f64 + 0.5) * resolution,
        )
    };
    if region.len() >= 3 {
        // Scanline fill: per row, the crossings of the row's centre line.
        let n = region.len();
        for iy in 0..height {
            let y = origin.y + (iy as f64 + 0.5) * resolution;
            let mut xs: Vec<f64> = (0..n)
                .filter_map(|i| {
                    let (a, b) = (region[i], region[(i + n - 1) % n]);
                    ((a.y > y) != (b.y > y)).then(|| (b.x - a.x) * (y - a.y) / (b.y - a.y) + a.x)
                })
                .collect();
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                // Cells whose centre x lies in [pair[0], pair[1]).
                let from = ((pair[0] - origin.x) / resolution - 0.5).ceil().max(0.0) as usize;
                let to =
                    (((pair[1] - origin.x) / resolution - 0.5).ceil().max(0.0) as usize).min(width);
                for c in &mut cells[iy * width + from.min(width)..iy * width + to] {
                    *c = FREE;
                }
            }
        }
    }
    for s in walls {
        let len = s.length();
        let steps = (len / (resolution * 0.25)).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let p = s.a + (s.b - s.a) * (k as f64 / steps as f64);
            let cx = ((p.x - origin.x) / resolution).floor() as i64;
            let cy = ((p.y - origin.y) / resolution).floor() as i64;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (x, y) = (cx + dx, cy + dy);
                    if x < 0 || y < 0 || x >= width as i64 || y >= height as i64 {
                        continue;
                    }
                    let (x, y) = (x as usize, y as usize);
                    let i = y * width + x;
                    if cells[i] != FREE && s.distance_to(centre(x, y)) <= resolution {
                        cells[i] = OCCUPIED;
                    }
                }
            }
        }
    }
    Ok(Occupancy {
        origin,
        resolution,
        width,
        height,
        cells,
    })
}

impl Occupancy {
    /// The binary PGM (P5, maxval 255), top row first.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        for row in (0..self.height).rev() {
            out.extend_from_slice(&self.cells[row * self.width..(row + 1) * self.width]);
        }
        out
    }

    /// map_server's YAML for the PGM named `image` (beside it).
    pub fn nav2_yaml(&self, image: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "image: {image}");
        let _ = writeln!(s, "mode: trinary");
        let _ = writeln!(s, "resolution: {}", self.resolution);
        let _ = writeln!(s, "origin: [{}, {}, 0.0]", self.origin.x, self.origin.y);
        let _ = writeln!(s, "negate: 0");
        let _ = writeln!(s, "occupied_thresh: 0.65");
        let _ = writeln!(s, "free_thresh: 0.25");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_is_free_inside_and_walled_outside() {
        let sq = [
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 0.0),
            Point2::new(2.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        let walls: Vec<Segment2> = (0..4)
            .map(|i| Segment2::new(sq[i], sq[(i + 1) % 4]))
            .collect();
        let o = occupancy(&sq, &walls, 0.1, 0.3).expect("raster");
        let free = o.cells.iter().filter(|&&c| c == FREE).count();
        assert_eq!(free, 20 * 10);
        assert!(o.cells.contains(&OCCUPIED));
        let pgm = o.to_pgm();
        let header = format!("P5\n{} {}\n255\n", o.width, o.height);
        assert!(pgm.starts_with(header.as_bytes()));
        assert_eq!(pgm.len(), header.len() + o.width * o.height);
        assert!(o.nav2_yaml("map.pgm").contains("origin: [-0.3"));
        assert_eq!(occupancy(&[], &[], 0.1, 0.0), Err(RasterError::Empty));
    }
}
