//! Synthetic scenes with a known camera-LiDAR extrinsic for the alignment
//! tests: a rectangular room (floor, vertical walls), a robot moving 10-25 cm
//! and turning 0-25 degrees per keyframe, a camera at a random pose on it,
//! KLT-like tracks (pixel noise, outliers), LiDAR returns, ground-wall
//! boundary segments (with clutter), optional bump and mirrored LiDAR.
#![allow(dead_code)]

use layoutd_fusion::align::free_space::RangeProfile;
use layoutd_fusion::align::ransac::PairObs;
use layoutd_fusion::align::rransac::BoundaryInput;
use layoutd_fusion::align::{AlignParams, Hypothesis, KeyframeInput, Track};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::{Se2, Segment2};
use nalgebra::{Matrix3, Point2, Rotation3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Room half extents (m) and wall height.
pub const ROOM_X: f64 = 5.0;
pub const ROOM_Y: f64 = 4.0;
pub const WALL_H: f64 = 2.6;

#[derive(Debug, Clone)]
pub struct GenConfig {
    pub seed: u64,
    pub mirrored: bool,
    pub keyframes: usize,
    pub tracks: usize,
    pub outlier_ratio: f64,
    pub pixel_noise: f64,
    pub max_turn_deg: f64,
    pub min_turn_deg: f64,
    pub lidar_sigma_t: f64,
    pub lidar_sigma_theta: f64,
    pub r_g_noise_deg: f64,
    /// Build R_g with det -1 (e_X, e_Y counter-clockwise from above).
    pub r_g_negative_det: bool,
    /// The camera moves on the robot before this keyframe.
    pub bump_at: Option<usize>,
    pub lidar_points: usize,
    pub lidar_range_noise: f64,
    pub segment_noise_px: f64,
    pub clutter_segments: usize,
    /// The robot rocks on the floor: at each keyframe the camera (rigid on
    /// the robot) is tilted about a random horizontal axis through its
    /// centre by a Gaussian angle of this sd (degrees), which the planar
    /// motion does not model. Drawn from a stream of its own, so 0 leaves
    /// every other draw as it was.
    pub rocking_deg: f64,
}

impl GenConfig {
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            mirrored: false,
            keyframes: 12,
            tracks: 400,
            outlier_ratio: 0.3,
            pixel_noise: 0.5,
            max_turn_deg: 25.0,
            min_turn_deg: 0.0,
            lidar_sigma_t: 0.002,
            lidar_sigma_theta: 0.05f64.to_radians(),
            r_g_noise_deg: 0.05,
            r_g_negative_det: false,
            bump_at: None,
            lidar_points: 400,
            lidar_range_noise: 0.01,
            segment_noise_px: 0.5,
            clutter_segments: 60,
            rocking_deg: 0.0,
        }
    }

    /// A generation test's scene `seed`: `keyframes` keyframes whose pairs
    /// turn at least 3.5 deg, the LiDAR's handedness and the sign of
    /// `R_g`'s determinant alternating with the seed (odd seeds mirrored,
    /// seeds 2 and 3 modulo 4 with the negative determinant), so a run over
    /// consecutive seeds covers all four.
    pub fn varied(seed: u64, keyframes: usize) -> Self {
        Self {
            keyframes,
            min_turn_deg: 3.5,
            mirrored: seed % 2 == 1,
            r_g_negative_det: seed % 4 >= 2,
            ..Self::new(seed)
        }
    }
}

/// The camera's true pose on the robot.
#[derive(Debug, Clone, Copy)]
pub struct Extrinsic {
    /// Camera-to-robot rotation (robot frame: x forward, y left, z up).
    pub r_wc: Matrix3<f64>,
    /// Camera centre in the robot frame XY.
    pub o: Vector2<f64>,
    /// Height above the floor.
    pub d: f64,
}

impl Extrinsic {
    pub fn random(rng: &mut ChaCha8Rng) -> Self {
        let d = rng.random_range(0.3..1.5);
        let pitch = rng.random_range(5.0f64..30.0).to_radians();
        let roll = rng.random_range(-5.0f64..5.0).to_radians();
        let yaw = rng.random_range(-20.0f64..20.0).to_radians();
        let o = Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
        Self::from_angles(d, pitch, roll, yaw, o)
    }

    pub fn from_angles(d: f64, pitch: f64, roll: f64, yaw: f64, o: Vector2<f64>) -> Self {
        // Camera looking along +x: x_c -> -y, y_c -> -z, z_c -> +x.
        let r0 = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), -pitch);
        let rr = Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        Self {
            r_wc: rz.matrix() * r0 * rx.matrix() * rr.matrix(),
            o,
            d,
        }
    }

    /// The vision's R_g (eq. 1 form: e_Z to the floor, e_X with no camera-y
    /// component, right-handed unless `negative_det`).
    pub fn r_g(&self, negative_det: bool) -> Matrix3<f64> {
        let ez = self.r_wc.transpose() * Vector3::new(0.0, 0.0, -1.0);
        let mut ex = Vector3::new(ez.z, 0.0, -ez.x).normalize();
        if ex.x < 0.0 {
            ex = -ex;
        }
        let mut ey = ez.cross(&ex);
        if negative_det {
            ey = -ey;
        }
        Matrix3::from_rows(&[ex.transpose(), ey.transpose(), ez.transpose()])
    }

    /// The exact hypothesis for an R_g.
    pub fn hypothesis(&self, r_g: Matrix3<f64>, mirrored: bool) -> Hypothesis {
        let m = self.r_wc * r_g.transpose();
        Hypothesis {
            d: self.d,
            phi: m[(1, 0)].atan2(m[(0, 0)]),
            o: self.o,
            mirrored,
            r_g,
        }
    }

    /// Camera pose in the physical world for a robot pose.
    pub fn camera_in_world(&self, pose: &Se2) -> (Matrix3<f64>, Vector3<f64>) {
        let rz = *Rotation3::from_axis_angle(&Vector3::z_axis(), pose.theta).matrix();
        let c = pose.apply(Point2::from(self.o));
        (rz * self.r_wc, Vector3::new(c.x, c.y, self.d))
    }
}

#[derive(Debug, Clone)]
pub struct Keyframe {
    pub pose: Se2,
    pub extrinsic: Extrinsic,
    /// Pair from the previous keyframe (identity/empty for the first).
    pub input: KeyframeInput,
    /// Ground truth per track: Some(true) floor, Some(false) wall, None outlier.
    pub track_kind: Vec<Option<bool>>,
    /// LiDAR returns in the LiDAR frame (as reported).
    pub lidar_points: Vec<Point2<f64>>,
    /// Ground-wall boundary segments (pixels), with clutter.
    pub segments: Vec<Segment2>,
    /// The reported LiDAR pose in the map (as reported).
    pub reported_pose: Se2,
}

#[derive(Debug, Clone)]
pub struct Scene {
    pub cfg: GenConfig,
    pub k: Intrinsics,
    pub keyframes: Vec<Keyframe>,
    /// Physical pose of the first keyframe (the map frame's origin).
    pub first_pose: Se2,
}

pub fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn small_rotation(rng: &mut ChaCha8Rng, sigma_deg: f64) -> Matrix3<f64> {
    let s = sigma_deg.to_radians();
    *Rotation3::new(Vector3::new(gauss(rng) * s, gauss(rng) * s, gauss(rng) * s)).matrix()
}

/// Nearest hit of a ray with the room (floor z = 0, walls; None: ceiling).
fn cast(c: &Vector3<f64>, dir: &Vector3<f64>) -> Option<(Vector3<f64>, bool)> {
    let mut best: Option<(f64, bool)> = None;
    if dir.z < -1e-9 {
        let t = -c.z / dir.z;
        best = Some((t, true));
    }
    for (axis, lim) in [(0usize, ROOM_X), (0, -ROOM_X), (1, ROOM_Y), (1, -ROOM_Y)] {
        if dir[axis].abs() < 1e-12 {
            continue;
        }
        let t = (lim - c[axis]) / dir[axis];
        if t > 0.0 && best.is_none_or(|b| t < b.0) {
            best = Some((t, false));
        }
    }
    let (t, floor) = best?;
    let p = c + dir * t;
    if p.z > WALL_H || p.x.abs() > ROOM_X + 1e-6 || p.y.abs() > ROOM_Y + 1e-6 {
        return None;
    }
    Some((p, floor))
}

fn project(
    k: &Intrinsics,
    r_wc: &Matrix3<f64>,
    c: &Vector3<f64>,
    p: &Vector3<f64>,
) -> Option<Point2<f64>> {
    let v = r_wc.transpose() * (p - c);
    if v.z < 0.05 {
        return None;
    }
    let px = k.project(&v)?;
    (px.x >= 0.0 && px.y >= 0.0 && px.x < k.width as f64 && px.y < k.height as f64).then_some(px)
}

fn ray_2d(origin: &Vector2<f64>, dir: &Vector2<f64>) -> f64 {
    let mut best = f64::INFINITY;
    for (axis, lim) in [(0usize, ROOM_X), (0, -ROOM_X), (1, ROOM_Y), (1, -ROOM_Y)] {
        if dir[axis].abs() < 1e-12 {
            continue;
        }
        let t = (lim - origin[axis]) / dir[axis];
        if t > 0.0 && t < best {
            best = t;
        }
    }
    best
}

fn mirror_se2(m: &Se2, mirrored: bool) -> Se2 {
    if mirrored {
        Se2::new(m.x, -m.y, -m.theta)
    } else {
        *m
    }
}

/// Generates a scene.
pub fn generate(cfg: &GenConfig) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let k = Intrinsics::paper_dataset();
    let mut ext = Extrinsic::random(&mut rng);
    let mut pose = Se2::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-3.1..3.1),
    );
    let mut keyframes: Vec<Keyframe> = Vec::new();
    let mut reported = Se2::identity();
    let mut rock_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x0000_7007_0c4e);
    let mut rocks: Vec<Matrix3<f64>> = Vec::new();
    let first_pose = pose;
    for kf in 0..cfg.keyframes {
        let prev = keyframes.last().map(|k| (k.pose, k.extrinsic));
        if kf > 0 {
            // Robot motion: turn 0-25 deg (towards the centre near the walls), move 10-25 cm.
            let p = Vector2::new(pose.x, pose.y);
            let mut turn = rng
                .random_range(cfg.min_turn_deg..=cfg.max_turn_deg)
                .to_radians();
            let to_centre = layoutd_fusion::geometry::wrap_angle((-p.y).atan2(-p.x) - pose.theta);
            if p.x.abs() > ROOM_X - 2.0 || p.y.abs() > ROOM_Y - 1.7 {
                turn *= to_centre.signum();
            } else if rng.random::<bool>() {
                turn = -turn;
            }
            let s = rng.random_range(0.10..0.25);
            pose = pose.compose(&Se2::new(
                s * (turn / 2.0).cos(),
                s * (turn / 2.0).sin(),
                turn,
            ));
            if cfg.bump_at == Some(kf) {
                let e = ext;
                let sign = |r: &mut ChaCha8Rng| if r.random::<bool>() { 1.0 } else { -1.0 };
                let dp = sign(&mut rng) * rng.random_range(3.0f64..6.0).to_radians();
                let dy = sign(&mut rng) * rng.random_range(4.0f64..8.0).to_radians();
                let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), dy).matrix()
                    * e.r_wc
                    * Rotation3::from_axis_angle(&Vector3::x_axis(), -dp).matrix();
                ext = Extrinsic {
                    r_wc: rot,
                    o: e.o + Vector2::new(0.05 * sign(&mut rng), 0.04 * sign(&mut rng)),
                    d: (e.d + 0.04 * sign(&mut rng)).max(0.3),
                };
            }
        }
        let r_g = small_rotation(&mut rng, cfg.r_g_noise_deg) * ext.r_g(cfg.r_g_negative_det);
        let rock = if cfg.rocking_deg > 0.0 {
            let a = rock_rng.random_range(0.0..std::f64::consts::TAU);
            let angle = gauss(&mut rock_rng) * cfg.rocking_deg.to_radians();
            *Rotation3::new(Vector3::new(a.cos(), a.sin(), 0.0) * angle).matrix()
        } else {
            Matrix3::identity()
        };
        rocks.push(rock);
        let (r_wc_j, c_j) = ext.camera_in_world(&pose);
        let r_wc_j = rock * r_wc_j;
        let mut tracks: Vec<Track> = Vec::new();
        let mut kinds = Vec::new();
        let mut motion = Se2::identity();
        if let Some((ppose, pext)) = prev {
            let (r_wc_i, c_i) = pext.camera_in_world(&ppose);
            let r_wc_i = rocks[kf - 1] * r_wc_i;
            let n_in = ((1.0 - cfg.outlier_ratio) * cfg.tracks as f64).round() as usize;
            let mut tries = 0;
            while tracks.len() < n_in && tries < cfg.tracks * 40 {
                tries += 1;
                let px = Point2::new(
                    rng.random_range(0.0..k.width as f64),
                    rng.random_range(0.0..k.height as f64),
                );
                let dir = r_wc_i * k.unproject(&px);
                let Some((p3, floor)) = cast(&c_i, &dir) else {
                    continue;
                };
                let Some(pj) = project(&k, &r_wc_j, &c_j, &p3) else {
                    continue;
                };
                let n = cfg.pixel_noise;
                let a = Point2::new(px.x + gauss(&mut rng) * n, px.y + gauss(&mut rng) * n);
                let b = Point2::new(pj.x + gauss(&mut rng) * n, pj.y + gauss(&mut rng) * n);
                tracks.push((a, b));
                kinds.push(Some(floor));
            }
            let n_out = cfg.tracks.saturating_sub(tracks.len());
            for _ in 0..n_out {
                let a = Point2::new(
                    rng.random_range(0.0..k.width as f64),
                    rng.random_range(0.0..k.height as f64),
                );
                let b = Point2::new(
                    (a.x + rng.random_range(-150.0..150.0)).clamp(0.0, k.width as f64 - 1.0),
                    (a.y + rng.random_range(-150.0..150.0)).clamp(0.0, k.height as f64 - 1.0),
                );
                tracks.push((a, b));
                kinds.push(None);
            }
            // Shuffle so outliers are not at the end.
            for i in (1..tracks.len()).rev() {
                let j = rng.random_range(0..=i);
                tracks.swap(i, j);
                kinds.swap(i, j);
            }
            let true_motion = pose.inverse().compose(&ppose);
            let noisy = Se2::new(
                true_motion.x + gauss(&mut rng) * cfg.lidar_sigma_t,
                true_motion.y + gauss(&mut rng) * cfg.lidar_sigma_t,
                true_motion.theta + gauss(&mut rng) * cfg.lidar_sigma_theta,
            );
            motion = mirror_se2(&noisy, cfg.mirrored);
            reported = reported.compose(&motion.inverse());
        }
        // LiDAR returns.
        let mut lidar_points = Vec::new();
        let o2 = Vector2::new(pose.x, pose.y);
        for i in 0..cfg.lidar_points {
            let a = i as f64 / cfg.lidar_points as f64 * std::f64::consts::TAU;
            let dir = Vector2::new((pose.theta + a).cos(), (pose.theta + a).sin());
            let r = ray_2d(&o2, &dir) + gauss(&mut rng) * cfg.lidar_range_noise;
            let p = Point2::new(r * a.cos(), r * a.sin());
            lidar_points.push(if cfg.mirrored {
                Point2::new(p.x, -p.y)
            } else {
                p
            });
        }
        // Ground-wall boundary segments.
        let mut segments = Vec::new();
        let corners = [
            Vector3::new(ROOM_X, ROOM_Y, 0.0),
            Vector3::new(-ROOM_X, ROOM_Y, 0.0),
            Vector3::new(-ROOM_X, -ROOM_Y, 0.0),
            Vector3::new(ROOM_X, -ROOM_Y, 0.0),
        ];
        for w in 0..4 {
            let (a, b) = (corners[w], corners[(w + 1) % 4]);
            let n = ((b - a).norm() / 0.05) as usize;
            let mut run: Vec<Point2<f64>> = Vec::new();
            let sn = cfg.segment_noise_px;
            let flush =
                |run: &mut Vec<Point2<f64>>, segs: &mut Vec<Segment2>, rng: &mut ChaCha8Rng| {
                    for chunk in run.chunks(12) {
                        if chunk.len() >= 4 {
                            let s = chunk[0];
                            let e = chunk[chunk.len() - 1];
                            let jit = |p: Point2<f64>, rng: &mut ChaCha8Rng| {
                                Point2::new(p.x + gauss(rng) * sn, p.y + gauss(rng) * sn)
                            };
                            segs.push(Segment2::new(jit(s, rng), jit(e, rng)));
                        }
                    }
                    run.clear();
                };
            for i in 0..=n {
                let p = a + (b - a) * (i as f64 / n as f64);
                match project(&k, &r_wc_j, &c_j, &p) {
                    Some(px) => run.push(px),
                    None => flush(&mut run, &mut segments, &mut rng),
                }
            }
            flush(&mut run, &mut segments, &mut rng);
        }
        for _ in 0..cfg.clutter_segments {
            let a = Point2::new(
                rng.random_range(0.0..k.width as f64),
                rng.random_range(0.0..k.height as f64),
            );
            let ang: f64 = rng.random_range(-0.5..0.5);
            let l = rng.random_range(40.0..200.0);
            segments.push(Segment2::new(
                a,
                Point2::new(a.x + l * ang.cos(), a.y + l * ang.sin()),
            ));
        }
        let input = KeyframeInput {
            lidar_motion_from_prev: motion,
            tracks,
            r_g,
            boundary: Some(BoundaryInput {
                lidar_points: lidar_points.clone(),
                segments: segments.clone(),
            }),
            // The usability gate takes the vertical's uncertainty from the
            // scatter of these R_g (independent draws of `r_g_noise_deg`).
            vertical_sd: None,
            free_space: keyframes
                .last()
                .and_then(|k: &Keyframe| RangeProfile::from_points(&k.lidar_points))
                .map(std::sync::Arc::new),
        };
        keyframes.push(Keyframe {
            pose,
            extrinsic: ext,
            input,
            track_kind: kinds,
            lidar_points,
            segments,
            reported_pose: reported,
        });
    }
    Scene {
        cfg: cfg.clone(),
        k,
        keyframes,
        first_pose,
    }
}

/// Rotation angle (deg) between the hypothesis' camera and the truth, camera
/// centre error (m) and height error (m).
pub fn pose_error(h: &Hypothesis, e: &Extrinsic) -> (f64, f64, f64) {
    let iso = h.camera_pose_in_lidar();
    let r = iso.rotation.to_rotation_matrix();
    let c = ((r.matrix().transpose() * e.r_wc).trace() - 1.0) * 0.5;
    let ang = c.clamp(-1.0, 1.0).acos().to_degrees();
    let t = iso.translation.vector;
    let pos = (t - Vector3::new(e.o.x, e.o.y, e.d)).norm();
    (ang, pos, (t.z - e.d).abs())
}

/// The default tuning with the usability gate's tolerances opened: for the
/// tests of what the gate does not decide (accuracy, restoring, handedness,
/// re-alignment after a bump), written before it existed and asserting
/// `Tracking` within a few keyframes. The gate delays usability on these
/// streams by some 50 keyframes (the heading's 3 sigma from 2 mm LiDAR
/// translation noise); it is tested by `align_gate.rs`.
pub fn gate_open() -> AlignParams {
    AlignParams {
        usable_rotation_3sigma: f64::INFINITY,
        usable_position_3sigma: f64::INFINITY,
        usable_height_3sigma: f64::INFINITY,
        min_distinct_turns: 0,
        ..AlignParams::default()
    }
}

/// A keyframe's pair as the alignment sees it, numbered `index`.
pub fn pair_obs(index: u64, kf: &Keyframe, k: &Intrinsics, params: &AlignParams) -> PairObs {
    PairObs::new(
        index,
        kf.input.lidar_motion_from_prev,
        kf.input.tracks.clone(),
        kf.input.r_g,
        k,
        params,
    )
}

/// The pairs of a scene's keyframes after the first, numbered from 1.
pub fn scene_pairs(scene: &Scene, params: &AlignParams) -> Vec<PairObs> {
    scene.keyframes[1..]
        .iter()
        .enumerate()
        .map(|(i, kf)| pair_obs(i as u64 + 1, kf, &scene.k, params))
        .collect()
}
