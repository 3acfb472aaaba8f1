//! Wall lines, the wall map, corners and the floor region on ray-cast scans
//! of a known room (docs/design.md §5.1, §7.1, §7.2), plus a summary on the paper's scenes.

mod lidar_common;

use layoutd_dataset::parse_scan;
use layoutd_fusion::lidar::corners::{find_corners, CornerParams};
use layoutd_fusion::lidar::filter::{filter_scan, FilterParams};
use layoutd_fusion::lidar::lines::{extract_lines, LineParams};
use layoutd_fusion::lidar::occupancy::{
    polygon_area, OccupancyGrid, OccupancyParams, RegionParams,
};
use layoutd_fusion::lidar::odometry::{LidarOdometry, OdometryParams};
use layoutd_fusion::lidar::wall_map::{WallMap, WallMapParams};
use lidar_common::{ellipse_path, World};
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// The test room's outline (the first 10 segments of `World::test_room`).
const OUTLINE: usize = 10;

#[test]
fn wall_map_corners_and_region_of_a_known_room() {
    let world = World::test_room();
    let truth = ellipse_path((0.0, 0.0), 4.2, 2.1, 0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut odo = LidarOdometry::new(OdometryParams::default());
    let mut walls = WallMap::new(WallMapParams::default());
    let mut grid = OccupancyGrid::new(OccupancyParams::default());
    let first = truth[0];
    // Map-frame versions of the true outline walls.
    let outline: Vec<_> = world.segments[..OUTLINE]
        .iter()
        .map(|s| s.transformed(&first.inverse()))
        .collect();
    let mut ids_of_truth: BTreeMap<usize, Vec<u32>> = BTreeMap::new();
    for pose in truth.iter().step_by(2) {
        let pts = filter_scan(
            &world.scan(pose, 1600, 12.0, 0.015, 0.01, &mut rng),
            &FilterParams::default(),
        );
        let up = odo.process(&pts, None).expect("registers");
        let Some(kf) = up.keyframe else { continue };
        let lines = extract_lines(&pts, &LineParams::default());
        let ids = walls.insert(&up.pose, &lines, kf);
        grid.integrate(&up.pose, &pts);
        // Record which ids each true wall was given.
        for (line, id) in lines.iter().zip(&ids) {
            let l = line.transformed(&up.pose);
            let mid = Point2::from((l.segment.a.coords + l.segment.b.coords) * 0.5);
            if let Some((k, _)) = outline
                .iter()
                .enumerate()
                .map(|(k, s)| (k, s.distance_to(mid)))
                .filter(|(_, d)| *d < 0.05)
                .min_by(|a, b| a.1.total_cmp(&b.1))
            {
                ids_of_truth.entry(k).or_default().push(*id);
            }
        }
    }
    // Ids are stable: every id a true wall was ever given resolves to the id
    // it got first (younger duplicates fold into the older wall).
    for (k, ids) in &ids_of_truth {
        for id in ids {
            assert_eq!(
                walls.resolve(*id),
                Some(ids[0]),
                "true wall {k}: ids {ids:?}"
            );
        }
    }
    let confirmed: Vec<_> = walls.confirmed(3).collect();
    println!(
        "walls: {} total, {} with support >= 3",
        walls.walls().len(),
        confirmed.len()
    );
    // Every true outline wall longer than 1 m is in the map, on its line.
    for (k, s) in outline.iter().enumerate().filter(|(_, s)| s.length() > 1.0) {
        let found = confirmed.iter().find(|w| {
            let ang = w.segment.direction().dot(&s.direction()).abs();
            ang > 2f64.to_radians().cos()
                && s.distance_to(Point2::from(
                    (w.segment.a.coords + w.segment.b.coords) * 0.5,
                )) < 0.03
        });
        let w = found.unwrap_or_else(|| panic!("outline wall {k} ({s:?}) not in the map"));
        println!(
            "  wall {k}: id {} support {} length {:.2} m of {:.2} m",
            w.id,
            w.support,
            w.segment.length(),
            s.length()
        );
        assert!(w.segment.length() > 0.6 * s.length());
    }
    // The room's corners (outline vertices between walls longer than 1 m).
    let corners = find_corners(confirmed.iter().copied(), &CornerParams::default());
    let mut matched = 0;
    for k in 0..OUTLINE {
        let (prev, next) = (&outline[(k + OUTLINE - 1) % OUTLINE], &outline[k]);
        if prev.length() < 1.0 || next.length() < 1.0 {
            continue;
        }
        let v = next.a;
        let best = corners
            .iter()
            .map(|c| (c.point - v).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(best < 0.05, "room corner {v} not found (nearest {best} m)");
        matched += 1;
    }
    println!(
        "corners: {} found, {matched} room corners matched within 5 cm",
        corners.len()
    );
    assert!(matched >= 5);
    // The floor region: the room's area (minus what the path never saw).
    let region = grid
        .floor_region(Point2::origin(), &RegionParams::default())
        .expect("region");
    let room_area = polygon_area(
        &world.segments[..OUTLINE]
            .iter()
            .map(|s| s.a)
            .collect::<Vec<_>>(),
    );
    let area = polygon_area(&region);
    println!(
        "region: {} vertices, {area:.2} m^2 of {room_area:.2} m^2",
        region.len()
    );
    assert!(
        area > 0.9 * room_area && area < 1.03 * room_area,
        "{area} vs {room_area}"
    );
}

#[test]
fn paper_scenes_summary() {
    let root = std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ));
    if !root.is_dir() {
        println!("skipped: dataset not found at {}", root.display());
        return;
    }
    for name in ["noncluttered-scene", "cluttered-scene", "long-corridor"] {
        let dir = root.join(name).join("lidar");
        let filter = FilterParams {
            min_range: 0.5, // the robot's own structure, see lidar_dataset.rs
            ..FilterParams::default()
        };
        let mut odo = LidarOdometry::new(OdometryParams {
            keyframe_distance: 0.0,
            keyframe_angle: 0.0,
            ..OdometryParams::default()
        });
        let mut walls = WallMap::new(WallMapParams::default());
        let mut grid = OccupancyGrid::new(OccupancyParams::default());
        let mut n = 0;
        while let Ok(text) = std::fs::read_to_string(dir.join(format!("{}.txt", n + 1))) {
            let pts = filter_scan(&parse_scan(name, &text).expect("parses"), &filter);
            let up = odo.process(&pts, None).expect("registers");
            walls.insert(&up.pose, &extract_lines(&pts, &LineParams::default()), n);
            grid.integrate(&up.pose, &pts);
            n += 1;
        }
        if n == 0 {
            println!("{name}: skipped (no scans)");
            continue;
        }
        let confirmed: Vec<_> = walls.confirmed(3).collect();
        let corners = find_corners(confirmed.iter().copied(), &CornerParams::default());
        let region = grid.floor_region(Point2::origin(), &RegionParams::default());
        let area = region.as_ref().map_or(0.0, |r| polygon_area(r));
        println!(
            "{name}: {n} scans, {} walls ({} with support >= 3), {} corners, region {} vertices {area:.1} m^2",
            walls.walls().len(),
            confirmed.len(),
            corners.len(),
            region.as_ref().map_or(0, Vec::len)
        );
        assert!(confirmed.len() >= 4 && area > 5.0, "{name}");
    }
}
