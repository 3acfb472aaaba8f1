//! LiDAR odometry on the paper's three scenes against the authors' pose.txt
//! (their own ICP): per-step relative motion, median and p90 (docs/design.md §5.1).
//! Skips with a message when the dataset is absent.

use layoutd_dataset::{parse_poses, parse_scan};
use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_fusion::lidar::filter::{filter_scan, FilterParams};
use layoutd_fusion::lidar::motion_between;
use layoutd_fusion::lidar::odometry::{LidarOdometry, OdometryParams};
use nalgebra::Point2;
use std::path::{Path, PathBuf};

const DATA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/lidar-camera-dataset"
);

struct Scene {
    scans: Vec<Vec<Point2<f64>>>,
    poses: Vec<Se2>,
}

fn load(dir: &Path) -> Option<Scene> {
    let poses_text = std::fs::read_to_string(dir.join("pose.txt")).ok()?;
    let poses: Vec<_> = parse_poses("pose.txt", &poses_text)
        .expect("pose.txt parses")
        .into_iter()
        .map(layoutd_fusion::geometry::Se2::from)
        .collect();
    let mut scans = Vec::new();
    for n in 1.. {
        let p = dir.join("lidar").join(format!("{n}.txt"));
        let Ok(text) = std::fs::read_to_string(&p) else {
            break;
        };
        let returns = parse_scan(&p.display().to_string(), &text).expect("scan parses");
        scans.push(filter_scan(&returns, &robot_filter()));
    }
    Some(Scene { scans, poses })
}

/// The paper's robot sees its own structure (mast, cables) at 0.25-0.45 m,
/// 90-150 degrees, in every scan; returns between 0.45 and 0.6 m are almost
/// absent. Robot-fixed points pull ICP towards zero motion where walls do not
/// constrain it (the corridor), so they are cut by the minimum range.
fn robot_filter() -> FilterParams {
    FilterParams {
        min_range: 0.5,
        ..FilterParams::default()
    }
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s[((s.len() - 1) as f64 * q).round() as usize]
}

fn dataset_params() -> OdometryParams {
    OdometryParams {
        // The robot stops at every scan of the dataset: each is a keyframe.
        keyframe_distance: 0.0,
        keyframe_angle: 0.0,
        ..OdometryParams::default()
    }
}

#[test]
fn per_step_motion_matches_the_authors_icp() {
    let root = PathBuf::from(DATA);
    if !root.is_dir() {
        println!("skipped: dataset not found at {}", root.display());
        return;
    }
    println!("scene               steps  trans median  p90      rot median  p90       searched  degenerate  >10cm");
    for name in ["noncluttered-scene", "cluttered-scene", "long-corridor"] {
        let Some(scene) = load(&root.join(name)) else {
            println!("{name}: skipped (files missing)");
            continue;
        };
        let mut odo = LidarOdometry::new(dataset_params());
        let mut et = Vec::new();
        let mut er = Vec::new();
        let mut searched = 0;
        let mut degenerate = 0;
        let mut big = Vec::new();
        let n = scene.scans.len().min(scene.poses.len());
        for k in 0..n {
            let up = odo
                .process(&scene.scans[k], None)
                .unwrap_or_else(|e| panic!("{name} scan {}: {e}", k + 1));
            if k == 0 {
                continue;
            }
            let truth = motion_between(&scene.poses[k - 1], &scene.poses[k]);
            let e = ((up.motion.x - truth.x).powi(2) + (up.motion.y - truth.y).powi(2)).sqrt();
            let r = wrap_angle(up.motion.theta - truth.theta).abs();
            et.push(e);
            er.push(r);
            searched += up.searched as usize;
            degenerate += up.degenerate.is_some() as usize;
            if e > 0.1 {
                big.push(format!(
                    "{}->{}: c {:.4} s {} ours ({:.3}, {:.3}, {:.2} deg) authors ({:.3}, {:.3}, {:.2} deg)",
                    k,
                    k + 1,
                    up.constraint,
                    up.searched,
                    up.motion.x,
                    up.motion.y,
                    up.motion.theta.to_degrees(),
                    truth.x,
                    truth.y,
                    truth.theta.to_degrees()
                ));
            }
        }
        let (tm, t9, rm, r9) = (
            quantile(&et, 0.5),
            quantile(&et, 0.9),
            quantile(&er, 0.5),
            quantile(&er, 0.9),
        );
        println!(
            "{name:<19} {:>5}  {:>8.2} cm  {:>5.2} cm  {:>6.3} deg  {:>6.3} deg  {searched:>8}  {degenerate:>10}  {:>5}",
            et.len(),
            tm * 100.0,
            t9 * 100.0,
            rm.to_degrees(),
            r9.to_degrees(),
            big.len()
        );
        for b in &big {
            println!("    {b}");
        }
        assert!(tm < 0.02, "{name}: median translation error {tm} m");
        assert!(
            rm < 0.5f64.to_radians(),
            "{name}: median rotation error {} deg",
            rm.to_degrees()
        );
    }
}
