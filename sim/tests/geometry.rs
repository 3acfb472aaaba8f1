//! Geometry against closed-form answers: image rows, LiDAR ranges, labels
//! versus the rendered image.

mod common;

use common::{box_room, CLEAN_CAMERA, CLEAN_LIDAR, POSES};
use layoutd_fusion::render::{FLOOR, UNKNOWN};
use layoutd_sim::lidar::exact_range;
use layoutd_sim::{Scenario, Simulator};

fn sim(text: &str) -> Simulator {
    Simulator::new(Scenario::from_toml_str("test", text).expect("valid scenario")).expect("builds")
}

/// Distance from (x, y) along angle `a` to the walls of the [0,6]x[0,4] box.
fn box_distance(x: f64, y: f64, a: f64) -> f64 {
    let (c, s) = (a.cos(), a.sin());
    let mut best = f64::INFINITY;
    for (t, ok) in [
        ((6.0 - x) / c, c > 0.0),
        ((0.0 - x) / c, c < 0.0),
        ((4.0 - y) / s, s > 0.0),
        ((0.0 - y) / s, s < 0.0),
    ] {
        if ok && t > 0.0 {
            best = best.min(t);
        }
    }
    best
}

#[test]
fn wall_lands_on_the_predicted_row() {
    let s = sim(&box_room(CLEAN_LIDAR, CLEAN_CAMERA, POSES));
    let kf = s.keyframes()[0];
    // Level camera 1 m up at (2, 2) facing +x: the far wall (x = 6) is 4 m
    // ahead, its foot at v = cy + fy * 1 / 4 and its top (2.5 m) at
    // v = cy - fy * 1.5 / 4, for the column through the principal point.
    let intr = s.intrinsics();
    let labels = s.labels_at(kf.frame_ns);
    let col = intr.cx.round() as usize;
    let w = intr.width as usize;
    let column: Vec<u8> = (0..intr.height as usize)
        .map(|v| labels.data[v * w + col])
        .collect();
    let foot = intr.cy + intr.fy / 4.0;
    let top = intr.cy - intr.fy * 1.5 / 4.0;
    let first_floor = column
        .iter()
        .position(|&l| l == FLOOR)
        .expect("floor visible") as f64;
    let first_wall = column
        .iter()
        .position(|&l| l != UNKNOWN)
        .expect("wall visible") as f64;
    // Pixel centres are integers: the first floor row is the first centre below the foot.
    assert_eq!(first_floor, foot.floor() + 1.0, "foot at {foot}");
    assert_eq!(first_wall, top.ceil(), "top at {top}");
    // The wall there is wall 2 (segment (6,0)-(6,4)).
    assert_eq!(column[(foot - 2.0) as usize], 2);
}

#[test]
fn lidar_ranges_equal_analytic_distances() {
    for mirrored in [false, true] {
        let lidar = format!("{CLEAN_LIDAR}\nmirrored = {mirrored}");
        let s = sim(&box_room(&lidar, CLEAN_CAMERA, POSES));
        for kf in s.keyframes() {
            let scan = s.scan_at(kf.scan_start_ns);
            assert_eq!(scan.samples.len(), 720);
            let p = kf.pose;
            for smp in &scan.samples {
                // Device angle to physical angle: mirrored turns the other way.
                let a = if mirrored { -smp.angle } else { smp.angle };
                let want = box_distance(p.x, p.y, p.theta + a);
                assert!(smp.quality > 0, "dropout with dropouts off");
                assert!(
                    (smp.range - want).abs() < 1e-9,
                    "range {} want {want}",
                    smp.range
                );
                let exact = exact_range(s.world(), &p, a).expect("hit");
                assert!((exact - want).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn labels_agree_with_the_rendered_image() {
    // Dark floor (0.2), bright walls (0.9 * shade), mid ceiling: in every
    // column the label changes where the image's intensity jumps.
    let camera = format!(
        "{}\nroll_deg = 3.0\nyaw_deg = 20.0\nsupersample = 4",
        CLEAN_CAMERA.replace("tilt_deg = 0.0", "tilt_deg = 10.0")
    );
    let s = sim(&box_room(CLEAN_LIDAR, &camera, POSES));
    for kf in s.keyframes() {
        let frame = s.frame_at(kf.frame_ns);
        let labels = s.labels_at(kf.frame_ns);
        let (w, h) = (frame.width as usize, frame.height as usize);
        let mut checked = 0;
        for x in (5..w - 5).step_by(7) {
            let col_l: Vec<u8> = (0..h).map(|v| labels.data[v * w + x]).collect();
            let col_i: Vec<u8> = (0..h).map(|v| frame.pixels[v * w + x]).collect();
            // Lowest wall row and the image row where the floor's darkness starts.
            let Some(boundary) = (1..h).find(|&v| {
                col_l[v - 1] != FLOOR && col_l[v] == FLOOR && col_l[v..].iter().all(|&l| l == FLOOR)
            }) else {
                continue;
            };
            let mid = (0.2 + 0.9 * 0.72) / 2.0 * 255.0;
            let dark = (0..h)
                .rev()
                .find(|&v| (col_i[v] as f64) > mid)
                .map(|v| v + 1)
                .expect("bright wall");
            assert!(
                (dark as i64 - boundary as i64).abs() <= 1,
                "column {x}: labels say floor from row {boundary}, image from row {dark}"
            );
            // Above the boundary the image is bright where the labels say wall.
            assert!(col_i[boundary - 2] as f64 > mid && (col_i[boundary + 1] as f64) < mid);
            checked += 1;
        }
        assert!(
            checked > 30,
            "only {checked} columns had a wall-floor boundary"
        );
    }
}

#[test]
fn mirrored_scans_and_poses_rebuild_the_mirrored_map() {
    // pose.txt of a mirrored LiDAR is (x, -y, -theta) of the map pose; the
    // scan point (r cos a, r sin a) mapped with it is the mirror of the true
    // wall point.
    let lidar = format!("{CLEAN_LIDAR}\nmirrored = true");
    let s = sim(&box_room(&lidar, CLEAN_CAMERA, POSES));
    let m0 = s.world_from_map();
    let map_walls: Vec<_> = s
        .world()
        .walls
        .iter()
        .map(|w| w.seg.transformed(&m0.inverse()))
        .collect();
    for kf in s.keyframes() {
        let pm = m0.inverse().compose(&kf.pose);
        let file = layoutd_fusion::geometry::Se2::new(pm.x, -pm.y, -pm.theta);
        let scan = s.scan_at(kf.scan_start_ns);
        for smp in scan.samples.iter().step_by(13) {
            let q = file.apply(nalgebra::Point2::new(
                smp.range * smp.angle.cos(),
                smp.range * smp.angle.sin(),
            ));
            let unmirrored = nalgebra::Point2::new(q.x, -q.y);
            let d = map_walls
                .iter()
                .map(|w| w.distance_to(unmirrored))
                .fold(f64::INFINITY, f64::min);
            assert!(d < 1e-6, "point {unmirrored} is {d} m from every wall");
        }
    }
}
