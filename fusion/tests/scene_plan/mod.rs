//! The LiDAR-only floor plan of a recorded scene, scan by scan through the
//! engine's own scan tracker, wall map and plan builder, every scan a
//! keyframe. Shared by the plan tests, the render bench and the
//! `render_diff` example (`#[path]` from the latter two).

#![allow(dead_code)] // each user takes what it needs

use layoutd_dataset::parse_scan;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::engine::layout::{FloorPlan, PlanBuilder};
use layoutd_fusion::engine::{EngineParams, ScanTracker};
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::lidar::lines::{extract_lines, LineSegment};
use layoutd_fusion::lidar::wall_map::WallMap;
use nalgebra::Point2;
use std::path::Path;

/// A scene's plan with what it was built from.
pub struct ScenePlan {
    pub plan: FloorPlan,
    pub walls: WallMap,
    /// Per scan, its LiDAR pose and filtered points (LiDAR frame).
    pub scans: Vec<(Se2, Vec<Point2<f64>>)>,
    /// Per line inserted into the wall map: scan index, the id it got and
    /// the line in the map frame.
    pub inserted: Vec<(usize, u32, LineSegment)>,
}

/// Builds the plan of the scene in `root` (`lidar/1.txt`, `2.txt`, ...),
/// `name` labelling parse errors. Errors name the scan that failed.
pub fn scene_plan(root: &Path, name: &str) -> Result<ScenePlan, String> {
    let mut params = EngineParams::new(Intrinsics::paper_dataset());
    params.odometry.keyframe_distance = 0.0;
    params.odometry.keyframe_angle = 0.0;
    let mut tracker = ScanTracker::new(&params);
    let mut walls = WallMap::new(params.wall_map.clone());
    let mut builder = PlanBuilder::new(params.plan.clone());
    let mut scans = Vec::new();
    let mut inserted = Vec::new();
    loop {
        let n = scans.len();
        let path = root.join("lidar").join(format!("{}.txt", n + 1));
        let Ok(text) = std::fs::read_to_string(&path) else {
            break;
        };
        let returns = parse_scan(name, &text).map_err(|e| format!("{}: {e}", path.display()))?;
        let tracked = tracker
            .track(&returns)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let pose = tracked.update.pose;
        let lines = extract_lines(&tracked.points, &params.lidar_lines);
        let ids = walls.insert(&pose, &lines, n);
        for (l, id) in lines.iter().zip(ids) {
            inserted.push((n, id, l.transformed(&pose)));
        }
        builder.add_scan(&pose, &tracked.points);
        scans.push((pose, tracked.points));
    }
    if scans.is_empty() {
        return Err(format!("{}: no scans under lidar/", root.display()));
    }
    Ok(ScenePlan {
        plan: builder.plan(&walls, false),
        walls,
        scans,
        inserted,
    })
}
