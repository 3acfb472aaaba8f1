//! Parsers for the paper dataset's text formats (see the data README).
//!
//! Pure functions over `&str`: the caller reads the files and passes the path
//! only for error messages. Units are converted here, once: centimetres and
//! millimetres to metres, degrees to radians.

use crate::geometry::{Se2, Segment2};
use nalgebra::Point2;
use thiserror::Error;

/// A parse failure, located by line (1-based) in the named source.
#[derive(Debug, Error, PartialEq)]
#[error("{source_name}:{line}: {message}")]
pub struct ParseError {
    /// The file (or other source) name given by the caller.
    pub source_name: String,
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

/// One LiDAR return as recorded: counter-clockwise angle (rad) in [0, 2pi),
/// range (m), quality (0-255 as the device reports it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Return {
    /// Angle in radians, counter-clockwise from x, in [0, 2pi).
    pub angle: f64,
    /// Range in metres.
    pub range: f64,
    /// Device quality value.
    pub quality: u8,
}

impl Return {
    /// The return as a point in the LiDAR frame: (r cos a, r sin a).
    pub fn point(&self) -> Point2<f64> {
        Point2::new(self.range * self.angle.cos(), self.range * self.angle.sin())
    }
}

fn numbers<'a>(
    src: &str,
    line_no: usize,
    line: &'a str,
    want: usize,
) -> Result<Vec<f64>, ParseError> {
    let fields: Vec<&'a str> = line.split_whitespace().collect();
    if fields.len() < want {
        return Err(ParseError {
            source_name: src.to_string(),
            line: line_no,
            message: format!("expected {want} numbers, found {}", fields.len()),
        });
    }
    fields
        .iter()
        .take(want)
        .enumerate()
        .map(|(i, f)| {
            f.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| ParseError {
                    source_name: src.to_string(),
                    line: line_no,
                    message: format!("column {}: '{f}' is not a finite number", i + 1),
                })
        })
        .collect()
}

fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().filter_map(|(i, l)| {
        let t = l.trim();
        (!t.is_empty() && !t.starts_with('#')).then_some((i + 1, t))
    })
}

/// Parses `lidar/N.txt`: `angle_deg range_mm quality` per line, `#` comments.
/// Zero ranges (no return) are kept: filtering is the odometry's decision.
pub fn parse_scan(src: &str, text: &str) -> Result<Vec<Return>, ParseError> {
    data_lines(text)
        .map(|(n, l)| {
            let v = numbers(src, n, l, 3)?;
            if v[1] < 0.0 {
                return Err(ParseError {
                    source_name: src.to_string(),
                    line: n,
                    message: format!("negative range {}", v[1]),
                });
            }
            if !(0.0..=255.0).contains(&v[2]) {
                return Err(ParseError {
                    source_name: src.to_string(),
                    line: n,
                    message: format!("quality {} outside 0..=255", v[2]),
                });
            }
            Ok(Return {
                angle: v[0].to_radians().rem_euclid(std::f64::consts::TAU),
                range: v[1] / 1000.0,
                quality: v[2] as u8,
            })
        })
        .collect()
}

/// Parses `pose.txt`: `x_cm y_cm theta_rad` per line.
pub fn parse_poses(src: &str, text: &str) -> Result<Vec<Se2>, ParseError> {
    data_lines(text)
        .map(|(n, l)| {
            let v = numbers(src, n, l, 3)?;
            Ok(Se2::new(v[0] / 100.0, v[1] / 100.0, v[2]))
        })
        .collect()
}

/// Parses `floorPlan.txt`: `x_st y_st x_ed y_ed` in cm per line.
pub fn parse_floorplan(src: &str, text: &str) -> Result<Vec<Segment2>, ParseError> {
    data_lines(text)
        .map(|(n, l)| {
            let v = numbers(src, n, l, 4)?;
            Ok(Segment2::new(
                Point2::new(v[0] / 100.0, v[1] / 100.0),
                Point2::new(v[2] / 100.0, v[3] / 100.0),
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_converts_units_and_wraps() {
        let r = parse_scan("s", "#c\n356.8579 5605.0 188\n360.0 1000 10\n").expect("parses");
        assert_eq!(r.len(), 2);
        assert!((r[0].angle - 356.8579f64.to_radians()).abs() < 1e-12);
        assert!((r[0].range - 5.605).abs() < 1e-12);
        assert_eq!(r[0].quality, 188);
        assert!(r[1].angle.abs() < 1e-12);
    }

    #[test]
    fn bad_line_is_located() {
        let e = parse_scan("lidar/3.txt", "# x\n1 2 3\n1 x 3\n").expect_err("bad");
        assert_eq!(e.line, 3);
        assert!(e.to_string().starts_with("lidar/3.txt:3:"), "{e}");
    }

    #[test]
    fn poses_in_metres() {
        let p = parse_poses("p", "# x y rad\n6.44 -2.75 0.04\n").expect("parses");
        assert!((p[0].x - 0.0644).abs() < 1e-12 && (p[0].theta - 0.04).abs() < 1e-12);
    }
}
