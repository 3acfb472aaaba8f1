//! Writers of the offline output contract (docs/design.md §9.1): floorplan.json,
//! trajectory.csv, alignment.json, segmentation/<stem>.png, overlays/,
//! floorplan.svg. Graders read exactly these files: keep them stable.

use super::history::HistoryEntry;
use anyhow::{Context, Result};
use layoutd_fusion::align::{AlignmentStatus, Hypothesis};
use layoutd_fusion::engine::FloorPlan;
use layoutd_fusion::geometry::Se2;
use nalgebra::UnitQuaternion;
use serde_json::json;
use std::fmt::Write as _;
use std::path::Path;

/// The offline runner's progress on stderr: a bar with the rate and the time
/// left, drawn only when stderr is a terminal (indicatif hides it otherwise,
/// so a log file gets no `\r` frames).
pub struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    /// A bar over `total` items labelled `what`, or nothing when `enabled`
    /// is false.
    pub fn new(enabled: bool, total: usize, what: &'static str) -> Self {
        Progress(enabled.then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            let style = indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} {per_sec} eta {eta}",
            )
            .map(|s| s.progress_chars("#> "))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style);
            bar.set_message(what);
            bar
        }))
    }

    /// One more item done.
    pub fn inc(&self) {
        if let Some(b) = &self.0 {
            b.inc(1);
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// `floorplan.json`: `{"units":"m","walls":[{"id","a","b"}],"corners":[[x,y]],"region":[[x,y]]}`.
pub fn write_floorplan(out: &Path, plan: &FloorPlan) -> Result<()> {
    let walls: Vec<_> = plan
        .walls
        .iter()
        .map(|w| {
            json!({"id": w.id, "a": [w.segment.a.x, w.segment.a.y], "b": [w.segment.b.x, w.segment.b.y], "support": w.support})
        })
        .collect();
    let v = json!({
        "units": "m",
        "walls": walls,
        "corners": plan.corners.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>(),
        "region": plan.region.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>(),
    });
    write(
        &out.join("floorplan.json"),
        serde_json::to_string_pretty(&v)?.as_bytes(),
    )
}

/// `trajectory.csv`: `scan,x,y,theta,state,epoch` per scan: the pose, then
/// the online alignment state and epoch after that keyframe (from
/// `history`; empty when the scan has no entry), so a re-alignment shows per
/// keyframe. The first four columns are the design's contract.
pub fn write_trajectory(out: &Path, poses: &[(u64, Se2)], history: &[HistoryEntry]) -> Result<()> {
    let mut s = String::from("scan,x,y,theta,state,epoch\n");
    for (n, p) in poses {
        let _ = write!(s, "{n},{:.6},{:.6},{:.6},", p.x, p.y, p.theta);
        match history.iter().find(|h| h.scan == *n) {
            Some(h) => {
                let _ = writeln!(s, "{},{}", h.state, h.epoch);
            }
            None => s.push_str(",\n"),
        }
    }
    write(&out.join("trajectory.csv"), s.as_bytes())
}

/// One re-alignment in the history: a new epoch won.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Realignment {
    /// The epoch that won.
    pub epoch: u64,
    /// The epoch it replaced (0: none had been established).
    pub previous_epoch: u64,
    /// Scan of the first keyframe after the previous epoch's last Tracking
    /// keyframe (its support had gone); `None` for the first alignment.
    pub support_lost_at_scan: Option<u64>,
    /// Scan of the keyframe at which the new epoch was first Tracking.
    pub won_at_scan: u64,
    /// Keyframes from the loss of support to the win, both counted (1: the
    /// new epoch won at the keyframe the old one failed).
    pub latency_keyframes: Option<usize>,
}

/// The epoch changes of a history: for each epoch, where it was first
/// Tracking and where the alignment before it had stopped being Tracking.
pub fn realignments(history: &[HistoryEntry]) -> Vec<Realignment> {
    let tracking = |h: &HistoryEntry| h.state == "Tracking";
    let mut out: Vec<Realignment> = Vec::new();
    let mut current = 0;
    // Index of the last keyframe Tracking with the current epoch.
    let mut last_tracking: Option<usize> = None;
    for (i, h) in history.iter().enumerate() {
        if tracking(h) && h.epoch != current {
            let lost = last_tracking.map(|j| j + 1).filter(|&j| j <= i);
            out.push(Realignment {
                epoch: h.epoch,
                previous_epoch: current,
                support_lost_at_scan: lost.map(|j| history[j].scan),
                won_at_scan: h.scan,
                latency_keyframes: lost.map(|j| i - j + 1),
            });
            current = h.epoch;
        }
        if tracking(h) && h.epoch == current {
            last_tracking = Some(i);
        }
    }
    out
}

/// `alignment.json`: d, phi, o, R_g, the camera pose in the LiDAR frame,
/// hypotheses, iterations, inlier ratio, the epoch changes
/// ([`realignments`]) and the per-keyframe history.
pub fn write_alignment(
    out: &Path,
    best: Option<&Hypothesis>,
    status: &AlignmentStatus,
    history: &[HistoryEntry],
) -> Result<()> {
    let best_json = best.map(|h| {
        let pose = h.camera_pose_in_lidar();
        let q: UnitQuaternion<f64> = pose.rotation;
        let r = q.to_rotation_matrix();
        let rm = r.matrix();
        json!({
            "d": h.d,
            "phi": h.phi,
            "o": [h.o.x, h.o.y],
            "handedness": if h.mirrored { "mirrored" } else { "upright" },
            "R_g": (0..3).map(|i| (0..3).map(|j| h.r_g[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "camera_pose_in_lidar": {
                "position": [pose.translation.x, pose.translation.y, pose.translation.z],
                "quaternion_xyzw": [q.i, q.j, q.k, q.w],
                "rotation": (0..3).map(|i| (0..3).map(|j| rm[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
                "frame": "world = LiDAR map frame un-mirrored, z up, floor at z = 0; camera axes OpenCV",
            },
        })
    });
    let total_iterations: usize = history.iter().map(|h| h.iterations).sum();
    let v = json!({
        "alignment": best_json,
        "state": format!("{:?}", status.state),
        "epoch": status.epoch,
        "hypotheses": status.hypotheses,
        "confidence": status.confidence,
        "support": status.support,
        "inlier_ratio": status.inlier_ratio,
        "iterations": total_iterations,
        "realignments": realignments(history),
        "history": history,
    });
    write(
        &out.join("alignment.json"),
        serde_json::to_string_pretty(&v)?.as_bytes(),
    )
}

/// `segmentation/<stem>.png`: 8-bit labels at the image's size.
pub fn write_labels(out: &Path, stem: &str, labels: &[u8], w: u32, h: u32) -> Result<()> {
    let img = image::GrayImage::from_raw(w, h, labels.to_vec())
        .context("label buffer does not match the image size")?;
    let path = out.join("segmentation").join(format!("{stem}.png"));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    img.save(&path)
        .with_context(|| format!("writing {}", path.display()))
}

fn label_colour(l: u8) -> [u8; 3] {
    match l {
        0 => [40, 200, 60],
        255 => [0, 0, 0],
        id => {
            // A stable, well-spread colour per wall id.
            let hsh = (id as u32).wrapping_mul(2_654_435_761);
            [
                (hsh >> 8) as u8 | 64,
                (hsh >> 16) as u8 | 32,
                (hsh >> 24) as u8 | 96,
            ]
        }
    }
}

/// `overlays/<stem>.jpg`: the image at half size with the labels blended in
/// and the floor/wall boundaries drawn.
pub fn write_overlay(
    out: &Path,
    stem: &str,
    gray: &[u8],
    labels: &[u8],
    w: u32,
    h: u32,
) -> Result<()> {
    let (ow, oh) = (w / 2, h / 2);
    let mut img = image::RgbImage::new(ow, oh);
    for y in 0..oh {
        for x in 0..ow {
            let k = (2 * y * w + 2 * x) as usize;
            let g = gray.get(k).copied().unwrap_or(0) as f32;
            let l = labels.get(k).copied().unwrap_or(255);
            let c = label_colour(l);
            let edge = x + 1 < ow
                && y + 1 < oh
                && (labels.get(k + 2).copied() != Some(l)
                    || labels.get(k + 2 * w as usize).copied() != Some(l));
            let px = if edge {
                [255, 0, 255]
            } else if l == 255 {
                [g as u8; 3]
            } else {
                [
                    (0.6 * g + 0.4 * c[0] as f32) as u8,
                    (0.6 * g + 0.4 * c[1] as f32) as u8,
                    (0.6 * g + 0.4 * c[2] as f32) as u8,
                ]
            };
            img.put_pixel(x, y, image::Rgb(px));
        }
    }
    let path = out.join("overlays").join(format!("{stem}.jpg"));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    img.save(&path)
        .with_context(|| format!("writing {}", path.display()))
}

/// `floorplan.svg`: walls, corners, the floor region and the trajectory.
pub fn write_floorplan_svg(out: &Path, plan: &FloorPlan, poses: &[(u64, Se2)]) -> Result<()> {
    let mut xs: Vec<f64> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    for w in &plan.walls {
        xs.extend([w.segment.a.x, w.segment.b.x]);
        ys.extend([w.segment.a.y, w.segment.b.y]);
    }
    for p in &plan.region {
        xs.push(p.x);
        ys.push(p.y);
    }
    for (_, p) in poses {
        xs.push(p.x);
        ys.push(p.y);
    }
    let fold = |v: &[f64], f: fn(f64, f64) -> f64, init: f64| v.iter().copied().fold(init, f);
    let (x0, x1) = (
        fold(&xs, f64::min, f64::INFINITY) - 0.5,
        fold(&xs, f64::max, f64::NEG_INFINITY) + 0.5,
    );
    let (y0, y1) = (
        fold(&ys, f64::min, f64::INFINITY) - 0.5,
        fold(&ys, f64::max, f64::NEG_INFINITY) + 0.5,
    );
    let (x0, x1, y0, y1) = if x0.is_finite() {
        (x0, x1, y0, y1)
    } else {
        (-1.0, 1.0, -1.0, 1.0)
    };
    let scale = 100.0; // px per metre
    let (wpx, hpx) = ((x1 - x0) * scale, (y1 - y0) * scale);
    // SVG y grows downwards: flip so the map's y (left) is up.
    let tx = |x: f64| (x - x0) * scale;
    let ty = |y: f64| (y1 - y) * scale;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{wpx:.0}" height="{hpx:.0}" viewBox="0 0 {wpx:.1} {hpx:.1}">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    if plan.region.len() >= 3 {
        let pts: Vec<String> = plan
            .region
            .iter()
            .map(|p| format!("{:.1},{:.1}", tx(p.x), ty(p.y)))
            .collect();
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="#dcefdc" stroke="none"/>"##,
            pts.join(" ")
        );
    }
    for w in &plan.walls {
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="black" stroke-width="4"><title>wall {}</title></line>"#,
            tx(w.segment.a.x),
            ty(w.segment.a.y),
            tx(w.segment.b.x),
            ty(w.segment.b.y),
            w.id
        );
    }
    for c in &plan.corners {
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{:.1}" r="6" fill="red"/>"#,
            tx(c.x),
            ty(c.y)
        );
    }
    if poses.len() > 1 {
        let pts: Vec<String> = poses
            .iter()
            .map(|(_, p)| format!("{:.1},{:.1}", tx(p.x), ty(p.y)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline points="{}" fill="none" stroke="blue" stroke-width="2"/>"#,
            pts.join(" ")
        );
    }
    s.push_str("</svg>\n");
    write(&out.join("floorplan.svg"), s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(scan: u64, state: &str, epoch: u64) -> HistoryEntry {
        HistoryEntry {
            scan,
            keyframe: scan - 1,
            state: state.into(),
            epoch,
            hypotheses: 1,
            iterations: 0,
            inlier_ratio: 1.0,
            support: 2.0,
            confidence: 0.5,
            best: None,
            tracks: 500,
            verdict: None,
        }
    }

    /// The shape of the `bump` run: aligned at scan 4, a flicker before the
    /// bump (same epoch: not a re-alignment), support lost at scan 50, the
    /// new epoch Tracking at scan 53.
    #[test]
    fn realignments_give_the_latency_of_each_epoch_change() {
        let mut h = vec![
            entry(1, "Searching", 0),
            entry(2, "Searching", 0),
            entry(3, "Searching", 0),
        ];
        h.extend((4..=46).map(|n| entry(n, "Tracking", 1)));
        h.push(entry(47, "Realigning", 1));
        h.extend((48..=49).map(|n| entry(n, "Tracking", 1)));
        h.extend((50..=52).map(|n| entry(n, "Realigning", 1)));
        h.extend((53..=62).map(|n| entry(n, "Tracking", 2)));
        let r = realignments(&h);
        assert_eq!(
            r,
            vec![
                Realignment {
                    epoch: 1,
                    previous_epoch: 0,
                    support_lost_at_scan: None,
                    won_at_scan: 4,
                    latency_keyframes: None,
                },
                Realignment {
                    epoch: 2,
                    previous_epoch: 1,
                    support_lost_at_scan: Some(50),
                    won_at_scan: 53,
                    latency_keyframes: Some(4),
                },
            ]
        );
    }

    #[test]
    fn trajectory_has_state_and_epoch_per_scan() {
        let dir = std::env::temp_dir().join(format!("layoutd-traj-{}", std::process::id()));
        let poses = vec![(1, Se2::new(0.0, 0.0, 0.0)), (2, Se2::new(0.1, 0.0, 0.01))];
        write_trajectory(
            &dir,
            &poses,
            &[entry(1, "Searching", 0), entry(2, "Tracking", 1)],
        )
        .expect("written");
        let text = std::fs::read_to_string(dir.join("trajectory.csv")).expect("read");
        let _ = std::fs::remove_dir_all(&dir);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "scan,x,y,theta,state,epoch");
        assert_eq!(lines[1], "1,0.000000,0.000000,0.000000,Searching,0");
        assert_eq!(lines[2], "2,0.100000,0.000000,0.010000,Tracking,1");
    }
}
