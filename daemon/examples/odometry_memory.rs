//! Memory of the daemon's scan stage alone: the ingest thread's
//! [`ScanTracker`] (filter + LiDAR odometry) over a dataset's scans, lap
//! after lap (no images, no engine), printing the process' RSS after each
//! lap. Isolates what `make soak` sees growing: a flat line here means the
//! growth is in the engine thread, a steady slope is the odometry's.
//! With `--layout`, each keyframe also goes through the engine's map and
//! floor-plan step (`extract_lines`, `WallMap::insert`, `PlanBuilder`, as
//! `KeyframeEngine::update_layout` runs them) and the lap's mean time of that
//! step is printed: whether the per-keyframe cost grows with the run.
//!
//! `cargo run --release -p layoutd --example odometry_memory -- DATASET [LAPS] [--layout]`
//! (DATASET: e.g. `out/soak/dataset`, written by `make soak`).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use layoutd::daemon::convert::engine_params;
use layoutd_dataset::parse_scan;
use layoutd_dataset::Dataset;
use layoutd_fusion::engine::layout::PlanBuilder;
use layoutd_fusion::engine::ScanTracker;
use layoutd_fusion::lidar::lines::extract_lines;
use layoutd_fusion::lidar::wall_map::WallMap;

fn rss_kb() -> Result<u64> {
    let status = std::fs::read_to_string("/proc/self/status").context("/proc/self/status")?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .context("no VmRSS in /proc/self/status")
}

fn main() -> Result<()> {
    let all: Vec<String> = std::env::args().skip(1).collect();
    let layout = all.iter().any(|a| a == "--layout");
    let mut args = all.iter().filter(|a| !a.starts_with("--"));
    let Some(dir) = args.next().map(PathBuf::from) else {
        bail!("usage: odometry_memory DATASET [LAPS] [--layout]");
    };
    let laps: usize = args.next().map_or(Ok(10), |s| s.parse()).context("LAPS")?;
    let ds = Dataset::open(&dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    let scans = ds
        .keyframes
        .iter()
        .map(|k| {
            let text = std::fs::read_to_string(&k.scan)
                .with_context(|| format!("reading {}", k.scan.display()))?;
            parse_scan(&k.scan.display().to_string(), &text)
                .map_err(|e| anyhow::anyhow!("{}: {e:?}", k.scan.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    // The soak's keyframe thresholds: every replayed scan a keyframe.
    let mut config = layoutd_config::Config::default();
    config.daemon.keyframe.distance_m = 0.05;
    config.daemon.keyframe.rotation_rad = 0.01;
    let params = engine_params(&config, None);
    let mut tracker = ScanTracker::new(&params);
    let mut walls = WallMap::new(params.wall_map.clone());
    let mut plans = PlanBuilder::new(params.plan.clone());
    let (mut keyframes, mut failures) = (0u64, 0u64);
    let start = rss_kb()?;
    println!("lap, scans, keyframes, failures, rss_kb, kb_per_keyframe_since_start, layout_ms_mean, walls");
    for lap in 1..=laps {
        let (mut layout_s, mut layout_n) = (0.0, 0u32);
        for returns in &scans {
            let t = match tracker.track(returns) {
                Ok(t) => t,
                Err(_) => {
                    failures += 1;
                    continue;
                }
            };
            if !t.is_keyframe() {
                continue;
            }
            keyframes += 1;
            if layout {
                let t0 = std::time::Instant::now();
                let lines = extract_lines(&t.points, &params.lidar_lines);
                walls.insert(&t.update.pose, &lines, keyframes as usize);
                plans.add_scan(&t.update.pose, &t.points);
                let plan = plans.plan(&walls, false);
                std::hint::black_box(plan);
                layout_s += t0.elapsed().as_secs_f64();
                layout_n += 1;
            }
        }
        let rss = rss_kb()?;
        println!(
            "{lap}, {}, {keyframes}, {failures}, {rss}, {:.1}, {:.2}, {}",
            lap * scans.len(),
            (rss as f64 - start as f64) / keyframes.max(1) as f64,
            layout_s * 1e3 / f64::from(layout_n.max(1)),
            walls.walls().len()
        );
    }
    Ok(())
}
