//! Running one draw: simulate it, feed the offline engine keyframe by
//! keyframe as `layoutctl run` does, score every keyframe against the truth.

use super::generate::{headings, Draw};
use super::score::{alignment_error, error_parts, score_draw, DrawScore, KeyframeScore};
use super::SweepOptions;
use crate::simulator::{SimError, Simulator};
use layoutd_dataset::parse_scan;
use layoutd_fusion::align::AlignmentStatus;
use layoutd_fusion::engine::{EngineParams, KeyframeData, KeyframeEngine, ScanTracker};
use layoutd_fusion::vision::GrayView;
use serde::Serialize;
use std::time::Instant;

/// A draw's result: what it was, how it scored, every keyframe.
#[derive(Debug, Clone, Serialize)]
pub struct DrawResult {
    /// Index in the sweep.
    pub index: usize,
    /// The draw's seed.
    pub seed: u64,
    /// What kind of world, mount and knocks it was.
    pub facts: super::generate::DrawFacts,
    /// Its figures.
    pub score: DrawScore,
    /// Wall time of the simulation and the engine, seconds.
    pub seconds: f64,
    /// Why keyframes were skipped (engine errors), if any.
    pub errors: Vec<String>,
    /// Every processed keyframe (written to the draw's own file, not the
    /// JSON line).
    #[serde(skip)]
    pub rows: Vec<KeyframeScore>,
}

/// What the engine loop hands over per keyframe.
pub struct EngineStep<'a> {
    /// 0-based simulator keyframe index.
    pub index: usize,
    /// The alignment status after the keyframe.
    pub status: &'a AlignmentStatus,
    /// KLT tracks.
    pub tracks: usize,
}

/// The engine parameters of a simulator run, as `layoutctl run` sets them
/// up for a dataset: every scan a keyframe (the robot stopped there), no
/// per-keyframe segmentation. The front end runs on one thread: the sweep
/// measures the alignment, not the latency.
pub fn offline_params(sim: &Simulator) -> EngineParams {
    let mut params = EngineParams::new(sim.intrinsics());
    params.odometry.keyframe_distance = 0.0;
    params.odometry.keyframe_angle = 0.0;
    params.segmentation_size = None;
    params.parallel_front_end = false;
    params
}

/// The whole offline engine over `sim`'s keyframes, in one function (the
/// loop `daemon/src/offline/run.rs` runs over a dataset folder, fed from
/// the simulator directly): each scan through its dataset text and the
/// `ScanTracker`, each keyframe through the `KeyframeEngine`. A keyframe the
/// tracker or the engine fails on is skipped with its error, as the offline
/// runner skips it. Returns the errors.
pub fn run_engine(
    sim: &Simulator,
    params: EngineParams,
    mut on_keyframe: impl FnMut(&EngineStep<'_>),
) -> Vec<String> {
    let mut errors = Vec::new();
    let mut tracker = ScanTracker::new(&params);
    let mut engine = KeyframeEngine::new(params);
    let mut id = 0u64;
    for (index, kf) in sim.keyframes().iter().enumerate() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = match parse_scan("sim", &text) {
            Ok(r) => r,
            Err(e) => {
                errors.push(format!("keyframe {}: {e}", kf.number));
                continue;
            }
        };
        let tracked = match tracker.track(&returns) {
            Ok(t) => t,
            Err(e) => {
                errors.push(format!("keyframe {}: {e}", kf.number));
                continue;
            }
        };
        let frame = sim.frame_at(kf.frame_ns);
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = match GrayView::new(&frame.pixels, w, h, w) {
            Ok(i) => i,
            Err(e) => {
                errors.push(format!("keyframe {}: {e}", kf.number));
                continue;
            }
        };
        let out = engine.process(&KeyframeData {
            id,
            stamp_ns: kf.frame_ns,
            pose: tracked.update.pose,
            pose_information: tracked.update.pose_information,
            points: &tracked.points,
            image,
        });
        id += 1;
        match out {
            Ok(o) => on_keyframe(&EngineStep {
                index,
                status: &o.status,
                tracks: o.tracks,
            }),
            Err(e) => errors.push(format!("keyframe {}: {e}", kf.number)),
        }
    }
    errors
}

/// The 3-sigma bounds the status reports (rotation deg, position m,
/// height m), the default [`SweepOptions::uncertainty`].
pub fn reported_sigma3(st: &AlignmentStatus) -> Option<[f64; 3]> {
    st.sigma3
        .as_ref()
        .map(|u| [u.rotation.to_degrees(), u.position, u.height])
}

/// Simulates and scores one draw.
pub fn run_draw(draw: &Draw, opts: &SweepOptions) -> Result<DrawResult, SimError> {
    let start = Instant::now();
    let sim = Simulator::new(draw.scenario.clone())?;
    let mirrored = sim.scenario().spec.lidar.mirrored;
    let mut rows: Vec<KeyframeScore> = Vec::with_capacity(sim.keyframes().len());
    let errors = run_engine(&sim, offline_params(&sim), |step| {
        let kf = &sim.keyframes()[step.index];
        let truth = sim.extrinsic_at(kf.frame_ns);
        let st = step.status;
        rows.push(KeyframeScore {
            index: step.index,
            truth_epoch: truth.epoch,
            state: st.state,
            epoch: st.epoch,
            usable: st.usable,
            handedness_right: st.best.as_ref().map(|b| b.mirrored == mirrored),
            error: st.best.as_ref().map(|b| alignment_error(b, &truth)),
            error_parts: st.best.as_ref().map(|b| error_parts(b, &truth)),
            sigma3_parts: st.sigma3.map(|u| {
                [
                    u.heading.to_degrees(),
                    u.vertical.to_degrees(),
                    u.evidence_vertical.to_degrees(),
                ]
            }),
            sigma3: opts
                .uncertainty
                .map_or_else(|| reported_sigma3(st), |f| f(st)),
            tracks: step.tracks,
            best_pair: st.best_pair,
            confirm_reason: st.confirm_reason,
        });
    });
    let score = score_draw(&draw.facts, &headings(&sim), &rows);
    Ok(DrawResult {
        index: draw.index,
        seed: draw.seed,
        facts: draw.facts.clone(),
        score,
        seconds: start.elapsed().as_secs_f64(),
        errors,
        rows,
    })
}
