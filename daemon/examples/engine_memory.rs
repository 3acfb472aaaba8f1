//! Heap of the daemon's whole keyframe pipeline over a dataset replayed lap
//! after lap, as `make soak` drives it: [`ScanTracker`] on every scan, and on
//! every keyframe [`KeyframeEngine::process_pose`] then
//! [`KeyframeEngine::update_layout`] (vision, alignment, fused poses, wall
//! map, floor plan), with the soak's thresholds (every scan a keyframe).
//! A counting global allocator gives the bytes in use exactly (no allocator
//! caches, no page granularity as in RSS); every `EVERY` keyframes it prints
//! them and the growth per 1000 keyframes since the warm-up. The images are
//! decoded once and shrunk by an integer factor (`--shrink`, default 4), with
//! the intrinsics scaled as the daemon scales them: the state of interest is
//! the map, the plan and the alignment, not the frames.
//!
//! `cargo run --release -p layoutd --example engine_memory -- DATASET [KEYFRAMES]
//! [--shrink N] [--every N] [--warmup N]` (DATASET: e.g. `out/soak/dataset`,
//! written by `make soak`; KEYFRAMES default 3000, EVERY 250, WARMUP 600 = the
//! soak's two minutes at 5 keyframes/s).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{bail, Context, Result};
use layoutd::daemon::convert::engine_params;
use layoutd_dataset::{load_keyframe, Dataset};
use layoutd_fusion::engine::{KeyframeData, KeyframeEngine, ScanTracker};
use layoutd_fusion::vision::GrayView;

/// The system allocator, counting the bytes in use.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to `System` with the caller's layout; the
// counters are only statistics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded as is.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as is.
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwarded as is.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
            let now = LIVE.fetch_add(new_size, Ordering::Relaxed) + new_size;
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Box-filter shrink of an 8-bit image by an integer factor.
fn shrink(img: &image::GrayImage, f: u32) -> image::GrayImage {
    if f <= 1 {
        return img.clone();
    }
    let (w, h) = (img.width() / f, img.height() / f);
    image::GrayImage::from_fn(w, h, |x, y| {
        let mut s = 0u32;
        for dy in 0..f {
            for dx in 0..f {
                s += u32::from(img.get_pixel(x * f + dx, y * f + dy)[0]);
            }
        }
        image::Luma([(s / (f * f)) as u8])
    })
}

fn flag(args: &[String], name: &str, default: usize) -> Result<usize> {
    match args.iter().position(|a| a == name) {
        Some(i) => args
            .get(i + 1)
            .with_context(|| format!("{name} needs a value"))?
            .parse()
            .with_context(|| name.to_string()),
        None => Ok(default),
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let shrink_by = flag(&args, "--shrink", 4)? as u32;
    let every = flag(&args, "--every", 250)?.max(1) as u64;
    let warmup = flag(&args, "--warmup", 600)? as u64;
    let mut positional = Vec::new();
    let mut i = 0;
    while i < args.len() {
        if args[i].starts_with("--") {
            i += 2;
        } else {
            positional.push(args[i].clone());
            i += 1;
        }
    }
    let Some(dir) = positional.first().map(PathBuf::from) else {
        bail!("usage: engine_memory DATASET [KEYFRAMES] [--shrink N] [--every N] [--warmup N]");
    };
    let total: u64 = positional
        .get(1)
        .map_or(Ok(3000), |s| s.parse())
        .context("KEYFRAMES")?;
    let ds = Dataset::open(&dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    let frames = ds
        .keyframes
        .iter()
        .map(|k| {
            let kf = load_keyframe(k).map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok((kf.returns, shrink(&kf.image, shrink_by)))
        })
        .collect::<Result<Vec<_>>>()?;
    let Some((_, first)) = frames.first() else {
        bail!("{}: no keyframes", dir.display());
    };
    let size = (first.width(), first.height());
    // The soak's configuration: every replayed scan a keyframe.
    let mut config = layoutd_config::Config::default();
    config.daemon.keyframe.distance_m = 0.05;
    config.daemon.keyframe.rotation_rad = 0.01;
    let params = engine_params(&config, Some(size));
    let mut tracker = ScanTracker::new(&params);
    let mut engine = KeyframeEngine::new(params);
    let (mut keyframes, mut errors, mut scans) = (0u64, 0u64, 0u64);
    let mut base: Option<(u64, usize)> = None;
    // The layout step's time over the current block of keyframes.
    let (mut layout_s, mut layout_n) = (0.0f64, 0u32);
    let t0 = std::time::Instant::now();
    println!(
        "# {} scans per lap, frames {}x{}; heap bytes in use",
        frames.len(),
        size.0,
        size.1
    );
    println!(
        "keyframes, laps, heap_kb, peak_kb, walls, map_walls, max_wall_id, region_vertices, state, layout_ms_mean, bytes_per_keyframe_since_warmup, kb_per_1000_keyframes"
    );
    'run: loop {
        for (returns, image) in &frames {
            scans += 1;
            let Ok(t) = tracker.track(returns) else {
                errors += 1;
                continue;
            };
            if !t.is_keyframe() {
                continue;
            }
            let view = GrayView::new(
                image.as_raw(),
                image.width() as usize,
                image.height() as usize,
                image.width() as usize,
            )
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            let data = KeyframeData {
                id: keyframes,
                stamp_ns: keyframes * 100_000_000,
                pose: t.update.pose,
                pose_information: t.update.pose_information,
                points: &t.points,
                image: view,
            };
            let layout = match engine.process_pose(&data) {
                Ok(_) => {
                    let t = std::time::Instant::now();
                    let l = engine.update_layout(&data);
                    layout_s += t.elapsed().as_secs_f64();
                    layout_n += 1;
                    Some(l)
                }
                Err(_) => {
                    errors += 1;
                    None
                }
            };
            keyframes += 1;
            if keyframes == warmup {
                base = Some((keyframes, LIVE.load(Ordering::Relaxed)));
            }
            if keyframes.is_multiple_of(every) || keyframes == total {
                let live = LIVE.load(Ordering::Relaxed);
                let (per_kf, per_1000) = match base {
                    Some((k0, b0)) if keyframes > k0 => {
                        let d = live as f64 - b0 as f64;
                        let per = d / (keyframes - k0) as f64;
                        (format!("{per:.0}"), format!("{:.1}", per * 1000.0 / 1024.0))
                    }
                    _ => ("-".into(), "-".into()),
                };
                let (walls, region) = layout
                    .as_ref()
                    .map_or((0, 0), |l| (l.plan.walls.len(), l.plan.region.len()));
                let map = engine.state().walls;
                let max_id = map.iter().map(|w| w.0).max().unwrap_or(0);
                println!(
                    "{keyframes}, {:.1}, {}, {}, {walls}, {}, {max_id}, {region}, {:?}, {:.2}, {per_kf}, {per_1000}",
                    scans as f64 / frames.len() as f64,
                    live / 1024,
                    PEAK.load(Ordering::Relaxed) / 1024,
                    map.len(),
                    engine.status().state,
                    layout_s * 1e3 / f64::from(layout_n.max(1)),
                );
                (layout_s, layout_n) = (0.0, 0);
            }
            if keyframes >= total {
                break 'run;
            }
        }
    }
    println!(
        "# {keyframes} keyframes, {errors} errors, {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
