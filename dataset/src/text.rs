//! The dataset's text formats (see the data README), parsed and written.
//!
//! Pure functions over `&str`: the caller reads the files and passes the path
//! only for error messages. Units are converted here, once: centimetres and
//! millimetres to metres, degrees to radians (and back when writing).

use std::fmt::Write as _;

use nalgebra::Point2;
use thiserror::Error;

use crate::Return;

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

/// A row of `pose.txt`: the LiDAR's planar pose, metres and radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians, as recorded.
    pub theta: f64,
}

/// A row of `floorPlan.txt`: one wall segment, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// First endpoint.
    pub a: Point2<f64>,
    /// Second endpoint.
    pub b: Point2<f64>,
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

/// The `#COUNT=N` header of a scan file, with its line: the number of
/// samples the recorder wrote, against which a truncated file is caught.
fn count_header(src: &str, text: &str) -> Result<Option<(usize, usize)>, ParseError> {
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if !t.starts_with('#') {
            // Headers come before the data.
            if !t.is_empty() {
                break;
            }
            continue;
        }
        if let Some(v) = t.strip_prefix("#COUNT=") {
            return v
                .trim()
                .parse::<usize>()
                .map(|n| Some((i + 1, n)))
                .map_err(|_| ParseError {
                    source_name: src.to_string(),
                    line: i + 1,
                    message: format!("#COUNT={v}: not a sample count"),
                });
        }
    }
    Ok(None)
}

/// Parses `lidar/N.txt`: `angle_deg range_mm quality` per line, `#` comments.
/// Zero ranges (no return) are kept: filtering is the odometry's decision.
/// When the file has a `#COUNT=N` header (the recorder's and the
/// simulator's do), it must hold exactly N samples: a file cut short by a
/// full disk or an interrupted copy is an error at the header's line, not a
/// partial scan.
pub fn parse_scan(src: &str, text: &str) -> Result<Vec<Return>, ParseError> {
    let count = count_header(src, text)?;
    let returns = data_lines(text)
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
        .collect::<Result<Vec<_>, _>>()?;
    if let Some((line, n)) = count {
        if returns.len() != n {
            let what = if returns.len() < n {
                "the file is truncated"
            } else {
                "the file holds more samples than its header says"
            };
            return Err(ParseError {
                source_name: src.to_string(),
                line,
                message: format!("#COUNT={n} but {} samples follow ({what})", returns.len()),
            });
        }
    }
    Ok(returns)
}

/// Formats a scan as `lidar/N.txt`: the `#RPLIDAR SCAN DATA{origin}` title,
/// `#COUNT=N`, one `#` line per `extra_header` entry, the column titles (the
/// recorder's spelling), then `angle_deg range_mm quality` per return.
pub fn format_scan(
    origin: &str,
    extra_header: &[String],
    returns: impl ExactSizeIterator<Item = Return>,
) -> String {
    let mut s = String::with_capacity(returns.len() * 24 + 200);
    let _ = writeln!(s, "#RPLIDAR SCAN DATA{origin}");
    let _ = writeln!(s, "#COUNT={}", returns.len());
    for h in extra_header {
        let _ = writeln!(s, "#{h}");
    }
    s.push_str("#Angule\tDistance\tQuality\n");
    for p in returns {
        let _ = writeln!(
            s,
            "{:.4} {:.1} {}",
            p.angle.to_degrees(),
            p.range * 1000.0,
            p.quality
        );
    }
    s
}

/// Parses `pose.txt`: `x_cm y_cm theta_rad` per line.
pub fn parse_poses(src: &str, text: &str) -> Result<Vec<PlanarPose>, ParseError> {
    data_lines(text)
        .map(|(n, l)| {
            let v = numbers(src, n, l, 3)?;
            Ok(PlanarPose {
                x: v[0] / 100.0,
                y: v[1] / 100.0,
                theta: v[2],
            })
        })
        .collect()
}

/// One `pose.txt` row (with its newline) for a pose in metres and radians.
pub fn format_pose_line(p: &PlanarPose) -> String {
    format!("{:.4} {:.4} {:.6}\n", p.x * 100.0, p.y * 100.0, p.theta)
}

/// Parses `floorPlan.txt`: `x_st y_st x_ed y_ed` in cm per line.
pub fn parse_floorplan(src: &str, text: &str) -> Result<Vec<Wall>, ParseError> {
    data_lines(text)
        .map(|(n, l)| {
            let v = numbers(src, n, l, 4)?;
            Ok(Wall {
                a: Point2::new(v[0] / 100.0, v[1] / 100.0),
                b: Point2::new(v[2] / 100.0, v[3] / 100.0),
            })
        })
        .collect()
}

/// One `floorPlan.txt` row (with its newline) for a wall in metres.
pub fn format_wall_line(w: &Wall) -> String {
    format!(
        "{:.2} {:.2} {:.2} {:.2}\n",
        w.a.x * 100.0,
        w.a.y * 100.0,
        w.b.x * 100.0,
        w.b.y * 100.0
    )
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

    #[test]
    fn truncated_scan_is_refused_at_its_count_header() {
        let text =
            "#RPLIDAR SCAN DATA\n#COUNT=3\n#Angule\tDistance\tQuality\n1 1000 188\n2 1000 188\n";
        let e = parse_scan("lidar/7.txt", text).expect_err("short");
        assert_eq!(e.line, 2);
        assert!(
            e.to_string().starts_with(
                "lidar/7.txt:2: #COUNT=3 but 2 samples follow (the file is truncated)"
            ),
            "{e}"
        );
        let longer = text.replace("COUNT=3", "COUNT=1");
        let e = parse_scan("lidar/7.txt", &longer).expect_err("long");
        assert!(e.message.contains("more samples"), "{e}");
        let right = text.replace("COUNT=3", "COUNT=2");
        assert_eq!(parse_scan("lidar/7.txt", &right).expect("whole").len(), 2);
        let bad = text.replace("COUNT=3", "COUNT=x");
        assert_eq!(parse_scan("s", &bad).expect_err("bad count").line, 2);
    }

    #[test]
    fn written_scan_reads_back() {
        let r = [
            Return {
                angle: 0.5,
                range: 1.25,
                quality: 188,
            },
            Return {
                angle: 6.0,
                range: 0.0,
                quality: 0,
            },
        ];
        let text = format_scan(" (test)", &["X=1".into()], r.iter().copied());
        assert!(
            text.starts_with("#RPLIDAR SCAN DATA (test)\n#COUNT=2\n#X=1\n"),
            "{text}"
        );
        let back = parse_scan("t", &text).expect("reads back");
        assert_eq!(back.len(), 2);
        assert!((back[0].angle - 0.5).abs() < 1e-5 && (back[0].range - 1.25).abs() < 1e-9);
    }
}
