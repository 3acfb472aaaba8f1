//! `layoutctl eval`: scores a run's outputs against a dataset's ground truth
//! with the paper's metrics (see `layoutd_fusion::eval` for how each is
//! computed), and, for simulated data, the alignment against the true
//! extrinsic (`truth.json`).

use anyhow::{bail, Context, Result};
use layoutd_fusion::dataset::parse_floorplan;
use layoutd_fusion::eval::{
    corner_rmse, f_score, register_plans, score_segmentation, truth_corners, truth_region,
};
use layoutd_fusion::geometry::Segment2;
use nalgebra::{Point2, Rotation3, Vector3};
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
    /// Mean per-plane pixel accuracy over them (the paper's "segmentation").
    pub segmentation_planes: Option<f64>,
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
    let corners = points(plan.get("corners"));
    let region = points(plan.get("region"));

    let fp_path = dataset.join("floorPlan.txt");
    if let Ok(text) = std::fs::read_to_string(&fp_path) {
        let truth = parse_floorplan(&fp_path.display().to_string(), &text)?;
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
            let s = score_segmentation(&resized, gt.as_raw());
            fw.push(s.floor_wall_accuracy);
            planes.push(s.plane_accuracy);
        }
        if !fw.is_empty() {
            report.segmentation_frames = fw.len();
            report.segmentation_floor_wall = Some(fw.iter().sum::<f64>() / fw.len() as f64);
            report.segmentation_planes = Some(planes.iter().sum::<f64>() / planes.len() as f64);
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
    }
    if report.registration.is_none()
        && report.segmentation_frames == 0
        && report.extrinsic_rotation_deg.is_none()
    {
        bail!(
            "{} has no ground truth to score against (floorPlan.txt, segmentGT/, truth.json)",
            dataset.display()
        );
    }
    Ok(report)
}
