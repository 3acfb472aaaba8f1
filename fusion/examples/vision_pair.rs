//! Times the vision front end on one dataset keyframe pair, stage by stage,
//! and prints what it found (so that a speed change that alters the results
//! is visible). Meant for profiling (`perf record -g`) and for quick
//! comparisons under load; the criterion bench `vision` is the reference.
//!
//! Run: `taskset -c 1 cargo run --release -p layoutd-fusion --example vision_pair [ITERATIONS]`
//!
//! Per stage it reports the minimum and the median over the iterations of the
//! wall time, and the mean of the thread's CPU time (Linux
//! `/proc/thread-self/schedstat`, which time slices taken by other processes
//! do not inflate): on a shared machine the wall minimum and the CPU mean
//! are the better estimates of the cost itself.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::vision::corners::{self, CornerParams};
use layoutd_fusion::vision::klt::{self, KltParams};
use layoutd_fusion::vision::lines::{self, LineParams};
use layoutd_fusion::vision::pyramid::Pyramid;
use layoutd_fusion::vision::{FrontEnd, FrontEndParams, GrayImage};

fn load(n: usize) -> Option<GrayImage> {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset/noncluttered-scene/images"
    ))
    .join(format!("undist{n}.jpg"));
    let img = image::open(&p).ok()?.to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    GrayImage::from_vec(img.into_raw(), w, h).ok()
}

/// CPU time of this thread so far, if the kernel reports it.
fn cpu_time() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = s.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

#[derive(Default)]
struct Times {
    wall: Vec<Duration>,
    cpu: Vec<Duration>,
}

fn stats(name: &str, t: &mut Times) {
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    t.wall.sort();
    t.cpu.sort();
    let n = t.wall.len();
    print!(
        "{name:>22}: wall min {:7.3} ms  median {:7.3} ms",
        ms(t.wall[0]),
        ms(t.wall[n / 2])
    );
    if !t.cpu.is_empty() {
        // The kernel updates the figure at scheduler ticks: single readings
        // are coarse, their mean is not biased.
        let mean = t.cpu.iter().sum::<Duration>() / t.cpu.len() as u32;
        print!(" | cpu mean {:7.3} ms", ms(mean));
    }
    println!();
}

fn time<T>(acc: &mut Times, f: impl FnOnce() -> T) -> T {
    let c = cpu_time();
    let t = Instant::now();
    let r = f();
    acc.wall.push(t.elapsed());
    if let (Some(c0), Some(c1)) = (c, cpu_time()) {
        acc.cpu.push(c1.saturating_sub(c0));
    }
    r
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iters: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(30);
    let (Some(a), Some(b)) = (load(60), load(61)) else {
        println!("skipped: dataset images not found");
        return Ok(());
    };
    let intr = Intrinsics::paper_dataset();
    let params = FrontEndParams::default();
    let kp = KltParams::default();
    let cp = CornerParams::default();
    let lp = LineParams::default();
    let mut t_pair = Times::default();
    let mut t_pyr = Times::default();
    let mut t_cor = Times::default();
    let mut t_klt = Times::default();
    let mut t_lin = Times::default();
    let mut summary = String::new();
    for it in 0..iters {
        let (fa, fb, tracks) = time(&mut t_pair, || {
            let mut fe = FrontEnd::new(intr, params.clone());
            let fa = fe.process(&a.view()).expect("calibrated size");
            let fb = fe.process(&b.view()).expect("calibrated size");
            let tr = fe.track(&fa, &fb, None);
            (fa, fb, tr)
        });
        let pa = time(&mut t_pyr, || Pyramid::build(&a.view(), kp.levels));
        let pb = Pyramid::build(&b.view(), kp.levels);
        let pts = time(&mut t_cor, || corners::detect(&pa, &cp));
        let tr = time(&mut t_klt, || klt::track(&pa, &pb, &pts, None, &kp));
        let segs = time(&mut t_lin, || {
            lines::detect_segments(&pa.level(1), 2.0, &lp)
        });
        if it == 0 {
            let ok = tracks.iter().filter(|t| t.is_ok()).count();
            let v = |f: &layoutd_fusion::vision::Frame| {
                f.vertical_estimate
                    .as_ref()
                    .map(|e| {
                        format!(
                            "{:.6?} ({} inliers)",
                            e.direction.as_slice(),
                            e.inliers.len()
                        )
                    })
                    .unwrap_or_else(|| "none".into())
            };
            summary = format!(
                "frame A: {} corners, {} segments ({} vertical), vertical {}\n\
                 frame B: {} corners, {} segments ({} vertical), vertical {}\n\
                 pair: {} of {} tracks pass FB; stage run: {} corners, {} tracks ok, {} segments",
                fa.corners.len(),
                fa.segments.len(),
                fa.vertical.len(),
                v(&fa),
                fb.corners.len(),
                fb.segments.len(),
                fb.vertical.len(),
                v(&fb),
                ok,
                tracks.len(),
                pts.len(),
                tr.iter().filter(|t| t.is_ok()).count(),
                segs.len()
            );
        }
    }
    println!("{summary}");
    stats("frontend_pair", &mut t_pair);
    stats("pyramid (5 levels)", &mut t_pyr);
    stats("corners", &mut t_cor);
    stats("klt_forward_backward", &mut t_klt);
    stats("lines_half_size", &mut t_lin);
    Ok(())
}
