//! Probes of relocalisation on a simulated world (docs/design.md §10.4):
//! the map a run builds, scans cast from any pose, and random poses inside
//! the room. Shared by `sim/tests/relocalise.rs` (the relocaliser alone) and
//! `daemon/tests/carried.rs` (the daemon's map keeper, a robot carried).

use crate::lidar::exact_range;
use crate::Simulator;
use layoutd_dataset::{parse_scan, Return};
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::geometry::{Se2, Segment2};
use layoutd_fusion::lidar::lines::extract_lines;
use layoutd_fusion::lidar::wall_map::WallMap;
use layoutd_fusion::map::raster::inside;
use layoutd_fusion::pipeline::{ScanStage, Selection};
use nalgebra::Point2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The map of a scenario's run: walls in the map frame (the first
/// keyframe's LiDAR frame), as the daemon's engine builds them.
pub fn mapped(sim: &Simulator) -> Vec<Segment2> {
    let params = EngineParams::new(sim.intrinsics());
    let mut scans = ScanStage::new(&params, Selection::EveryScan);
    let mut walls = WallMap::new(params.wall_map.clone());
    for (i, kf) in sim.keyframes().iter().enumerate() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = parse_scan("sim", &text).expect("scan text");
        let Ok(Some(k)) = scans.track(&returns, kf.scan_start_ns) else {
            continue;
        };
        let lines = extract_lines(&k.points, &params.lidar_lines);
        walls.insert(&k.pose, &lines, i);
    }
    walls.walls().iter().map(|w| w.segment).collect()
}

/// A revolution of 1600 samples from `pose` (world frame) with the
/// scenario's range noise (3 mm + 0.4 %) and 1 % dropouts.
pub fn scan_from(sim: &Simulator, pose: &Se2, rng: &mut ChaCha8Rng) -> Vec<Return> {
    let spec = &sim.scenario().spec.lidar;
    (0..spec.samples_per_rev)
        .filter_map(|i| {
            let a = i as f64 * std::f64::consts::TAU / spec.samples_per_rev as f64;
            let r = exact_range(sim.world(), pose, a)?;
            let n: f64 = {
                // Box-Muller.
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            };
            let r = r + (spec.range_sigma_m + spec.range_sigma_rel * r) * n;
            (rng.random::<f64>() >= spec.dropout_prob && r < spec.max_range_m).then_some(Return {
                angle: a,
                range: r,
                quality: 188,
            })
        })
        .collect()
}

/// Random poses inside the region, at least `clearance` from every wall.
pub fn start_poses(sim: &Simulator, n: usize, seed: u64, clearance: f64) -> Vec<Se2> {
    let region = &sim.world().region;
    let segs: Vec<Segment2> = sim.world().lidar_segments.iter().map(|s| s.0).collect();
    let (lo, hi) = region.iter().fold(
        (
            Point2::new(f64::INFINITY, f64::INFINITY),
            Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        ),
        |(lo, hi), p| {
            (
                Point2::new(lo.x.min(p.x), lo.y.min(p.y)),
                Point2::new(hi.x.max(p.x), hi.y.max(p.y)),
            )
        },
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    while out.len() < n {
        let p = Point2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
        if inside(region, p) && segs.iter().all(|s| s.distance_to(p) >= clearance) {
            let th = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            out.push(Se2::new(p.x, p.y, th));
        }
    }
    out
}
