//! Vertical vanishing point: synthetic segment sets and a rendered room with
//! known camera tilt and roll, and the per-frame agreement on the paper's data.

mod vision_common;

use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::vision::corners::CornerParams;
use layoutd_fusion::vision::lines::{detect_segments, split_vertical, LineParams, LineSegment};
use layoutd_fusion::vision::pyramid::Pyramid;
use layoutd_fusion::vision::topdown::TopDown;
use layoutd_fusion::vision::vanishing::{
    angle_deg, estimate_vertical_joint, estimate_vertical_vp, VpAccumulator, VpParams,
};
use layoutd_fusion::vision::{FrontEnd, FrontEndParams, GrayImage};
use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// World (z up) to camera rotation for a camera looking along world +x,
/// pitched down by `pitch` and rolled by `roll` (degrees).
fn camera_rotation(pitch: f64, roll: f64) -> Matrix3<f64> {
    // Level camera: x_c = -y_w (right), y_c = -z_w (down), z_c = x_w (forward).
    let level = Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
    let pitch = Rotation3::from_axis_angle(&Vector3::x_axis(), pitch.to_radians());
    let roll = Rotation3::from_axis_angle(&Vector3::z_axis(), roll.to_radians());
    roll.matrix() * pitch.matrix() * level
}

fn true_down(r_cw: &Matrix3<f64>) -> Vector3<f64> {
    r_cw * Vector3::new(0.0, 0.0, -1.0)
}

#[test]
fn synthetic_segments_with_known_tilt() {
    let intr = Intrinsics::paper_dataset();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (pitch, roll) in [(20.0, 0.0), (25.0, 3.0), (10.0, -5.0), (35.0, 1.5)] {
        let r = camera_rotation(pitch, roll);
        let c = Vector3::new(0.0, 0.0, 1.0);
        let mut segs = Vec::new();
        // Vertical 3D segments in front of the camera, endpoint noise 0.5 px,
        // plus 30 % slanted clutter.
        while segs.len() < 60 {
            let x = rng.random_range(1.0..6.0);
            let y = rng.random_range(-3.0..3.0);
            let z0 = rng.random_range(0.0..1.0);
            let z1 = z0 + rng.random_range(0.3..1.5);
            let clutter = segs.len() % 10 < 3;
            let (dx, dy) = if clutter {
                (rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5))
            } else {
                (0.0, 0.0)
            };
            let a = r * (Vector3::new(x, y, z0) - c);
            let b = r * (Vector3::new(x + dx, y + dy, z1) - c);
            let (Some(pa), Some(pb)) = (intr.project(&a), intr.project(&b)) else {
                continue;
            };
            let inside = |p: &Point2<f64>| p.x > 0.0 && p.y > 0.0 && p.x < 1920.0 && p.y < 1080.0;
            if !inside(&pa) || !inside(&pb) || (pa - pb).norm() < 40.0 {
                continue;
            }
            let mut n = || rng.random_range(-0.5..0.5) as f32;
            segs.push(LineSegment {
                a: Point2::new(pa.x as f32 + n(), pa.y as f32 + n()),
                b: Point2::new(pb.x as f32 + n(), pb.y as f32 + n()),
                width: 1.0,
                significance: 10.0,
            });
        }
        let est = estimate_vertical_vp(&segs, &intr, None, &VpParams::default()).expect("estimate");
        let err = angle_deg(&est.direction, &true_down(&r));
        println!(
            "pitch {pitch} roll {roll}: error {err:.4} deg, {} inliers of {}",
            est.inliers.len(),
            segs.len()
        );
        assert!(err < 0.2, "error {err} deg");
        assert!(est.inliers.len() >= 35);
        // The top-down frame built from it has e_Z along the true vertical.
        let td = TopDown::from_vertical(&intr, &est.direction).expect("valid");
        assert!(angle_deg(&td.e_z(), &true_down(&r)) < 0.2);
        assert!(
            td.e_z().dot(&true_down(&r)) > 0.0,
            "e_Z points to the floor"
        );
    }
}

/// Projects the 3D segment a-b (world) with endpoint noise, if both ends
/// are in the image and it is at least `min_len` pixels long.
fn project_segment(
    intr: &Intrinsics,
    r: &Matrix3<f64>,
    c: &Vector3<f64>,
    a: Vector3<f64>,
    b: Vector3<f64>,
    min_len: f64,
    rng: &mut ChaCha8Rng,
) -> Option<LineSegment> {
    let pa = intr.project(&(r * (a - c)))?;
    let pb = intr.project(&(r * (b - c)))?;
    let inside = |p: &Point2<f64>| p.x > 0.0 && p.y > 0.0 && p.x < 1920.0 && p.y < 1080.0;
    if !inside(&pa) || !inside(&pb) || (pa - pb).norm() < min_len {
        return None;
    }
    let mut n = || rng.random_range(-0.5..0.5) as f32;
    Some(LineSegment {
        a: Point2::new(pa.x as f32 + n(), pa.y as f32 + n()),
        b: Point2::new(pb.x as f32 + n(), pb.y as f32 + n()),
        width: 1.0,
        significance: 10.0,
    })
}

/// The joint estimate on synthetic vertical segments plus floor lines along
/// two perpendicular directions and a third, oblique one (not Manhattan),
/// with slanted clutter: the vertical stays within 0.2 degrees, every
/// horizontal direction found is one of the true ones and perpendicular
/// to the estimate, and the horizontal lines tighten the estimate.
#[test]
fn joint_estimate_with_known_tilt() {
    let intr = Intrinsics::paper_dataset();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let c = Vector3::new(0.0, 0.0, 1.0);
    let oblique = Vector3::new(1.0, 0.6, 0.0).normalize();
    let truths = [Vector3::x(), Vector3::y(), oblique];
    let (mut err_joint, mut err_vert) = (0.0, 0.0);
    let trials = 40;
    for t in 0..trials {
        let (pitch, roll) = (rng.random_range(10.0..35.0), rng.random_range(-4.0..4.0));
        let r = camera_rotation(pitch, roll);
        let mut vertical = Vec::new();
        while vertical.len() < 25 {
            let x = rng.random_range(1.0..6.0);
            let y = rng.random_range(-3.0..3.0);
            let z0 = rng.random_range(0.0..1.0);
            let z1 = z0 + rng.random_range(0.3..1.5);
            let a = Vector3::new(x, y, z0);
            let b = Vector3::new(x, y, z1);
            if let Some(s) = project_segment(&intr, &r, &c, a, b, 40.0, &mut rng) {
                vertical.push(s);
            }
        }
        let mut other = Vec::new();
        let mut tries = 0;
        while other.len() < 90 && tries < 100_000 {
            tries += 1;
            let p = Vector3::new(rng.random_range(0.5..6.0), rng.random_range(-3.0..3.0), 0.0);
            let len = rng.random_range(0.3..2.0);
            // Two thirds along the three horizontal directions, a third
            // slanted or random clutter on the floor and in the air.
            let d = match other.len() % 9 {
                0..=2 => truths[0],
                3 | 4 => truths[1],
                5 => truths[2],
                _ => Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.5..0.5),
                ),
            };
            let p = if other.len() % 9 >= 6 {
                p + Vector3::new(0.0, 0.0, rng.random_range(0.0..1.0))
            } else {
                p
            };
            if let Some(s) = project_segment(&intr, &r, &c, p, p + d * len, 40.0, &mut rng) {
                other.push(s);
            }
        }
        let params = VpParams::default();
        let j = estimate_vertical_joint(&vertical, &other, &intr, None, &params).expect("estimate");
        let truth = true_down(&r);
        let e = angle_deg(&j.vertical.direction, &truth);
        let ev = angle_deg(&j.vertical_only.direction, &truth);
        if t < 4 {
            println!(
                "pitch {pitch:.1} roll {roll:.1}: joint error {e:.4} deg, vertical-only {ev:.4} deg, {} horizontal directions",
                j.horizontals.len()
            );
        }
        assert!(e < 0.2, "joint error {e} deg");
        assert!(j.horizontals.len() >= 2, "found {:?}", j.horizontals);
        for h in &j.horizontals {
            assert!(h.direction.dot(&j.vertical.direction).abs() < 1e-9);
            let best = truths
                .iter()
                .map(|t| angle_deg(&h.direction, &(r * t)))
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 1.0,
                "horizontal direction {best} deg from the nearest true one, {} members, pitch {pitch} roll {roll}: {:?}",
                h.members.len(),
                j.horizontals.iter().map(|h| h.members.len()).collect::<Vec<_>>()
            );
        }
        err_joint += e * e;
        err_vert += ev * ev;
    }
    let (rj, rv) = (
        (err_joint / trials as f64).sqrt(),
        (err_vert / trials as f64).sqrt(),
    );
    println!("{trials} trials: joint rms error {rj:.4} deg, vertical-only {rv:.4} deg");
    assert!(rj < rv, "joint rms {rj} vs vertical-only rms {rv}");
    // Without horizontal evidence the joint estimate is the vertical one.
    let r = camera_rotation(22.0, 1.0);
    let mut vertical = Vec::new();
    while vertical.len() < 25 {
        let (x, y) = (rng.random_range(1.0..6.0), rng.random_range(-3.0..3.0));
        let a = Vector3::new(x, y, 0.2);
        if let Some(s) = project_segment(&intr, &r, &c, a, a + Vector3::z(), 40.0, &mut rng) {
            vertical.push(s);
        }
    }
    let p = VpParams::default();
    let j = estimate_vertical_joint(&vertical, &[], &intr, None, &p).expect("estimate");
    let v = estimate_vertical_vp(&vertical, &intr, None, &p).expect("estimate");
    assert!(j.horizontals.is_empty());
    assert_eq!(j.vertical, v);
}

/// Renders a box room (walls with vertical stripes, plain floor and ceiling)
/// seen by a camera at `c` with rotation `r_cw`, 3x3 supersampled.
fn render_room(intr: &Intrinsics, r_cw: &Matrix3<f64>, c: &Vector3<f64>) -> GrayImage {
    let kinv = intr.k_inv();
    let r_wc = r_cw.transpose();
    let (hx, hy, hz) = (3.0, 2.5, 2.6);
    let shade = |px: f64, py: f64| -> f64 {
        let d = r_wc * (kinv * Vector3::new(px, py, 1.0));
        let mut best = (f64::INFINITY, 0.0);
        let mut hit = |t: f64, v: f64| {
            if t > 1e-9 && t < best.0 {
                best = (t, v);
            }
        };
        let stripe = |s: f64| {
            if (s / 0.3).floor() as i64 % 2 == 0 {
                60.0
            } else {
                190.0
            }
        };
        for (sgn, axis) in [(1.0, 0), (-1.0, 0), (1.0, 1), (-1.0, 1)] {
            let (lim, dd, cc) = if axis == 0 {
                (hx, d.x, c.x)
            } else {
                (hy, d.y, c.y)
            };
            if dd.abs() > 1e-12 {
                let t = (sgn * lim - cc) / dd;
                let p = c + d * t;
                let along = if axis == 0 { p.y } else { p.x };
                hit(t, stripe(along + 10.0));
            }
        }
        if d.z.abs() > 1e-12 {
            hit(-c.z / d.z, 110.0);
            hit((hz - c.z) / d.z, 225.0);
        }
        best.1
    };
    let (w, h) = (intr.width as usize, intr.height as usize);
    GrayImage::from_fn(w, h, |x, y| {
        let mut s = 0.0;
        for j in 0..3 {
            for i in 0..3 {
                s += shade(
                    x as f64 + (i as f64 - 1.0) / 3.0,
                    y as f64 + (j as f64 - 1.0) / 3.0,
                );
            }
        }
        (s / 9.0).round() as u8
    })
}

#[test]
fn rendered_room_with_known_tilt() {
    // Half the dataset's resolution keeps the render quick.
    let intr = Intrinsics::paper_dataset().scaled(960, 540);
    for (pitch, roll) in [(22.0, 2.0), (15.0, -4.0)] {
        let r = camera_rotation(pitch, roll);
        let img = render_room(&intr, &r, &Vector3::new(-1.0, 0.3, 1.0));
        let pyr = Pyramid::build(&img.view(), 2);
        let params = LineParams::default();
        let segs = detect_segments(&pyr.level(1), 2.0, &params);
        let (vert, _) = split_vertical(&segs, None, &params);
        let est = estimate_vertical_vp(&vert, &intr, None, &VpParams::default()).expect("estimate");
        let err = angle_deg(&est.direction, &true_down(&r));
        println!(
            "rendered pitch {pitch} roll {roll}: {} segments, {} vertical, {} inliers, error {err:.4} deg",
            segs.len(),
            vert.len(),
            est.inliers.len()
        );
        assert!(err < 0.2, "error {err} deg");
        // Jointly with the floor-wall and ceiling-wall boundaries.
        let (vert, other) = split_vertical(&segs, None, &params);
        let j = estimate_vertical_joint(&vert, &other, &intr, None, &VpParams::default())
            .expect("estimate");
        let errj = angle_deg(&j.vertical.direction, &true_down(&r));
        println!(
            "rendered pitch {pitch} roll {roll}: joint error {errj:.4} deg with {} horizontal directions",
            j.horizontals.len()
        );
        assert!(errj < 0.2, "joint error {errj} deg");
        // Re-splitting with the vanishing point keeps the inliers vertical.
        let (vert2, _) = split_vertical(&segs, Some(&est.vp), &params);
        assert!(vert2.len() >= est.inliers.len() * 9 / 10);
    }
}

/// Per-frame estimates on the paper's scenes, run as the front end runs
/// them (the accumulated direction is the prior of the next frame).
#[test]
fn dataset_frames_agree() {
    let Some(root) = vision_common::dataset_dir() else {
        return;
    };
    let intr = Intrinsics::paper_dataset();
    for scene in ["noncluttered-scene", "cluttered-scene"] {
        let dir = root.join(scene);
        let n = vision_common::image_count(&dir);
        if n == 0 {
            println!("skipped: no images in {}", dir.display());
            continue;
        }
        // Every fifth frame of the long scene, every second of the short one:
        // these give the spreads of all frames within 0.02 deg (the example
        // `vision_vp` runs all of them), where every seventh / third, used
        // before, happened to give 0.1 deg less.
        let step = if n > 60 { 5 } else { 2 };
        let params = FrontEndParams {
            corners: CornerParams {
                max_corners: 0,
                ..CornerParams::default()
            },
            ..FrontEndParams::default()
        };
        // Both estimators replay the front end's loop beside it on the same
        // segments, each with its own accumulator as the prior, whichever
        // of them FrontEnd::process calls.
        let (lp, vp) = (params.lines.clone(), params.vp.clone());
        let mut vacc = VpAccumulator::new(vp.clone());
        let mut jacc = VpAccumulator::new(vp.clone());
        let mut fe = FrontEnd::new(intr, params);
        let (mut dirs, mut vdirs, mut jdirs) = (Vec::new(), Vec::new(), Vec::new());
        let frames: Vec<usize> = (1..=n).step_by(step).collect();
        for &k in &frames {
            let img = vision_common::load_gray(&dir, k).expect("readable image");
            let f = fe.process(&img.view()).expect("calibrated size");
            match (&f.vertical_estimate, &f.vertical_error) {
                (Some(e), _) => dirs.push(e.direction),
                (None, Some(e)) => println!("{scene} frame {k}: {e}"),
                (None, None) => unreachable!("an estimate or an error"),
            }
            let prior = vacc.direction();
            let pvp = prior.map(|d| intr.k() * d);
            let (v, _) = split_vertical(&f.segments, pvp.as_ref(), &lp);
            if let Ok(e) = estimate_vertical_vp(&v, &intr, prior.as_ref(), &vp) {
                vacc.push(&e);
                vdirs.push(e.direction);
            }
            let prior = jacc.direction();
            let pvp = prior.map(|d| intr.k() * d);
            let (v, o) = split_vertical(&f.segments, pvp.as_ref(), &lp);
            if let Ok(j) = estimate_vertical_joint(&v, &o, &intr, prior.as_ref(), &vp) {
                jacc.push(&j.vertical);
                jdirs.push(j.vertical.direction);
            }
        }
        let sd_of = |d: &[Vector3<f64>]| {
            let m = d.iter().fold(Vector3::zeros(), |a, x| a + x).normalize();
            (d.iter().map(|x| angle_deg(x, &m).powi(2)).sum::<f64>() / d.len() as f64).sqrt()
        };
        let (vsd, jsd) = (sd_of(&vdirs), sd_of(&jdirs));
        println!(
            "{scene}: per-frame standard deviation, vertical segments only {vsd:.3} deg ({} frames), jointly with the horizontal directions {jsd:.3} deg ({} frames), of {}",
            vdirs.len(),
            jdirs.len(),
            frames.len()
        );
        assert!(jdirs.len() >= vdirs.len(), "the joint estimate lost frames");
        let acc_dir = fe.vertical().expect("some estimate");
        // Standard deviation of the per-frame directions about their own mean.
        let mean = dirs.iter().fold(Vector3::zeros(), |a, d| a + d).normalize();
        let devs: Vec<f64> = dirs.iter().map(|d| angle_deg(d, &mean)).collect();
        let sd = (devs.iter().map(|d| d * d).sum::<f64>() / devs.len() as f64).sqrt();
        let pitch = mean.z.atan2(mean.y).to_degrees();
        let roll = mean.x.atan2(mean.y).to_degrees();
        println!(
            "{scene}: {} of {} frames estimated, angular standard deviation {sd:.3} deg (max deviation {:.3}), pitch {pitch:.2} deg, roll {roll:.2} deg, accumulated direction {:.3} deg from the mean, mount changes {}",
            dirs.len(),
            frames.len(),
            devs.iter().cloned().fold(0.0, f64::max),
            angle_deg(&acc_dir, &mean),
            fe.accumulator().changes()
        );
        assert!(dirs.len() * 10 >= frames.len() * 7, "too few estimates");
        // Target 0.3 deg, not met. Over all frames (example `vision_vp`):
        // vertical segments alone 0.40 / 0.41 deg (non-cluttered /
        // cluttered), jointly with the horizontal directions 0.33 / 0.35.
        // The vertical-only and the horizontal-only estimates move together
        // from frame to frame (correlation 0.3-0.6 in pitch, 0.65-0.75 in
        // roll): their common part, 0.25-0.3 deg, is the camera (or the
        // scene's structure) really tilting, which no per-frame estimator
        // can remove. The bounds guard against regressions.
        assert!(sd < 0.5, "{scene}: front end's per-frame spread {sd} deg");
        assert!(
            vsd < 0.5,
            "{scene}: vertical-only per-frame spread {vsd} deg"
        );
        assert!(jsd < 0.4, "{scene}: joint per-frame spread {jsd} deg");
        assert!(jsd < vsd, "{scene}: joint {jsd} vs vertical-only {vsd} deg");
        assert_eq!(jacc.changes(), 0, "the camera is rigid in the dataset");
        assert_eq!(
            fe.accumulator().changes(),
            0,
            "the camera is rigid in the dataset"
        );
    }
}

/// Each estimate's own standard deviation (`VerticalEstimate::sd_deg`)
/// against the actual error over many noise draws: vertical segments with
/// 0.5 px endpoint noise, spread over the image or bunched in one corner of
/// it. The predicted and the actual rms error agree within 35 %, and both
/// grow when the segments are bunched (a poorly conditioned direction that
/// the inlier count alone does not show).
#[test]
fn own_sd_matches_the_error_over_noise_draws() {
    let intr = Intrinsics::paper_dataset();
    let r = camera_rotation(25.0, 1.0);
    let c = Vector3::new(0.0, 0.0, 1.0);
    let truth = true_down(&r);
    let mut results = Vec::new();
    for (name, y_range) in [("spread", -3.0..3.0), ("bunched", 0.6..1.2)] {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let (mut err2, mut own) = (0.0, Vec::new());
        let draws = 150;
        for _ in 0..draws {
            let mut segs = Vec::new();
            while segs.len() < 25 {
                let x = rng.random_range(2.0..6.0);
                let y = rng.random_range(y_range.clone());
                let z0 = rng.random_range(0.0..0.8);
                let z1 = z0 + rng.random_range(0.4..1.4);
                if let Some(s) = project_segment(
                    &intr,
                    &r,
                    &c,
                    Vector3::new(x, y, z0),
                    Vector3::new(x, y, z1),
                    40.0,
                    &mut rng,
                ) {
                    segs.push(s);
                }
            }
            let est =
                estimate_vertical_vp(&segs, &intr, None, &VpParams::default()).expect("estimate");
            err2 += angle_deg(&est.direction, &truth).powi(2);
            own.push(est.sd_deg);
        }
        own.sort_by(f64::total_cmp);
        let actual = (err2 / draws as f64).sqrt();
        let predicted = own[own.len() / 2];
        println!("{name}: actual rms error {actual:.4} deg, own sd (median) {predicted:.4} deg");
        let ratio = predicted / actual;
        assert!(
            (0.65..1.35).contains(&ratio),
            "{name}: own sd {predicted:.4} against the actual {actual:.4} deg"
        );
        results.push((actual, predicted));
    }
    assert!(
        results[1].0 > 1.5 * results[0].0,
        "bunching hurts: {results:?}"
    );
    assert!(
        results[1].1 > 1.5 * results[0].1,
        "and the own sd sees it: {results:?}"
    );
}

/// `camera_rotation` with the camera also yawed about the world's vertical.
fn camera_rotation_yawed(pitch: f64, roll: f64, yaw: f64) -> Matrix3<f64> {
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw.to_radians());
    camera_rotation(pitch, roll) * yaw.matrix().transpose()
}

/// The vertical is found from the first frames (`change_frames` of them
/// must agree) for steep mounts
/// (tilt up to 35 deg, any yaw, a few degrees of roll) without a prior, and
/// after a knock larger than the prior window (`VpParams::prior_deg`) the
/// front end searches globally again, so the accumulator adopts the new
/// vertical once `change_frames` frames agree.
#[test]
fn front_end_finds_steep_verticals_without_a_prior_and_after_a_knock() {
    let intr = Intrinsics::paper_dataset().scaled(960, 540);
    let params = FrontEndParams::default();
    let c = Vector3::new(-1.0, 0.3, 1.2);
    for (pitch, roll, yaw) in [(30.0, -4.0, 20.0), (35.0, 5.0, -40.0), (25.0, 0.0, 45.0)] {
        let r = camera_rotation_yawed(pitch, roll, yaw);
        let img = render_room(&intr, &r, &c);
        let mut fe = FrontEnd::new(intr, params.clone());
        // No frame alone starts the estimate: `change_frames` agreeing ones do.
        let mut frame = fe.process(&img.view()).expect("frame");
        for _ in 1..params.vp.change_frames {
            assert!(fe.vertical().is_none(), "one frame started the vertical");
            frame = fe.process(&img.view()).expect("frame");
        }
        let v = fe.vertical().unwrap_or_else(|| {
            panic!(
                "pitch {pitch} roll {roll} yaw {yaw}: no vertical in the first frames ({:?})",
                frame.vertical_error
            )
        });
        let err = angle_deg(&v, &true_down(&r));
        println!("pitch {pitch} roll {roll} yaw {yaw}: first vertical off by {err:.3} deg");
        assert!(err < 0.2, "pitch {pitch}: {err} deg");
    }
    // A knock of 12 deg of tilt (more than the 5 deg prior window).
    let before = camera_rotation_yawed(15.0, 1.0, 10.0);
    let after = camera_rotation_yawed(27.0, -2.0, 10.0);
    let mut fe = FrontEnd::new(intr, params.clone());
    let img = render_room(&intr, &before, &c);
    for _ in 0..3 {
        fe.process(&img.view()).expect("frame");
    }
    let v0 = fe.vertical().expect("vertical before the knock");
    assert!(angle_deg(&v0, &true_down(&before)) < 0.2);
    let img = render_room(&intr, &after, &c);
    let mut adopted = None;
    for k in 1..=params.vp.change_frames + 1 {
        fe.process(&img.view()).expect("frame");
        let v = fe.vertical().expect("vertical");
        if angle_deg(&v, &true_down(&after)) < 0.2 {
            adopted = Some(k);
            break;
        }
    }
    println!("the knock's new vertical adopted after {adopted:?} frames");
    assert!(
        adopted.is_some_and(|k| k <= params.vp.change_frames),
        "the new vertical was not adopted: {adopted:?}"
    );
}
