//! Per-frame vertical vanishing point on the paper's scenes, run as the
//! front end runs it (the accumulated direction is the next frame's prior),
//! over every frame (the test `vision_vanishing` samples every 5th / 2nd):
//! what each frame estimates (tilt, roll, inliers, residual) and how much
//! the frames agree, with three diagnostics of where the spread comes from:
//!
//! - the inliers' signed residuals against the image position product X Y,
//!   which residual radial distortion would make grow linearly;
//! - the direction fitted to the left and to the right image half
//!   separately: a real camera rotation (the robot tilting on the floor)
//!   moves both halves together, estimation error does not;
//! - the dominant horizontal vanishing direction h of the other segments,
//!   found without the vertical: if the vertical wanders by estimation
//!   error, h . v follows it; if the camera really tilts, h . v stays 0.
//!
//! Run: `cargo run --release -p layoutd-fusion --example vision_vp [SCENE...] [--step N] [--verbose]`
//! (environment `VP_MINLEN` = minimum vertical segment length in pixels and
//! `VP_INL` = inlier threshold in degrees override the defaults).

use std::path::PathBuf;

use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::vision::corners::CornerParams;
use layoutd_fusion::vision::vanishing::angle_deg;
use layoutd_fusion::vision::{FrontEnd, FrontEndParams, GrayImage};
use nalgebra::Vector3;

fn load(dir: &std::path::Path, n: usize) -> Option<GrayImage> {
    let img = image::open(dir.join("images").join(format!("undist{n}.jpg")))
        .ok()?
        .to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    GrayImage::from_vec(img.into_raw(), w, h).ok()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ));
    let mut scenes = Vec::new();
    let mut step = 1usize;
    let mut verbose = false;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--step" => {
                step = args.get(i + 1).ok_or("--step needs N")?.parse()?;
                i += 1;
            }
            "--verbose" => verbose = true,
            s => scenes.push(s.to_string()),
        }
        i += 1;
    }
    if scenes.is_empty() {
        scenes = vec!["noncluttered-scene".into(), "cluttered-scene".into()];
    }
    let intr = Intrinsics::paper_dataset();
    for scene in &scenes {
        let dir = root.join(scene);
        if !dir.is_dir() {
            println!("skipped: {} not found", dir.display());
            continue;
        }
        let env = |k: &str| std::env::var(k).ok().and_then(|s| s.parse::<f64>().ok());
        let mut params = FrontEndParams {
            corners: CornerParams {
                max_corners: 0,
                ..CornerParams::default()
            },
            ..FrontEndParams::default()
        };
        if let Some(v) = env("VP_MINLEN") {
            params.lines.min_vertical_length = v as f32;
        }
        if let Some(v) = env("VP_INL") {
            params.vp.inlier_deg = v;
        }
        let mut fe = FrontEnd::new(intr, params);
        let mut rows = Vec::new();
        // Signed per-segment residuals of the inliers against their own
        // frame's estimate, with the segment's normalised midpoint (X, Y):
        // residual radial distortion k1 bends a vertical line at X by about
        // 2 k1 X Y radians, so a clear dependence on X Y would reveal it.
        let mut res: Vec<(f64, f64, f64, f64)> = Vec::new();
        // Per frame, the direction re-fitted to the inliers of the left and
        // of the right image half separately: a real rotation of the camera
        // (the robot tilting on the floor) moves both, a bias from
        // particular segments moves one.
        let mut halves: Vec<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> = Vec::new();
        let kinv = intr.k_inv();
        // Per frame: the dominant horizontal vanishing direction h among the
        // other segments (found without using v) and asin(h . v): if the
        // vertical estimates wander because the camera really tilts, h
        // moves with v and h . v stays zero; if they wander because of
        // estimation error, h . v follows the wander.
        let mut orth: Vec<(Vector3<f64>, f64)> = Vec::new();
        let mut k = 1;
        while let Some(img) = load(&dir, k) {
            let f = fe.process(&img.view())?;
            if let Some(e) = &f.vertical_estimate {
                let normals: Vec<(Vector3<f64>, f64)> = f
                    .other
                    .iter()
                    .filter(|s| s.length() > 60.0)
                    .map(|s| {
                        let a = kinv * Vector3::new(s.a.x as f64, s.a.y as f64, 1.0);
                        let b = kinv * Vector3::new(s.b.x as f64, s.b.y as f64, 1.0);
                        (a.cross(&b).normalize(), s.length() as f64)
                    })
                    .collect();
                let thr = 0.3f64.to_radians().sin();
                let score = |d: &Vector3<f64>| -> f64 {
                    normals
                        .iter()
                        .filter(|(n, _)| n.dot(d).abs() < thr)
                        .map(|(_, l)| l)
                        .sum()
                };
                let mut best: Option<(f64, Vector3<f64>)> = None;
                let nn = normals.len();
                let mut seed = 12345u64;
                for _ in 0..2000 {
                    if nn < 2 {
                        break;
                    }
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let i = (seed >> 33) as usize % nn;
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let j = (seed >> 33) as usize % nn;
                    let d = normals[i].0.cross(&normals[j].0);
                    if i == j || d.norm() < 1e-2 {
                        continue;
                    }
                    let d = d.normalize();
                    // Roughly horizontal (within 10 deg of perpendicular to v).
                    if d.dot(&e.direction).abs() > 10f64.to_radians().sin() {
                        continue;
                    }
                    let s = score(&d);
                    if best.as_ref().is_none_or(|b| s > b.0) {
                        best = Some((s, d));
                    }
                }
                if let Some((_, mut d)) = best {
                    for _ in 0..3 {
                        let mut m = nalgebra::Matrix3::zeros();
                        for (n, l) in &normals {
                            if n.dot(&d).abs() < thr {
                                m += n * n.transpose() * (l * l);
                            }
                        }
                        let eig = nalgebra::SymmetricEigen::new(m);
                        let nd = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
                        d = if nd.dot(&d) < 0.0 { -nd } else { nd };
                    }
                    orth.push((e.direction, d.dot(&e.direction).asin().to_degrees()));
                }
                let fit = |left: bool| -> Option<Vector3<f64>> {
                    let mut m = nalgebra::Matrix3::zeros();
                    let mut cnt = 0;
                    for &i in &e.inliers {
                        let s = &f.vertical[i];
                        if (s.midpoint().x < intr.cx as f32) != left {
                            continue;
                        }
                        let a = kinv * Vector3::new(s.a.x as f64, s.a.y as f64, 1.0);
                        let b = kinv * Vector3::new(s.b.x as f64, s.b.y as f64, 1.0);
                        let n = a.cross(&b).normalize();
                        let l = s.length() as f64;
                        m += n * n.transpose() * (l * l);
                        cnt += 1;
                    }
                    if cnt < 10 {
                        return None;
                    }
                    let eig = nalgebra::SymmetricEigen::new(m);
                    let v = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
                    Some(if v.y < 0.0 { -v } else { v })
                };
                if let (Some(l), Some(r)) = (fit(true), fit(false)) {
                    halves.push((l, r, e.direction));
                }
                let vp = e.vp;
                for &i in &e.inliers {
                    let s = &f.vertical[i];
                    let m = s.midpoint();
                    let d = s.b - s.a;
                    let (dx, dy) = (d.x as f64, d.y as f64);
                    let to = (vp.x - vp.z * m.x as f64, vp.y - vp.z * m.y as f64);
                    // Orient both downwards (towards the floor VP).
                    let sg = if dy < 0.0 { -1.0 } else { 1.0 };
                    let st = if to.1 < 0.0 { -1.0 } else { 1.0 };
                    let a1 = (sg * dx).atan2(sg * dy);
                    let a2 = (st * to.0).atan2(st * to.1);
                    let x = (m.x as f64 - intr.cx) / intr.fx;
                    let y = (m.y as f64 - intr.cy) / intr.fy;
                    res.push(((a1 - a2).to_degrees(), x, y, s.length() as f64));
                }
            }
            match &f.vertical_estimate {
                Some(e) => {
                    rows.push((k, e.direction, e.inliers.len(), f.vertical.len(), e.rms_deg))
                }
                None => println!("{scene} frame {k}: {:?}", f.vertical_error),
            }
            k += step;
        }
        let dirs: Vec<Vector3<f64>> = rows.iter().map(|r| r.1).collect();
        let mean = dirs.iter().fold(Vector3::zeros(), |a, d| a + d).normalize();
        let sd = (dirs
            .iter()
            .map(|d| angle_deg(d, &mean).powi(2))
            .sum::<f64>()
            / dirs.len() as f64)
            .sqrt();
        // Tilt about the camera x axis and roll about z, relative to the mean.
        let pitch = |d: &Vector3<f64>| d.z.atan2(d.y).to_degrees();
        let roll = |d: &Vector3<f64>| d.x.atan2(d.y).to_degrees();
        let (pm, rm) = (pitch(&mean), roll(&mean));
        if verbose {
            for (k, d, inl, nv, rms) in &rows {
                println!(
                    "{scene} {k:4}: dpitch {:+.3} droll {:+.3} dev {:.3} deg, {inl:3} inliers of {nv:3}, rms {rms:.3} deg",
                    pitch(d) - pm,
                    roll(d) - rm,
                    angle_deg(d, &mean)
                );
            }
        }
        let sdp =
            (dirs.iter().map(|d| (pitch(d) - pm).powi(2)).sum::<f64>() / dirs.len() as f64).sqrt();
        let sdr =
            (dirs.iter().map(|d| (roll(d) - rm).powi(2)).sum::<f64>() / dirs.len() as f64).sqrt();
        // Frame-to-frame differences: noise that is independent per frame
        // shows as sqrt(2) sd; a slowly varying bias (scene or robot tilt)
        // as much less.
        let diffs: Vec<f64> = dirs.windows(2).map(|w| angle_deg(&w[0], &w[1])).collect();
        let rms_diff =
            (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len().max(1) as f64).sqrt();
        if !res.is_empty() {
            // Least squares r = c0 + c1 X Y (degrees), length-weighted.
            let (mut s00, mut s01, mut s11, mut b0, mut b1, mut sw, mut srr) =
                (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            for &(r, x, y, l) in &res {
                let q = x * y;
                s00 += l;
                s01 += l * q;
                s11 += l * q * q;
                b0 += l * r;
                b1 += l * r * q;
                sw += l;
                srr += l * r * r;
            }
            let det = s00 * s11 - s01 * s01;
            let c0 = (s11 * b0 - s01 * b1) / det;
            let c1 = (s00 * b1 - s01 * b0) / det;
            let mut sres = 0.0;
            for &(r, x, y, l) in &res {
                sres += l * (r - c0 - c1 * x * y).powi(2);
            }
            println!(
                "{scene}: {} inlier segments, residual rms {:.3} deg; fit r = {c0:+.4} + {c1:+.4} X Y deg leaves rms {:.3} (k1 ~ {:+.5})",
                res.len(),
                (srr / sw).sqrt(),
                (sres / sw).sqrt(),
                c1.to_radians() / 2.0
            );
            // Binned by X Y to show the shape.
            let mut bins = [(0.0f64, 0.0f64, 0usize); 8];
            for &(r, x, y, l) in &res {
                let q = ((x * y + 0.4) / 0.1).floor().clamp(0.0, 7.0) as usize;
                bins[q].0 += l * r;
                bins[q].1 += l;
                bins[q].2 += 1;
            }
            for (i, b) in bins.iter().enumerate() {
                if b.2 > 0 {
                    println!(
                        "   X Y in [{:+.1}, {:+.1}): {:4} segments, mean residual {:+.3} deg",
                        -0.4 + 0.1 * i as f64,
                        -0.3 + 0.1 * i as f64,
                        b.2,
                        b.0 / b.1
                    );
                }
            }
        }
        // Only frames whose full estimate is near the scene's median
        // direction (not the spurious ones).
        let med = {
            let mut p: Vec<f64> = rows.iter().map(|r| r.1.z.atan2(r.1.y)).collect();
            p.sort_by(f64::total_cmp);
            p.get(p.len() / 2).copied().unwrap_or(0.0)
        };
        halves.retain(|h| (h.2.z.atan2(h.2.y) - med).abs().to_degrees() < 3.0);
        orth.retain(|h| (h.0.z.atan2(h.0.y) - med).abs().to_degrees() < 3.0);
        if orth.len() > 3 {
            let n = orth.len() as f64;
            let pm2 = orth
                .iter()
                .map(|o| o.0.z.atan2(o.0.y).to_degrees())
                .sum::<f64>()
                / n;
            let rm2 = orth
                .iter()
                .map(|o| o.0.x.atan2(o.0.y).to_degrees())
                .sum::<f64>()
                / n;
            let om = orth.iter().map(|o| o.1).sum::<f64>() / n;
            let (mut sp, mut sr, mut so, mut cpo, mut cro) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (v, o) in &orth {
                let dp = v.z.atan2(v.y).to_degrees() - pm2;
                let dr = v.x.atan2(v.y).to_degrees() - rm2;
                let d_o = o - om;
                sp += dp * dp;
                sr += dr * dr;
                so += d_o * d_o;
                cpo += dp * d_o;
                cro += dr * d_o;
            }
            println!(
                "{scene}: {} frames with a horizontal VP: asin(h.v) mean {om:+.3} sd {:.3} deg; correlation with v's pitch {:+.2}, with its roll {:+.2}",
                orth.len(),
                (so / n).sqrt(),
                cpo / (sp * so).sqrt(),
                cro / (sr * so).sqrt()
            );
        }
        if halves.len() > 3 {
            let corr = |f: &dyn Fn(&Vector3<f64>) -> f64| {
                let a: Vec<f64> = halves.iter().map(|h| f(&h.0)).collect();
                let b: Vec<f64> = halves.iter().map(|h| f(&h.1)).collect();
                let n = a.len() as f64;
                let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
                let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
                for (x, y) in a.iter().zip(&b) {
                    sab += (x - ma) * (y - mb);
                    saa += (x - ma).powi(2);
                    sbb += (y - mb).powi(2);
                }
                (sab / (saa * sbb).sqrt(), (saa / n).sqrt(), (sbb / n).sqrt())
            };
            let (cp, sl, sr) = corr(&|d| d.z.atan2(d.y).to_degrees());
            let (cr, rl, rr) = corr(&|d| d.x.atan2(d.y).to_degrees());
            println!(
                "{scene}: {} frames with both halves: pitch sd left {sl:.3} right {sr:.3} deg, correlation {cp:.2}; roll sd left {rl:.3} right {rr:.3}, correlation {cr:.2}",
                halves.len()
            );
        }
        let robust: Vec<f64> = {
            let med = {
                let mut p: Vec<f64> = rows.iter().map(|r| r.1.z.atan2(r.1.y)).collect();
                p.sort_by(f64::total_cmp);
                p[p.len() / 2]
            };
            let good: Vec<Vector3<f64>> = dirs
                .iter()
                .filter(|d| (d.z.atan2(d.y) - med).abs().to_degrees() < 3.0)
                .copied()
                .collect();
            let m = good.iter().fold(Vector3::zeros(), |a, d| a + d).normalize();
            let cd: Vec<f64> = good.windows(2).map(|w| angle_deg(&w[0], &w[1])).collect();
            println!(
                "{scene}: good frames' consecutive rms difference {:.3} deg (independent noise would give sqrt(2) sd)",
                (cd.iter().map(|d| d * d).sum::<f64>() / cd.len().max(1) as f64).sqrt()
            );
            vec![
                good.len() as f64,
                (good.iter().map(|d| angle_deg(d, &m).powi(2)).sum::<f64>() / good.len() as f64)
                    .sqrt(),
            ]
        };
        println!(
            "{scene}: {} frames within 3 deg of the median pitch, sd {:.3} deg",
            robust[0], robust[1]
        );
        println!(
            "{scene}: {} frames, sd {sd:.3} deg (pitch {sdp:.3}, roll {sdr:.3}), consecutive rms diff {rms_diff:.3} deg, mean pitch {pm:.2} roll {rm:.2}",
            dirs.len()
        );
    }
    Ok(())
}
