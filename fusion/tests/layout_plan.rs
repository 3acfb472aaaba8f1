//! The floor plan of a known room with clutter (docs/design.md §7.2):
//! ray-cast scans along a loop, the engine's wall map and plan builder, and
//! the plan checked against the room: clutter boxes inside the room are not
//! walls, the corners of the room (including a recess whose side walls the
//! LiDAR barely sees) are found, and the region is the room.

mod lidar_common;

use layoutd_fusion::engine::layout::{PlanBuilder, PlanParams, BEYOND_LABEL};
use layoutd_fusion::eval::polygon_area;
use layoutd_fusion::lidar::lines::{extract_lines, LineParams};
use layoutd_fusion::lidar::wall_map::{WallMap, WallMapParams};
use lidar_common::{ellipse_path, World};
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The test room's outline (the first 10 segments of `World::test_room`).
const OUTLINE: usize = 10;

#[test]
fn clutter_is_not_walls_and_room_corners_are_found() {
    let world = World::test_room();
    let outline = &world.segments[..OUTLINE];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut walls = WallMap::new(WallMapParams::default());
    let mut builder = PlanBuilder::new(PlanParams::default());
    for (k, pose) in ellipse_path((0.0, 0.0), 4.2, 2.1, 0.15).iter().enumerate() {
        let points: Vec<Point2<f64>> = world
            .scan(pose, 1600, 12.0, 0.01, 0.0, &mut rng)
            .iter()
            .map(|r| Point2::new(r.range * r.angle.cos(), r.range * r.angle.sin()))
            .collect();
        walls.insert(pose, &extract_lines(&points, &LineParams::default()), k);
        builder.add_scan(pose, &points);
    }
    let plan = builder.plan(&walls, false);
    for w in &plan.walls {
        println!("wall {:3} support {:3} {:?}", w.id, w.support, w.segment);
    }
    for w in walls.confirmed(2) {
        println!(
            "map wall {:3} support {:3} {:?}",
            w.id, w.support, w.segment
        );
    }

    // Every wall of the plan lies on the room's outline: the faces of the
    // four boxes (seen all round, islands in the free space) are left out.
    let boxes_seen = walls
        .confirmed(2)
        .filter(|w| {
            let mid = Point2::from((w.segment.a.coords + w.segment.b.coords) * 0.5);
            outline.iter().all(|s| s.distance_to(mid) > 0.1)
        })
        .count();
    assert!(
        boxes_seen >= 4,
        "the map holds the boxes' faces ({boxes_seen})"
    );
    for w in &plan.walls {
        let mid = Point2::from((w.segment.a.coords + w.segment.b.coords) * 0.5);
        let d = outline
            .iter()
            .map(|s| s.distance_to(mid))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d < 0.06,
            "wall {} {:?} is not on the room's outline",
            w.id,
            w.segment
        );
    }

    // The room's corners, including both ends of the recess's short side
    // walls (0.6 m, seen edge-on from the loop: found as steps between the
    // parallel walls they join).
    let mut worst: f64 = 0.0;
    for s in outline {
        let d = plan
            .corners
            .iter()
            .map(|c| (c - s.a).norm())
            .fold(f64::INFINITY, f64::min);
        println!(
            "room corner ({:5.2}, {:5.2}): nearest {d:.3} m",
            s.a.x, s.a.y
        );
        worst = worst.max(d);
    }
    assert!(
        worst < 0.1,
        "a room corner is {worst} m from the nearest corner"
    );

    // The region is the room (the boxes are not holes).
    let room: Vec<Point2<f64>> = outline.iter().map(|s| s.a).collect();
    let (area, room_area) = (polygon_area(&plan.region), polygon_area(&room));
    println!("region {area:.3} m^2, room {room_area:.3} m^2");
    assert!(
        // The outline lies on the walls, not a cell inside them (93.05 of
        // 93.15 m^2 when written).
        area > 0.99 * room_area && area < 1.01 * room_area,
        "region {area} m^2, room {room_area} m^2"
    );

    // Labels: one per wall plane, all below the label of what lies beyond.
    let labels = plan.label_walls();
    assert!(labels.len() >= plan.walls.len());
    assert!(labels.iter().all(|(l, _)| *l >= 1 && *l < BEYOND_LABEL));
}
