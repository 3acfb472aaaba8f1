//! KLT on synthetic frames with known flow: a smooth random texture warped by
//! known homographies with bilinear resampling.

mod vision_common;

use layoutd_fusion::vision::corners::{self, CornerParams};
use layoutd_fusion::vision::klt::{self, KltParams};
use layoutd_fusion::vision::pyramid::Pyramid;
use nalgebra::{Matrix3, Point2, Vector3};
use vision_common::{median, texture, warp};

fn apply(h: &Matrix3<f64>, p: Point2<f32>) -> Point2<f64> {
    let v = h * Vector3::new(p.x as f64, p.y as f64, 1.0);
    Point2::new(v.x / v.z, v.y / v.z)
}

/// Tracks corners through `h` and returns (endpoint errors of passing tracks, corners).
fn run(h: &Matrix3<f64>, prior: Option<&Matrix3<f64>>) -> (Vec<f64>, usize) {
    let a = texture(640, 480, 7);
    let b = warp(&a, h);
    let pa = Pyramid::build(&a.view(), 4);
    let pb = Pyramid::build(&b.view(), 4);
    let params = CornerParams {
        max_corners: 400,
        border: 40.0,
        ..CornerParams::default()
    };
    let pts = corners::detect(&pa, &params);
    let tracks = klt::track(&pa, &pb, &pts, prior, &KltParams::default());
    let (w, hh) = (640.0, 480.0);
    let errs: Vec<f64> = tracks
        .iter()
        .filter(|t| t.is_ok())
        .filter(|t| {
            // Only points whose true position is well inside image j.
            let q = apply(h, t.p_i);
            q.x > 15.0 && q.y > 15.0 && q.x < w - 15.0 && q.y < hh - 15.0
        })
        .map(|t| {
            let q = apply(h, t.p_i);
            ((t.p_j.x as f64 - q.x).powi(2) + (t.p_j.y as f64 - q.y).powi(2)).sqrt()
        })
        .collect();
    (errs, pts.len())
}

#[test]
fn translation_flow_is_recovered() {
    let h = Matrix3::new(1.0, 0.0, 17.3, 0.0, 1.0, -9.6, 0.0, 0.0, 1.0);
    let (errs, n) = run(&h, None);
    let med = median(&errs);
    println!(
        "translation: {} of {n} tracked, median endpoint error {med:.4} px",
        errs.len()
    );
    assert!(errs.len() as f64 > 0.8 * n as f64, "{} of {n}", errs.len());
    assert!(med < 0.3, "median endpoint error {med}");
}

#[test]
fn similarity_flow_is_recovered() {
    // 3 degrees of rotation, 3 % zoom and a shift: pure-translation KLT copes.
    let (c, s) = (
        3.0f64.to_radians().cos() * 1.03,
        3.0f64.to_radians().sin() * 1.03,
    );
    let h = Matrix3::new(c, -s, 12.0, s, c, -20.0, 0.0, 0.0, 1.0);
    let (errs, n) = run(&h, None);
    let med = median(&errs);
    println!(
        "similarity: {} of {n} tracked, median endpoint error {med:.4} px",
        errs.len()
    );
    assert!(errs.len() as f64 > 0.6 * n as f64, "{} of {n}", errs.len());
    assert!(med < 0.3, "median endpoint error {med}");
}

/// A strong floor-like warp (forward motion: the image stretches by 1.5
/// vertically, shears, and moves by up to ~200 px): with the homography as
/// prior most features are tracked accurately, without it most are lost.
#[test]
fn floor_homography_prior_helps() {
    let h = Matrix3::new(1.1, 0.15, 20.0, 0.0, 1.5, 60.0, 0.0, 0.0002, 1.0);
    let (errs_p, n) = run(&h, Some(&h));
    let (errs_n, _) = run(&h, None);
    let med = median(&errs_p);
    println!(
        "floor warp: with prior {} of {n} tracked (median error {med:.4} px), without {}",
        errs_p.len(),
        errs_n.len()
    );
    assert!(med < 0.3, "median endpoint error {med}");
    // Most corners leave the image under this warp; of those that stay,
    // the prior keeps many, pure pyramidal search almost none.
    assert!(errs_p.len() > 120, "with prior {} of {n}", errs_p.len());
    assert!(
        errs_p.len() > 10 * errs_n.len(),
        "prior {} vs none {}",
        errs_p.len(),
        errs_n.len()
    );
}

/// The daemon's two-thread front end (corners and lines on one thread, the
/// KLT's features shared between both) gives exactly what one thread gives,
/// in the same order, with and without a prior.
#[test]
fn two_threads_give_the_single_thread_result() {
    use layoutd_fusion::camera::Intrinsics;
    use layoutd_fusion::vision::{FrontEnd, FrontEndParams};
    let a = texture(640, 480, 11);
    let h = Matrix3::new(1.01, 0.002, 6.5, -0.003, 0.99, 4.25, 1e-6, 0.0, 1.0);
    let b = warp(&a, &h);
    let intr = Intrinsics {
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
        skew: 0.0,
        width: 640,
        height: 480,
    };
    let fe = FrontEnd::new(intr, FrontEndParams::default());
    let pa = fe.pyramid(&a.view()).expect("calibrated size");
    let fa = fe.features(&pa);
    let mut fe_mut = fe.clone();
    let prev = fe_mut.finish(pa, fa);
    assert!(prev.corners.len() > 100, "{} corners", prev.corners.len());
    let pb = fe.pyramid(&b.view()).expect("calibrated size");
    for prior in [None, Some(&h)] {
        let (f1, t1) = fe.features_and_track(&pb, Some(&prev), prior, false);
        let (f2, t2) = fe.features_and_track(&pb, Some(&prev), prior, true);
        assert_eq!(f1.corners, f2.corners);
        assert_eq!(f1.segments, f2.segments);
        let (t1, t2) = (t1.expect("tracked"), t2.expect("tracked"));
        assert_eq!(t1.len(), prev.corners.len());
        assert_eq!(t1.len(), t2.len());
        for (x, y) in t1.iter().zip(&t2) {
            assert_eq!((x.p_i, x.p_j, x.status), (y.p_i, y.p_j, y.status));
            assert!(
                x.fb_error == y.fb_error || (x.fb_error.is_infinite() && y.fb_error.is_infinite())
            );
        }
        assert!(t1.iter().filter(|t| t.is_ok()).count() > 50);
    }
}
