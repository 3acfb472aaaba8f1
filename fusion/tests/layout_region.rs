//! The floor region of the plan against known rooms (docs/design.md §7.3):
//! ray-cast scans along a straight drive, the engine's wall map and plan
//! builder, and the region scored by the F-score of its area against the
//! room's polygon.
//!
//! - Floor hidden behind a convex corner (a room seen only past a
//!   corridor's corner) is filled up to the floor seen beyond it.
//! - A side corridor the robot only looked into is cut where its shorter
//!   wall ends, straight across, not diagonally between the two walls' ends.
//! - Along the walls the region lies on them, not a cell inside.
//! - A corner hidden behind furniture is still a corner of the plan, where
//!   its two walls' lines meet.

mod lidar_common;

use layoutd_fusion::engine::layout::{FloorPlan, PlanBuilder, PlanParams};
use layoutd_fusion::eval::{f_score, polygon_area};
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::lidar::lines::{extract_lines, LineParams};
use layoutd_fusion::lidar::wall_map::{WallMap, WallMapParams};
use lidar_common::World;
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Drives from `from` to `to` in 0.15 m steps, scanning, and returns the plan.
fn drive(world: &World, from: (f64, f64), to: (f64, f64), params: PlanParams) -> FloorPlan {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut walls = WallMap::new(WallMapParams::default());
    let mut builder = PlanBuilder::new(params);
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let n = ((dx * dx + dy * dy).sqrt() / 0.15).ceil() as usize;
    for k in 0..=n {
        let t = k as f64 / n as f64;
        let pose = Se2::new(from.0 + dx * t, from.1 + dy * t, dy.atan2(dx));
        let points: Vec<Point2<f64>> = world
            .scan(&pose, 1600, 12.0, 0.01, 0.0, &mut rng)
            .iter()
            .map(|r| Point2::new(r.range * r.angle.cos(), r.range * r.angle.sin()))
            .collect();
        walls.insert(&pose, &extract_lines(&points, &LineParams::default()), k);
        builder.add_scan(&pose, &points);
    }
    builder.plan(&walls, false)
}

fn polygon(p: &[(f64, f64)]) -> Vec<Point2<f64>> {
    p.iter().map(|&(x, y)| Point2::new(x, y)).collect()
}

fn score(plan: &FloorPlan, truth: &[Point2<f64>]) -> f64 {
    f_score(&plan.region, truth, &Se2::identity(), 0.01, false).expect("f-score")
}

#[test]
fn floor_behind_a_convex_corner_is_filled() {
    // A hall (x 0..3, y -6..0, wider than an opening that is closed) opens
    // at the convex corner (0, 0) into a room (x -4..3, y 0..4). Driving up
    // the hall, the robot sees the room past the corner but never the floor
    // just behind it, nor the wall y = 0 to its left: about 2 m^2 of the
    // room is in the corner's shadow.
    let room = [
        (0.0, -6.0),
        (3.0, -6.0),
        (3.0, 4.0),
        (-4.0, 4.0),
        (-4.0, 0.0),
        (0.0, 0.0),
    ];
    let world = World::room(&room, &[]);
    let truth = polygon(&room);
    let plain = drive(
        &world,
        (1.5, -5.5),
        (1.5, -0.4),
        PlanParams {
            fill_shadows: false,
            ..PlanParams::default()
        },
    );
    let filled = drive(&world, (1.5, -5.5), (1.5, -0.4), PlanParams::default());
    let (f_plain, f_filled) = (score(&plain, &truth), score(&filled, &truth));
    let area = polygon_area(&truth);
    println!(
        "room {area:.2} m^2: region {:.2} m^2 (F {f_plain:.4}) without the fill, {:.2} m^2 (F {f_filled:.4}) with it",
        polygon_area(&plain.region),
        polygon_area(&filled.region)
    );
    assert!(f_plain < 0.98, "the shadow is not in the scans ({f_plain})");
    assert!(f_filled > 0.985, "the shadow is filled ({f_filled})");
    // Nothing outside the room is claimed: the fill stops at the room's
    // far wall, where the seen floor ends.
    assert!(polygon_area(&filled.region) < area * 1.005);
}

#[test]
fn a_side_corridor_is_cut_where_its_shorter_wall_ends() {
    // A corridor (x 0..2, y 0..8) with a side corridor to the right between
    // y 3 and 5. Its upper wall ends at x 4, where it widens into a room
    // up to y 7; its lower wall runs on to x 6. The robot drives up the main
    // corridor and only looks in: the region is the main corridor plus the
    // mouth of the side one up to x 4, cut straight across at x 4.
    let world = World::room(
        &[
            (0.0, 0.0),
            (2.0, 0.0),
            (2.0, 3.0),
            (6.0, 3.0),
            (6.0, 7.0),
            (4.0, 7.0),
            (4.0, 5.0),
            (2.0, 5.0),
            (2.0, 8.0),
            (0.0, 8.0),
        ],
        &[],
    );
    let expected = polygon(&[
        (0.0, 0.0),
        (2.0, 0.0),
        (2.0, 3.0),
        (4.0, 3.0),
        (4.0, 5.0),
        (2.0, 5.0),
        (2.0, 8.0),
        (0.0, 8.0),
    ]);
    let plan = drive(&world, (1.0, 0.5), (1.0, 7.5), PlanParams::default());
    let f = score(&plan, &expected);
    let beyond = plan.region.iter().map(|p| p.x).fold(f64::MIN, f64::max);
    println!(
        "region {:.2} m^2 (expected {:.2}), F {f:.4}, reaching x {beyond:.2}",
        polygon_area(&plan.region),
        polygon_area(&expected)
    );
    assert!(
        beyond < 4.1,
        "the region leaks past the mouth to x {beyond}"
    );
    assert!(f > 0.985, "F {f}");
}

#[test]
fn a_corner_hidden_behind_a_box_is_found() {
    // A 6 m x 4 m room with a box (x 4..5, y 0.3..1.3) a metre in front of
    // its corner (6, 0). Driving along y = 2 the LiDAR sees the bottom wall
    // only up to about x 4.5 and the right wall only down to about y 0.6:
    // neither the corner nor the walls next to it.
    let world = World::room(
        &[(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)],
        &[((4.5, 0.8), (0.5, 0.5))],
    );
    let plan = drive(&world, (1.0, 2.0), (4.0, 2.0), PlanParams::default());
    for w in &plan.walls {
        println!("wall {:3} {:?}", w.id, w.segment);
    }
    let nearest = |q: Point2<f64>| {
        plan.corners
            .iter()
            .map(|c| (c - q).norm())
            .fold(f64::INFINITY, f64::min)
    };
    for (x, y) in [(0.0, 0.0), (6.0, 4.0), (0.0, 4.0), (6.0, 0.0)] {
        println!(
            "corner ({x}, {y}): nearest {:.3} m",
            nearest(Point2::new(x, y))
        );
    }
    assert!(nearest(Point2::new(6.0, 0.0)) < 0.05, "the hidden corner");
    // No corner is claimed outside the room.
    for c in &plan.corners {
        assert!(
            (-0.05..=6.05).contains(&c.x) && (-0.05..=4.05).contains(&c.y),
            "corner {c:?} outside the room"
        );
    }
}
