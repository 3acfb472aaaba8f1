//! How far apart the LiDAR measures the ground truth's walls within single
//! scans, against the distances `floorPlan.txt` draws.
//!
//! A wall-intersection RMSE mixes three things: the floor plan's own
//! measurements, the odometry that stitches the scans, and the layout
//! built on them. Within one scan there is no odometry: when one revolution
//! sees two parallel walls of the ground truth, the distance between them is
//! pure ranging. So for every pair of parallel ground-truth walls, and every
//! scan that sees both, this example measures that distance (the median
//! signed offset of the scan's points near each wall, along their common
//! normal) and compares it with the floor plan's. A LiDAR range-scale error
//! would stretch every direction alike; a floor plan drawn or measured too
//! long in one direction shows as pairs along that direction only. Ranging
//! that degrades with distance shows as a pair measured shorter from afar:
//! each pair's scans are split at their median distance to the two walls,
//! and both halves are printed (for two walls on opposite sides of the
//! robot that distance is fixed by the geometry, so only pairs on one side
//! tell).
//!
//! Scans are placed with the dataset's own poses (pose.txt) and brought into
//! the floor plan's frame with the registration `layoutctl eval` found
//! (`eval.json` in a run's output). The registration and the poses only
//! choose which points belong to which wall; the distances themselves come
//! from single scans.
//!
//! Run: `target/release/layoutctl run --dataset DIR --out OUT &&
//! target/release/layoutctl eval --dataset DIR --out OUT`, then
//! `cargo run --release -p layoutd-fusion --example gt_ranging -- DIR OUT`.

use std::path::PathBuf;

use layoutd_dataset::{parse_floorplan, parse_poses, parse_scan};
use layoutd_fusion::geometry::Segment2;
use nalgebra::{Point2, Rotation2, Vector2};

/// Half-width of the band around a wall's line that counts as that wall, m.
const BAND: f64 = 0.25;
/// Points this close to a wall's ends are left out (corners, other walls), m.
const END_MARGIN: f64 = 0.15;
/// A wall counts as seen by a scan with this many points in its band.
const MIN_POINTS: usize = 5;
/// Walls within this angle of each other are a parallel pair, degrees.
const PARALLEL_DEG: f64 = 3.0;
/// Pairs closer than this (two faces of one thin wall) are skipped, m.
const MIN_SEPARATION: f64 = 0.5;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dir, out] = args.as_slice() else {
        return Err("usage: gt_ranging DATASET_SCENE_DIR RUN_OUT_DIR".into());
    };
    let dir = PathBuf::from(dir);
    if !dir.is_dir() {
        println!("skipped: {} not found", dir.display());
        return Ok(());
    }
    let read = |p: PathBuf| -> Result<(String, String), Box<dyn std::error::Error>> {
        let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        Ok((p.display().to_string(), text))
    };
    let (src, text) = read(dir.join("floorPlan.txt"))?;
    let walls: Vec<_> = parse_floorplan(&src, &text)?
        .into_iter()
        .map(layoutd_fusion::geometry::Segment2::from)
        .collect();
    let (src, text) = read(dir.join("pose.txt"))?;
    let poses: Vec<_> = parse_poses(&src, &text)?
        .into_iter()
        .map(layoutd_fusion::geometry::Se2::from)
        .collect();
    let (src, text) = read(PathBuf::from(out).join("eval.json"))?;
    let eval: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{src}: {e}"))?;
    let reg = eval["registration"]
        .as_array()
        .filter(|a| a.len() == 3)
        .and_then(|a| Some((a[0].as_f64()?, a[1].as_f64()?, a[2].as_f64()?)))
        .ok_or_else(|| format!("{src}: no registration [tx, ty, theta]"))?;
    // The run's map is the dataset's LiDAR frame, mirrored when the aligner
    // found the LiDAR mirrored, and the evaluation mirrors it back before
    // registering: the two cancel, so the registration applies to the
    // dataset's frame as it is.
    let (rot, t) = (Rotation2::new(reg.2), Vector2::new(reg.0, reg.1));

    // Per scan, per wall: the median signed offset of its points from the
    // wall's line (along the wall's left normal), if the scan sees it.
    let normal = |w: &Segment2| {
        let d = w.direction();
        Vector2::new(-d.y, d.x)
    };
    let mut seen: Vec<Vec<Option<f64>>> = Vec::new();
    // The robot's position per scan, in the floor plan's frame.
    let mut at: Vec<Point2<f64>> = Vec::new();
    for (k, pose) in poses.iter().enumerate() {
        let path = dir.join("lidar").join(format!("{}.txt", k + 1));
        let Ok((src, text)) = read(path) else {
            continue;
        };
        let scan = parse_scan(&src, &text)?;
        let pts: Vec<Point2<f64>> = scan
            .iter()
            .filter(|r| r.range > 0.0)
            .map(|r| rot * pose.apply(r.point()) + t)
            .collect();
        at.push(rot * pose.apply(Point2::origin()) + t);
        seen.push(
            walls
                .iter()
                .map(|w| {
                    let (d, n, len) = (w.direction(), normal(w), w.length());
                    let mut off: Vec<f64> = pts
                        .iter()
                        .filter_map(|p| {
                            let q = p - w.a;
                            let s = q.dot(&d);
                            let o = q.dot(&n);
                            (s > END_MARGIN && s < len - END_MARGIN && o.abs() < BAND).then_some(o)
                        })
                        .collect();
                    (off.len() >= MIN_POINTS).then(|| median(&mut off))
                })
                .collect(),
        );
    }

    println!(
        "{}: {} scans, {} ground-truth walls; pairs of parallel walls seen by one scan",
        dir.display(),
        seen.len(),
        walls.len()
    );
    println!(
        "{:>28} {:>28} | scans | floor plan m | one scan m (sd) | near / far half m | difference cm | ratio",
        "wall", "wall"
    );
    let fmt = |w: &Segment2| format!("({:.2},{:.2})-({:.2},{:.2})", w.a.x, w.a.y, w.b.x, w.b.y);
    let mut by_axis: [Vec<f64>; 2] = Default::default();
    for i in 0..walls.len() {
        for j in i + 1..walls.len() {
            let (wi, wj) = (&walls[i], &walls[j]);
            let (ni, nj) = (normal(wi), normal(wj));
            let cos = ni.dot(&nj);
            if cos.abs() < PARALLEL_DEG.to_radians().cos() {
                continue;
            }
            // Separation along i's normal: j's line sits at this offset.
            let gt = (wj.a - wi.a).dot(&ni);
            if gt.abs() < MIN_SEPARATION {
                continue;
            }
            let sign = cos.signum();
            // (separation, robot's mean distance to the two walls' lines)
            let mut both: Vec<(f64, f64)> = seen
                .iter()
                .zip(&at)
                .filter_map(|(s, p)| {
                    let range = ((p - wi.a).dot(&ni).abs() + (p - wj.a).dot(&nj).abs()) / 2.0;
                    Some((gt + sign * s[j]? - s[i]?, range))
                })
                .collect();
            if both.len() < 4 {
                continue;
            }
            both.sort_by(|a, b| a.1.total_cmp(&b.1));
            let half = both.len() / 2;
            let mut near: Vec<f64> = both[..half].iter().map(|b| b.0).collect();
            let mut far: Vec<f64> = both[half..].iter().map(|b| b.0).collect();
            let (near, far) = (median(&mut near), median(&mut far));
            let (r_near, r_far) = (both[half / 2].1, both[half + (both.len() - half) / 2].1);
            let mut d: Vec<f64> = both.iter().map(|b| b.0).collect();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
            let m = median(&mut d);
            let ratio = m / gt;
            // Which floor-plan axis the separation runs along.
            by_axis[usize::from(ni.y.abs() > ni.x.abs())].push(ratio);
            println!(
                "{:>28} {:>28} | {:5} | {:12.3} | {:8.3} ({:.3}) | {:.3} at {:.1} / {:.3} at {:.1} | {:13.1} | {:.4}",
                fmt(wi),
                fmt(wj),
                d.len(),
                gt.abs(),
                m.abs(),
                sd,
                near.abs(),
                r_near,
                far.abs(),
                r_far,
                (m.abs() - gt.abs()) * 100.0,
                ratio
            );
        }
    }
    for (axis, r) in by_axis.iter_mut().enumerate() {
        if !r.is_empty() {
            println!(
                "separations along the floor plan's {}: {} pairs, median ratio one scan / floor plan {:.4}",
                ["x", "y"][axis],
                r.len(),
                median(r)
            );
        }
    }
    Ok(())
}
