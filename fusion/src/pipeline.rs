//! One owner of the keyframe stream: scans and frames in, one report per
//! keyframe out.
//!
//! [`Pipeline`] puts together what every caller of the engine needs around
//! [`KeyframeEngine`]: the per-scan odometry ([`ScanTracker`]) and its
//! keyframe selection, the frame size the camera intrinsics are scaled to,
//! the keyframe ids, the restored state (a prior to be confirmed, its epoch
//! carried on so epochs keep increasing across restarts), and the pose a
//! keyframe without a usable image gets from the LiDAR alone. The daemon,
//! the offline runner, the simulator's tests and the benches all drive it,
//! so a keyframe goes down into the fusion crate once and comes back once.
//!
//! It is pure (no I/O, no clock but the engine's timings, no logging): what
//! a caller logs is in the report's [`PipelineEvent`]s, what it persists is
//! [`KeyframeStage::persisted_state`].
//!
//! A daemon runs the scan tracking on every revolution and the keyframes on
//! another thread: [`Pipeline::split`] gives the two stages, [`ScanStage`]
//! and [`KeyframeStage`], each owning its part.
//!
//! Poses are in the world frame of [`crate::engine`]: the LiDAR map frame
//! un-mirrored once the alignment has decided the LiDAR's handedness.

use crate::align::extrinsic::unmirror_se2;
use crate::align::{AlignParams, AlignmentState, AlignmentStatus, Hypothesis};
use crate::engine::{
    covariance, EngineError, EngineParams, EngineState, FloorPlan, KeyframeData, KeyframeEngine,
    PoseTimings, StateError, TrackedScan,
};
use crate::geometry::{wrap_angle, Se2, Segment2};
use crate::vision::GrayView;
use layoutd_dataset::Return;
use nalgebra::{Isometry3, Matrix3, Point2};

pub use crate::engine::ScanTracker;

/// How far from the map's origin (the first keyframe of the run that saved
/// it) a restored wall may lie, in metres: a building's map stays well
/// within 10 km of where it started, so a wall beyond is a corrupt value.
pub const MAX_MAP_EXTENT_M: f64 = 10_000.0;

/// Which scans become keyframes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The odometry decides (every `keyframe_distance` of travel or
    /// `keyframe_angle` of turn): a live LiDAR.
    Odometry,
    /// Every registered scan: a dataset whose scans were taken where the
    /// robot stopped.
    EveryScan,
}

/// A keyframe scan after tracking, waiting for its frame.
#[derive(Debug, Clone)]
pub struct Keyframe {
    /// Stamp of the scan (CLOCK_MONOTONIC ns, or a dataset's index).
    pub stamp_ns: u64,
    /// LiDAR pose in the map from the odometry.
    pub pose: Se2,
    /// Its information (x, y, theta).
    pub pose_information: Matrix3<f64>,
    /// Filtered points, LiDAR frame.
    pub points: Vec<Point2<f64>>,
}

impl Keyframe {
    fn from_tracked(stamp_ns: u64, t: TrackedScan) -> Self {
        Self {
            stamp_ns,
            pose: t.update.pose,
            pose_information: t.update.pose_information,
            points: t.points,
        }
    }
}

/// A camera frame paired with a keyframe: 8-bit gray, rows packed.
#[derive(Debug, Clone, Copy)]
pub struct FrameRef<'a> {
    /// `width * height` pixels.
    pub pixels: &'a [u8],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// Where a keyframe's pose came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PoseSource {
    /// The engine: the LiDAR fused with the camera, the alignment updated.
    Fused,
    /// The LiDAR odometry alone: the keyframe had no usable image.
    LidarOnly(LidarOnlyReason),
}

/// Why a keyframe's pose is the LiDAR's alone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LidarOnlyReason {
    /// No frame was paired with the scan (camera stale).
    NoFrame,
    /// The frame size changed after the first processed keyframe.
    FrameSizeChanged,
    /// The frame's pixels do not make an image of its size.
    UnusableFrame(String),
    /// The engine could not use the image.
    Engine(String),
}

/// What happened at a keyframe that a caller may log (the pipeline itself
/// does no I/O).
#[derive(Debug, Clone, PartialEq)]
pub enum PipelineEvent {
    /// The alignment state changed.
    StateChanged {
        /// The new state.
        state: AlignmentState,
        /// The aligner's keyframe counter.
        keyframe: u64,
    },
    /// The restored alignment is the best again; new keyframes must confirm it.
    RestoredSelected {
        /// Its (restored) epoch.
        epoch: u64,
    },
    /// The restored alignment was confirmed by new keyframes.
    RestoredConfirmed {
        /// Its epoch.
        epoch: u64,
        /// The aligner's keyframe counter.
        keyframe: u64,
    },
    /// A new best alignment (epoch change).
    NewAlignment {
        /// Its epoch (restart offset included).
        epoch: u64,
        /// The hypothesis.
        hypothesis: Hypothesis,
    },
    /// The frame size changed mid-run: the keyframe went on without its image.
    FrameSizeChanged {
        /// The new width.
        width: u32,
        /// The new height.
        height: u32,
    },
    /// The frame could not be viewed as an image.
    UnusableFrame {
        /// Keyframe id.
        keyframe: u64,
        /// What was wrong.
        message: String,
    },
    /// The engine refused the keyframe's image.
    EngineError {
        /// Engine errors so far.
        errors: u64,
        /// Keyframe id.
        keyframe: u64,
        /// What was wrong.
        message: String,
    },
}

/// The pose half of a keyframe's report: what a daemon publishes first.
#[derive(Debug, Clone)]
pub struct PoseReport {
    /// Keyframe id (consecutive from 0 in this run).
    pub id: u64,
    /// Stamp of the keyframe's scan.
    pub stamp_ns: u64,
    /// LiDAR pose in the world (un-mirrored), fused or the odometry's.
    pub lidar_pose: Se2,
    /// Its covariance (un-mirrored like the pose).
    pub lidar_covariance: Matrix3<f64>,
    /// The pose in the LiDAR map frame as measured (not un-mirrored): the
    /// fused pose when the camera is fused, the odometry's otherwise.
    pub map_pose: Se2,
    /// Camera pose in the world (`T_world_cam`), only while the alignment
    /// is usable.
    pub camera_pose: Option<Isometry3<f64>>,
    /// The alignment status after this keyframe (the engine's epoch).
    pub status: AlignmentStatus,
    /// The epoch to publish: the status' plus the restored state's offset.
    pub epoch: u64,
    /// Fused, or the LiDAR's alone and why.
    pub source: PoseSource,
    /// KLT tracks that passed the forward-backward check.
    pub tracks: usize,
    /// Where the time went (zero for a LiDAR-only pose).
    pub timings: PoseTimings,
    /// What happened, in order, for the caller to log.
    pub events: Vec<PipelineEvent>,
    /// The best alignment changed: the state is worth persisting (after the
    /// layout, which the state holds too).
    pub alignment_changed: bool,
}

/// A rendered label image (0 floor, wall id, 255 unknown).
#[derive(Debug, Clone)]
pub struct Labels {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height` labels, rows packed.
    pub data: Vec<u8>,
}

/// What a keyframe does once its pose is out: the caller's answer to the
/// pose ([`KeyframeStage::process_then`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterPose {
    /// The floor plan, and the labels when asked for.
    Layout,
    /// The caller is behind: the keyframe goes into the map (so later
    /// layouts are the same as if nothing had been skipped) and its corners
    /// are detected for the next keyframe's tracking, but the floor plan
    /// and the labels, views of the map that change nothing, are skipped.
    MapOnly,
}

/// Everything a keyframe produced.
#[derive(Debug, Clone)]
pub struct KeyframeReport {
    /// The pose (also handed to the `on_pose` callback before the layout).
    pub pose: PoseReport,
    /// The floor plan after this keyframe (`None` for a LiDAR-only pose:
    /// the map is not updated without the engine; `None` too when the
    /// caller answered [`AfterPose::MapOnly`]).
    pub plan: Option<FloorPlan>,
    /// Labels: the engine's own (`EngineParams::segmentation_size`), or, on
    /// request, rendered at the frame's size while the alignment is usable.
    pub labels: Option<Labels>,
    /// The caller answered [`AfterPose::MapOnly`]: the floor plan was not made.
    pub layout_skipped: bool,
    /// ... and labels that would have been rendered were not.
    pub labels_skipped: bool,
}

/// The per-scan half: filtering, odometry and keyframe selection.
#[derive(Debug)]
pub struct ScanStage {
    tracker: ScanTracker,
    selection: Selection,
}

impl ScanStage {
    /// A scan stage with the pipeline's parameters.
    pub fn new(params: &EngineParams, selection: Selection) -> Self {
        Self {
            tracker: ScanTracker::new(params),
            selection,
        }
    }

    /// Changes the keyframe thresholds (live reload).
    pub fn set_keyframe_thresholds(&mut self, distance_m: f64, angle_rad: f64) {
        self.tracker.set_keyframe_thresholds(distance_m, angle_rad);
    }

    /// Tracks one revolution; `Some` when it is a keyframe. An error is a
    /// scan that did not register (the odometry is unchanged).
    pub fn track(
        &mut self,
        returns: &[Return],
        stamp_ns: u64,
    ) -> Result<Option<Keyframe>, EngineError> {
        let t = self.tracker.track(returns)?;
        let keyframe = match self.selection {
            Selection::Odometry => t.is_keyframe(),
            Selection::EveryScan => true,
        };
        Ok(keyframe.then(|| Keyframe::from_tracked(stamp_ns, t)))
    }
}

/// The per-keyframe half: the engine, the frame size, the keyframe ids,
/// the restored state's confirmation and epoch offset.
pub struct KeyframeStage {
    params: EngineParams,
    engine: KeyframeEngine,
    /// Frame size the engine's intrinsics are scaled to (`None` before the
    /// first frame).
    frame_size: Option<(u32, u32)>,
    /// Keyframes the engine processed (its size can change only before the first).
    processed: u64,
    /// The restored state while it is still the best knowledge (not yet
    /// replaced by a new alignment, not dropped by a realign request).
    prior: Option<EngineState>,
    /// The restored map, saved in place of the new one until an alignment
    /// is confirmed by new keyframes (the new map is then the better one).
    restored_walls: Option<Vec<(u32, Segment2)>>,
    /// Added to the engine's epoch (the restored state's), so epochs keep
    /// increasing across restarts.
    epoch_offset: u64,
    /// The restored alignment is the best again but not yet tracked.
    restored_pending: bool,
    next_id: u64,
    last_state: AlignmentState,
    last_epoch: u64,
    engine_errors: u64,
}

impl KeyframeStage {
    /// A keyframe stage, from a restored state when there is one (checked
    /// with [`check_restored`] by the caller that loaded it).
    pub fn new(params: EngineParams, prior: Option<EngineState>) -> Self {
        let engine = Self::engine_for(&params, prior.as_ref());
        Self {
            epoch_offset: prior.as_ref().map_or(0, |p| p.epoch),
            restored_walls: prior
                .as_ref()
                .filter(|p| !p.walls.is_empty())
                .map(|p| p.walls.clone()),
            params,
            engine,
            frame_size: None,
            processed: 0,
            prior,
            restored_pending: false,
            next_id: 0,
            last_state: AlignmentState::Searching,
            last_epoch: 0,
            engine_errors: 0,
        }
    }

    fn engine_for(params: &EngineParams, prior: Option<&EngineState>) -> KeyframeEngine {
        match prior {
            Some(p) => KeyframeEngine::with_prior(params.clone(), p),
            None => KeyframeEngine::new(params.clone()),
        }
    }

    /// The engine (read-only: its alignment, map, fused poses).
    pub fn engine(&self) -> &KeyframeEngine {
        &self.engine
    }

    /// The alignment status of the last keyframe (the engine's epoch; add
    /// [`Self::epoch_offset`] to publish it).
    pub fn status(&self) -> &AlignmentStatus {
        self.engine.status()
    }

    /// The restored state's epoch offset (see [`PoseReport::epoch`]).
    pub fn epoch_offset(&self) -> u64 {
        self.epoch_offset
    }

    /// The id the next keyframe gets (= keyframes seen).
    pub fn next_keyframe_id(&self) -> u64 {
        self.next_id
    }

    /// Keyframes the engine processed (LiDAR-only ones not counted).
    pub fn processed(&self) -> u64 {
        self.processed
    }

    /// The frame size the intrinsics are scaled to, once a frame arrived.
    pub fn frame_size(&self) -> Option<(u32, u32)> {
        self.frame_size
    }

    /// The current best alignment.
    pub fn alignment(&self) -> Option<&Hypothesis> {
        self.engine.alignment()
    }

    /// Changes the alignment's tuning live; the handedness stays (it needs
    /// a new search, a restart).
    pub fn set_align_tuning(&mut self, p: AlignParams) {
        self.engine.set_align_tuning(p);
        self.params.align = self.engine.params().align.clone();
    }

    /// Drops the current alignment and the restored state, and searches anew.
    pub fn force_realign(&mut self) {
        self.engine.force_realign();
        self.prior = None;
        self.restored_walls = None;
    }

    /// The state to persist: the engine's, with the restored state standing
    /// in for what the engine has not re-established yet (its alignment
    /// until a new one is selected, its map until an alignment is confirmed).
    pub fn persisted_state(&self) -> EngineState {
        let mut s = self.engine.state();
        s.epoch += self.epoch_offset;
        if let Some(p) = &self.prior {
            if s.alignment.is_none() {
                s.alignment = p.alignment.clone();
                s.alignment_evidence = p.alignment_evidence.clone();
                s.epoch = s.epoch.max(p.epoch);
            }
            if s.walls.is_empty() {
                s.walls = p.walls.clone();
            }
            s.keyframes += p.keyframes;
        }
        if let Some(w) = &self.restored_walls {
            s.walls = w.clone();
        }
        s
    }

    /// Renders `plan` as seen by a camera at `t_world_cam` into a `w x h`
    /// label image.
    pub fn render_labels(
        &self,
        plan: &FloorPlan,
        t_world_cam: &Isometry3<f64>,
        w: u32,
        h: u32,
    ) -> Option<Vec<u8>> {
        self.engine.render_labels(plan, t_world_cam, w, h)
    }

    /// Processes one keyframe with its frame (`None`: no frame paired).
    /// `on_pose` gets the pose as soon as it exists, before the map and the
    /// layout (which take longer and nothing that follows the robot should
    /// wait for); the report has it too. `labels`: render the labels at the
    /// frame's size while the alignment is usable.
    ///
    /// ```
    /// use layoutd_fusion::camera::Intrinsics;
    /// use layoutd_fusion::engine::EngineParams;
    /// use layoutd_fusion::geometry::Se2;
    /// use layoutd_fusion::pipeline::{Keyframe, KeyframeStage, PoseSource, LidarOnlyReason};
    /// use nalgebra::Matrix3;
    ///
    /// let k = Intrinsics { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0, skew: 0.0,
    ///                      width: 640, height: 480 };
    /// let mut stage = KeyframeStage::new(EngineParams::new(k), None);
    /// let kf = Keyframe { stamp_ns: 7, pose: Se2::new(1.0, 2.0, 0.5),
    ///                     pose_information: Matrix3::identity() * 1e4, points: vec![] };
    /// // No frame paired: the pose is the LiDAR's alone, published at once.
    /// let mut published = None;
    /// let r = stage.process(&kf, None, false, |p| published = Some(p.lidar_pose));
    /// assert_eq!(r.pose.source, PoseSource::LidarOnly(LidarOnlyReason::NoFrame));
    /// assert_eq!(published, Some(Se2::new(1.0, 2.0, 0.5)));
    /// assert_eq!((r.pose.id, stage.next_keyframe_id()), (0, 1));
    /// ```
    pub fn process(
        &mut self,
        kf: &Keyframe,
        frame: Option<FrameRef<'_>>,
        labels: bool,
        on_pose: impl FnOnce(&PoseReport),
    ) -> KeyframeReport {
        self.process_then(kf, frame, labels, |p| {
            on_pose(p);
            AfterPose::Layout
        })
    }

    /// [`Self::process`] where `on_pose` also says what follows the pose:
    /// a caller that is behind answers [`AfterPose::MapOnly`] and the
    /// keyframe's floor plan and labels are skipped (the map, the alignment
    /// and the tracking are the same either way). Not asked for a LiDAR-only
    /// pose, which has no layout.
    pub fn process_then(
        &mut self,
        kf: &Keyframe,
        frame: Option<FrameRef<'_>>,
        labels: bool,
        on_pose: impl FnOnce(&PoseReport) -> AfterPose,
    ) -> KeyframeReport {
        let id = self.next_id;
        self.next_id += 1;
        let mut events = Vec::new();
        let Some(frame) = frame else {
            return self.lidar_only(id, kf, LidarOnlyReason::NoFrame, events, on_pose);
        };
        let size = (frame.width, frame.height);
        if self.frame_size != Some(size) {
            if self.processed > 0 {
                events.push(PipelineEvent::FrameSizeChanged {
                    width: size.0,
                    height: size.1,
                });
                return self.lidar_only(id, kf, LidarOnlyReason::FrameSizeChanged, events, on_pose);
            }
            // Scale the intrinsics to the frames actually received.
            let k = self.params.intrinsics;
            if size != (k.width, k.height) {
                self.params.intrinsics = k.scaled(size.0, size.1);
                self.engine = Self::engine_for(&self.params, self.prior.as_ref());
            }
            self.frame_size = Some(size);
        }
        let image = match GrayView::new(
            frame.pixels,
            frame.width as usize,
            frame.height as usize,
            frame.width as usize,
        ) {
            Ok(v) => v,
            Err(e) => {
                let message = e.to_string();
                events.push(PipelineEvent::UnusableFrame {
                    keyframe: id,
                    message: message.clone(),
                });
                let why = LidarOnlyReason::UnusableFrame(message);
                return self.lidar_only(id, kf, why, events, on_pose);
            }
        };
        let data = KeyframeData {
            id,
            stamp_ns: kf.stamp_ns,
            pose: kf.pose,
            pose_information: kf.pose_information,
            points: &kf.points,
            image,
        };
        let output = match self.engine.process_pose(&data) {
            Ok(o) => o,
            Err(e) => {
                self.engine_errors += 1;
                let message = e.to_string();
                events.push(PipelineEvent::EngineError {
                    errors: self.engine_errors,
                    keyframe: id,
                    message: message.clone(),
                });
                return self.lidar_only(id, kf, LidarOnlyReason::Engine(message), events, on_pose);
            }
        };
        self.processed += 1;
        let alignment_changed = self.follow_alignment(&output.status, &mut events);
        let camera_pose = if output.status.usable {
            output.camera_pose
        } else {
            None
        };
        let pose = PoseReport {
            id,
            stamp_ns: output.stamp_ns,
            lidar_pose: output.lidar_pose,
            lidar_covariance: output.lidar_covariance,
            map_pose: self.engine.correct_pose(&kf.pose),
            camera_pose,
            epoch: output.status.epoch + self.epoch_offset,
            status: output.status,
            source: PoseSource::Fused,
            tracks: output.tracks,
            timings: output.timings,
            events,
            alignment_changed,
        };
        let after = on_pose(&pose);
        self.engine.complete_keyframe();
        self.engine.add_to_map(&data);
        if after == AfterPose::MapOnly {
            let rendered = labels || self.engine.params().segmentation_size.is_some();
            let labels_skipped = rendered && pose.camera_pose.is_some();
            return KeyframeReport {
                pose,
                plan: None,
                labels: None,
                layout_skipped: true,
                labels_skipped,
            };
        }
        let layout = self.engine.layout();
        let labels = match (layout.labels, self.engine.params().segmentation_size) {
            (Some(data), Some((width, height))) => Some(Labels {
                width,
                height,
                data,
            }),
            _ if labels && pose.status.usable => match (&pose.camera_pose, self.frame_size) {
                (Some(t), Some((w, h))) => {
                    self.engine
                        .render_labels(&layout.plan, t, w, h)
                        .map(|data| Labels {
                            width: w,
                            height: h,
                            data,
                        })
                }
                _ => None,
            },
            _ => None,
        };
        KeyframeReport {
            pose,
            plan: Some(layout.plan),
            labels,
            layout_skipped: false,
            labels_skipped: false,
        }
    }

    /// Follows the alignment: state changes, a restored prior selected and
    /// confirmed (its epoch kept), new alignments. True when the best
    /// alignment changed.
    fn follow_alignment(&mut self, s: &AlignmentStatus, events: &mut Vec<PipelineEvent>) -> bool {
        if s.state != self.last_state {
            events.push(PipelineEvent::StateChanged {
                state: s.state,
                keyframe: s.keyframe,
            });
            self.last_state = s.state;
        }
        if s.state == AlignmentState::Tracking && s.usable {
            if self.restored_pending {
                self.restored_pending = false;
                events.push(PipelineEvent::RestoredConfirmed {
                    epoch: s.epoch + self.epoch_offset,
                    keyframe: s.keyframe,
                });
            }
            // An alignment holds on new keyframes: the new map is the one
            // to keep from now on.
            self.restored_walls = None;
        }
        if s.epoch == self.last_epoch {
            return false;
        }
        self.last_epoch = s.epoch;
        if let (Some(p), Some(best)) = (&self.prior, &s.best) {
            if p.alignment
                .as_ref()
                .is_some_and(|a| same_alignment(a, best))
            {
                // The restored alignment is the best again: keep its
                // epoch; it is confirmed once new keyframes track it.
                self.epoch_offset = p.epoch.saturating_sub(s.epoch);
                self.restored_pending = true;
                events.push(PipelineEvent::RestoredSelected { epoch: p.epoch });
            }
        } else {
            self.restored_pending = false;
        }
        if let Some(h) = &s.best {
            events.push(PipelineEvent::NewAlignment {
                epoch: s.epoch + self.epoch_offset,
                hypothesis: h.clone(),
            });
        }
        self.prior = None;
        true
    }

    /// A keyframe without a usable image: the pose from the LiDAR alone,
    /// un-mirrored by the current best alignment's handedness.
    fn lidar_only(
        &mut self,
        id: u64,
        kf: &Keyframe,
        why: LidarOnlyReason,
        events: Vec<PipelineEvent>,
        on_pose: impl FnOnce(&PoseReport) -> AfterPose,
    ) -> KeyframeReport {
        let mirrored = self.engine.alignment().is_some_and(|h| h.mirrored);
        let status = self.engine.status().clone();
        let pose = PoseReport {
            id,
            stamp_ns: kf.stamp_ns,
            lidar_pose: unmirror_se2(&kf.pose, mirrored),
            lidar_covariance: covariance(&kf.pose_information, mirrored),
            map_pose: kf.pose,
            camera_pose: None,
            epoch: status.epoch + self.epoch_offset,
            status,
            source: PoseSource::LidarOnly(why),
            tracks: 0,
            timings: PoseTimings::default(),
            events,
            alignment_changed: false,
        };
        // No layout to skip: the answer does not matter.
        let _ = on_pose(&pose);
        KeyframeReport {
            pose,
            plan: None,
            labels: None,
            layout_skipped: false,
            labels_skipped: false,
        }
    }
}

/// The whole stream: a [`ScanStage`] and a [`KeyframeStage`] in one.
///
/// ```
/// use layoutd_fusion::camera::Intrinsics;
/// use layoutd_dataset::Return;
/// use layoutd_fusion::engine::EngineParams;
/// use layoutd_fusion::pipeline::{FrameRef, Pipeline, PoseSource, Selection};
///
/// let k = Intrinsics { fx: 100.0, fy: 100.0, cx: 79.5, cy: 59.5, skew: 0.0,
///                      width: 160, height: 120 };
/// let mut pipeline = Pipeline::new(EngineParams::new(k), None, Selection::EveryScan);
/// // A square room of 8 m seen from its centre, one return per degree.
/// let returns: Vec<Return> = (0..360)
///     .map(|i| {
///         let a = (i as f64).to_radians();
///         let r = 4.0 / a.cos().abs().max(a.sin().abs());
///         Return { angle: a, range: r, quality: 47 }
///     })
///     .collect();
/// let pixels = vec![128u8; 160 * 120];
/// let frame = FrameRef { pixels: &pixels, width: 160, height: 120 };
/// let report = pipeline.push(&returns, 0, Some(frame), false).unwrap().unwrap();
/// assert_eq!(report.pose.id, 0);
/// assert_eq!(report.pose.source, PoseSource::Fused);
/// assert!(report.plan.is_some());
/// ```
pub struct Pipeline {
    scans: ScanStage,
    keyframes: KeyframeStage,
}

impl Pipeline {
    /// A pipeline from the engine's parameters, starting from a restored
    /// state when there is one (see [`check_restored`]).
    pub fn new(params: EngineParams, prior: Option<EngineState>, selection: Selection) -> Self {
        Self {
            scans: ScanStage::new(&params, selection),
            keyframes: KeyframeStage::new(params, prior),
        }
    }

    /// The two stages, for a daemon that runs them on two threads.
    pub fn split(self) -> (ScanStage, KeyframeStage) {
        (self.scans, self.keyframes)
    }

    /// The per-scan stage.
    pub fn scans(&mut self) -> &mut ScanStage {
        &mut self.scans
    }

    /// The per-keyframe stage.
    pub fn keyframes(&self) -> &KeyframeStage {
        &self.keyframes
    }

    /// The per-keyframe stage, mutable (tuning, realign).
    pub fn keyframes_mut(&mut self) -> &mut KeyframeStage {
        &mut self.keyframes
    }

    /// One revolution with the frame paired with it: `Ok(None)` when the
    /// scan is not a keyframe, an error when it did not register.
    pub fn push(
        &mut self,
        returns: &[Return],
        stamp_ns: u64,
        frame: Option<FrameRef<'_>>,
        labels: bool,
    ) -> Result<Option<KeyframeReport>, EngineError> {
        let Some(kf) = self.scans.track(returns, stamp_ns)? else {
            return Ok(None);
        };
        Ok(Some(self.keyframes.process(&kf, frame, labels, |_| {})))
    }
}

/// Two hypotheses describe the same mounting (a restored prior re-won).
fn same_alignment(a: &Hypothesis, b: &Hypothesis) -> bool {
    a.mirrored == b.mirrored
        && (a.d - b.d).abs() <= 0.05 * a.d.abs().max(0.1)
        && wrap_angle(a.phi - b.phi).abs() <= 2f64.to_radians()
        && (a.o - b.o).norm() <= 0.05
}

/// Checks that a restored state is plausible for this mount and map, beyond
/// [`EngineState::validate`]'s domains: the camera height within the
/// alignment's plausible heights (`align.min_height..=max_height`), its
/// offset from the LiDAR within `align.max_offset`, the heading within
/// (-pi, pi] (the aligner keeps it wrapped), every wall within
/// [`MAX_MAP_EXTENT_M`] of the map's origin. A state that fails would be a
/// prior no new keyframe can confirm, and saved again at shutdown.
///
/// ```
/// use layoutd_fusion::align::AlignParams;
/// use layoutd_fusion::engine::EngineState;
/// use layoutd_fusion::pipeline::check_restored;
///
/// let mut s = EngineState::default();
/// assert!(check_restored(&s, &AlignParams::default()).is_ok());
/// s.walls.push((1, layoutd_fusion::geometry::Segment2::new(
///     nalgebra::Point2::new(0.0, 0.0), nalgebra::Point2::new(1e300, 0.0))));
/// let e = check_restored(&s, &AlignParams::default()).unwrap_err();
/// assert!(e.to_string().starts_with("walls[0]"), "{e}");
/// ```
pub fn check_restored(state: &EngineState, align: &AlignParams) -> Result<(), StateError> {
    let invalid = |key: &str, problem: String| StateError::Invalid {
        key: key.to_string(),
        problem,
    };
    if let Some(h) = &state.alignment {
        if !(align.min_height..=align.max_height).contains(&h.d) {
            return Err(invalid(
                "alignment.d",
                format!(
                    "camera height {} m is outside the plausible mount heights {}..={} m",
                    h.d, align.min_height, align.max_height
                ),
            ));
        }
        if !(..=std::f64::consts::PI + 1e-9).contains(&h.phi.abs()) {
            return Err(invalid(
                "alignment.phi",
                format!("heading {} rad is outside -pi..=pi", h.phi),
            ));
        }
        let o = h.o.norm();
        if !(..=align.max_offset).contains(&o) {
            return Err(invalid(
                "alignment.o",
                format!(
                    "camera offset {o} m from the LiDAR is beyond the plausible {} m",
                    align.max_offset
                ),
            ));
        }
    }
    for (i, (id, s)) in state.walls.iter().enumerate() {
        let coords = [s.a.x, s.a.y, s.b.x, s.b.y];
        // The farthest coordinate; NaN when any is (f64::max would skip it).
        let far = coords.into_iter().map(f64::abs).fold(0.0f64, |m, v| {
            if m.is_nan() || v.is_nan() {
                f64::NAN
            } else {
                m.max(v)
            }
        });
        if !(..=MAX_MAP_EXTENT_M).contains(&far) {
            return Err(invalid(
                &format!("walls[{i}]"),
                format!(
                    "wall {id} reaches {far:.3e} m from the map's origin, beyond the map's \
                     plausible extent of {MAX_MAP_EXTENT_M} m"
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use nalgebra::Vector2;

    fn params() -> EngineParams {
        EngineParams::new(Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 319.5,
            cy: 239.5,
            skew: 0.0,
            width: 640,
            height: 480,
        })
    }

    fn restored() -> EngineState {
        EngineState {
            alignment: Some(Hypothesis {
                d: 0.9,
                phi: -1.5,
                o: Vector2::new(0.08, 0.0),
                mirrored: false,
                r_g: Matrix3::identity(),
            }),
            alignment_evidence: None,
            epoch: 4,
            walls: (0..11)
                .map(|i| {
                    let y = f64::from(i);
                    (i, Segment2::new(Point2::new(0.0, y), Point2::new(1.0, y)))
                })
                .collect(),
            keyframes: 40,
        }
    }

    #[test]
    fn implausible_restored_values_are_named() {
        let a = AlignParams::default();
        assert_eq!(check_restored(&restored(), &a), Ok(()));
        let with = |f: &dyn Fn(&mut EngineState)| {
            let mut s = restored();
            f(&mut s);
            check_restored(&s, &a).expect_err("implausible").to_string()
        };
        let e = with(&|s| s.alignment.as_mut().expect("a").d = 1e9);
        assert!(
            e.starts_with("alignment.d: camera height 1000000000 m"),
            "{e}"
        );
        let e = with(&|s| s.alignment.as_mut().expect("a").o = Vector2::new(1e9, -1e9));
        assert!(e.starts_with("alignment.o:"), "{e}");
        let e = with(&|s| s.alignment.as_mut().expect("a").phi = 1e9);
        assert!(e.starts_with("alignment.phi:"), "{e}");
        let e = with(&|s| s.walls[3].1.b.x = 1e300);
        assert!(e.starts_with("walls[3]: wall 3 reaches 1"), "{e}");
        let e = with(&|s| s.walls[0].1.a.y = f64::NAN);
        assert!(e.starts_with("walls[0]"), "{e}");
    }

    /// Saves keep the restored map until an alignment is confirmed: LiDAR-only
    /// keyframes (no engine) and an unconfirmed restart never overwrite it.
    #[test]
    fn saves_keep_the_restored_map_until_confirmed() {
        let mut stage = KeyframeStage::new(params(), Some(restored()));
        let kf = Keyframe {
            stamp_ns: 1,
            pose: Se2::identity(),
            pose_information: Matrix3::identity(),
            points: Vec::new(),
        };
        for _ in 0..3 {
            stage.process(&kf, None, false, |_| {});
        }
        let s = stage.persisted_state();
        assert_eq!(s.walls, restored().walls);
        assert_eq!(s.epoch, 4);
        assert_eq!(s.alignment, restored().alignment);
        // A realign request drops the restored state, map included.
        stage.force_realign();
        assert!(stage.persisted_state().walls.is_empty());
    }
}
