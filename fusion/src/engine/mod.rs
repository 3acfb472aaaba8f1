//! The whole pipeline per keyframe (docs/design.md §2.3), as two stages so a
//! daemon can run them on separate threads:
//!
//! - [`ScanTracker`] runs on every LiDAR revolution (about 1 ms): filtering and
//!   scan-to-local-map odometry; it decides which scans are keyframes (every
//!   `keyframe_distance` of travel or `keyframe_angle` of turn).
//! - [`KeyframeEngine`] runs on keyframes only: the vision front end (pyramid,
//!   corners, KLT against the previous keyframe, lines, vertical vanishing
//!   point), the recursive-RANSAC alignment, the fused keyframe poses
//!   ([`crate::planar`]: the camera's floor motion fused with ICP by
//!   information over a sliding-window pose graph, docs/design.md §8), the wall
//!   map, the floor plan and the segmentation. The odometry is not changed:
//!   the engine keeps a correction of its poses, and every output (poses,
//!   map, plan, labels) uses the fused pose.
//!
//! Both are pure and deterministic: the offline runner, the daemon, the tests
//! and the benches drive the same code.
//!
//! Output frame: the *world* is the LiDAR map frame (the first keyframe's LiDAR
//! frame), un-mirrored once the alignment has decided the LiDAR's handedness
//! (y flipped for a mirrored LiDAR), z up, floor at z = 0. Until a hypothesis
//! exists the outputs are in the LiDAR map frame as measured.

pub mod layout;
mod segmentation;
mod state;

pub use layout::{FloorPlan, PlanWall};
pub use state::{EngineState, StateError};

use crate::align::{
    self, rransac::BoundaryInput, AlignParams, Aligner, AlignmentStatus, Hypothesis, KeyframeInput,
};
use crate::camera::Intrinsics;
use crate::geometry::{Se2, Segment2};
use crate::lidar::filter::{filter_scan, FilterParams};
use crate::lidar::lines::{extract_lines, LineParams as LidarLineParams};
use crate::lidar::odometry::{LidarOdometry, OdometryError, OdometryParams, OdometryUpdate};
use crate::lidar::wall_map::{WallMap, WallMapParams};
use crate::planar::{
    LoopCloser, LoopOutcome, LoopParams, OdometryKeyframe, PlanarParams, PlanarStep, PlanarTracker,
    VisionInput,
};
use crate::vision::floor_motion::FloorMotionPrior;
use crate::vision::frontend::{Features, Frame, FrontEnd, FrontEndParams};
use crate::vision::topdown::floor_homography;
use crate::vision::GrayView;
use layoutd_dataset::Return;
use nalgebra::{Isometry3, Matrix2, Matrix3, Point2};
use std::time::Instant;
use thiserror::Error;

/// Every tuning parameter of the pipeline.
#[derive(Debug, Clone)]
pub struct EngineParams {
    /// Camera intrinsics (the images are undistorted).
    pub intrinsics: Intrinsics,
    /// LiDAR return filtering.
    pub filter: FilterParams,
    /// Odometry, including the keyframe thresholds.
    pub odometry: OdometryParams,
    /// Wall lines per scan.
    pub lidar_lines: LidarLineParams,
    /// Wall map merging.
    pub wall_map: WallMapParams,
    /// The vision front end.
    pub vision: FrontEndParams,
    /// Alignment (RANSAC budget, thresholds, handedness, hypotheses).
    pub align: AlignParams,
    /// Floor plan extraction.
    pub plan: layout::PlanParams,
    /// Fused planar localisation (camera floor motion + ICP, sliding-window
    /// pose graph; docs/design.md §8). `planar.enabled = false` gives LiDAR-only
    /// poses for comparison.
    pub planar: PlanarParams,
    /// Loop closure over every keyframe (docs/design.md §8.4): on the fused
    /// poses, or on the odometry's when `planar.enabled` is false.
    pub loops: LoopParams,
    /// Segmentation output: `None` disables it; otherwise the label image size.
    pub segmentation_size: Option<(u32, u32)>,
    /// Refine the tracked alignment on the ground-wall boundaries (the
    /// paper's point-to-line step, docs/design.md §6.6). Off by default: on the
    /// paper's scenes it changed nothing or cost segmentation, and it pulls a
    /// restored alignment off before new motion cues constrain it; on the
    /// simulator it improves the camera position but worsens the rotation
    /// (figures: docs/results.md §4).
    pub refine_with_boundaries: bool,
    /// Detect this frame's corners and segments on a second thread while the
    /// KLT runs (the outputs are the same either way; it halves the vision
    /// step's latency on a two-core robot).
    pub parallel_front_end: bool,
}

impl EngineParams {
    /// Defaults for a camera.
    pub fn new(intrinsics: Intrinsics) -> Self {
        Self {
            intrinsics,
            // Returns closer than 0.5 m are the robot's own structure on the
            // paper's platform (seen at 0.25-0.45 m in every scan); they pull
            // ICP towards zero motion in corridors.
            filter: FilterParams {
                min_range: 0.5,
                ..FilterParams::default()
            },
            odometry: OdometryParams::default(),
            lidar_lines: LidarLineParams::default(),
            wall_map: WallMapParams::default(),
            vision: FrontEndParams::default(),
            align: AlignParams::default(),
            plan: layout::PlanParams::default(),
            planar: PlanarParams::default(),
            loops: LoopParams::default(),
            segmentation_size: Some((intrinsics.width, intrinsics.height)),
            refine_with_boundaries: false,
            parallel_front_end: true,
        }
    }
}

/// Why a scan or keyframe could not be used (the state is unchanged).
#[derive(Debug, Error)]
pub enum EngineError {
    /// The scan had too few usable returns or did not register.
    #[error(transparent)]
    Odometry(#[from] OdometryError),
    /// The image could not be used.
    #[error("keyframe {keyframe}: image: {message}")]
    Image {
        /// Keyframe id.
        keyframe: u64,
        /// What was wrong.
        message: String,
    },
}

/// A scan after tracking.
#[derive(Debug, Clone)]
pub struct TrackedScan {
    /// The odometry result (pose, information, degeneracy, keyframe decision).
    pub update: OdometryUpdate,
    /// Filtered points in the LiDAR frame.
    pub points: Vec<Point2<f64>>,
}

impl TrackedScan {
    /// Whether the odometry made this scan a keyframe.
    pub fn is_keyframe(&self) -> bool {
        self.update.keyframe.is_some()
    }
}

/// Stage 1: per-scan filtering and odometry.
#[derive(Debug)]
pub struct ScanTracker {
    filter: FilterParams,
    odometry: LidarOdometry,
}

impl ScanTracker {
    /// A tracker with the pipeline's parameters.
    pub fn new(params: &EngineParams) -> Self {
        Self {
            filter: params.filter.clone(),
            odometry: LidarOdometry::new(params.odometry.clone()),
        }
    }

    /// Changes the keyframe thresholds (live reload).
    pub fn set_keyframe_thresholds(&mut self, distance_m: f64, angle_rad: f64) {
        self.odometry.set_keyframe_thresholds(distance_m, angle_rad);
    }

    /// Filters and registers one revolution.
    pub fn track(&mut self, returns: &[Return]) -> Result<TrackedScan, EngineError> {
        let points = filter_scan(returns, &self.filter);
        let update = self.odometry.process(&points, None)?;
        Ok(TrackedScan { update, points })
    }
}

/// A keyframe handed to stage 2.
#[derive(Debug, Clone)]
pub struct KeyframeData<'a> {
    /// Keyframe id (consecutive from 0).
    pub id: u64,
    /// CLOCK_MONOTONIC ns of the scan (or the dataset index).
    pub stamp_ns: u64,
    /// LiDAR pose in the map.
    pub pose: Se2,
    /// Information of `pose` (x, y, theta).
    pub pose_information: Matrix3<f64>,
    /// Filtered points, LiDAR frame.
    pub points: &'a [Point2<f64>],
    /// The paired camera frame, 8-bit gray at the intrinsics' size.
    pub image: GrayView<'a>,
}

/// The pose half of a keyframe's outputs ([`KeyframeEngine::process_pose`]).
#[derive(Debug, Clone)]
pub struct PoseOutput {
    /// Keyframe id.
    pub id: u64,
    /// Stamp of the keyframe.
    pub stamp_ns: u64,
    /// LiDAR pose in the world (see the module doc).
    pub lidar_pose: Se2,
    /// Covariance of `lidar_pose` (inverse information, regularised).
    pub lidar_covariance: Matrix3<f64>,
    /// Camera pose in the world (`T_world_cam`, OpenCV camera axes), when aligned.
    pub camera_pose: Option<Isometry3<f64>>,
    /// The alignment status after this keyframe.
    pub status: AlignmentStatus,
    /// Tracks that passed the forward-backward check against the previous keyframe.
    pub tracks: usize,
    /// Where the time went (wall clock; not part of the deterministic output).
    pub timings: PoseTimings,
}

/// Wall-clock time of the stages of [`KeyframeEngine::process_pose`], in
/// seconds: what a daemon logs and a bench splits the keyframe by.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PoseTimings {
    /// docs/design.md §5.2: pyramid, corners, KLT (with the floor prior), lines and
    /// the vanishing point.
    pub vision_s: f64,
    /// docs/design.md §8: the camera's floor motion fused with ICP over the window.
    pub localisation_s: f64,
    /// docs/design.md §6.2-§6.5: motion cues, RANSAC and the recursive hypothesis set.
    pub alignment_s: f64,
}

/// The layout half of a keyframe's outputs ([`KeyframeEngine::update_layout`]).
#[derive(Debug, Clone)]
pub struct LayoutOutput {
    /// The floor plan in the world frame.
    pub plan: FloorPlan,
    /// Segmentation labels (0 floor, wall id, 255 unknown) at
    /// `segmentation_size`, when enabled and aligned.
    pub labels: Option<Vec<u8>>,
}

/// What stage 2 produced for a keyframe.
#[derive(Debug, Clone)]
pub struct KeyframeOutput {
    /// Keyframe id.
    pub id: u64,
    /// Stamp of the keyframe.
    pub stamp_ns: u64,
    /// LiDAR pose in the world (see the module doc).
    pub lidar_pose: Se2,
    /// Covariance of `lidar_pose` (inverse information, regularised).
    pub lidar_covariance: Matrix3<f64>,
    /// Camera pose in the world (`T_world_cam`, OpenCV camera axes), when aligned.
    pub camera_pose: Option<Isometry3<f64>>,
    /// The alignment status after this keyframe.
    pub status: AlignmentStatus,
    /// The floor plan in the world frame.
    pub plan: FloorPlan,
    /// Segmentation labels (0 floor, wall id, 255 unknown) at
    /// `segmentation_size`, when enabled and aligned.
    pub labels: Option<Vec<u8>>,
    /// Tracks that passed the forward-backward check against the previous keyframe.
    pub tracks: usize,
}

struct PrevKeyframe {
    pose: Se2,
    frame: Frame,
    /// Its LiDAR points: the free space the next pair's floor tracks must
    /// lie in (`align::free_space`).
    points: Vec<Point2<f64>>,
    /// Its corners (what the next keyframe's KLT tracks) are still to be
    /// detected: [`KeyframeEngine::complete_keyframe`] does it after the
    /// pose is out, `process_pose` before the next KLT at the latest.
    corners_pending: bool,
}

/// Stage 2: per-keyframe vision, alignment, map and layout.
pub struct KeyframeEngine {
    params: EngineParams,
    front_end: FrontEnd,
    aligner: Aligner,
    walls: WallMap,
    plan_builder: layout::PlanBuilder,
    prev: Option<PrevKeyframe>,
    keyframes: u64,
    /// The LiDAR-map pose of the keyframe being processed, set by
    /// `process_pose` and used by `update_layout`.
    map_pose: Se2,
    /// The camera pose of the keyframe being processed, when aligned.
    camera_pose: Option<Isometry3<f64>>,
    /// The fused keyframe pose chain (a correction of the odometry's poses).
    planar: PlanarTracker,
    /// What the fused localisation did with the last keyframe.
    planar_step: Option<PlanarStep>,
    /// The last usable alignment and the keyframe it was usable at (the
    /// camera's floor motion keeps using it for a while when the aligner
    /// briefly loses support).
    held_alignment: Option<(Hypothesis, u64)>,
    /// Loop closure: the pose graph over every keyframe and the correction
    /// it gives the fused poses.
    loops: LoopCloser,
    /// The keyframe's pose before the loop correction (fused, or the
    /// odometry's), set by `process_pose` for `add_to_map`.
    uncorrected_pose: Se2,
    /// What loop closure did with the last keyframe.
    loop_outcome: LoopOutcome,
    /// A map rebuild after a loop closure, in progress.
    rebuild: Option<MapRebuild>,
    /// The floor's motion in the top-down view: the KLT's prior before an
    /// alignment predicts it.
    floor_motion: FloorMotionPrior,
}

/// A wall map and free space being rebuilt from the corrected keyframes.
struct MapRebuild {
    walls: WallMap,
    plan: layout::PlanBuilder,
    /// The next keyframe (index into the loop closer's) to insert.
    next: usize,
}

impl MapRebuild {
    /// An empty map to rebuild into.
    fn new(params: &EngineParams) -> Self {
        Self {
            walls: WallMap::new(params.wall_map.clone()),
            plan: layout::PlanBuilder::new(params.plan.clone()),
            next: 0,
        }
    }
}

impl KeyframeEngine {
    /// A fresh engine.
    pub fn new(params: EngineParams) -> Self {
        let front_end = FrontEnd::new(params.intrinsics, params.vision.clone());
        let aligner = Aligner::new(params.align.clone(), params.intrinsics);
        let walls = WallMap::new(params.wall_map.clone());
        let plan_builder = layout::PlanBuilder::new(params.plan.clone());
        let planar = PlanarTracker::new(params.planar.clone(), params.odometry.icp.clone());
        let loops = LoopCloser::new(params.loops.clone());
        Self {
            params,
            front_end,
            aligner,
            walls,
            plan_builder,
            prev: None,
            keyframes: 0,
            map_pose: Se2::identity(),
            camera_pose: None,
            planar,
            planar_step: None,
            held_alignment: None,
            loops,
            uncorrected_pose: Se2::identity(),
            loop_outcome: LoopOutcome::NotDue,
            rebuild: None,
            floor_motion: FloorMotionPrior::new(),
        }
    }

    /// A fresh engine that starts from a saved state as a prior: the saved
    /// alignment must be confirmed by new keyframes before it is trusted.
    pub fn with_prior(params: EngineParams, state: &EngineState) -> Self {
        let mut e = Self::new(params);
        if let Some(h) = &state.alignment {
            e.aligner = Aligner::new(e.params.align.clone(), e.params.intrinsics)
                .with_prior_evidence(h.clone(), state.alignment_evidence.clone());
        }
        e
    }

    /// The parameters in use.
    pub fn params(&self) -> &EngineParams {
        &self.params
    }

    /// Changes the alignment's tuning live (see [`Aligner::set_tuning`]).
    pub fn set_align_tuning(&mut self, p: AlignParams) {
        self.aligner.set_tuning(p.clone());
        self.params.align = AlignParams {
            handedness: self.params.align.handedness,
            ..p
        };
    }

    /// Drops the current alignment and searches anew (hot re-alignment on request).
    pub fn force_realign(&mut self) {
        self.aligner.force_realign();
        self.held_alignment = None;
    }

    /// The current best alignment.
    pub fn alignment(&self) -> Option<&Hypothesis> {
        self.aligner.best()
    }

    /// What the fused localisation did with the last keyframe (`None` when
    /// disabled or before the first keyframe).
    pub fn planar_step(&self) -> Option<&PlanarStep> {
        self.planar_step.as_ref()
    }

    /// The fused pose (LiDAR map frame, as measured) of an odometry pose
    /// reported after the last keyframe, e.g. a non-keyframe scan's: the last
    /// keyframe's correction applied to it (identity when disabled).
    pub fn correct_pose(&self, odometry_pose: &Se2) -> Se2 {
        let fused = if self.params.planar.enabled {
            self.planar.correct(odometry_pose)
        } else {
            *odometry_pose
        };
        self.loops.correction().compose(&fused)
    }

    /// The loop closure: its graph, counts and correction.
    pub fn loops(&self) -> &LoopCloser {
        &self.loops
    }

    /// What loop closure did with the last keyframe added to the map.
    pub fn loop_outcome(&self) -> &LoopOutcome {
        &self.loop_outcome
    }

    /// The floor plan now, in the world frame (`mirrored`: the handedness to
    /// un-mirror with).
    pub fn plan(&self, mirrored: bool) -> FloorPlan {
        self.plan_builder.plan(&self.walls, mirrored)
    }

    /// The alignment status of the last keyframe.
    pub fn status(&self) -> &AlignmentStatus {
        self.aligner.status()
    }

    /// The wall map (what a saved map's walls and their fits come from).
    pub fn wall_map(&self) -> &WallMap {
        &self.walls
    }

    /// What a restart needs: the alignment and the map.
    pub fn state(&self) -> EngineState {
        EngineState {
            alignment: self.aligner.best().cloned(),
            alignment_evidence: self.aligner.best_tracked().map(|t| t.evidence()),
            epoch: self.aligner.status().epoch,
            walls: self
                .walls
                .walls()
                .iter()
                .map(|w| (w.id, w.segment))
                .collect(),
            keyframes: self.keyframes,
        }
    }

    /// Processes one keyframe: [`Self::process_pose`] then [`Self::update_layout`].
    pub fn process(&mut self, kf: &KeyframeData) -> Result<KeyframeOutput, EngineError> {
        let pose = self.process_pose(kf)?;
        let layout = self.update_layout(kf);
        Ok(KeyframeOutput {
            id: pose.id,
            stamp_ns: pose.stamp_ns,
            lidar_pose: pose.lidar_pose,
            lidar_covariance: pose.lidar_covariance,
            camera_pose: pose.camera_pose,
            status: pose.status,
            plan: layout.plan,
            labels: layout.labels,
            tracks: pose.tracks,
        })
    }

    /// The part of a keyframe its published pose needs (docs/design.md §2.3):
    /// the vision front end, the KLT tracks against the previous keyframe and
    /// the recursive-RANSAC alignment. The map and the layout wait for
    /// [`Self::update_layout`], so a daemon can publish the pose first.
    pub fn process_pose(&mut self, kf: &KeyframeData) -> Result<PoseOutput, EngineError> {
        // The previous keyframe's corners, if its caller did not complete it.
        self.complete_keyframe();
        let t_start = Instant::now();
        let pyramid = self
            .front_end
            .pyramid(&kf.image)
            .map_err(|e| EngineError::Image {
                keyframe: kf.id,
                message: e.to_string(),
            })?;
        let planar = self.params.planar.enabled;
        // KLT prior: the fused prediction when fusing (ICP alone slides
        // along a corridor), else the odometry's motion. It uses the top-down
        // view accumulated before this frame (this frame's vanishing point
        // moves it by hundredths of a degree), so the KLT need not wait for
        // the line detector.
        let lidar_motion = self.prev.as_ref().map(|prev| {
            let predicted = if planar {
                self.planar.predict(&kf.pose, &kf.pose_information)
            } else {
                None
            };
            predicted.unwrap_or_else(|| crate::lidar::motion_between(&prev.pose, &kf.pose))
        });
        // Without an alignment to predict the floor, its motion in the
        // top-down view from the earlier pairs (`vision::floor_motion`).
        let view = self.front_end.top_down();
        let aligned_prior = lidar_motion.and_then(|m| self.floor_prior(&m));
        let floor_motion_prior = match (&view, &lidar_motion) {
            (Some(td), Some(m)) => self.floor_motion.predict(td, m),
            _ => None,
        };
        let prior = aligned_prior.or(floor_motion_prior);
        // The segments of this frame (its vanishing point) on a second
        // thread while the KLT tracks the previous keyframe into its
        // pyramid, the two sharing the KLT's features: the results do not
        // depend on the threads. Its corners are only the next keyframe's
        // KLT's: detected after the pose (`complete_keyframe`).
        let (segments, mut klt) = self.front_end.segments_and_track(
            &pyramid,
            self.prev.as_ref().map(|p| &p.frame),
            prior.as_ref(),
            self.params.parallel_front_end,
        );
        // An alignment that no longer predicts the floor (the camera was
        // knocked, the hypothesis is wrong) starves the tracker: where it
        // kept under a quarter of the features, the floor's own motion is
        // tried too and the pair keeps whichever tracked more.
        if let (Some(prev), Some(alt), Some(tracks)) = (
            self.prev.as_ref(),
            floor_motion_prior.filter(|_| aligned_prior.is_some()),
            klt.as_ref(),
        ) {
            let ok = tracks.iter().filter(|t| t.is_ok()).count();
            if 4 * ok < prev.frame.corners.len() {
                let retried = self.front_end.track_into(&prev.frame, &pyramid, Some(&alt));
                if retried.iter().filter(|t| t.is_ok()).count() > ok {
                    klt = Some(retried);
                }
            }
        }
        let features = Features {
            corners: Vec::new(),
            segments,
        };
        let frame = self.front_end.finish(pyramid, features);
        let t_vision = Instant::now();

        // Alignment over the pair (previous keyframe, this one).
        let mut tracks = 0;
        // The alignment in force before this keyframe: the one the camera's
        // floor motion is computed with.
        if self.aligner.status().usable {
            if let Some(h) = self.aligner.best() {
                self.held_alignment = Some((h.clone(), kf.id));
            }
        }
        let aligned = self.held_alignment.as_ref().and_then(|(h, at)| {
            (kf.id.saturating_sub(*at) <= self.params.planar.hold_alignment_keyframes)
                .then(|| h.clone())
        });
        let mut pair: Option<(Vec<align::Track>, Matrix3<f64>)> = None;
        if let Some(klt) = klt {
            let pairs: Vec<align::Track> = klt
                .iter()
                .filter(|t| t.is_ok())
                .map(|t| {
                    (
                        Point2::new(f64::from(t.p_i.x), f64::from(t.p_i.y)),
                        Point2::new(f64::from(t.p_j.x), f64::from(t.p_j.y)),
                    )
                })
                .collect();
            // The floor's normal from the same tracks: the vertical where
            // the walls give no vanishing point (docs/design.md §6.1). A pair
            // without one (a turn in place, too few floor tracks) adds
            // nothing, which is not an error.
            if let Ok((_, plane)) = self.front_end.observe_floor_motion(&pairs) {
                if let (Some(td), Some(m)) = (&view, &lidar_motion) {
                    self.floor_motion.observe(&plane.h_px, td, m);
                }
            }
            // The axis of the same pair's turn: the vertical whatever the
            // camera sees, where the LiDAR turned enough to observe it.
            if let Some(m) = &lidar_motion {
                let _ = self.front_end.observe_turn(&pairs, m.theta);
            }
            if let Some(td) = self.front_end.top_down() {
                tracks = pairs.len();
                pair = Some((pairs, td.r_g));
            }
        }
        // Fused localisation (docs/design.md §8): the camera's floor motion fused
        // with the ICP motion by information, refined over the window.
        let mut information = kf.pose_information;
        let mut aligner_motion = self.prev.as_ref().map(|p| (p.pose, kf.pose));
        // What of the floor the previous keyframe's LiDAR saw: floor tracks
        // are taken only inside it (`align::free_space`).
        let free_space = self
            .prev
            .as_ref()
            .and_then(|p| align::free_space::RangeProfile::from_points(&p.points));
        if planar {
            let vision = match (&aligner_motion, &pair, &aligned) {
                (Some(_), Some((tracks, _)), Some(h)) => Some(VisionInput {
                    tracks,
                    hypothesis: h,
                    intrinsics: &self.params.intrinsics,
                    free_space: free_space.as_ref(),
                }),
                _ => None,
            };
            let step = self.planar.step(
                &OdometryKeyframe {
                    id: kf.id,
                    pose: kf.pose,
                    pose_information: kf.pose_information,
                    points: kf.points,
                },
                vision,
            );
            self.uncorrected_pose = step.pose;
            information = step.information;
            if self.params.planar.fused_motion_to_aligner {
                if let Some(prev_pose) = step.prev_pose {
                    aligner_motion = Some((prev_pose, step.pose));
                }
            }
            // A pair whose motion nothing measured along ICP's free axis
            // would teach the alignment a wrong scale: left out.
            if step.icp_degenerate.is_some() && !step.visual_used {
                aligner_motion = None;
            }
            self.planar_step = Some(step);
        } else {
            self.uncorrected_pose = kf.pose;
        }
        self.map_pose = self.loops.correction().compose(&self.uncorrected_pose);
        let t_localised = Instant::now();
        if let (Some((pairs, r_g)), Some((from, to))) = (pair, aligner_motion) {
            let mut input = KeyframeInput::from_poses(&from, &to, pairs, r_g);
            input.free_space = free_space.map(std::sync::Arc::new);
            // The vertical's own uncertainty, for the usability gate.
            input.vertical_sd = self
                .front_end
                .vertical_standard_error_deg()
                .map(f64::to_radians);
            if self.params.refine_with_boundaries {
                // Step 6: the image's non-vertical segments are the
                // ground-wall boundary candidates the LiDAR points, projected
                // as floor points, are pulled onto.
                input.boundary = Some(BoundaryInput {
                    lidar_points: kf.points.to_vec(),
                    segments: frame
                        .other
                        .iter()
                        .map(|l| {
                            Segment2::new(
                                Point2::new(f64::from(l.a.x), f64::from(l.a.y)),
                                Point2::new(f64::from(l.b.x), f64::from(l.b.y)),
                            )
                        })
                        .collect(),
                });
            }
            self.aligner.push(input);
        }
        self.prev = Some(PrevKeyframe {
            pose: kf.pose,
            frame,
            points: kf.points.to_vec(),
            corners_pending: true,
        });
        self.keyframes += 1;

        let status = self.aligner.status().clone();
        let best = if status.usable {
            status.best.clone()
        } else {
            None
        };
        let mirrored = best.as_ref().is_some_and(|h| h.mirrored);
        let lidar_pose = align::extrinsic::unmirror_se2(&self.map_pose, mirrored);
        let camera_pose = best.as_ref().map(|h| h.camera_pose_in_map(&self.map_pose));
        self.camera_pose = camera_pose;
        let t_end = Instant::now();
        Ok(PoseOutput {
            id: kf.id,
            stamp_ns: kf.stamp_ns,
            lidar_pose,
            lidar_covariance: covariance(&information, mirrored),
            camera_pose,
            status,
            tracks,
            timings: PoseTimings {
                vision_s: (t_vision - t_start).as_secs_f64(),
                localisation_s: (t_localised - t_vision).as_secs_f64(),
                alignment_s: (t_end - t_localised).as_secs_f64(),
            },
        })
    }

    /// What of a keyframe the next one needs and its pose did not: the
    /// corners the next KLT tracks from this frame. Idempotent; the next
    /// [`Self::process_pose`] calls it too, so skipping it changes nothing
    /// but when the time is spent.
    pub fn complete_keyframe(&mut self) {
        if let Some(prev) = self.prev.as_mut().filter(|p| p.corners_pending) {
            prev.frame.corners = self.front_end.corners(&prev.frame.pyramid);
            prev.corners_pending = false;
        }
    }

    /// The rest of a keyframe after [`Self::process_pose`] (docs/design.md
    /// §7): [`Self::complete_keyframe`], [`Self::add_to_map`] and
    /// [`Self::layout`].
    pub fn update_layout(&mut self, kf: &KeyframeData) -> LayoutOutput {
        self.complete_keyframe();
        self.add_to_map(kf);
        self.layout()
    }

    /// The keyframe's scan into the map at its (fused) pose: wall lines
    /// into the wall map, the scan into the floor plan's free space. What
    /// the next layouts are made of, so it is never skipped.
    pub fn add_to_map(&mut self, kf: &KeyframeData) {
        let lines = extract_lines(kf.points, &self.params.lidar_lines);
        self.walls.insert(&self.map_pose, &lines, kf.id as usize);
        self.plan_builder.add_scan(&self.map_pose, kf.points);
        // Loop closure after the pose is out (docs/design.md §8.4): a
        // closure corrects the next poses and, when keyframes moved, the
        // map is rebuilt from the corrected trajectory.
        let prev = self
            .planar_step
            .as_ref()
            .filter(|_| self.params.planar.enabled)
            .and_then(|s| s.prev_pose);
        let prunes = self.loops.prunes();
        self.loop_outcome = self.loops.add(
            kf.id,
            &self.uncorrected_pose,
            prev.as_ref(),
            &lines,
            kf.points,
        );
        if self.loops.prunes() != prunes && self.rebuild.is_some() {
            // The graph's indices changed under the rebuild: start it again.
            self.rebuild = Some(MapRebuild::new(&self.params));
        }
        if let LoopOutcome::Closed { rebuild: true, .. } = self.loop_outcome {
            let params = &self.params;
            self.rebuild.get_or_insert_with(|| MapRebuild::new(params));
        }
        self.advance_rebuild();
    }

    /// The next keyframes of a rebuild in progress: the wall map and the
    /// plan's free space again from every keyframe at its corrected pose
    /// (the poses as they are when it gets to each), a bounded number per
    /// keyframe; the rebuilt map replaces the live one when it has caught up
    /// (keyframes added meanwhile went into both).
    fn advance_rebuild(&mut self) {
        let Some(r) = self.rebuild.as_mut() else {
            return;
        };
        let n = self.loops.len();
        let end = (r.next + self.params.loops.rebuild_keyframes_per_step.max(1)).min(n);
        for i in r.next..end {
            let (id, pose, scan) = self.loops.keyframe(i);
            match scan {
                Some((lines, points)) => {
                    r.walls.insert(&pose, lines, id as usize);
                    r.plan.add_scan(&pose, points);
                    self.loops.set_built(i, pose);
                }
                None => r.plan.add_path(&pose),
            }
        }
        r.next = end;
        if end < n {
            return;
        }
        if let Some(done) = self.rebuild.take() {
            self.walls = done.walls;
            self.plan_builder = done.plan;
        }
        if self.loops.needs_rebuild() {
            // Keyframes the closures moved after the rebuild had passed them.
            self.rebuild = Some(MapRebuild::new(&self.params));
        }
    }

    /// The floor plan from the map as it stands, and the segmentation when
    /// enabled and aligned: a view of the map that changes nothing, so a
    /// caller that is behind may skip it.
    pub fn layout(&self) -> LayoutOutput {
        let mirrored =
            self.aligner.status().usable && self.aligner.best().is_some_and(|h| h.mirrored);
        let plan = self.plan_builder.plan(&self.walls, mirrored);
        let labels = match (&self.camera_pose, self.params.segmentation_size) {
            (Some(t_world_cam), Some((w, h))) => self.render_labels(&plan, t_world_cam, w, h),
            _ => None,
        };
        LayoutOutput { plan, labels }
    }

    /// Renders the floor plan as seen by a camera at `t_world_cam` into a
    /// `w x h` label image (nearest surface wins).
    pub fn render_labels(
        &self,
        plan: &FloorPlan,
        t_world_cam: &Isometry3<f64>,
        w: u32,
        h: u32,
    ) -> Option<Vec<u8>> {
        layout::render_plan(plan, &self.params.intrinsics.scaled(w, h), t_world_cam)
    }

    /// The floor homography predicted by the current alignment, image i to
    /// image j: the KLT's initial guess, since floor features move by a
    /// hundred pixels or more between keyframes. In the LiDAR frame a floor
    /// point is `x_l = d M p_g + o_l` with `M = S R_phi D` and `o_l = S o`
    /// (`S` mirrors a mirrored LiDAR, `D` turns the top-down view of a proper
    /// `R_g` into the view from above; see [`crate::align`]).
    fn floor_prior(&self, motion: &Se2) -> Option<Matrix3<f64>> {
        // A hypothesis being confirmed (or a restored prior awaiting
        // confirmation) already predicts the floor: without it the pairs
        // that are to confirm it track worse. It is only a starting point.
        let h = self.aligner.prediction()?;
        let td = self.front_end.top_down()?;
        let s = if h.mirrored {
            Matrix2::new(1.0, 0.0, 0.0, -1.0)
        } else {
            Matrix2::identity()
        };
        let dm = if td.r_g.determinant() > 0.0 {
            Matrix2::new(1.0, 0.0, 0.0, -1.0)
        } else {
            Matrix2::identity()
        };
        let m = s * align::extrinsic::rot2(h.phi) * dm;
        let o = s * h.o;
        floor_homography(&td, &motion.rotation(), &motion.translation(), h.d, &m, &o)
    }
}

/// Covariance from information, regularised so a degenerate direction gets a
/// large but finite variance; un-mirrored like the pose. The one definition:
/// [`crate::pipeline`] gives a LiDAR-only pose the same.
pub(crate) fn covariance(info: &Matrix3<f64>, mirrored: bool) -> Matrix3<f64> {
    let reg = info + Matrix3::identity() * 1e-6;
    let mut c = reg
        .try_inverse()
        .unwrap_or_else(|| Matrix3::identity() * 1e6);
    if mirrored {
        // S C S with S = diag(1, -1, -1): y and theta change sign.
        let s = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, -1.0));
        c = s * c * s;
    }
    c
}
