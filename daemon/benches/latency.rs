//! End-to-end latency of the daemon: from a keyframe's scan being published
//! (its frame published just before, as a camera at 30 Hz would have) to the
//! keyframe's pose arriving at a subscriber, through a real `layoutd`
//! process, at 1920x1080. Keyframes are the simulator's room, played forth
//! and back so the run can last as long as criterion wants; one keyframe is
//! in flight at a time, published at least 100 ms after the previous one (a
//! robot at 1.5 m/s with keyframes 15 cm apart), so each measures the
//! latency of an engine that has finished the previous keyframe's map. Prints the median and p99
//! besides criterion's figures.
//!
//! `cargo bench -p layoutd --bench latency`

use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::Criterion;
use layoutd_ipc::transport::{FrameGeometry, Ipc, IpcOptions};
use layoutd_ipc::{
    FrameHeader, LidarSample, ScanHeader, ScanMode, FOURCC_GREY, SAMPLE_FLAG_NO_RETURN,
    SCHEMA_VERSION,
};
use layoutd_sim::{Scenario, Simulator};

#[path = "../tests/support/mod.rs"]
mod support;
use support::{DaemonConfig, Env, Proc};

const KEYFRAMES: usize = 24;
const STEP_NS: u64 = 200_000_000;
/// Wall-clock spacing of the keyframes the bench publishes.
const KEYFRAME_INTERVAL: Duration = Duration::from_millis(100);

struct Keyframe {
    samples: Vec<LidarSample>,
    pixels: Vec<u8>,
}

/// The daemon, stopped cleanly (SIGTERM) at the end; its folder goes with
/// the [`Env`] (kept with `LAYOUTD_BENCH_KEEP` set).
struct Daemon(Proc);

impl Drop for Daemon {
    fn drop(&mut self) {
        self.0.signal(libc::SIGTERM);
        let _ = self.0.child.wait();
    }
}

fn main() {
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("sim");
    let k = sim.intrinsics();
    let (w, h) = (k.width, k.height);
    eprintln!("rendering {KEYFRAMES} keyframes at {w}x{h} ...");
    let keyframes: Vec<Keyframe> = sim
        .keyframes()
        .iter()
        .take(KEYFRAMES)
        .map(|kf| {
            let t = kf.arrive_ns;
            let scan = sim.scan_at(t);
            let samples = scan
                .samples
                .iter()
                .map(|s| LidarSample {
                    angle_rad: s.angle as f32,
                    range_m: s.range as f32,
                    offset_ns: s.t_ns.saturating_sub(scan.start_ns) as u32,
                    quality: s.quality,
                    flags: if s.range > 0.0 {
                        0
                    } else {
                        SAMPLE_FLAG_NO_RETURN
                    },
                    _reserved: 0,
                })
                .collect();
            Keyframe {
                samples,
                pixels: sim.frame_at(t).pixels,
            }
        })
        .collect();

    let env = Env::new("bench", "latency");
    env.write_config(&DaemonConfig {
        log_level: "warn",
        keyframe_distance_m: 0.05,
        keyframe_rotation_rad: Some(0.05),
        ..DaemonConfig::default()
    });
    let _daemon = Daemon(env.layoutd(1));
    let root = env.root.clone();

    let ipc = Ipc::open_with(&root, &IpcOptions::new("bench-latency")).expect("ipc");
    let scans = ipc.scan_publisher().expect("scan pub");
    let frames = ipc
        .frame_publisher(FrameGeometry {
            width: w,
            height: h,
            bytes_per_pixel: 1,
        })
        .expect("frame pub");
    let poses = ipc.pose_subscriber().expect("pose sub");

    let mut step = 0u64;
    let mut index = 0usize;
    let mut forward = true;
    let latencies = Mutex::new(Vec::<Duration>::new());
    let mut lost = 0u32;
    // One keyframe through the daemon; None when no pose came (not a keyframe).
    let mut last_publish: Option<Instant> = None;
    let mut one = || -> Option<Duration> {
        step += 1;
        let kf = &keyframes[index];
        if forward && index + 1 == keyframes.len() {
            forward = false;
        } else if !forward && index == 0 {
            forward = true;
        }
        index = if forward { index + 1 } else { index - 1 };
        let mid = 1_000_000_000_000 + step * STEP_NS;
        let fh = FrameHeader {
            schema_version: SCHEMA_VERSION,
            sequence: step,
            stamp_ns: mid,
            width: w,
            height: h,
            stride: w,
            fourcc: FOURCC_GREY,
            payload_len: u64::from(w * h),
            ..Default::default()
        };
        // Keyframes at a robot's pace: 15 cm apart at 1.5 m/s is one every
        // 100 ms. Back to back, a scan would also wait for the previous
        // keyframe's map and plan, which is throughput, not latency.
        if let Some(last) = last_publish {
            let next: Instant = last + KEYFRAME_INTERVAL;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
        frames.publish_copy(&fh, &kf.pixels).expect("frame");
        let sh = ScanHeader {
            schema_version: SCHEMA_VERSION,
            sequence: step,
            stamp_start_ns: mid - STEP_NS / 4,
            stamp_end_ns: mid + STEP_NS / 4,
            sample_count: kf.samples.len() as u32,
            scan_mode: ScanMode::Replay as u32,
            ..Default::default()
        };
        let t0 = Instant::now();
        last_publish = Some(t0);
        scans.publish_copy(&sh, &kf.samples).expect("scan");
        let deadline = t0 + Duration::from_secs(3);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            if let Some(p) = poses.receive_timeout(left).expect("receive") {
                if p.payload().stamp_ns == mid {
                    return Some(t0.elapsed());
                }
            }
        }
    };
    // Warm up: the daemon's first keyframes, subscriptions connected.
    for _ in 0..6 {
        let _ = one();
    }

    let mut c = Criterion::default()
        .sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .configure_from_args();
    c.bench_function("scan_to_pose_1920x1080", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                match one() {
                    Some(d) => {
                        total += d;
                        latencies.lock().expect("lock").push(d);
                    }
                    None => lost += 1,
                }
            }
            total
        })
    });
    c.final_summary();
    let mut l = latencies.into_inner().expect("lock");
    l.sort();
    if l.is_empty() {
        eprintln!("no poses received");
        return;
    }
    let q = |p: f64| l[((l.len() - 1) as f64 * p).round() as usize];
    println!(
        "scan-to-pose latency over {} keyframes: median {:.1} ms, p99 {:.1} ms, max {:.1} ms ({} scans gave no pose)",
        l.len(),
        q(0.5).as_secs_f64() * 1e3,
        q(0.99).as_secs_f64() * 1e3,
        l[l.len() - 1].as_secs_f64() * 1e3,
        lost
    );
}
