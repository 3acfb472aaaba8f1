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
//!
//! Then, replaying the front end's loop on the same segments, the spread of
//! every frame's estimate for each estimator variant: the vertical segments
//! alone (`estimate_vertical_vp`), the maximum-likelihood refinement with
//! endpoint distances (plain and Cauchy), and the joint estimate with the
//! horizontal directions (`estimate_vertical_joint`), each with the spread
//! of the accumulated direction (what the top-down homography uses) beside
//! it; and the independent-evidence check: per frame the vertical from the
//! vertical segments alone and from the horizontal directions alone, whose
//! covariance is the part of the spread that is real camera motion.
//!
//! Run: `cargo run --release -p layoutd-fusion --example vision_vp [SCENE...] [--step N] [--verbose]`
//! (environment `VP_MINLEN` = minimum vertical segment length in pixels and
//! `VP_INL` = inlier threshold in degrees override the defaults;
//! `VP_VARIANTS="hw:2,hinl:0.7;hfam:2"` adds joint variants with changed
//! `VpParams` (hw, hinl, hmin, hfam, hmem, hx, rounds, inl);
//! `VP_FSCALE` / `VP_DCY` perturb the calibration; `VP_SERIES=1` prints the
//! per-frame pitch and roll of both independent estimates).
//!
//! `--tilts OUT` compares the per-frame vertical with a measurement that
//! shares nothing with the line segments: the tilt of the later camera that
//! the aligner estimates from each keyframe pair's KLT tracks
//! (`PairVerdict::tilt` in `OUT/SCENE/alignment.json`, written by
//! `layoutctl run --dataset .../SCENE --out OUT/SCENE`). If the camera really
//! tilts between keyframes, the change of the per-frame vertical between the
//! pair's frames follows the tracks' tilt; if the per-frame spread were
//! estimation error, the two would not correlate.

use std::path::PathBuf;

use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::vision::corners::CornerParams;
use layoutd_fusion::vision::lines::{split_vertical, LineParams, LineSegment};
use layoutd_fusion::vision::vanishing::{
    angle_deg, estimate_vertical_joint, estimate_vertical_vp, tangent_basis, VerticalEstimate,
    VpAccumulator, VpError, VpParams,
};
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
    let mut tilts: Option<PathBuf> = None;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--step" => {
                step = args.get(i + 1).ok_or("--step needs N")?.parse()?;
                i += 1;
            }
            "--verbose" => verbose = true,
            "--tilts" => {
                tilts = Some(PathBuf::from(args.get(i + 1).ok_or("--tilts needs OUT")?));
                i += 1;
            }
            s => scenes.push(s.to_string()),
        }
        i += 1;
    }
    if scenes.is_empty() {
        scenes = vec!["noncluttered-scene".into(), "cluttered-scene".into()];
    }
    let mut intr = Intrinsics::paper_dataset();
    // Sensitivity to the calibration: `VP_FSCALE` scales the focal lengths,
    // `VP_DCY` shifts the principal point's row (pixels).
    if let Some(f) = std::env::var("VP_FSCALE")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
    {
        intr.fx *= f;
        intr.fy *= f;
    }
    if let Some(d) = std::env::var("VP_DCY")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
    {
        intr.cy += d;
    }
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
        let mut fe = FrontEnd::new(intr, params.clone());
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
        let mut all_segments: Vec<Vec<LineSegment>> = Vec::new();
        while let Some(img) = load(&dir, k) {
            let f = fe.process(&img.view())?;
            all_segments.push(f.segments.clone());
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
                Some(e) => rows.push((
                    k,
                    e.direction,
                    e.inliers.len(),
                    f.vertical.len(),
                    e.rms_deg,
                    e.sd_deg,
                )),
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
        if let Some(out) = &tilts {
            let by_frame: std::collections::HashMap<usize, Vector3<f64>> =
                rows.iter().map(|r| (r.0, r.1)).collect();
            compare_tilts(scene, &out.join(scene), &mean, &by_frame)?;
        }
        if verbose {
            for (k, d, inl, nv, rms, sdd) in &rows {
                println!(
                    "{scene} {k:4}: dpitch {:+.3} droll {:+.3} dev {:.3} deg, {inl:3} inliers of {nv:3}, rms {rms:.3} deg, own sd {sdd:.3} deg",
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
        // Each estimate's own standard deviation (from its residuals and the
        // layout of its segments) against the spread between frames: if the
        // frames disagreed by estimation noise, the two would be alike.
        let mut own: Vec<f64> = rows.iter().map(|r| r.5).collect();
        own.sort_by(f64::total_cmp);
        if !own.is_empty() {
            println!(
                "{scene}: the estimates' own sd: median {:.3} deg, 90th percentile {:.3} deg, against the spread {sd:.3} deg",
                own[own.len() / 2],
                own[own.len() * 9 / 10]
            );
        }
        variants(scene, &all_segments, &intr, &params.lines, &params.vp);
    }
    Ok(())
}

/// Correlates the aligner's per-pair track tilts (alignment.json history,
/// `verdict.tilt`: rotation of the later camera, rad) with the change of the
/// per-frame vertical between the pair's two frames, per pitch and roll.
fn compare_tilts(
    scene: &str,
    out: &std::path::Path,
    mean: &Vector3<f64>,
    by_frame: &std::collections::HashMap<usize, Vector3<f64>>,
) -> Result<(), Box<dyn std::error::Error>> {
    let path = out.join("alignment.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let history = json["history"]
        .as_array()
        .ok_or_else(|| format!("{}: no history", path.display()))?;
    let pitch = |d: &Vector3<f64>| d.z.atan2(d.y).to_degrees();
    let roll = |d: &Vector3<f64>| d.x.atan2(d.y).to_degrees();
    // (track tilt's pitch, roll change; vertical's pitch, roll change), deg
    let mut pairs: Vec<[f64; 4]> = Vec::new();
    for w in history.windows(2) {
        let scan = |e: &serde_json::Value| e["scan"].as_u64().map(|s| s as usize);
        let (Some(i), Some(j)) = (scan(&w[0]), scan(&w[1])) else {
            continue;
        };
        let Some(t) = w[1]["verdict"]["tilt"].as_array() else {
            continue;
        };
        let t: Vec<f64> = t.iter().filter_map(|x| x.as_f64()).collect();
        let [x, y, z] = t[..] else {
            continue;
        };
        let tilt = Vector3::new(x, y, z);
        if tilt.norm() == 0.0 {
            continue;
        }
        let (Some(vi), Some(vj)) = (by_frame.get(&i), by_frame.get(&j)) else {
            continue;
        };
        let moved = nalgebra::Rotation3::new(tilt) * mean;
        pairs.push([
            pitch(&moved) - pitch(mean),
            roll(&moved) - roll(mean),
            pitch(vj) - pitch(vi),
            roll(vj) - roll(vi),
        ]);
    }
    if pairs.len() < 3 {
        println!(
            "{scene}: {} pairs with a track tilt and both verticals: too few",
            pairs.len()
        );
        return Ok(());
    }
    let n = pairs.len() as f64;
    for (axis, name) in ["pitch", "roll"].iter().enumerate() {
        let x: Vec<f64> = pairs.iter().map(|p| p[axis]).collect();
        let y: Vec<f64> = pairs.iter().map(|p| p[axis + 2]).collect();
        let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
        let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
        let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
        let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
        println!(
            "{scene}: {name}: {} pairs, the tracks' tilt sd {:.3} deg, the vertical's change sd {:.3} deg, correlation {:+.2}",
            pairs.len(),
            (sxx / n).sqrt(),
            (syy / n).sqrt(),
            sxy / (sxx * syy).sqrt().max(1e-12)
        );
    }
    Ok(())
}

type Estimator = dyn Fn(
    &[LineSegment],
    &[LineSegment],
    &Intrinsics,
    Option<&Vector3<f64>>,
    &VpParams,
) -> Result<VerticalEstimate, VpError>;

/// Per-frame and accumulated directions of one estimator, replaying the
/// front end's loop (`FrontEnd::process`: the accumulated direction is the
/// prior of the split and of the search; after `change_frames` misses, a
/// search without it) on the frames' detected segments.
fn replay(
    frames: &[Vec<LineSegment>],
    intr: &Intrinsics,
    lp: &LineParams,
    vp: &VpParams,
    est: &Estimator,
    time: &mut f64,
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>, usize) {
    let mut acc = VpAccumulator::new(vp.clone());
    let mut misses = 0;
    let (mut per, mut accd) = (Vec::new(), Vec::new());
    for segs in frames {
        let prior = acc.direction();
        let pvp = prior.map(|d| intr.k() * d);
        let (v, o) = split_vertical(segs, pvp.as_ref(), lp);
        let t = std::time::Instant::now();
        let mut r = est(&v, &o, intr, prior.as_ref(), vp);
        *time += t.elapsed().as_secs_f64();
        if r.is_err() && prior.is_some() {
            misses += 1;
        } else {
            misses = 0;
        }
        if r.is_err() && prior.is_some() && misses >= vp.change_frames.max(1) {
            let (v2, o2) = split_vertical(segs, None, lp);
            let r2 = est(&v2, &o2, intr, None, vp);
            if r2.is_ok() {
                r = r2;
            }
        }
        if let Ok(e) = r {
            acc.push(&e);
            per.push(e.direction);
        }
        if let Some(d) = acc.direction() {
            accd.push(d);
        }
    }
    (per, accd, acc.changes())
}

/// Angular standard deviation about the mean, pitch and roll parts, and
/// the rms difference of consecutive directions, degrees.
fn spread(d: &[Vector3<f64>]) -> (f64, f64, f64, f64) {
    if d.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = d.iter().fold(Vector3::zeros(), |a, x| a + x).normalize();
    let n = d.len() as f64;
    let sd = (d.iter().map(|x| angle_deg(x, &mean).powi(2)).sum::<f64>() / n).sqrt();
    let pitch = |x: &Vector3<f64>| x.z.atan2(x.y).to_degrees();
    let roll = |x: &Vector3<f64>| x.x.atan2(x.y).to_degrees();
    let sp = (d
        .iter()
        .map(|x| (pitch(x) - pitch(&mean)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let sr = (d
        .iter()
        .map(|x| (roll(x) - roll(&mean)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let cd = (d
        .windows(2)
        .map(|w| angle_deg(&w[0], &w[1]).powi(2))
        .sum::<f64>()
        / (d.len() - 1).max(1) as f64)
        .sqrt();
    (sd, sp, sr, cd)
}

/// The spread of every frame's estimate for each estimator variant.
fn variants(
    scene: &str,
    frames: &[Vec<LineSegment>],
    intr: &Intrinsics,
    lp: &LineParams,
    base: &VpParams,
) {
    let only: &Estimator = &|v, _o, i, p, q| estimate_vertical_vp(v, i, p, q);
    let joint: &Estimator =
        &|v, o, i, p, q| estimate_vertical_joint(v, o, i, p, q).map(|j| j.vertical);
    let ml: &Estimator =
        &|v, _o, i, p, q| estimate_vertical_vp(v, i, p, q).map(|e| ml_refine(v, i, &e, false));
    let ml_cauchy: &Estimator =
        &|v, _o, i, p, q| estimate_vertical_vp(v, i, p, q).map(|e| ml_refine(v, i, &e, true));
    let mut list: Vec<(String, VpParams, &Estimator)> = vec![
        ("vertical only".into(), base.clone(), only),
        (
            "vertical only, ML endpoint distances".into(),
            base.clone(),
            ml,
        ),
        (
            "vertical only, ML endpoint distances, Cauchy".into(),
            base.clone(),
            ml_cauchy,
        ),
        ("joint".into(), base.clone(), joint),
    ];
    if let Ok(spec) = std::env::var("VP_VARIANTS") {
        // name=field:value,field:value;...
        for item in spec.split(';').filter(|s| !s.is_empty()) {
            let mut q = base.clone();
            for kv in item.split(',') {
                let Some((k, val)) = kv.split_once(':') else {
                    continue;
                };
                let Ok(x) = val.parse::<f64>() else { continue };
                match k {
                    "hw" => q.horizontal_weight = x,
                    "hinl" => q.horizontal_inlier_deg = x,
                    "hmin" => q.horizontal_min_length = x,
                    "hfam" => q.horizontal_families = x as usize,
                    "hmem" => q.horizontal_min_members = x as usize,
                    "hx" => q.horizon_exclusion_deg = x,
                    "rounds" => q.joint_rounds = x as usize,
                    "inl" => q.inlier_deg = x,
                    _ => eprintln!("unknown variant field {k}"),
                }
            }
            list.push((format!("joint {item}"), q, joint));
        }
    }
    independent(scene, frames, intr, lp, base);
    for (name, q, est) in &list {
        let mut el = 0.0;
        let (per, accd, changes) = replay(frames, intr, lp, q, *est, &mut el);
        el /= frames.len().max(1) as f64;
        let (sd, sp, sr, cd) = spread(&per);
        let mean = per.iter().fold(Vector3::zeros(), |a, x| a + x).normalize();
        let mut devs: Vec<f64> = per.iter().map(|x| angle_deg(x, &mean)).collect();
        devs.sort_by(f64::total_cmp);
        let top: Vec<String> = devs
            .iter()
            .rev()
            .take(4)
            .map(|d| format!("{d:.2}"))
            .collect();
        let (asd, _, _, _) = spread(&accd);
        println!(
            "{scene} [{name}]: {}/{} frames, per-frame sd {sd:.3} deg (pitch {sp:.3} roll {sr:.3}, consecutive {cd:.3}); accumulated sd {asd:.3}; changes {changes}; {:.3} ms/frame in the estimator; largest deviations {}",
            per.len(),
            frames.len(),
            el * 1e3,
            top.join(" ")
        );
    }
}

/// Independent evidence: per frame, the vertical from the vertical
/// segments alone and the vertical from the horizontal directions alone
/// (each family's vanishing direction refitted freely from its own
/// segments, then the direction perpendicular to all of them). If the
/// camera really tilts from frame to frame, both move together.
fn independent(
    scene: &str,
    frames: &[Vec<LineSegment>],
    intr: &Intrinsics,
    lp: &LineParams,
    vp: &VpParams,
) {
    let kinv = intr.k_inv();
    let mut acc = VpAccumulator::new(vp.clone());
    let mut pairs: Vec<(usize, Vector3<f64>, Vector3<f64>, usize)> = Vec::new();
    for (k, segs) in frames.iter().enumerate() {
        let prior = acc.direction();
        let pvp = prior.map(|d| intr.k() * d);
        let (v, o) = split_vertical(segs, pvp.as_ref(), lp);
        let Ok(j) = estimate_vertical_joint(&v, &o, intr, prior.as_ref(), vp) else {
            continue;
        };
        acc.push(&j.vertical_only);
        let mut hm = nalgebra::Matrix3::zeros();
        let mut fams = 0;
        let normal = |s: &LineSegment| {
            let a = kinv * Vector3::new(s.a.x as f64, s.a.y as f64, 1.0);
            let b = kinv * Vector3::new(s.b.x as f64, s.b.y as f64, 1.0);
            a.cross(&b).normalize()
        };
        let thr = vp.horizontal_inlier_deg.to_radians().sin();
        for f in &j.horizontals {
            // Refit freely, re-selecting members by the free direction
            // (not the one constrained to be perpendicular to v), so that
            // the selection does not tie h to v.
            let mut h = f.direction;
            let mut members = f.members.clone();
            for _ in 0..4 {
                let mut m = nalgebra::Matrix3::zeros();
                for &i in &members {
                    let n = normal(&o[i]);
                    m += n * n.transpose() * (o[i].length() as f64).powi(2);
                }
                let eig = nalgebra::SymmetricEigen::new(m);
                h = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
                members = (0..o.len())
                    .filter(|&i| {
                        o[i].length() as f64 >= vp.horizontal_min_length
                            && normal(&o[i]).dot(&h).abs() < thr
                    })
                    .collect();
                if members.len() < 3 {
                    break;
                }
            }
            hm += h * h.transpose() * f.support;
            fams += 1;
        }
        if fams < 2 {
            continue;
        }
        let eig = nalgebra::SymmetricEigen::new(hm);
        let vh = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
        let vh = if vh.y < 0.0 { -vh } else { vh };
        // Two nearly parallel families do not fix v.
        let mut ev = eig.eigenvalues.as_slice().to_vec();
        ev.sort_by(f64::total_cmp);
        if ev[1] < 0.05 * ev[2] {
            continue;
        }
        pairs.push((k + 1, j.vertical_only.direction, vh, fams));
    }
    if pairs.len() < 4 {
        return;
    }
    let pitch = |x: &Vector3<f64>| x.z.atan2(x.y).to_degrees();
    let roll = |x: &Vector3<f64>| x.x.atan2(x.y).to_degrees();
    let stats = |f: &dyn Fn(&Vector3<f64>) -> f64| {
        let a: Vec<f64> = pairs.iter().map(|p| f(&p.1)).collect();
        let b: Vec<f64> = pairs.iter().map(|p| f(&p.2)).collect();
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (x, y) in a.iter().zip(&b) {
            sab += (x - ma) * (y - mb);
            saa += (x - ma).powi(2);
            sbb += (y - mb).powi(2);
        }
        (
            ma,
            mb,
            (saa / n).sqrt(),
            (sbb / n).sqrt(),
            sab / (saa * sbb).sqrt(),
        )
    };
    let (pa, pb, spa, spb, cp) = stats(&pitch);
    let (ra, rb, sra, srb, cr) = stats(&roll);
    println!(
        "{scene}: {} frames with >= 2 horizontal families: pitch vertical-only {pa:.2} sd {spa:.3}, horizontal-only {pb:.2} sd {spb:.3}, correlation {cp:+.2}; roll {ra:.2} sd {sra:.3} / {rb:.2} sd {srb:.3}, correlation {cr:+.2}",
        pairs.len()
    );
    // With independent errors, cov(a, b) = var(common motion).
    let common = (cp * spa * spb + cr * sra * srb).max(0.0).sqrt();
    println!(
        "{scene}: motion common to both (covariance of pitch plus of roll): sd {common:.3} deg"
    );
    if std::env::var("VP_SERIES").is_ok() {
        for (k, a, b, f) in &pairs {
            println!(
                "{scene} {k:4}: pitch {:+.3} {:+.3} roll {:+.3} {:+.3} ({f} families)",
                pitch(a) - pa,
                pitch(b) - pb,
                roll(a) - ra,
                roll(b) - rb
            );
        }
    }
}

/// Idea 2, evaluated here: the maximum-likelihood vanishing point under
/// endpoint noise. Each inlier's endpoints' distances (pixels) to the line
/// through its midpoint and the vanishing point K v; Gauss-Newton over the
/// tangent plane of v (numeric Jacobian), optionally Cauchy-weighted at
/// 1 px.
fn ml_refine(
    segs: &[LineSegment],
    intr: &Intrinsics,
    e: &VerticalEstimate,
    cauchy: bool,
) -> VerticalEstimate {
    let k = intr.k();
    let res = |v: &Vector3<f64>, s: &LineSegment| -> f64 {
        let p = k * v;
        let m = s.midpoint();
        let mh = Vector3::new(m.x as f64, m.y as f64, 1.0);
        let l = mh.cross(&p);
        let nrm = (l.x * l.x + l.y * l.y).sqrt().max(1e-12);
        // Both endpoints are equally far on opposite sides: one residual
        // per endpoint, sqrt(2) of one.
        l.dot(&Vector3::new(s.a.x as f64, s.a.y as f64, 1.0)) / nrm
    };
    let mut v = e.direction;
    for _ in 0..5 {
        let (e1, e2) = tangent_basis(&v);
        let h = 1e-6;
        let mut hm = nalgebra::Matrix2::zeros();
        let mut g = nalgebra::Vector2::zeros();
        for &i in &e.inliers {
            let s = &segs[i];
            let r = res(&v, s);
            let j = nalgebra::Vector2::new(
                (res(&(v + e1 * h).normalize(), s) - r) / h,
                (res(&(v + e2 * h).normalize(), s) - r) / h,
            );
            let w = if cauchy { 1.0 / (1.0 + r * r) } else { 1.0 };
            hm += j * j.transpose() * (2.0 * w);
            g += j * (2.0 * w * r);
        }
        let Some(d) = hm.try_inverse().map(|m| -(m * g)) else {
            break;
        };
        v = (v + e1 * d.x + e2 * d.y).normalize();
    }
    let v = if v.y < 0.0 { -v } else { v };
    VerticalEstimate {
        direction: v,
        vp: k * v,
        ..e.clone()
    }
}
