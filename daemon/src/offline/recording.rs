//! `layoutctl run --dataset F.mcap`: the engine over a recorded live
//! session (`layoutctl record`), as the daemon ran it.
//!
//! A dataset folder is a list of keyframes (every scan one); a recording is
//! the LiDAR's revolutions and the camera's frames as the daemon received
//! them. So this runner does what the daemon's two threads do (§2.3, §2.4)
//! on the recorded raw channels, in stamp order: every revolution goes
//! through `ScanStage::track` with the daemon's keyframe selection
//! (`Selection::Odometry`, the recording's config); a keyframe is paired
//! with the frame nearest in time within `daemon.pairing.tolerance_s`
//! among the frames held (the daemon holds the newest two and waits for
//! one at or after the scan), and goes through `KeyframeStage::process`
//! with the same conversions the daemon publishes with
//! (`daemon::convert`). The daemon's state file recorded at the start is
//! the prior, as the daemon restored it.
//!
//! Every [`CALIBRATION_CHECK_EVERY`]-th keyframe with a usable alignment
//! also gets a calibration check picture, `calibration/<keyframe id>.png`
//! ([`super::calibration_check`]).
//!
//! Besides the output contract's floorplan.json, trajectory.csv,
//! alignment.json and floorplan.svg, it writes `keyframes.csv`: per
//! keyframe the published pose and alignment status fields with every
//! float in Rust's shortest round-trip form, so a comparison with what the
//! daemon published live is exact (the determinism contract: identical as
//! long as the daemon dropped no keyframe, i.e. a lockstep replay).

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use layoutd_config::Config;
use layoutd_fusion::engine::EngineState;
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::pipeline::{FrameRef, Keyframe, Pipeline, PoseReport, PoseSource, Selection};
use layoutd_ipc::{AlignedPose, AlignmentStatus, FOURCC_GREY, FOURCC_YUYV};
use layoutd_record::{meta, End, Message, RecordingReader, SensorStream};

use super::history::HistoryEntry;
use super::outputs;
use crate::daemon::convert::{
    engine_params, pose_message, returns_from_samples, state_code, status_message, MapFrame,
    StatusExtras,
};

/// True when `path` names a recording (an `.mcap` file) rather than a
/// dataset folder.
pub fn is_recording(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
        && !path.is_dir()
}

/// What a recording says about the session it holds.
#[derive(Debug, Clone, Default)]
pub struct RecordingInfo {
    /// The config text the recorder resolved (`None`: built-in defaults).
    pub config_text: Option<String>,
    /// Where that config came from.
    pub config_source: Option<String>,
    /// The daemon's state file as recorded at the start.
    pub state_json: Option<String>,
}

/// Reads the metadata records before the first message.
pub fn recording_info(path: &Path) -> Result<RecordingInfo> {
    let mut r = RecordingReader::open(path)?;
    let mut info = RecordingInfo::default();
    while let Some(item) = r.next_item()? {
        match item {
            layoutd_record::reader::Item::Metadata { name, map } => {
                if name == meta::CONFIG {
                    info.config_text = map.get("text").cloned();
                    info.config_source = map.get("path").or(map.get("source")).cloned();
                } else if name == meta::STATE {
                    info.state_json = map.get("json").cloned();
                }
            }
            layoutd_record::reader::Item::Message { .. } => break,
            _ => {}
        }
    }
    Ok(info)
}

/// Options of a run over a recording.
#[derive(Debug, Clone)]
pub struct RecordingRunOptions {
    /// The config (the recording's, unless the caller chose another).
    pub config: Config,
    /// The prior: the recorded state file (`None`: start fresh).
    pub prior: Option<EngineState>,
    /// Write calibration check pictures (`calibration/`, see
    /// [`super::calibration_check`]).
    pub calibration_check: bool,
}

/// What a run over a recording produced.
#[derive(Debug, Clone)]
pub struct RecordingSummary {
    /// Scans read.
    pub scans: u64,
    /// Frames read.
    pub frames: u64,
    /// Keyframes processed.
    pub keyframes: u64,
    /// Keyframes without a frame within the tolerance.
    pub unpaired: u64,
    /// Calibration check pictures written.
    pub calibration_checks: u64,
    /// How the file ended (a cut file is read up to its last complete chunk).
    pub end: End,
    /// Output folder.
    pub out: PathBuf,
}

/// A gray frame the engine can take (GREY, or YUYV's luma, as the daemon).
pub struct Gray {
    /// The frame's stamp, ns.
    pub stamp: u64,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// `width * height` luma bytes.
    pub pixels: Vec<u8>,
}

/// The frame of `message` as the engine sees it (None: not a frame, or
/// not GREY/YUYV, or a payload shorter than its header says).
pub fn gray(message: &Message) -> Option<Gray> {
    let Message::Frame { header: h, pixels } = message else {
        return None;
    };
    let (w, ht, stride) = (h.width as usize, h.height as usize, h.stride as usize);
    let bpp = match h.fourcc {
        FOURCC_GREY => 1,
        FOURCC_YUYV => 2,
        _ => return None,
    };
    if w == 0 || ht == 0 || stride < w * bpp || pixels.len() < stride * (ht - 1) + w * bpp {
        return None;
    }
    let mut out = Vec::with_capacity(w * ht);
    for row in pixels.chunks(stride).take(ht) {
        if bpp == 1 {
            out.extend_from_slice(&row[..w]);
        } else {
            out.extend(row[..2 * w].iter().step_by(2));
        }
    }
    Some(Gray {
        stamp: h.stamp_ns,
        width: h.width,
        height: h.height,
        pixels: out,
    })
}

/// The pose the daemon publishes for a keyframe (its `pose_message_of`,
/// never stale offline).
fn published_pose(p: &PoseReport, frame: MapFrame) -> AlignedPose {
    let state = match p.source {
        PoseSource::Fused | PoseSource::LidarOnly(_) => state_code(p.status.state),
    };
    pose_message(
        p.id,
        p.stamp_ns,
        p.epoch,
        state,
        frame,
        &p.lidar_pose,
        &p.lidar_covariance,
        p.camera_pose.as_ref(),
    )
}

/// The header of `keyframes.csv`.
pub const KEYFRAMES_CSV_HEADER: &str = "keyframe_id,stamp_ns,state,epoch,x,y,theta,camera_valid,cam_x,cam_y,cam_z,q_x,q_y,q_z,q_w,status_state,status_epoch,has_hypothesis,d,phi,o_x,o_y,support,confidence,live_hypotheses,handedness";

/// One `keyframes.csv` row from a pose and the status after its keyframe
/// (also what a test writes from the live messages to compare).
pub fn keyframe_row(p: &AlignedPose, s: &AlignmentStatus) -> String {
    let mut r = String::new();
    let _ = write!(
        r,
        "{},{},{},{},{},{},{},{}",
        p.keyframe_id,
        p.stamp_ns,
        p.alignment_state,
        p.epoch,
        p.lidar_pose[0],
        p.lidar_pose[1],
        p.lidar_pose[2],
        p.camera_valid
    );
    for v in p.camera_position.iter().chain(&p.camera_orientation) {
        let _ = write!(r, ",{v}");
    }
    let _ = write!(
        r,
        ",{},{},{},{},{},{},{},{},{},{},{}",
        s.state,
        s.epoch,
        s.has_hypothesis,
        s.d,
        s.phi,
        s.o[0],
        s.o[1],
        s.support,
        s.confidence,
        s.live_hypotheses,
        s.handedness
    );
    r
}

struct Pending {
    keyframe: Keyframe,
}

/// Every this many keyframes with a usable alignment get a calibration
/// check picture (`calibration/<keyframe id>.png`).
pub const CALIBRATION_CHECK_EVERY: u64 = 10;

struct Run {
    pipeline: Pipeline,
    /// The config's intrinsics (scaled to each frame for the pictures).
    intrinsics: layoutd_fusion::camera::Intrinsics,
    /// Where the calibration check pictures go (None: none).
    check_dir: Option<PathBuf>,
    checks: u64,
    tolerance_ns: u64,
    frames: VecDeque<Gray>,
    pending: Option<Pending>,
    map_frame: MapFrame,
    rows: String,
    history: Vec<HistoryEntry>,
    poses: Vec<(u64, Se2)>,
    keyframes: u64,
    unpaired: u64,
}

impl Run {
    fn on_frame(&mut self, g: Gray) {
        let stamp = g.stamp;
        self.frames.push_back(g);
        // The daemon holds the newest frame and the one being received.
        while self.frames.len() > 2 {
            self.frames.pop_front();
        }
        if self
            .pending
            .as_ref()
            .is_some_and(|p| stamp >= p.keyframe.stamp_ns)
        {
            if let Some(p) = self.pending.take() {
                self.resolve(p.keyframe);
            }
        }
    }

    fn on_scan(&mut self, message: &Message, returns: &mut Vec<layoutd_dataset::Return>) {
        let Message::Scan { samples, .. } = message else {
            return;
        };
        let stamp = message.stamp_ns();
        // A keyframe waiting for a frame is paired with what there is once
        // the stream has passed it by more than the tolerance (the daemon's
        // wait ends at the tolerance).
        if self
            .pending
            .as_ref()
            .is_some_and(|p| stamp > p.keyframe.stamp_ns.saturating_add(self.tolerance_ns))
        {
            if let Some(p) = self.pending.take() {
                self.resolve(p.keyframe);
            }
        }
        returns_from_samples(samples, returns);
        let keyframe = match self.pipeline.scans().track(returns, stamp) {
            Ok(Some(k)) => k,
            Ok(None) => return,
            Err(e) => {
                tracing::debug!("scan at {stamp} did not register: {e}");
                return;
            }
        };
        if let Some(p) = self.pending.take() {
            self.resolve(p.keyframe);
        }
        if self.frames.back().is_some_and(|f| f.stamp >= stamp) {
            self.resolve(keyframe);
        } else {
            self.pending = Some(Pending { keyframe });
        }
    }

    fn resolve(&mut self, kf: Keyframe) {
        let nearest = self
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| (i, f.stamp.abs_diff(kf.stamp_ns)))
            .min_by_key(|&(_, d)| d)
            .filter(|&(_, d)| d <= self.tolerance_ns)
            .map(|(i, _)| i);
        let frame = nearest.map(|i| {
            self.frames.drain(..i);
            self.frames.pop_front()
        });
        let frame = frame.flatten();
        if frame.is_none() {
            self.unpaired += 1;
        }
        let fref = frame.as_ref().map(|f| FrameRef {
            pixels: &f.pixels,
            width: f.width,
            height: f.height,
        });
        let map_frame = self.map_frame;
        let mut pose = None;
        let report = self
            .pipeline
            .keyframes_mut()
            .process(&kf, fref, false, |p| {
                pose = Some(published_pose(p, map_frame))
            });
        let stage = self.pipeline.keyframes();
        let extras = StatusExtras {
            keyframe_id: stage.next_keyframe_id().saturating_sub(1),
            stamp_ns: kf.stamp_ns,
            epoch_offset: stage.epoch_offset(),
            frame: Some(map_frame),
            ..Default::default()
        };
        let status = status_message(stage.status(), &extras);
        if let (Some(dir), Some(f), Some(t)) = (
            &self.check_dir,
            frame.as_ref(),
            report.pose.camera_pose.as_ref(),
        ) {
            if report.pose.id.is_multiple_of(CALIBRATION_CHECK_EVERY) {
                let k = if (f.width, f.height) == (self.intrinsics.width, self.intrinsics.height) {
                    self.intrinsics
                } else {
                    self.intrinsics.scaled(f.width, f.height)
                };
                let walls: Vec<_> = report
                    .plan
                    .as_ref()
                    .map(|p| p.walls.iter().map(|w| (w.segment.a, w.segment.b)).collect())
                    .unwrap_or_default();
                let mirrored = report.pose.status.best.as_ref().is_some_and(|b| b.mirrored);
                let img = super::calibration_check::picture(
                    &f.pixels,
                    f.width,
                    f.height,
                    &k,
                    t,
                    &report.pose.lidar_pose,
                    mirrored,
                    &kf.points,
                    &walls,
                );
                let path = dir.join(format!("{}.png", report.pose.id));
                match img.save(&path) {
                    Ok(()) => self.checks += 1,
                    Err(e) => tracing::warn!("{}: {e}", path.display()),
                }
            }
        }
        let Some(pose) = pose else { return };
        self.rows.push_str(&keyframe_row(&pose, &status));
        self.rows.push('\n');
        self.keyframes += 1;
        let p = &report.pose;
        let st = &p.status;
        self.poses.push((p.id, p.lidar_pose));
        self.history.push(HistoryEntry {
            scan: p.id,
            keyframe: p.id,
            state: st.state,
            epoch: p.epoch,
            hypotheses: st.hypotheses,
            iterations: st.ransac_iterations,
            inlier_ratio: st.inlier_ratio,
            support: st.support,
            confidence: st.confidence,
            best: st
                .best
                .as_ref()
                .map(|b| (b.d, b.phi, [b.o.x, b.o.y], b.mirrored)),
            tracks: p.tracks,
            verdict: st.best_pair,
        });
    }
}

/// Runs the engine over the recording `path` and writes the outputs under `out`.
pub fn run_recording(
    path: &Path,
    out: &Path,
    opts: &RecordingRunOptions,
) -> Result<RecordingSummary> {
    let reader = RecordingReader::open(path)?;
    let params = engine_params(&opts.config, None);
    let check_dir = opts.calibration_check.then(|| out.join("calibration"));
    if let Some(d) = &check_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut run = Run {
        intrinsics: params.intrinsics,
        check_dir,
        checks: 0,
        pipeline: Pipeline::new(params, opts.prior.clone(), Selection::Odometry),
        tolerance_ns: opts.config.daemon.pairing.tolerance().as_nanos() as u64,
        frames: VecDeque::new(),
        pending: None,
        // A fixed id: the live session's is random (compared apart).
        map_frame: MapFrame {
            map_id: 1,
            localization: layoutd_ipc::LocalizationState::Session,
        },
        rows: format!("{KEYFRAMES_CSV_HEADER}\n"),
        history: Vec::new(),
        poses: Vec::new(),
        keyframes: 0,
        unpaired: 0,
    };
    let (mut scans, mut frames) = (0u64, 0u64);
    let mut returns = Vec::with_capacity(2048);
    let mut stream = SensorStream::new(reader);
    while let Some(rec) = stream.next_sensor()? {
        match &rec.message {
            Message::Scan { .. } => {
                scans += 1;
                run.on_scan(&rec.message, &mut returns);
            }
            _ => {
                frames += 1;
                if let Some(g) = gray(&rec.message) {
                    run.on_frame(g);
                }
            }
        }
    }
    let reader = stream.reader();
    if let Some(p) = run.pending.take() {
        run.resolve(p.keyframe);
    }
    let end = reader.end().clone();
    if let End::Truncated {
        at_byte,
        file_len,
        reason,
    } = &end
    {
        tracing::warn!(
            "{}: cut after byte {at_byte} of {file_len} ({reason}): ran on what was complete",
            path.display()
        );
    }
    if run.keyframes == 0 {
        bail!(
            "{}: no keyframe ({scans} scans, {frames} frames on the raw channels)",
            path.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("keyframes.csv"), run.rows.as_bytes())
        .with_context(|| format!("writing {}", out.join("keyframes.csv").display()))?;
    let engine = run.pipeline.keyframes();
    let best = engine.alignment().cloned();
    let mirrored = best.as_ref().is_some_and(|b| b.mirrored);
    let plan = engine.engine().plan(mirrored);
    outputs::write_floorplan(out, &plan)?;
    outputs::write_trajectory(out, &run.poses, &run.history)?;
    outputs::write_alignment(out, best.as_ref(), engine.status(), &run.history)?;
    outputs::write_floorplan_svg(out, &plan, &run.poses)?;
    Ok(RecordingSummary {
        scans,
        frames,
        keyframes: run.keyframes,
        unpaired: run.unpaired,
        calibration_checks: run.checks,
        end,
        out: out.to_path_buf(),
    })
}
