//! `layoutctl eval`: scores a run's outputs against a dataset's ground truth
//! with the paper's metrics (see `layoutd_fusion::eval` for how each is
//! computed), and, for simulated data, the alignment against the true
//! extrinsic (`truth.json`).

use anyhow::{Context, Result};
use layoutd_dataset::parse_floorplan;
use layoutd_fusion::align::Hypothesis;
use layoutd_fusion::eval::{
    corner_rmse, f_score, region_plane_accuracy, register_plans, score_segmentation, truth_corners,
    truth_region, SegmentationScore,
};
use layoutd_fusion::geometry::Segment2;
use layoutd_fusion::plan_check::{check_plan, PlanCheck, PlanCheckParams};
use nalgebra::{Point2, Rotation3, Vector2, Vector3};
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

/// Scores of one run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EvalReport {
    /// Ground-truth segmentation frames compared.
    pub segmentation_frames: usize,
    /// Mean floor/wall pixel accuracy over them.
    pub segmentation_floor_wall: Option<f64>,
    /// Mean per-plane pixel accuracy over them (the paper's "segmentation"),
    /// wall ids matched one-to-one to the ground truth's gray levels.
    pub segmentation_planes: Option<f64>,
    /// The same with each connected region of a gray level as its own plane
    /// (the ground truth reuses levels for different walls in one image;
    /// `layoutd_fusion::eval::region_plane_accuracy`). Paper scenes only.
    pub segmentation_plane_regions: Option<f64>,
    /// RMSE of wall intersections after rigid registration (m).
    pub corner_rmse_m: Option<f64>,
    /// F-score of the floor area within the ground truth's bounding box.
    pub f_score: Option<f64>,
    /// F-score of the floor area over everything explored.
    pub f_score_unclipped: Option<f64>,
    /// Registration of the plan to the ground truth (x, y, theta).
    pub registration: Option<[f64; 3]>,
    /// Simulated data: rotation error of the camera in the LiDAR frame (deg).
    pub extrinsic_rotation_deg: Option<f64>,
    /// Simulated data: horizontal camera position error (m).
    pub extrinsic_position_m: Option<f64>,
    /// Simulated data: camera height error (m).
    pub extrinsic_height_m: Option<f64>,
    /// Simulated data: whether the handedness found matches.
    pub handedness_correct: Option<bool>,
    /// Frame our plan was compared in: `"world"` (the un-mirrored output, for
    /// simulated data, whose floorPlan.txt is physical) or `"lidar"` (the
    /// recording's LiDAR frame, for the paper's data, see [`evaluate`]).
    pub plan_frame: Option<String>,
    /// Simulated data: keyframes (0-based, from the start) whose best
    /// hypothesis was compared with that keyframe's true extrinsic.
    pub extrinsic_keyframes: usize,
    /// Simulated data: first keyframe (0-based) whose best hypothesis is
    /// within the extrinsic tolerances (0.3 deg, 2 cm, 1 cm height; docs/design.md §9.3).
    pub extrinsic_first_within_tolerance: Option<u64>,
    /// Simulated data: share of the compared keyframes within tolerance.
    pub extrinsic_within_tolerance_ratio: Option<f64>,
    /// Simulated data: (rotation deg, position m, height m) at keyframe 10.
    pub extrinsic_at_keyframe_10: Option<[f64; 3]>,
    /// The plan's self-check, for any dataset (docs/design.md §9.5).
    pub self_check: Option<PlanCheck>,
}

/// The extrinsic tolerances (docs/design.md §9.3): rotation (deg), position (m), height (m).
const TOLERANCE: [f64; 3] = [0.3, 0.02, 0.01];

/// Rotation (deg), horizontal position (m) and height (m) errors of a camera
/// pose in the (un-mirrored) LiDAR frame against a truth extrinsic
/// (`t_lidar_cam`, `camera_height_d` of truth.json). The truth is in the
/// physical LiDAR frame; ours is the LiDAR frame un-mirrored, which is the
/// physical frame for an upright and a mirrored LiDAR alike (the mirror is in
/// the measurement, not the mount). The truth's translation is relative to
/// the LiDAR centre (z above it), ours to the floor (z = d): only xy of the
/// translations and the heights are compared.
fn extrinsic_errors(ext: &Value, pose: &nalgebra::Isometry3<f64>) -> Option<[f64; 3]> {
    let m = ext.pointer("/t_lidar_cam/rotation")?.as_array()?;
    let mut r = nalgebra::Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = m.get(i)?.get(j)?.as_f64()?;
        }
    }
    let rt = Rotation3::from_matrix_unchecked(r);
    let a = ext.pointer("/t_lidar_cam/translation")?.as_array()?;
    let tt = Vector3::new(
        a.first()?.as_f64()?,
        a.get(1)?.as_f64()?,
        a.get(2)?.as_f64()?,
    );
    let dt = ext.get("camera_height_d")?.as_f64()?;
    let ro = pose.rotation.to_rotation_matrix();
    let to = pose.translation.vector;
    Some([
        (rt.inverse() * ro).angle().to_degrees(),
        (tt.xy() - to.xy()).norm(),
        (to.z - dt).abs(),
    ])
}

fn matrix3(v: Option<&Value>) -> Option<nalgebra::Matrix3<f64>> {
    let m = v?.as_array()?;
    let mut r = nalgebra::Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = m.get(i)?.get(j)?.as_f64()?;
        }
    }
    Some(r)
}

fn read_json(path: &Path) -> Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

fn pt(v: &Value) -> Option<Point2<f64>> {
    Some(Point2::new(v.get(0)?.as_f64()?, v.get(1)?.as_f64()?))
}

fn points(v: Option<&Value>) -> Vec<Point2<f64>> {
    v.and_then(|a| a.as_array())
        .map(|a| a.iter().filter_map(pt).collect())
        .unwrap_or_default()
}

/// Scores predicted labels against the simulator's ground-truth labels
/// (truth.json: 0 floor, wall id 1..=254, 255 unknown = ceiling, furniture,
/// nothing), not the paper's gray levels, which `score_segmentation` expects
/// (read as gray levels, the simulator's small wall ids snap to black, the
/// floor, and every wall pixel counts as wrong). Pixels unknown in the truth
/// are left out; a pixel we leave unknown counts as wrong. Planes: the
/// paper's measure, wall ids matched one-to-one greedily by overlap.
fn score_label_segmentation(pred: &[u8], gt: &[u8]) -> SegmentationScore {
    let mut overlap = std::collections::HashMap::<(u8, u8), usize>::new();
    let (mut n, mut fw) = (0usize, 0usize);
    for (&p, &g) in pred.iter().zip(gt) {
        if g == 255 {
            continue;
        }
        n += 1;
        if p != 255 && (p == 0) == (g == 0) {
            fw += 1;
        }
        *overlap.entry((p, g)).or_default() += 1;
    }
    if n == 0 {
        return SegmentationScore::default();
    }
    let mut plane = overlap.get(&(0, 0)).copied().unwrap_or(0);
    let mut pairs: Vec<(usize, u8, u8)> = overlap
        .iter()
        .filter(|((p, g), _)| *p != 0 && *p != 255 && *g != 0)
        .map(|(&(p, g), &c)| (c, p, g))
        .collect();
    pairs.sort_unstable_by(|a, b| b.cmp(a));
    let (mut used_p, mut used_g) = ([false; 256], [false; 256]);
    for (c, p, g) in pairs {
        if !used_p[p as usize] && !used_g[g as usize] {
            used_p[p as usize] = true;
            used_g[g as usize] = true;
            plane += c;
        }
    }
    SegmentationScore {
        floor_wall_accuracy: fw as f64 / n as f64,
        plane_accuracy: plane as f64 / n as f64,
        pixels: n,
    }
}

/// Per keyframe: the best hypothesis reported after each keyframe
/// (alignment.json `history[].best` = `[d, phi, [o_x, o_y], mirrored]`, with
/// the final `R_g`, which is constant up to vanishing-point noise) against
/// that keyframe's own true extrinsic (truth.json `keyframes[].extrinsic`: a
/// bump changes it mid-run). The tolerances must be met within
/// 10 keyframes of the start (docs/design.md §9.3), which the final
/// alignment alone cannot show.
fn per_keyframe_extrinsic(truth: &Value, align: &Value, report: &mut EvalReport) {
    let Some(r_g) = matrix3(align.pointer("/alignment/R_g")) else {
        return;
    };
    let mirrored_truth = truth
        .pointer("/lidar/mirrored")
        .and_then(|m| m.as_bool())
        .unwrap_or(false);
    let truth_kf: std::collections::HashMap<u64, &Value> = truth
        .get("keyframes")
        .and_then(|k| k.as_array())
        .map(|ks| {
            ks.iter()
                .filter_map(|k| Some((k.get("number")?.as_u64()?, k.get("extrinsic")?)))
                .collect()
        })
        .unwrap_or_default();
    let Some(hist) = align.get("history").and_then(|h| h.as_array()) else {
        return;
    };
    let (mut n, mut ok) = (0usize, 0usize);
    for h in hist {
        let parsed = (|| {
            let b = h.get("best")?.as_array()?;
            let o = b.get(2)?.as_array()?;
            let hyp = Hypothesis {
                d: b.first()?.as_f64()?,
                phi: b.get(1)?.as_f64()?,
                o: Vector2::new(o.first()?.as_f64()?, o.get(1)?.as_f64()?),
                mirrored: b.get(3)?.as_bool()?,
                r_g,
            };
            let ext = truth_kf.get(&h.get("scan")?.as_u64()?)?;
            let e = extrinsic_errors(ext, &hyp.camera_pose_in_lidar())?;
            Some((h.get("keyframe")?.as_u64()?, hyp.mirrored, e))
        })();
        let Some((kf, mirrored, e)) = parsed else {
            continue;
        };
        n += 1;
        let within = mirrored == mirrored_truth && e.iter().zip(TOLERANCE).all(|(x, t)| *x <= t);
        if within {
            ok += 1;
            report.extrinsic_first_within_tolerance.get_or_insert(kf);
        }
        if kf == 10 {
            report.extrinsic_at_keyframe_10 = Some(e);
        }
    }
    report.extrinsic_keyframes = n;
    if n > 0 {
        report.extrinsic_within_tolerance_ratio = Some(ok as f64 / n as f64);
    }
}

/// Evaluates `out` (a `layoutctl run` output folder) against `dataset`.
pub fn evaluate(dataset: &Path, out: &Path) -> Result<EvalReport> {
    let mut report = EvalReport::default();
    let plan = read_json(&out.join("floorplan.json"))?;
    let walls: Vec<Segment2> = plan
        .get("walls")
        .and_then(|w| w.as_array())
        .map(|ws| {
            ws.iter()
                .filter_map(|w| Some(Segment2::new(pt(w.get("a")?)?, pt(w.get("b")?)?)))
                .collect()
        })
        .unwrap_or_default();
    report.self_check = Some(check_plan(
        &walls,
        &read_path(&out.join("trajectory.csv"))?,
        &PlanCheckParams::default(),
    ));
    let mut corners = points(plan.get("corners"));
    let mut region = points(plan.get("region"));
    let mut walls = walls;

    // The frame of floorPlan.txt. The simulator's is physical (truth.json:
    // "never mirrored"), so our un-mirrored output is compared as it is. The
    // paper's floor plans are in the frame of their recordings' LiDAR maps
    // (the data README: they agree with the LiDAR maps built with the
    // recorded angle sense), whose handedness is the LiDAR's, not the
    // camera's world: our plan is mapped back into the LiDAR frame (y flipped
    // when the alignment found the LiDAR mirrored) before the rigid
    // registration. A wrong handedness would still show in the segmentation,
    // which is rendered through the camera.
    let simulated = dataset.join("truth.json").exists();
    let alignment = read_json(&out.join("alignment.json")).ok();
    let mirrored_ours = alignment
        .as_ref()
        .and_then(|a| a.pointer("/alignment/handedness"))
        .and_then(|h| h.as_str())
        == Some("mirrored");
    if !simulated && mirrored_ours {
        let flip = |p: &Point2<f64>| Point2::new(p.x, -p.y);
        walls = walls
            .iter()
            .map(|w| Segment2::new(flip(&w.a), flip(&w.b)))
            .collect();
        corners = corners.iter().map(flip).collect();
        // A reflection reverses the polygon's orientation: restore it.
        region = region.iter().rev().map(flip).collect();
    }

    let fp_path = dataset.join("floorPlan.txt");
    if let Ok(text) = std::fs::read_to_string(&fp_path) {
        let truth: Vec<Segment2> = parse_floorplan(&fp_path.display().to_string(), &text)?
            .into_iter()
            .map(Segment2::from)
            .collect();
        report.plan_frame = Some(if !simulated && mirrored_ours {
            "lidar".to_string()
        } else {
            "world".to_string()
        });
        if let Some(t) = register_plans(&walls, &truth) {
            report.registration = Some([t.x, t.y, t.theta]);
            report.corner_rmse_m = corner_rmse(&corners, &truth_corners(&truth), &t);
            let tr = truth_region(&truth);
            report.f_score = f_score(&region, &tr, &t, 0.02, true);
            report.f_score_unclipped = f_score(&region, &tr, &t, 0.02, false);
        }
    }

    // Segmentation: every segmentGT/gtN.png against segmentation/<stem N>.png.
    let gt_dir = dataset.join("segmentGT");
    if let Ok(entries) = std::fs::read_dir(&gt_dir) {
        let mut fw = Vec::new();
        let mut planes = Vec::new();
        let mut regions = Vec::new();
        let mut gts: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        gts.sort();
        for gt_path in gts {
            let Some(stem) = gt_path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
            else {
                continue;
            };
            let Some(n) = stem.strip_prefix("gt") else {
                continue;
            };
            let pred_path = out.join("segmentation").join(format!("undist{n}.png"));
            let pred_path = if pred_path.exists() {
                pred_path
            } else {
                out.join("segmentation").join(format!("{n}.png"))
            };
            let gt = image::open(&gt_path)
                .with_context(|| format!("reading {}", gt_path.display()))?
                .to_luma8();
            let pred = match image::open(&pred_path) {
                Ok(p) => p.to_luma8(),
                Err(_) => {
                    // A missing prediction scores as all wrong.
                    fw.push(0.0);
                    planes.push(0.0);
                    if !simulated {
                        regions.push(0.0);
                    }
                    continue;
                }
            };
            // Nearest sampling of the prediction at the ground truth's size.
            let (gw, gh) = gt.dimensions();
            let (pw, ph) = pred.dimensions();
            let mut resized = vec![255u8; (gw * gh) as usize];
            for y in 0..gh {
                let sy = (((y as f64 + 0.5) * ph as f64 / gh as f64) as u32).min(ph - 1);
                for x in 0..gw {
                    let sx = (((x as f64 + 0.5) * pw as f64 / gw as f64) as u32).min(pw - 1);
                    resized[(y * gw + x) as usize] = pred.get_pixel(sx, sy)[0];
                }
            }
            let s = if simulated {
                score_label_segmentation(&resized, gt.as_raw())
            } else {
                score_segmentation(&resized, gt.as_raw())
            };
            fw.push(s.floor_wall_accuracy);
            planes.push(s.plane_accuracy);
            if !simulated {
                regions.push(region_plane_accuracy(&resized, gt.as_raw(), gw as usize));
            }
        }
        if !fw.is_empty() {
            report.segmentation_frames = fw.len();
            report.segmentation_floor_wall = Some(fw.iter().sum::<f64>() / fw.len() as f64);
            report.segmentation_planes = Some(planes.iter().sum::<f64>() / planes.len() as f64);
            report.segmentation_plane_regions =
                (!regions.is_empty()).then(|| regions.iter().sum::<f64>() / regions.len() as f64);
        }
    }

    // Simulated data: compare the alignment with the true extrinsic.
    let truth_path = dataset.join("truth.json");
    if truth_path.exists() {
        let truth = read_json(&truth_path)?;
        let align = read_json(&out.join("alignment.json"))?;
        if let (Some(ext), Some(ours)) = (
            truth
                .get("epochs")
                .and_then(|e| e.as_array())
                .and_then(|e| e.last())
                .and_then(|e| e.get("extrinsic")),
            align.get("alignment").filter(|a| !a.is_null()),
        ) {
            let mirrored_truth = truth
                .pointer("/lidar/mirrored")
                .and_then(|m| m.as_bool())
                .unwrap_or(false);
            let mirrored_ours = ours.get("handedness").and_then(|h| h.as_str()) == Some("mirrored");
            report.handedness_correct = Some(mirrored_truth == mirrored_ours);
            let rot = |v: Option<&Value>| -> Option<Rotation3<f64>> {
                let m = v?.as_array()?;
                let mut r = nalgebra::Matrix3::zeros();
                for i in 0..3 {
                    for j in 0..3 {
                        r[(i, j)] = m.get(i)?.get(j)?.as_f64()?;
                    }
                }
                Some(Rotation3::from_matrix_unchecked(r))
            };
            let vec3 = |v: Option<&Value>| -> Option<Vector3<f64>> {
                let a = v?.as_array()?;
                Some(Vector3::new(
                    a.first()?.as_f64()?,
                    a.get(1)?.as_f64()?,
                    a.get(2)?.as_f64()?,
                ))
            };
            // The truth is in the physical LiDAR frame; ours is un-mirrored,
            // which is the physical frame for an upright and a mirrored LiDAR
            // alike (the mirror is in the measurement, not the mount).
            let rt = rot(ext.pointer("/t_lidar_cam/rotation"));
            let ro = rot(ours.pointer("/camera_pose_in_lidar/rotation"));
            if let (Some(rt), Some(ro)) = (rt, ro) {
                report.extrinsic_rotation_deg = Some((rt.inverse() * ro).angle().to_degrees());
            }
            let tt = vec3(ext.pointer("/t_lidar_cam/translation"));
            let to = vec3(ours.pointer("/camera_pose_in_lidar/position"));
            if let (Some(tt), Some(to)) = (tt, to) {
                report.extrinsic_position_m = Some((tt.xy() - to.xy()).norm());
            }
            if let (Some(d), Some(dt)) = (
                ours.get("d").and_then(|d| d.as_f64()),
                ext.get("camera_height_d").and_then(|d| d.as_f64()),
            ) {
                report.extrinsic_height_m = Some((d - dt).abs());
            }
        }
        per_keyframe_extrinsic(&truth, &align, &mut report);
    }
    Ok(report)
}

/// The positions of `trajectory.csv` (`scan,x,y,...`), in order; none when
/// the file is absent. A malformed line is an error naming it.
fn read_path(path: &Path) -> Result<Vec<Point2<f64>>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let mut f = line.split(',').skip(1);
        let mut num = |name: &str| -> Result<f64> {
            let v = f.next().unwrap_or("");
            v.trim().parse::<f64>().with_context(|| {
                format!("{}:{}: {name} `{v}` is not a number", path.display(), i + 1)
            })
        };
        let x = num("x")?;
        let y = num("y")?;
        out.push(Point2::new(x, y));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulator_labels_are_scored_as_labels() {
        // Truth: floor, wall 3, wall 7, unknown (ceiling). Ours names the
        // walls 1 and 2, gets one wall pixel wrong (floor) and leaves one
        // pixel unknown.
        let gt = [0, 0, 3, 3, 3, 7, 7, 255, 255, 0];
        let pred = [0, 0, 1, 1, 0, 2, 2, 1, 1, 255];
        let s = score_label_segmentation(&pred, &gt);
        assert_eq!(s.pixels, 8);
        assert!((s.floor_wall_accuracy - 6.0 / 8.0).abs() < 1e-12);
        assert!((s.plane_accuracy - 6.0 / 8.0).abs() < 1e-12);
        // The paper's gray-level scorer would read the small wall ids as floor.
        let paper = score_segmentation(&pred, &gt);
        assert!(paper.floor_wall_accuracy < s.floor_wall_accuracy);
        // Swapped wall ids score the same floor/wall but lose the planes.
        let swapped = [0, 0, 2, 2, 0, 2, 2, 1, 1, 255];
        let s2 = score_label_segmentation(&swapped, &gt);
        assert!((s2.floor_wall_accuracy - s.floor_wall_accuracy).abs() < 1e-12);
        assert!(s2.plane_accuracy < s.plane_accuracy);
    }
}
