//! ICP and odometry on ray-cast scans: accuracy, the motion convention,
//! robustness, and corridor degeneracy (docs/design.md §5.1).

mod lidar_common;

use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_fusion::lidar::filter::{filter_scan, FilterParams};
use layoutd_fusion::lidar::icp::{align, IcpParams};
use layoutd_fusion::lidar::motion_between;
use layoutd_fusion::lidar::odometry::{LidarOdometry, OdometryParams};
use lidar_common::{ellipse_path, path_length, World};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn room_trajectory_absolute_error_under_2cm_over_20m() {
    let world = World::test_room();
    let truth = ellipse_path((0.0, 0.0), 4.2, 2.1, 0.1);
    let length = path_length(&truth);
    assert!(length > 19.5, "path {length} m");
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut odo = LidarOdometry::new(OdometryParams::default());
    let first_inv = truth[0].inverse();
    let mut sq = 0.0;
    let mut worst: f64 = 0.0;
    let mut worst_theta: f64 = 0.0;
    for pose in &truth {
        let returns = world.scan(pose, 1600, 12.0, 0.015, 0.01, &mut rng);
        let pts = filter_scan(&returns, &FilterParams::default());
        let up = odo.process(&pts, None).expect("registers");
        let t = first_inv.compose(pose);
        let e = ((up.pose.x - t.x).powi(2) + (up.pose.y - t.y).powi(2)).sqrt();
        sq += e * e;
        worst = worst.max(e);
        worst_theta = worst_theta.max(wrap_angle(up.pose.theta - t.theta).abs());
    }
    let ate = (sq / truth.len() as f64).sqrt();
    println!(
        "room: {} scans over {length:.1} m: ATE rmse {:.2} cm, max {:.2} cm, max heading error {:.3} deg, keyframes {}",
        truth.len(),
        ate * 100.0,
        worst * 100.0,
        worst_theta.to_degrees(),
        odo.keyframe_count()
    );
    assert!(ate < 0.02, "ATE {ate} m");
    assert!(worst < 0.04, "max error {worst} m");
}

#[test]
fn scan_to_scan_motion_follows_the_design_convention() {
    let world = World::test_room();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let pose_i = Se2::new(-1.0, 0.5, 0.3);
    let pose_j = Se2::new(-0.8, 0.62, 0.45);
    let si = filter_scan(
        &world.scan(&pose_i, 1600, 12.0, 0.015, 0.0, &mut rng),
        &FilterParams::default(),
    );
    let sj = filter_scan(
        &world.scan(&pose_j, 1600, 12.0, 0.015, 0.0, &mut rng),
        &FilterParams::default(),
    );
    // (R^l, t^l) maps keyframe-i coordinates to keyframe j: align(i onto j).
    let r = align(&si, &sj, &Se2::identity(), &IcpParams::default()).expect("converges");
    let truth = motion_between(&pose_i, &pose_j);
    assert!(
        (r.motion.x - truth.x).abs() < 0.01 && (r.motion.y - truth.y).abs() < 0.01,
        "{:?} vs {truth:?}",
        r.motion
    );
    assert!(wrap_angle(r.motion.theta - truth.theta).abs() < 0.2f64.to_radians());
    assert!(r.degenerate.is_none());
    assert!(r.inlier_fraction > 0.8, "{}", r.inlier_fraction);
    // The information matrix is positive definite and of plausible size.
    let ev = r.information.symmetric_eigenvalues();
    assert!(ev.min() > 1e3, "{ev}");
}

#[test]
fn robust_to_outliers_and_moved_clutter() {
    let room = World::test_room();
    // Keyframe j sees a box that was not there at keyframe i (a person, a chair).
    let mut cluttered = World::test_room();
    cluttered
        .segments
        .extend(World::room(&[(1.0, -1.5), (1.8, -1.5), (1.8, -0.9), (1.0, -0.9)], &[]).segments);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let pose_i = Se2::new(-2.0, -1.0, -0.2);
    let pose_j = Se2::new(-1.85, -0.9, -0.05);
    let si = filter_scan(
        &room.scan(&pose_i, 1600, 12.0, 0.02, 0.1, &mut rng),
        &FilterParams::default(),
    );
    let sj = filter_scan(
        &cluttered.scan(&pose_j, 1600, 12.0, 0.02, 0.1, &mut rng),
        &FilterParams::default(),
    );
    let r = align(&si, &sj, &Se2::identity(), &IcpParams::default()).expect("converges");
    let truth = motion_between(&pose_i, &pose_j);
    let et = ((r.motion.x - truth.x).powi(2) + (r.motion.y - truth.y).powi(2)).sqrt();
    assert!(et < 0.01, "translation error {et} m");
    assert!(wrap_angle(r.motion.theta - truth.theta).abs() < 0.25f64.to_radians());
}

#[test]
fn corridor_is_flagged_degenerate_along_its_axis() {
    // Two long parallel walls, no ends within the 10 m range.
    let world = World::room(
        &[(-80.0, -1.0), (80.0, -1.0), (80.0, 1.1), (-80.0, 1.1)],
        &[],
    );
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let heading = 0.2f64;
    let pose_i = Se2::new(0.0, 0.0, heading);
    let pose_j = Se2::new(0.15, 0.02, heading + 0.03);
    let si = filter_scan(
        &world.scan(&pose_i, 1600, 10.0, 0.015, 0.0, &mut rng),
        &FilterParams::default(),
    );
    let sj = filter_scan(
        &world.scan(&pose_j, 1600, 10.0, 0.015, 0.0, &mut rng),
        &FilterParams::default(),
    );
    let r = align(&si, &sj, &Se2::identity(), &IcpParams::default()).expect("converges");
    let d = r.degenerate.expect("corridor must be flagged degenerate");
    // The corridor axis in keyframe j's frame: world x rotated by -theta_j.
    let axis = nalgebra::Vector2::new((-pose_j.theta).cos(), (-pose_j.theta).sin());
    assert!(d.dot(&axis).abs() > 0.99, "direction {d} vs axis {axis}");
    // Across the axis and in rotation the motion is still measured.
    let truth = motion_between(&pose_i, &pose_j);
    let across = nalgebra::Vector2::new(-axis.y, axis.x);
    let err = nalgebra::Vector2::new(r.motion.x - truth.x, r.motion.y - truth.y);
    assert!(
        err.dot(&across).abs() < 0.01,
        "cross-axis error {}",
        err.dot(&across)
    );
    assert!(wrap_angle(r.motion.theta - truth.theta).abs() < 0.3f64.to_radians());
    // The information along the axis is tiny compared with across it.
    let info_t = r.information.fixed_view::<2, 2>(0, 0).into_owned();
    let along = (axis.transpose() * info_t * axis)[(0, 0)];
    let across_info = (across.transpose() * info_t * across)[(0, 0)];
    assert!(
        along < 0.05 * across_info,
        "along {along} across {across_info}"
    );

    // The odometry reports it too, in the scan's frame.
    let mut odo = LidarOdometry::new(OdometryParams::default());
    odo.process(&si, None).expect("first scan");
    let up = odo.process(&sj, None).expect("second scan");
    let d = up.degenerate.expect("odometry flags the corridor");
    assert!(d.dot(&axis).abs() > 0.99, "{d}");

    // A room is not degenerate.
    let room = World::test_room();
    let pose_i = Se2::new(-1.0, -1.0, heading);
    let pose_j = Se2::new(-0.85, -0.98, heading + 0.03);
    let a = filter_scan(
        &room.scan(&pose_i, 1600, 10.0, 0.015, 0.0, &mut rng),
        &FilterParams::default(),
    );
    let b = filter_scan(
        &room.scan(&pose_j, 1600, 10.0, 0.015, 0.0, &mut rng),
        &FilterParams::default(),
    );
    assert!(align(&a, &b, &Se2::identity(), &IcpParams::default())
        .expect("room")
        .degenerate
        .is_none());
}
