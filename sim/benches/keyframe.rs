//! What one keyframe costs in the engine, stage by stage, at 1920x1080 on
//! the simulator's `room` (docs/design.md §13: the steps after the front end in at most
//! 20 ms; the pose's share of the end-to-end latency).
//!
//! - `front_end`: pyramid, corners, lines, vanishing point of the new frame
//!   and the KLT against the previous keyframe (docs/design.md §5.2).
//! - `pose_one_core` and `pose`: [`KeyframeEngine::process_pose`], i.e. the
//!   front end with the KLT's floor prior, the fused localisation (step 8)
//!   and the recursive-RANSAC alignment (steps 3-6); on one core, and with
//!   the frame's corners and lines on a second thread beside the KLT as the
//!   daemon runs it. The engine's own stage timings split it.
//! - `layout`: [`KeyframeEngine::update_layout`] with the segmentation
//!   enabled: wall lines into the map, the floor plan, the labels (step 7).
//!
//! Steps 3-7 are the alignment's share of `pose_one_core` plus `layout`; the
//! bench prints that sum.
//! Each iteration processes the next keyframe of the run (the engine is
//! stateful); a fresh engine starts over when the keyframes run out, and only
//! the timed call is measured.
//!
//! `cargo bench -p layoutd-sim --bench keyframe`

use std::time::{Duration, Instant};

use criterion::Criterion;
use layoutd_dataset::parse_scan;
use layoutd_fusion::engine::{EngineParams, KeyframeData, KeyframeEngine};
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::pipeline::{ScanStage, Selection};
use layoutd_fusion::vision::frontend::FrontEnd;
use layoutd_fusion::vision::GrayView;
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;
use nalgebra::{Matrix3, Point2};

/// Keyframes rendered once; the engine cycles over them.
const KEYFRAMES: usize = 24;

struct Prepared {
    id: u64,
    stamp_ns: u64,
    pose: Se2,
    info: Matrix3<f64>,
    points: Vec<Point2<f64>>,
    pixels: Vec<u8>,
    width: usize,
    height: usize,
}

impl Prepared {
    fn data(&self) -> KeyframeData<'_> {
        KeyframeData {
            id: self.id,
            stamp_ns: self.stamp_ns,
            pose: self.pose,
            pose_information: self.info,
            points: &self.points,
            image: GrayView::new(&self.pixels, self.width, self.height, self.width)
                .expect("rendered frame has its size"),
        }
    }
}

fn prepare() -> (EngineParams, Vec<Prepared>) {
    let mut scenario = Scenario::builtin("room").expect("built-in scenario");
    scenario.spec.trajectory.max_keyframes = Some(KEYFRAMES);
    let sim = Simulator::new(scenario).expect("simulator");
    let params = EngineParams::new(sim.intrinsics());
    // The pipeline's scan stage (the keyframe stage's parts are what is timed).
    let mut tracker = ScanStage::new(&params, Selection::EveryScan);
    let mut out = Vec::new();
    for (id, kf) in sim.keyframes().iter().enumerate() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = parse_scan("room", &text).expect("simulated scan parses");
        let tracked = tracker
            .track(&returns, kf.frame_ns)
            .expect("scan registers")
            .expect("every scan is a keyframe");
        let frame = sim.frame_at(kf.frame_ns);
        out.push(Prepared {
            id: id as u64,
            stamp_ns: kf.frame_ns,
            pose: tracked.pose,
            info: tracked.pose_information,
            points: tracked.points,
            width: frame.width as usize,
            height: frame.height as usize,
            pixels: frame.pixels,
        });
    }
    (params, out)
}

/// Runs the keyframes in order through one engine, across criterion's
/// calls (so the measured keyframes are a steady mix of the whole run, with
/// the alignment found), starting over with a fresh engine when the
/// keyframes run out; only `measure`'s part of each keyframe is timed.
struct Runner<'a> {
    params: &'a EngineParams,
    kfs: &'a [Prepared],
    engine: KeyframeEngine,
    next: usize,
}

impl<'a> Runner<'a> {
    fn new(params: &'a EngineParams, kfs: &'a [Prepared]) -> Self {
        Self {
            params,
            kfs,
            engine: KeyframeEngine::new(params.clone()),
            next: 0,
        }
    }

    fn run(
        &mut self,
        iters: u64,
        mut measure: impl FnMut(&mut KeyframeEngine, &Prepared) -> Duration,
    ) -> Duration {
        let mut total = Duration::ZERO;
        for _ in 0..iters {
            if self.next == self.kfs.len() {
                self.engine = KeyframeEngine::new(self.params.clone());
                self.next = 0;
            }
            total += measure(&mut self.engine, &self.kfs[self.next]);
            self.next += 1;
        }
        total
    }
}

fn main() {
    eprintln!("rendering {KEYFRAMES} keyframes of `room` at 1920x1080 ...");
    let (params, kfs) = prepare();
    let mut c = Criterion::default()
        .configure_from_args()
        .sample_size(20)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(8));

    // Total time and keyframes of each bench over all its samples (warm-up included).
    let mut sums = [(0.0f64, 0u64); 4];
    let mut fe = FrontEnd::new(params.intrinsics, params.vision.clone());
    let mut prev = None;
    let mut k = 0;
    c.bench_function("keyframe/front_end", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let kf = &kfs[k % kfs.len()];
                k += 1;
                let t = Instant::now();
                let frame = fe.process(&kf.data().image).expect("calibrated size");
                if let Some(p) = &prev {
                    std::hint::black_box(fe.track(p, &frame, None));
                }
                total += t.elapsed();
                prev = Some(frame);
            }
            sums[0].0 += total.as_secs_f64();
            sums[0].1 += iters;
            total
        })
    });
    // The pose stage on one core (the front end's second thread off) and as
    // the daemon runs it (corners and lines beside the KLT); the engine's own
    // timings split it into the vision, localisation and alignment steps.
    let serial = EngineParams {
        parallel_front_end: false,
        ..params.clone()
    };
    let mut split = [[0.0f64; 3]; 2];
    let mut split_n = [0u64; 2];
    for (v, (name, p)) in [
        ("keyframe/pose_one_core", &serial),
        ("keyframe/pose", &params),
    ]
    .into_iter()
    .enumerate()
    {
        let mut runner = Runner::new(p, &kfs);
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let total = runner.run(iters, |e, kf| {
                    let data = kf.data();
                    let t = Instant::now();
                    let r = e.process_pose(&data);
                    let dt = t.elapsed();
                    let out = r.expect("keyframe");
                    split[v][0] += out.timings.vision_s;
                    split[v][1] += out.timings.localisation_s;
                    split[v][2] += out.timings.alignment_s;
                    split_n[v] += 1;
                    std::hint::black_box(out);
                    // Keep the engine's map in step, untimed.
                    std::hint::black_box(e.update_layout(&data));
                    dt
                });
                sums[1 + v].0 += total.as_secs_f64();
                sums[1 + v].1 += iters;
                total
            })
        });
    }
    let mut runner = Runner::new(&params, &kfs);
    c.bench_function("keyframe/layout", |b| {
        b.iter_custom(|iters| {
            let total = runner.run(iters, |e, kf| {
                let data = kf.data();
                std::hint::black_box(e.process_pose(&data).expect("keyframe"));
                let t = Instant::now();
                let l = e.update_layout(&data);
                let dt = t.elapsed();
                std::hint::black_box(l);
                dt
            });
            sums[3].0 += total.as_secs_f64();
            sums[3].1 += iters;
            total
        })
    });
    c.final_summary();
    let means = sums.map(|(t, n)| t / n.max(1) as f64);
    let ms = |v: usize, k: usize| split[v][k] / split_n[v].max(1) as f64 * 1e3;
    eprintln!(
        "per keyframe (mean over all samples): front end alone {:.1} ms; pose on one core {:.1} ms \
         (vision {:.1}, localisation {:.1}, alignment {:.1}); pose with the second thread {:.1} ms \
         (vision {:.1}); layout {:.1} ms",
        means[0] * 1e3,
        means[1] * 1e3,
        ms(0, 0),
        ms(0, 1),
        ms(0, 2),
        means[2] * 1e3,
        ms(1, 0),
        means[3] * 1e3,
    );
    eprintln!(
        "steps 3-7 (alignment + layout, one core) = {:.1} ms; with step 8 (fused localisation) {:.1} ms",
        ms(0, 2) + means[3] * 1e3,
        ms(0, 1) + ms(0, 2) + means[3] * 1e3,
    );
}
