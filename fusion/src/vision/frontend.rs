//! The per-keyframe vision front end: everything docs/design.md §5.2 computes
//! for one frame (pyramid, corners, segments, vertical vanishing point) and
//! for one keyframe pair (forward-backward KLT), with the vertical direction
//! accumulated across frames.

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Matrix3, Point2, Vector3};
use thiserror::Error;

use super::corners::{self, CornerParams};
use super::floor_normal::{floor_plane, FloorNormalError, FloorNormalParams, FloorPlane};
use super::image::GrayView;
use super::klt::{self, KltParams, Track};
use super::lines::{self, LineParams, LineSegment};
use super::pyramid::Pyramid;
use super::topdown::TopDown;
use super::turn_axis::{turn_axis, TurnAxis, TurnAxisError, TurnAxisParams};
use super::vanishing::{
    angle_deg, estimate_vertical_vp, estimate_vertical_vp_joint, split_vertical_global,
    VerticalEstimate, VpAccumulator, VpError, VpParams, VpUpdate,
};
use crate::camera::Intrinsics;

/// Front-end settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontEndParams {
    /// Pyramid levels (KLT uses up to `klt.levels` of them).
    pub pyramid_levels: usize,
    /// Pyramid level the line detector runs on (1 = half size).
    pub line_level: usize,
    /// Corner detector.
    pub corners: CornerParams,
    /// Tracker.
    pub klt: KltParams,
    /// Line detector and vertical split.
    pub lines: LineParams,
    /// Vanishing point and accumulator.
    pub vp: VpParams,
    /// The vertical from the floor's homography (docs/design.md §6.1).
    pub floor: FloorNormalParams,
    /// The floor's normals are accumulated with this gate, degrees: one
    /// pair's normal is a few tenths of a degree less precise than a
    /// frame's vanishing point. The turns' axes use the same gate.
    pub floor_gate_deg: f64,
    /// The vertical from the axis of a turn (docs/design.md §6.1).
    pub turn: TurnAxisParams,
}

impl Default for FrontEndParams {
    fn default() -> Self {
        Self {
            pyramid_levels: 5,
            line_level: 1,
            corners: CornerParams::default(),
            klt: KltParams::default(),
            lines: LineParams::default(),
            vp: VpParams::default(),
            floor: FloorNormalParams::default(),
            floor_gate_deg: 2.0,
            turn: TurnAxisParams::default(),
        }
    }
}

/// Why a frame cannot be processed.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum FrontEndError {
    /// The image does not have the calibrated size.
    #[error("image is {got_w}x{got_h}, the intrinsics are for {want_w}x{want_h}")]
    SizeMismatch {
        /// Image width.
        got_w: usize,
        /// Image height.
        got_h: usize,
        /// Calibrated width.
        want_w: u32,
        /// Calibrated height.
        want_h: u32,
    },
}

/// Everything the front end extracted from one frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Gray pyramid (kept for tracking against the next keyframe).
    pub pyramid: Pyramid,
    /// Corners to track from this frame, level-0 pixels.
    pub corners: Vec<Point2<f32>>,
    /// All detected segments, level-0 pixels.
    pub segments: Vec<LineSegment>,
    /// Vertical segments (vanishing point candidates).
    pub vertical: Vec<LineSegment>,
    /// Other segments (ground-wall boundary candidates).
    pub other: Vec<LineSegment>,
    /// This frame's own vertical estimate, if any.
    pub vertical_estimate: Option<VerticalEstimate>,
    /// Why there is none, if so.
    pub vertical_error: Option<VpError>,
    /// What the estimate did to the accumulated direction.
    pub vp_update: Option<VpUpdate>,
}

/// The least standard error of the floor's vertical, degrees: what is left
/// of a common bias of the pairs' normals. Their mean error over a run's
/// pairs on the simulator is 0.02-0.05 deg (`sim/examples/frontend_diag.rs`);
/// the spread itself is not a floor (a rocking robot's normals really move
/// from pair to pair, and their mean is the mount's).
pub const FLOOR_BIAS_DEG: f64 = 0.05;

/// The floor's accumulator gates at this many times its normals' spread
/// (within 0.5 deg and `floor_gate_deg`): one pair's normal is precise to a
/// tenth of a degree, so a knock of a degree is a change of the mount, not
/// a sample to average ([`VpParams::gate_sigmas`]).
pub const FLOOR_GATE_SIGMAS: f64 = 4.0;

/// Features per unit of KLT work shared between the two threads of
/// [`FrontEnd::features_and_track`]: small enough to balance, large enough
/// that taking one costs nothing.
const KLT_CHUNK: usize = 32;

/// What [`FrontEnd::features`] finds in a frame's pyramid.
#[derive(Debug, Clone)]
pub struct Features {
    /// Corners to track from this frame, level-0 pixels.
    pub corners: Vec<Point2<f32>>,
    /// All detected segments, level-0 pixels.
    pub segments: Vec<LineSegment>,
}

/// The vision front end with its accumulated vertical direction.
#[derive(Debug, Clone)]
pub struct FrontEnd {
    intr: Intrinsics,
    params: FrontEndParams,
    acc: VpAccumulator,
    /// The floor's normals, one per keyframe pair.
    floor: VpAccumulator,
    /// The turns' axes, one per turning keyframe pair.
    turn: VpAccumulator,
    /// Frames finished.
    frames: u64,
    /// When each source of the vertical last accepted a sample and last
    /// declared a change of the mount, by [`Source`].
    events: [SourceEvents; 3],
}

/// The three sources of the vertical (docs/design.md §6.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    /// The vanishing points of the walls' vertical edges.
    Vp = 0,
    /// The floor's homography.
    Floor = 1,
    /// The axes of the robot's turns.
    Turn = 2,
}

/// The frames at which a source last took a sample in and last declared a
/// change of the mount.
#[derive(Debug, Clone, Copy, Default)]
struct SourceEvents {
    accepted_at: Option<u64>,
    changed_at: Option<u64>,
}

impl FrontEnd {
    /// A front end for a calibrated camera.
    pub fn new(intr: Intrinsics, params: FrontEndParams) -> Self {
        let acc = VpAccumulator::new(params.vp.clone());
        let floor = VpAccumulator::new(VpParams {
            gate_deg: params.floor_gate_deg,
            gate_sigmas: Some(FLOOR_GATE_SIGMAS),
            ..params.vp.clone()
        });
        let turn = floor.clone();
        Self {
            intr,
            params,
            acc,
            floor,
            turn,
            frames: 0,
            events: [SourceEvents::default(); 3],
        }
    }

    /// The settings.
    pub fn params(&self) -> &FrontEndParams {
        &self.params
    }

    /// Processes one frame: pyramid, corners, segments, vertical split and
    /// vanishing point (with the accumulated direction as prior; when that
    /// finds nothing or jumps, once more without, so that a knock of any
    /// size is detected). The same as
    /// [`Self::pyramid`], [`Self::features`] and [`Self::finish`] in turn.
    pub fn process(&mut self, img: &GrayView) -> Result<Frame, FrontEndError> {
        let pyramid = self.pyramid(img)?;
        let features = self.features(&pyramid);
        Ok(self.finish(pyramid, features))
    }

    /// The frame's gray pyramid: the first step, which everything else of
    /// the frame (and the KLT from the previous keyframe) reads.
    pub fn pyramid(&self, img: &GrayView) -> Result<Pyramid, FrontEndError> {
        if img.width() != self.intr.width as usize || img.height() != self.intr.height as usize {
            return Err(FrontEndError::SizeMismatch {
                got_w: img.width(),
                got_h: img.height(),
                want_w: self.intr.width,
                want_h: self.intr.height,
            });
        }
        let p = &self.params;
        Ok(Pyramid::build(img, p.pyramid_levels.max(p.line_level + 1)))
    }

    /// Corners and line segments of a frame's pyramid. It only reads the
    /// pyramid and the settings, so it can run on another thread while the
    /// KLT tracks the previous keyframe into the same pyramid.
    pub fn features(&self, pyramid: &Pyramid) -> Features {
        Features {
            corners: self.corners(pyramid),
            segments: self.segments(pyramid),
        }
    }

    /// The corners of [`Self::features`] alone: what the KLT tracks from
    /// this frame into the next keyframe, so a caller may detect them after
    /// this keyframe's outputs are out.
    pub fn corners(&self, pyramid: &Pyramid) -> Vec<Point2<f32>> {
        corners::detect(pyramid, &self.params.corners)
    }

    /// The line segments of [`Self::features`] alone: what this frame's
    /// vanishing point ([`Self::finish`]) needs.
    pub fn segments(&self, pyramid: &Pyramid) -> Vec<LineSegment> {
        let p = &self.params;
        let ll = p.line_level.min(pyramid.num_levels() - 1);
        lines::detect_segments(&pyramid.level(ll), (1u32 << ll) as f32, &p.lines)
    }

    /// The vertical split of the segments and the vanishing point, which
    /// updates the accumulated direction: the last step of a frame.
    pub fn finish(&mut self, pyramid: Pyramid, features: Features) -> Frame {
        let p = &self.params;
        let Features { corners, segments } = features;
        let prior = self.vertical();
        let prior_vp = prior.map(|d| self.intr.k() * d);
        let (mut vertical, mut other) =
            lines::split_vertical(&segments, prior_vp.as_ref(), &p.lines);
        let intr = &self.intr;
        let estimate = |vertical: &[LineSegment], other: &[LineSegment], prior| {
            if p.vp.joint {
                estimate_vertical_vp_joint(vertical, other, intr, prior, &p.vp)
            } else {
                estimate_vertical_vp(vertical, intr, prior, &p.vp)
            }
        };
        let mut result = estimate(&vertical, &other, prior.as_ref());
        // The global search (no window around the accumulated vertical):
        // on the first frames, whenever the window finds no support (the
        // camera may have been knocked by more than `prior_deg`), and
        // whenever the window's estimate jumps away from the accumulated
        // vertical (a knock within the window, or a wrong consensus in it).
        // The accumulator decides what is kept: a frame off the running
        // estimate counts towards a change of the mount only with
        // `change_frames` agreeing frames in a row.
        let jumped = match (&result, &prior) {
            (Ok(e), Some(v)) => angle_deg(&e.direction, v) > p.vp.gate_deg,
            _ => false,
        };
        if result.is_err() || jumped {
            if let Some((v2, o2, r2)) = self.global_vertical(&segments) {
                let better = match &result {
                    Ok(e) => r2.support > e.support,
                    Err(_) => true,
                };
                if better {
                    vertical = v2;
                    other = o2;
                    result = Ok(r2);
                }
            }
        }
        let (vertical_estimate, vertical_error, vp_update) = match result {
            Ok(e) => {
                let u = self.acc.push(&e);
                self.record(Source::Vp, u);
                (Some(e), None, Some(u))
            }
            Err(e) => (None, Some(e), None),
        };
        self.frames += 1;
        Frame {
            pyramid,
            corners,
            segments,
            vertical,
            other,
            vertical_estimate,
            vertical_error,
            vp_update,
        }
    }

    /// The vertical searched without a prior: first among the segments
    /// near the image's y axis (as before any prior exists), then, when
    /// that finds none, among every segment that can be the image of a
    /// vertical within `max_tilt_deg` ([`split_vertical_global`]); the
    /// segments are then split again around the direction found and the
    /// estimate repeated with it as the prior, so the verticals far from
    /// the image centre (which lean towards the vanishing point) count.
    fn global_vertical(
        &self,
        segments: &[LineSegment],
    ) -> Option<(Vec<LineSegment>, Vec<LineSegment>, VerticalEstimate)> {
        let p = &self.params;
        let intr = &self.intr;
        let estimate = |vertical: &[LineSegment], other: &[LineSegment], prior| {
            if p.vp.joint {
                estimate_vertical_vp_joint(vertical, other, intr, prior, &p.vp)
            } else {
                estimate_vertical_vp(vertical, intr, prior, &p.vp)
            }
        };
        let (v1, o1) = lines::split_vertical(segments, None, &p.lines);
        if let Ok(e) = estimate(&v1, &o1, None) {
            return Some((v1, o1, e));
        }
        let (v2, o2) = split_vertical_global(
            segments,
            intr,
            p.vp.max_tilt_deg,
            p.lines.min_vertical_length,
        );
        let coarse = estimate(&v2, &o2, None).ok()?;
        let vp = intr.k() * coarse.direction;
        let (v3, o3) = lines::split_vertical(segments, Some(&vp), &p.lines);
        match estimate(&v3, &o3, Some(&coarse.direction)) {
            Ok(e) => Some((v3, o3, e)),
            Err(_) => Some((v2, o2, coarse)),
        }
    }

    /// Forward-backward KLT of `prev`'s corners into `next`; `prior` is a
    /// floor homography from `prev` pixels to `next` pixels.
    pub fn track(&self, prev: &Frame, next: &Frame, prior: Option<&Matrix3<f64>>) -> Vec<Track> {
        self.track_into(prev, &next.pyramid, prior)
    }

    /// [`Self::track`] into the next frame's pyramid alone, before its
    /// features are known.
    pub fn track_into(
        &self,
        prev: &Frame,
        next: &Pyramid,
        prior: Option<&Matrix3<f64>>,
    ) -> Vec<Track> {
        klt::track(&prev.pyramid, next, &prev.corners, prior, &self.params.klt)
    }

    /// [`Self::features`] of a frame's pyramid and [`Self::track_into`] it
    /// from `prev`, on two threads when `parallel`: one detects the corners
    /// and segments, then both take chunks of the KLT's features in turn
    /// (each feature's forward-backward track is independent of the others),
    /// so the work is shared however the two costs compare. The result is
    /// the same as on one thread, in the same order.
    pub fn features_and_track(
        &self,
        pyramid: &Pyramid,
        prev: Option<&Frame>,
        prior: Option<&Matrix3<f64>>,
        parallel: bool,
    ) -> (Features, Option<Vec<Track>>) {
        self.beside_track(pyramid, prev, prior, parallel, || self.features(pyramid))
    }

    /// [`Self::features_and_track`] with the segments alone: the corners,
    /// which only the next keyframe's KLT reads, are left to
    /// [`Self::corners`] once this keyframe's pose is out.
    pub fn segments_and_track(
        &self,
        pyramid: &Pyramid,
        prev: Option<&Frame>,
        prior: Option<&Matrix3<f64>>,
        parallel: bool,
    ) -> (Vec<LineSegment>, Option<Vec<Track>>) {
        self.beside_track(pyramid, prev, prior, parallel, || self.segments(pyramid))
    }

    /// `side` and the KLT from `prev` into `pyramid`, `side` first on the
    /// helper thread when `parallel` (see [`Self::features_and_track`]).
    fn beside_track<T: Send>(
        &self,
        pyramid: &Pyramid,
        prev: Option<&Frame>,
        prior: Option<&Matrix3<f64>>,
        parallel: bool,
        side: impl FnOnce() -> T + Send,
    ) -> (T, Option<Vec<Track>>) {
        let Some(prev) = prev else {
            return (side(), None);
        };
        if !parallel {
            return (side(), Some(self.track_into(prev, pyramid, prior)));
        }
        let pts = &prev.corners;
        let chunks = pts.len().div_ceil(KLT_CHUNK);
        let next = AtomicUsize::new(0);
        let work = || {
            let mut done = Vec::new();
            loop {
                let c = next.fetch_add(1, Ordering::Relaxed);
                if c >= chunks {
                    return done;
                }
                let part = &pts[c * KLT_CHUNK..((c + 1) * KLT_CHUNK).min(pts.len())];
                let tracks = klt::track(&prev.pyramid, pyramid, part, prior, &self.params.klt);
                done.push((c, tracks));
            }
        };
        let (features, mut parts) = std::thread::scope(|s| {
            let helper = s.spawn(|| {
                let features = side();
                (features, work())
            });
            let mut parts = work();
            let (features, theirs) = helper
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            parts.extend(theirs);
            (features, parts)
        });
        parts.sort_unstable_by_key(|(c, _)| *c);
        let tracks = parts.into_iter().flat_map(|(_, t)| t).collect();
        (features, Some(tracks))
    }

    /// The floor's motion between the previous keyframe and this one (KLT
    /// pixel pairs): one floor normal into its accumulator. Call after
    /// [`Self::finish`] of this frame. Returns what the normal did to the
    /// accumulator and the floor plane it came from (its homography is the
    /// next pair's KLT prior, [`super::floor_motion`]).
    pub fn observe_floor_motion(
        &mut self,
        tracks: &[(Point2<f64>, Point2<f64>)],
    ) -> Result<(VpUpdate, FloorPlane), FloorNormalError> {
        let plane = floor_plane(tracks, &self.intr, &self.params.floor)?;
        let u = self.floor.push(&plane.normal);
        self.record(Source::Floor, u);
        Ok((u, plane))
    }

    /// The axis of the camera's rotation between the previous keyframe and
    /// this one (KLT pixel pairs), over which the LiDAR turned by
    /// `lidar_turn_rad`: one vertical into the turns' accumulator
    /// ([`super::turn_axis`]). Call after [`Self::finish`] of this frame.
    pub fn observe_turn(
        &mut self,
        tracks: &[(Point2<f64>, Point2<f64>)],
        lidar_turn_rad: f64,
    ) -> Result<(VpUpdate, TurnAxis), TurnAxisError> {
        let axis = turn_axis(tracks, &self.intr, lidar_turn_rad, &self.params.turn)?;
        let u = self.turn.push(&axis.vertical);
        self.record(Source::Turn, u);
        Ok((u, axis))
    }

    /// Notes what a sample did to a source's accumulator.
    fn record(&mut self, source: Source, u: VpUpdate) {
        let e = &mut self.events[source as usize];
        if u != VpUpdate::Rejected {
            e.accepted_at = Some(self.frames);
        }
        if u == VpUpdate::Changed {
            e.changed_at = Some(self.frames);
        }
    }

    /// Whether a source's estimate is the vertical now: it has one, and
    /// neither the floor nor the turns have seen the mount change since
    /// the source last took a sample in. A source that merely stops (the
    /// vanishing points on a stretch of plain wall, the turns on a
    /// straight) keeps its estimate; a knock it cannot confirm hands over
    /// to the sources that saw it. The vanishing points' own changes stale
    /// nothing: a chance consensus of edges is likelier than a floor's or
    /// a turn's.
    fn current(&self, source: Source) -> bool {
        let acc = match source {
            Source::Vp => &self.acc,
            Source::Floor => &self.floor,
            Source::Turn => &self.turn,
        };
        if acc.direction().is_none() {
            return false;
        }
        let accepted = self.events[source as usize].accepted_at;
        [Source::Floor, Source::Turn]
            .into_iter()
            .filter(|&o| o != source)
            .all(|o| match (self.events[o as usize].changed_at, accepted) {
                (Some(changed), Some(accepted)) => accepted >= changed,
                (Some(_), None) => false,
                (None, _) => true,
            })
    }

    /// The vertical direction (camera frame, towards the floor) and its
    /// standard error, degrees: the accumulated vanishing points, the
    /// floor's normals and the turns' axes, each with its own precision
    /// (docs/design.md §6.1).
    ///
    /// The most precise current source is the reference; the others that
    /// agree with it within three combined standard errors are averaged
    /// in by inverse variance. One that disagrees carries a bias its own
    /// spread does not show (vanishing points of a few texture streaks that
    /// are not plumb, a floor that is not the dominant plane), and is left
    /// out: a vertical from a blend of contradicting ones would be right
    /// for none. The floor's and the turns' errors are their standard
    /// errors, at least [`FLOOR_BIAS_DEG`].
    fn vertical_and_error(&self) -> Option<(Vector3<f64>, f64)> {
        const MIN_SE_DEG: f64 = 0.01;
        let se = |acc: &VpAccumulator, floor: f64| {
            acc.standard_error_deg()
                .unwrap_or(f64::INFINITY)
                .max(floor)
                .max(MIN_SE_DEG)
        };
        let mut sources: Vec<(Vector3<f64>, f64)> = [
            (Source::Vp, &self.acc, MIN_SE_DEG),
            (Source::Floor, &self.floor, FLOOR_BIAS_DEG),
            (Source::Turn, &self.turn, FLOOR_BIAS_DEG),
        ]
        .into_iter()
        .filter(|(s, _, _)| self.current(*s))
        .filter_map(|(_, acc, floor)| acc.direction().map(|d| (d, se(acc, floor))))
        .collect();
        if sources.is_empty() {
            return self
                .acc
                .direction()
                .map(|d| (d, self.acc.standard_error_deg().unwrap_or(f64::INFINITY)));
        }
        // Stable: among equally (im)precise sources the vanishing points
        // come first, then the floor.
        sources.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (dr, sr) = sources[0];
        if !sr.is_finite() {
            return Some((dr, sr));
        }
        let mut sum = Vector3::zeros();
        let mut info = 0.0;
        for (d, sd) in &sources {
            if !sd.is_finite() || angle_deg(d, &dr) > 3.0 * sr.hypot(*sd) {
                continue;
            }
            let d = if d.dot(&dr) < 0.0 { -d } else { *d };
            let w = sd.powi(-2);
            sum += d * w;
            info += w;
        }
        let d = sum.try_normalize(1e-12)?;
        Some((d, info.sqrt().recip()))
    }

    /// The vertical direction (camera frame, towards the floor): see
    /// [`Self::vertical_and_error`].
    pub fn vertical(&self) -> Option<Vector3<f64>> {
        self.vertical_and_error().map(|(d, _)| d)
    }

    /// The standard error of [`Self::vertical`], degrees.
    pub fn vertical_standard_error_deg(&self) -> Option<f64> {
        self.vertical_and_error()
            .map(|(_, se)| se)
            .filter(|se| se.is_finite())
    }

    /// R_g and H_g (eq. 1) from the vertical direction.
    pub fn top_down(&self) -> Option<TopDown> {
        self.vertical()
            .and_then(|d| TopDown::from_vertical(&self.intr, &d))
    }

    /// The floor normals' accumulator.
    pub fn floor_accumulator(&self) -> &VpAccumulator {
        &self.floor
    }

    /// The turns' axes' accumulator.
    pub fn turn_accumulator(&self) -> &VpAccumulator {
        &self.turn
    }

    /// The accumulator (frames, spread, detected changes).
    pub fn accumulator(&self) -> &VpAccumulator {
        &self.acc
    }
}
