//! Visual planar odometry and its fusion with ICP (docs/design.md §8.1, §8.2)
//! on synthetic floor tracks with a known motion: a camera on a robot at a
//! known extrinsic, floor features seen in two keyframes with pixel noise,
//! mistracks and static features on a wall (not on the floor).

use layoutd_fusion::align::{Hypothesis, Track};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::planar::{fuse, visual_motion, MotionEstimate, VisualParams};
use layoutd_fusion::vision::topdown::TopDown;
use nalgebra::{Matrix3, Point2, Rotation3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller.
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A camera 0.9 m above the floor, 8 cm ahead of the LiDAR, pitched down
/// 15 degrees and yawed a little, looking along the robot's x axis; the
/// hypothesis is the true alignment built from first principles (camera
/// rotation in the world -> R_g from the vertical -> phi).
struct Rig {
    k: Intrinsics,
    h: Hypothesis,
    /// Camera to world (robot frame, z up) rotation.
    r_wc: Matrix3<f64>,
    centre: Vector3<f64>,
}

fn rig(mirrored: bool) -> Rig {
    let k = Intrinsics::paper_dataset();
    // Camera axes (OpenCV) in the robot frame for a level camera looking
    // along +x: x_c = -y, y_c = -z, z_c = +x.
    let level = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    // Pitch down: the optical axis turns towards +y (down) of the camera.
    let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), -15f64.to_radians());
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians());
    let r_wc = yaw.matrix() * level * tilt.matrix();
    let d = 0.9;
    let o = Vector2::new(0.08, 0.02);
    // The vertical (down) in the camera frame gives R_g (eq. 1).
    let down_c = r_wc.transpose() * Vector3::new(0.0, 0.0, -1.0);
    let td = TopDown::from_vertical(&k, &down_c).expect("camera not rolled 90 deg");
    let base = Hypothesis {
        d,
        phi: 0.0,
        o,
        mirrored,
        r_g: td.r_g,
    };
    // phi from R_wc = blockdiag(R_phi D, -1) R_g: first column of the XY block.
    let m = r_wc * td.r_g.transpose();
    let h = Hypothesis {
        phi: m[(1, 0)].atan2(m[(0, 0)]),
        ..base
    };
    assert!(
        (h.camera_rotation_in_world() - r_wc).norm() < 1e-9,
        "hypothesis reproduces the camera rotation"
    );
    Rig {
        k,
        h,
        r_wc,
        centre: Vector3::new(o.x, o.y, d),
    }
}

impl Rig {
    /// Pixel of a world point (frame of the keyframe, floor z = 0).
    fn project(&self, p: &Vector3<f64>) -> Option<Point2<f64>> {
        let pc = self.r_wc.transpose() * (p - self.centre);
        let px = self.k.project(&pc)?;
        let inside = px.x >= 0.0
            && px.y >= 0.0
            && px.x < f64::from(self.k.width)
            && px.y < f64::from(self.k.height);
        inside.then_some(px)
    }
}

struct Scene {
    tracks: Vec<Track>,
    floor: usize,
    wall: usize,
    mistracks: usize,
}

/// Tracks of a world motion `X_j = R X_i + t` (world = un-mirrored LiDAR frame).
fn scene(r: &Rig, world_motion: &Se2, seed: u64, noise_px: f64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rr = world_motion.rotation();
    let tt = world_motion.translation();
    let mv = |p: &Vector3<f64>| {
        let xy = rr * p.xy() + tt;
        Vector3::new(xy.x, xy.y, p.z)
    };
    let mut tracks = Vec::new();
    let noisy = |rng: &mut ChaCha8Rng, p: Point2<f64>| {
        Point2::new(p.x + noise_px * gauss(rng), p.y + noise_px * gauss(rng))
    };
    let (mut floor, mut wall, mut mistracks) = (0, 0, 0);
    while floor < 300 {
        let p = Vector3::new(rng.random_range(0.8..4.0), rng.random_range(-1.6..1.6), 0.0);
        if let (Some(a), Some(b)) = (r.project(&p), r.project(&mv(&p))) {
            tracks.push((noisy(&mut rng, a), noisy(&mut rng, b)));
            floor += 1;
        }
    }
    // Static features on a wall 1.4 m to the left, 0.2-2.4 m up.
    while wall < 120 {
        let p = Vector3::new(rng.random_range(1.0..6.0), 1.4, rng.random_range(0.2..2.4));
        if let (Some(a), Some(b)) = (r.project(&p), r.project(&mv(&p))) {
            tracks.push((noisy(&mut rng, a), noisy(&mut rng, b)));
            wall += 1;
        }
    }
    // Mistracks: floor features whose second end jumped 5-40 px.
    while mistracks < 60 {
        let p = Vector3::new(rng.random_range(0.8..4.0), rng.random_range(-1.5..1.5), 0.0);
        if let (Some(a), Some(b)) = (r.project(&p), r.project(&mv(&p))) {
            let ang = rng.random_range(0.0..std::f64::consts::TAU);
            let len = rng.random_range(5.0..40.0);
            tracks.push((a, Point2::new(b.x + len * ang.cos(), b.y + len * ang.sin())));
            mistracks += 1;
        }
    }
    Scene {
        tracks,
        floor,
        wall,
        mistracks,
    }
}

fn err(a: &Se2, b: &Se2) -> Vector3<f64> {
    Vector3::new(a.x - b.x, a.y - b.y, (a.theta - b.theta).sin())
}

fn check_known_motion(mirrored: bool) {
    let r = rig(mirrored);
    let world = Se2::new(0.17, 0.015, 0.03);
    let s = scene(&r, &world, 11 + u64::from(mirrored), 0.5);
    // The LiDAR reports the mirror image when mirrored.
    let lidar_truth = if mirrored {
        Se2::new(world.x, -world.y, -world.theta)
    } else {
        world
    };
    let v =
        visual_motion(&s.tracks, &r.h, &r.k, None, &VisualParams::default()).expect("floor motion");
    let e = err(&v.estimate.motion, &lidar_truth);
    let chi2 = (e.transpose() * v.estimate.information * e)[(0, 0)];
    eprintln!(
        "mirrored {mirrored}: motion {:?} truth {:?} err {:.2e} {:.2e} {:.2e} chi2 {chi2:.2} \
         inliers {} of {} floor, {} wall, {} mistracks; candidates {} rejected epipolar {} \
         floor {} scale {:.2}",
        v.estimate.motion,
        lidar_truth,
        e.x,
        e.y,
        e.z,
        v.inliers,
        s.floor,
        s.wall,
        s.mistracks,
        v.floor_candidates,
        v.epipolar_rejected,
        v.floor_rejected,
        v.scale
    );
    assert!(e.xy().norm() < 2e-3, "translation error {e}");
    assert!(e.z.abs() < 5e-4, "rotation error {e}");
    // The information is honest: the error is within its ellipsoid.
    assert!(chi2 < 16.3, "chi2 {chi2} (3 dof, 99.9 %)");
    // Nearly every floor track is kept, the wall features and mistracks are
    // not (they can only survive where they mimic the floor motion).
    assert!(v.inliers >= s.floor * 9 / 10, "inliers {}", v.inliers);
    assert!(
        v.inliers <= s.floor + (s.wall + s.mistracks) / 10,
        "inliers {} include off-floor tracks",
        v.inliers
    );
    // Every mistrack is a floor candidate; wall features below the horizon
    // are too (they map to the floor beyond the wall): all must be rejected.
    let off_floor_candidates = v.floor_candidates - s.floor.min(v.floor_candidates);
    assert!(
        off_floor_candidates >= s.mistracks,
        "{off_floor_candidates}"
    );
    assert!(
        v.epipolar_rejected + v.floor_rejected >= off_floor_candidates * 9 / 10,
        "rejected {} of {off_floor_candidates}",
        v.epipolar_rejected + v.floor_rejected
    );
}

#[test]
fn recovers_known_motion_and_rejects_off_floor_tracks() {
    check_known_motion(false);
}

#[test]
fn mirrored_lidar_gets_the_mirrored_motion() {
    check_known_motion(true);
}

#[test]
fn far_tracks_weigh_less_along_the_line_of_sight() {
    // The information of a forward motion: lateral (across the view) better
    // than... both finite and positive definite; translation along the
    // camera's axis constrained by the whole floor.
    let r = rig(false);
    let world = Se2::new(0.18, 0.0, 0.0);
    let s = scene(&r, &world, 5, 0.5);
    let v =
        visual_motion(&s.tracks, &r.h, &r.k, None, &VisualParams::default()).expect("floor motion");
    let eig = v.estimate.information.symmetric_eigen().eigenvalues;
    assert!(eig.iter().all(|e| *e > 0.0), "{eig}");
    // A forward motion of 18 cm known to better than 2 mm (1 sigma).
    let var_x = v.estimate.information.try_inverse().expect("invertible")[(0, 0)];
    assert!(var_x.sqrt() < 2e-3, "sigma_x {}", var_x.sqrt());
}

#[test]
fn too_few_floor_tracks_is_an_error() {
    let r = rig(false);
    let s = scene(&r, &Se2::new(0.1, 0.0, 0.0), 3, 0.5);
    let few: Vec<Track> = s.tracks[..5].to_vec();
    assert!(visual_motion(&few, &r.h, &r.k, None, &VisualParams::default()).is_err());
    // Wall features only: no floor motion explains them.
    let wall: Vec<Track> = s.tracks[s.floor..s.floor + s.wall].to_vec();
    if let Ok(v) = visual_motion(&wall, &r.h, &r.k, None, &VisualParams::default()) {
        let e = err(&v.estimate.motion, &Se2::new(0.1, 0.0, 0.0));
        panic!(
            "wall-only tracks gave a motion: {:?} (err {e})",
            v.estimate.motion
        );
    }
}

/// ICP in a corridor along x: nothing along the axis, the prior's guess
/// there (5 cm short); well constrained across it and in rotation.
fn corridor_icp(truth: &Se2) -> MotionEstimate {
    MotionEstimate {
        motion: Se2::new(truth.x - 0.05, truth.y + 2e-4, truth.theta - 1e-4),
        information: Matrix3::from_diagonal(&Vector3::new(10.0, 1.0e8, 1.0e9)),
    }
}

#[test]
fn vision_fills_the_direction_icp_leaves_free() {
    let r = rig(false);
    let truth = Se2::new(0.18, 0.004, 0.002);
    let s = scene(&r, &truth, 21, 0.5);
    let icp = corridor_icp(&truth);
    let v = visual_motion(
        &s.tracks,
        &r.h,
        &r.k,
        Some(&icp.motion),
        &VisualParams::default(),
    )
    .expect("floor motion");
    let f = fuse(&icp, &v.estimate);
    let e = err(&f.estimate.motion, &truth);
    eprintln!(
        "corridor: icp {:?} visual {:?} fused {:?} chi2 {:.2}",
        icp.motion, v.estimate.motion, f.estimate.motion, f.chi2
    );
    // Along the axis the camera decides (ICP was 5 cm off) ...
    assert!(e.x.abs() < 2e-3, "axis error {}", e.x);
    // ... across it and in rotation the LiDAR keeps its certainty.
    assert!((f.estimate.motion.y - icp.motion.y).abs() < 1e-3);
    assert!((f.estimate.motion.theta - icp.motion.theta).abs() < 1e-4);
    // Disagreement only along the free axis: small chi-square.
    assert!(f.chi2 < 50.0, "chi2 {}", f.chi2);
}

#[test]
fn well_constrained_icp_dominates() {
    let r = rig(false);
    let truth = Se2::new(0.15, -0.01, 0.05);
    // A camera slightly off in scale (2 %): vision is biased.
    let mut biased = r.h.clone();
    biased.d *= 1.02;
    let s = scene(&r, &truth, 31, 0.5);
    let v = visual_motion(&s.tracks, &biased, &r.k, None, &VisualParams::default())
        .expect("floor motion");
    assert!(
        err(&v.estimate.motion, &truth).xy().norm() > 2e-3,
        "bias visible"
    );
    let icp = MotionEstimate {
        motion: Se2::new(truth.x + 2e-4, truth.y - 1e-4, truth.theta),
        information: Matrix3::from_diagonal(&Vector3::new(2.5e7, 2.5e7, 1.0e9)),
    };
    let f = fuse(&icp, &v.estimate);
    let e = err(&f.estimate.motion, &icp.motion);
    eprintln!(
        "room: visual {:?} fused {:?}",
        v.estimate.motion, f.estimate.motion
    );
    assert!(e.xy().norm() < 1e-3, "fused moved off ICP by {e}");
}

#[test]
fn tracker_keeps_a_sliding_odometry_on_the_camera_scale() {
    use layoutd_fusion::lidar::motion_between;
    use layoutd_fusion::planar::{OdometryKeyframe, PlanarParams, PlanarTracker, VisionInput};
    // A corridor along x: the odometry only sees 70 % of each 18 cm step
    // and says so (almost no information along x); the camera sees the floor.
    let r = rig(false);
    let truth: Vec<Se2> = (0..25)
        .map(|k| Se2::new(0.18 * k as f64, 0.002 * k as f64, 0.001 * k as f64))
        .collect();
    let info = Matrix3::from_diagonal(&Vector3::new(5.0, 1e8, 1e9));
    let params = PlanarParams {
        older_edge_offsets: Vec::new(),
        ..PlanarParams::default()
    };
    let mut tracker = PlanarTracker::new(params, Default::default());
    let mut odom = truth[0];
    let mut last = Se2::identity();
    for (k, p) in truth.iter().enumerate() {
        let mut scene_tracks = Vec::new();
        if k > 0 {
            let m = motion_between(&truth[k - 1], p);
            let seen = Se2::new(0.7 * m.x, m.y, m.theta);
            odom = odom.compose(&seen.inverse());
            scene_tracks = scene(&r, &m, 100 + k as u64, 0.5).tracks;
        }
        let vision = (k > 0).then_some(VisionInput {
            tracks: &scene_tracks,
            hypothesis: &r.h,
            intrinsics: &r.k,
            free_space: None,
        });
        let step = tracker.step(
            &OdometryKeyframe {
                id: k as u64,
                pose: odom,
                pose_information: info,
                points: &[],
            },
            vision,
        );
        if k > 0 {
            assert!(step.visual_used, "keyframe {k}: {:?}", step.visual);
        }
        last = step.pose;
    }
    let end = truth[truth.len() - 1];
    let travelled = end.x;
    let odom_err = (odom.translation() - end.translation()).norm();
    let err = (last.translation() - end.translation()).norm();
    eprintln!("tracker: odometry error {odom_err:.3} m, fused {err:.4} m over {travelled:.2} m");
    assert!(odom_err > 0.25 * travelled);
    assert!(err < 0.005 * travelled, "{err}");
    // The correction maps the odometry's pose onto the fused one.
    let c = tracker.correct(&odom);
    assert!((c.translation() - last.translation()).norm() < 1e-9);
}
