//! The map that survives restarts, on the engine thread (docs/design.md
//! §4.1, §10): which frame poses and layouts are published in, the
//! relocalisation in a restored map, and the map to save.
//!
//! At start a restored map (state file version 3, `state.map`) is
//! relocalised in: poses are published in a fresh session frame
//! (`Localizing`, its own random `map_id`) until a relocalisation attempt
//! ([`layoutd_fusion::map::reloc`]) over the last [`RELOC_KEYFRAMES`]
//! keyframes' scans is unique; from then on they are `Localized`, in the
//! restored map's frame with its `map_id`. An ambiguous answer (a symmetric
//! room) is published as `Ambiguous` and never taken. While localised each
//! keyframe is refined against the map (its drift follows the map); a
//! keyframe the map no longer explains starts global attempts again, and a
//! unique answer elsewhere (the robot carried away) moves the frame.
//!
//! Without a restored map the session's own map is the map: it is saved
//! with the session's id, and the next start relocalises in it. A restored
//! map is never overwritten by a session that did not localise in it
//! (`layoutctl map clear` forgets it).
//!
//! All frames here are the map frames *as measured* (LiDAR frames, not
//! un-mirrored) except where a name says `world`: the published frame,
//! un-mirrored by the alignment's handedness (docs/design.md §4.2).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use layoutd_fusion::align::extrinsic::unmirror_se2;
use layoutd_fusion::engine::{FloorPlan, PlanWall};
use layoutd_fusion::geometry::{wrap_angle, Se2, Segment2};
use layoutd_fusion::lidar::lines::{extract_lines, LineParams};
use layoutd_fusion::lidar::wall_map::{WallMap, WallMapParams};
use layoutd_fusion::map::raster::occupancy;
use layoutd_fusion::map::reloc::{RelocOutcome, RelocParams, Relocaliser};
use layoutd_fusion::map::SavedMap;
use layoutd_ipc::LocalizationState;
use nalgebra::{Isometry3, Matrix3, Point2, Translation3, UnitQuaternion, Vector3};

use super::convert::MapFrame;

/// Keyframes whose scans one relocalisation attempt puts together (by the
/// session's odometry).
pub const RELOC_KEYFRAMES: usize = 3;
/// Attempts at every keyframe at first; after these, every
/// [`RETRY_EVERY`]-th keyframe (a robot outside the map does not pay an
/// attempt per keyframe forever).
const EAGER_ATTEMPTS: u64 = 10;
const RETRY_EVERY: u64 = 5;
/// A user's pose is searched within this radius (m) and angle (rad).
const GUESS_RADIUS: f64 = 1.0;
const GUESS_ANGLE: f64 = 0.5;
/// While localised: a refinement that moves the pose more than this is not
/// followed (it is not drift); the share of points on walls below
/// [`LOST_INLIERS`] starts global attempts again.
const TRACK_MAX_STEP: f64 = 0.2;
const TRACK_MAX_TURN: f64 = 0.05;
const LOST_INLIERS: f64 = 0.3;
/// A unique answer this far (m, rad) from the tracked pose moves the frame.
const MOVED_DISTANCE: f64 = 0.3;
const MOVED_ANGLE: f64 = 0.087;
/// Resolution of a Nav2 export, metres.
pub const NAV2_RESOLUTION: f64 = 0.05;

/// What the keeper did at a keyframe, for the log.
#[derive(Debug, Clone, PartialEq)]
pub enum MapEvent {
    /// Localised in the restored map.
    Localized {
        /// LiDAR pose in the map (as measured).
        pose: Se2,
        /// Mean likelihood of the match.
        score: f64,
        /// From a user's pose.
        from_guess: bool,
    },
    /// Two distinct poses explain the scans: not taken.
    Ambiguous {
        /// The best, and the best distinct one.
        best: Se2,
        /// The best distinct pose.
        second: Se2,
        /// Their scores.
        scores: (f64, f64),
    },
    /// Nothing in the map explains the scans.
    NotFound {
        /// Best score seen.
        score: f64,
    },
    /// A unique answer away from the tracked pose: the robot was moved.
    Moved {
        /// The new pose.
        pose: Se2,
    },
}

/// Export formats of `layoutctl map export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    /// Nav2 map_server: `map.pgm` + `map.yaml`.
    Nav2,
    /// `floorplan.json` (the offline runner's format).
    Floorplan,
    /// `floorplan.svg`.
    Svg,
}

/// Why the map commands failed.
#[derive(Debug, thiserror::Error)]
pub enum MapCommandError {
    /// No map to export or localise in.
    #[error("no map yet: {0}")]
    NoMap(&'static str),
    /// The export could not be written.
    #[error("cannot export to {}: {message}", dir.display())]
    Export {
        /// The output directory.
        dir: PathBuf,
        /// What failed.
        message: String,
    },
}

/// The map state of the engine thread.
pub struct MapKeeper {
    restored: Option<SavedMap>,
    reloc: Option<Relocaliser>,
    session: MapFrame,
    /// `T_map_session` (as measured), once localised.
    t_map_session: Option<Se2>,
    state: LocalizationState,
    recent: VecDeque<(Se2, Vec<Point2<f64>>)>,
    /// A user's pose (map frame as measured) to localise near.
    guess: Option<Se2>,
    attempts: u64,
    since_attempt: u64,
    /// Keyframes since the map stopped explaining the scans (0: it does).
    unexplained: u64,
    /// What [`Self::check`] found of the keyframe [`Self::observe`] is
    /// given next (`None`: not checked).
    checked: Option<bool>,
    /// Keyframe poses of this session: session frame.
    session_keyframes: SavedMap,
    /// Keyframes added to the restored map while localised (map frame).
    added: Vec<Se2>,
    /// The restored map's walls, continued with the walls seen while
    /// localised, each keyframe's at its own localised pose (map frame): a
    /// restored wall is refitted with them from its saved moments as the
    /// uninterrupted run would have refitted it. Mapping the session's wall
    /// map with one transform instead would rotate what was seen early by
    /// however far the session odometry turned against the map since.
    localised_walls: WallMap,
    last_event: Option<MapEvent>,
}

impl MapKeeper {
    /// The keeper of a start: `restored` is the saved map, if any.
    pub fn new(restored: Option<SavedMap>) -> Self {
        let session = MapFrame::new_session();
        let reloc = restored
            .as_ref()
            .map(|m| Relocaliser::new(&m.wall_segments(), RelocParams::default()))
            .filter(Relocaliser::has_map);
        if let (Some(m), None) = (&restored, &reloc) {
            tracing::warn!(
                map_id = format_args!("{:016x}", m.map_id),
                walls = m.walls.len(),
                "the restored map has no walls to relocalise against: it is kept, \
                 poses stay in the session frame (layoutctl map clear to start a new map)"
            );
        }
        let state = if reloc.is_some() {
            LocalizationState::Localizing
        } else {
            LocalizationState::Session
        };
        let localised_walls = restored.as_ref().map_or_else(
            || WallMap::new(WallMapParams::default()),
            |m| WallMap::restore(WallMapParams::default(), &m.walls, &m.wall_fits),
        );
        Self {
            restored,
            reloc,
            session,
            t_map_session: None,
            state,
            recent: VecDeque::new(),
            guess: None,
            attempts: 0,
            since_attempt: 0,
            unexplained: 0,
            checked: None,
            session_keyframes: SavedMap::new(session.map_id),
            added: Vec::new(),
            localised_walls,
            last_event: None,
        }
    }

    /// The frame poses and layouts are published in now.
    pub fn frame(&self) -> MapFrame {
        match (&self.restored, self.localised()) {
            (Some(m), Some(_)) => MapFrame {
                map_id: m.map_id,
                localization: LocalizationState::Localized,
            },
            (Some(_), None) if self.t_map_session.is_some() => MapFrame {
                // Lost while localised: the session frame until found again.
                map_id: self.session.map_id,
                localization: LocalizationState::Localizing,
            },
            _ => MapFrame {
                map_id: self.session.map_id,
                localization: self.state,
            },
        }
    }

    /// `T_map_session` while the map explains the scans.
    fn localised(&self) -> Option<Se2> {
        self.t_map_session.filter(|_| self.unexplained == 0)
    }

    /// The restored map's id, if one was restored (and not cleared).
    pub fn restored_id(&self) -> Option<u64> {
        self.restored.as_ref().map(|m| m.map_id)
    }

    /// What the last attempt or check found.
    pub fn last_event(&self) -> Option<&MapEvent> {
        self.last_event.as_ref()
    }

    /// The published frame's transform from the session's world frame
    /// (un-mirrored by `mirrored`), `None` while not localised.
    pub fn world_transform(&self, mirrored: bool) -> Option<Se2> {
        self.localised().map(|t| unmirror_se2(&t, mirrored))
    }

    /// One keyframe before its pose is published (`map_pose` the session
    /// pose as measured, `points` its scan, LiDAR frame): while localised,
    /// refines it against the map and decides whether the map still
    /// explains it. One it does not is published in the session frame as
    /// `localizing` (a robot carried elsewhere must not publish its old
    /// frame as `localized`); [`Self::observe`] then looks for it. About a
    /// millisecond (one refinement); a no-op when not localised.
    pub fn check(&mut self, map_pose: Se2, points: &[Point2<f64>]) {
        self.checked = None;
        let (Some(reloc), Some(t)) = (self.reloc.as_ref(), self.t_map_session) else {
            return;
        };
        // Tracked against the map as this session has grown it: a scan's
        // points on structure the restored map lacks then meet the walls
        // they are, not the nearest restored one (which pulled a session
        // 4 deg off over 5 m; docs/results.md §15). Explained: most points
        // on walls after a correction the odometry's drift allows. Tried
        // while lost too (a scan hidden by people for a keyframe).
        let predicted = t.compose(&map_pose);
        let grown: Vec<Segment2> = self
            .localised_walls
            .walls()
            .iter()
            .map(|w| w.segment)
            .collect();
        let explained = match reloc.refine_with(&grown, points, &predicted) {
            Some((pose, inliers)) if inliers >= LOST_INLIERS => {
                let step = (pose.x - predicted.x).hypot(pose.y - predicted.y);
                let ok = step <= TRACK_MAX_STEP
                    && wrap_angle(pose.theta - predicted.theta).abs() <= TRACK_MAX_TURN;
                if ok {
                    self.t_map_session = Some(pose.compose(&map_pose.inverse()));
                }
                ok
            }
            _ => false,
        };
        if explained {
            self.unexplained = 0;
        } else if self.unexplained == 0 {
            self.unexplained = 1;
        }
        self.checked = Some(explained);
    }

    /// One keyframe after its pose was published (the same `map_pose` and
    /// `points` as [`Self::check`], which runs first; without it the check
    /// is made here). `may_attempt`: the engine is not behind (an attempt
    /// costs tens of ms).
    pub fn observe(
        &mut self,
        map_pose: Se2,
        points: &[Point2<f64>],
        may_attempt: bool,
    ) -> Option<MapEvent> {
        if self.checked.is_none() {
            self.check(map_pose, points);
        }
        let explained = self.checked.take();
        self.session_keyframes.push_keyframe(map_pose);
        self.recent.push_back((map_pose, points.to_vec()));
        while self.recent.len() > RELOC_KEYFRAMES {
            self.recent.pop_front();
        }
        let reloc = self.reloc.as_ref()?;
        if let Some(t) = self.t_map_session {
            let map_now = t.compose(&map_pose);
            if explained == Some(true) {
                add_localised(
                    &mut self.localised_walls,
                    self.added.len(),
                    &map_now,
                    points,
                );
                self.added.push(map_now);
                return None;
            }
            // Lost: the keyframe is not added to the map (its pose in the
            // map is unknown).
            if self.unexplained == 1 {
                // The scans before do not go with this one (the robot may
                // have been carried): attempts start from it, then join the
                // next ones by the odometry.
                while self.recent.len() > 1 {
                    self.recent.pop_front();
                }
            }
            let lost = self.unexplained;
            self.unexplained += 1;
            // An attempt at each of the first keyframes after the loss, then
            // every RETRY_EVERY-th.
            let due = lost <= RELOC_KEYFRAMES as u64 || lost.is_multiple_of(RETRY_EVERY);
            if !may_attempt || !due {
                return None;
            }
            let out = reloc.localise(&self.stacked());
            let RelocOutcome::Localized(m) = out else {
                return None;
            };
            let far = (m.pose.x - map_now.x).hypot(m.pose.y - map_now.y) > MOVED_DISTANCE
                || wrap_angle(m.pose.theta - map_now.theta).abs() > MOVED_ANGLE;
            self.t_map_session = Some(m.pose.compose(&map_pose.inverse()));
            self.unexplained = 0;
            add_localised(&mut self.localised_walls, self.added.len(), &m.pose, points);
            self.added.push(m.pose);
            let e = if far {
                MapEvent::Moved { pose: m.pose }
            } else {
                MapEvent::Localized {
                    pose: m.pose,
                    score: m.score,
                    from_guess: false,
                }
            };
            self.last_event = Some(e.clone());
            return Some(e);
        }
        self.since_attempt += 1;
        let due = self.guess.is_some()
            || self.attempts < EAGER_ATTEMPTS
            || self.since_attempt >= RETRY_EVERY;
        if !may_attempt || !due {
            return None;
        }
        self.attempts += 1;
        self.since_attempt = 0;
        let stacked = self.stacked();
        let from_guess = self.guess.is_some();
        let out = match &self.guess {
            Some(g) => reloc.localise_near(&stacked, g, GUESS_RADIUS, GUESS_ANGLE),
            None => reloc.localise(&stacked),
        };
        let e = match out {
            RelocOutcome::Localized(m) => {
                self.t_map_session = Some(m.pose.compose(&map_pose.inverse()));
                self.state = LocalizationState::Localized;
                self.guess = None;
                add_localised(&mut self.localised_walls, self.added.len(), &m.pose, points);
                self.added.push(m.pose);
                MapEvent::Localized {
                    pose: m.pose,
                    score: m.score,
                    from_guess,
                }
            }
            RelocOutcome::Ambiguous { best, second } => {
                self.state = LocalizationState::Ambiguous;
                MapEvent::Ambiguous {
                    best: best.pose,
                    second: second.pose,
                    scores: (best.score, second.score),
                }
            }
            RelocOutcome::NotFound { best_score } => {
                self.state = LocalizationState::Localizing;
                MapEvent::NotFound { score: best_score }
            }
        };
        self.last_event = Some(e.clone());
        Some(e)
    }

    /// The recent keyframes' points in the newest one's frame.
    fn stacked(&self) -> Vec<Point2<f64>> {
        let Some((newest, _)) = self.recent.back() else {
            return Vec::new();
        };
        let inv = newest.inverse();
        self.recent
            .iter()
            .flat_map(|(p, pts)| {
                let t = inv.compose(p);
                pts.iter().map(move |q| t.apply(*q))
            })
            .collect()
    }

    /// `layoutctl localize --pose`: localise near `world_pose` (the
    /// published frame of the restored map, un-mirrored by `mirrored`) at
    /// the next keyframe, dropping the current localisation.
    pub fn localise_at(&mut self, world_pose: Se2, mirrored: bool) -> Result<(), MapCommandError> {
        if self.reloc.is_none() {
            return Err(MapCommandError::NoMap(
                "no saved map was restored to localise in (the session's own map is the frame)",
            ));
        }
        self.guess = Some(unmirror_se2(&world_pose, mirrored));
        self.t_map_session = None;
        self.state = LocalizationState::Localizing;
        Ok(())
    }

    /// `layoutctl map clear`: forget the restored map; the session's own
    /// map is the map from now on (and is what the next save writes).
    pub fn clear(&mut self) {
        self.restored = None;
        self.reloc = None;
        self.t_map_session = None;
        self.guess = None;
        self.added.clear();
        self.localised_walls = WallMap::new(WallMapParams::default());
        self.state = LocalizationState::Session;
        self.last_event = None;
    }

    /// The map to save: the restored one (with the keyframes and walls
    /// added while localised in it), or else the session's own, built from
    /// the engine's `walls` and the last floor plan (`plan`, world frame, and
    /// whether it was un-mirrored), with `corrected` as its keyframe poses
    /// when loop closure has corrected them since they were published (map
    /// frame as measured). `None` when there is nothing yet.
    pub fn persisted(
        &self,
        walls: &WallMap,
        plan: Option<&(FloorPlan, bool)>,
        mirrored: Option<bool>,
        corrected: Option<&[Se2]>,
    ) -> Option<SavedMap> {
        if let Some(m) = &self.restored {
            let mut m = m.clone();
            for k in &self.added {
                m.push_keyframe(*k);
            }
            // What this session saw of the walls while localised, in the
            // map's frame, has been merged into the restored walls (one map
            // across restarts); unchanged when it never localised.
            m.walls = wall_segments(&self.localised_walls);
            m.wall_fits = self.localised_walls.fits();
            return Some(m);
        }
        if walls.walls().is_empty() {
            return None;
        }
        let mut m = self.session_keyframes.clone();
        if let Some(poses) = corrected {
            let seen = m.keyframes_seen;
            m.keyframes.clear();
            for p in poses {
                m.push_keyframe(*p);
            }
            m.keyframes_seen = seen.max(poses.len() as u64);
        }
        m.mirrored = mirrored;
        m.walls = wall_segments(walls);
        m.wall_fits = walls.fits();
        if let Some((p, plan_mirrored)) = plan {
            // Back to the map frame as measured (mirroring is an involution).
            let back = |q: &Point2<f64>| {
                if *plan_mirrored {
                    Point2::new(q.x, -q.y)
                } else {
                    *q
                }
            };
            m.plan_walls = p
                .walls
                .iter()
                .map(|w| (w.id, Segment2::new(back(&w.segment.a), back(&w.segment.b))))
                .collect();
            m.corners = p.corners.iter().map(back).collect();
            m.region = p.region.iter().map(back).collect();
        }
        Some(m)
    }

    /// One line for `layoutctl map info`.
    pub fn info(&self, saved: Option<&SavedMap>) -> String {
        let f = self.frame();
        let state = match f.localization {
            LocalizationState::Session => "session",
            LocalizationState::Localizing => "localizing",
            LocalizationState::Localized => "localized",
            LocalizationState::Ambiguous => "ambiguous",
        };
        let mut s = format!("frame {:016x} {state}", f.map_id);
        match saved {
            Some(m) => s.push_str(&format!(
                ", map {:016x}: {} walls, {} plan walls, {} region vertices, {} keyframes ({} seen)",
                m.map_id,
                m.walls.len(),
                m.plan_walls.len(),
                m.region.len(),
                m.keyframes.len(),
                m.keyframes_seen
            )),
            None => s.push_str(", no map yet"),
        }
        if let Some(r) = self.restored_id() {
            s.push_str(&format!(", restored {r:016x}"));
        }
        s.push_str(&format!(", {} attempts", self.attempts));
        s
    }
}

/// A keyframe's walls (`points`, LiDAR frame) into `walls` at its map pose.
fn add_localised(walls: &mut WallMap, keyframe: usize, map_pose: &Se2, points: &[Point2<f64>]) {
    let lines = extract_lines(points, &LineParams::default());
    walls.insert(map_pose, &lines, keyframe);
}

/// A wall map's walls as a saved map keeps them: id and extent.
fn wall_segments(walls: &WallMap) -> Vec<(u32, Segment2)> {
    walls.walls().iter().map(|w| (w.id, w.segment)).collect()
}

/// A floor plan moved by `t` (world frames).
pub fn transform_plan(plan: &FloorPlan, t: &Se2) -> FloorPlan {
    FloorPlan {
        walls: plan
            .walls
            .iter()
            .map(|w| PlanWall {
                id: w.id,
                segment: w.segment.transformed(t),
                support: w.support,
            })
            .collect(),
        corners: plan.corners.iter().map(|c| t.apply(*c)).collect(),
        region: plan.region.iter().map(|c| t.apply(*c)).collect(),
    }
}

/// A covariance (x, y, theta) turned by `theta`.
pub fn rotate_covariance(c: &Matrix3<f64>, theta: f64) -> Matrix3<f64> {
    let (s, co) = theta.sin_cos();
    let r = Matrix3::new(co, -s, 0.0, s, co, 0.0, 0.0, 0.0, 1.0);
    r * c * r.transpose()
}

/// A planar motion as a 3D isometry about z.
pub fn isometry_of(t: &Se2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), t.theta),
    )
}

/// A pose message moved from the session's world frame into the map's by
/// `t` (from [`MapKeeper::world_transform`]): the LiDAR pose, its
/// covariance (turned) and the camera pose.
pub fn localise_message(m: &mut layoutd_ipc::AlignedPose, t: &Se2) {
    let [x, y, th] = m.lidar_pose;
    let p = t.compose(&Se2::new(x, y, th));
    m.lidar_pose = [p.x, p.y, p.theta];
    let c = rotate_covariance(&Matrix3::from_row_slice(&m.lidar_covariance), t.theta);
    for r in 0..3 {
        for k in 0..3 {
            m.lidar_covariance[r * 3 + k] = c[(r, k)];
        }
    }
    if m.camera_valid != 0 {
        let [cx, cy, cz] = m.camera_position;
        let [qi, qj, qk, qw] = m.camera_orientation;
        let cam = Isometry3::from_parts(
            Translation3::new(cx, cy, cz),
            UnitQuaternion::new_normalize(nalgebra::Quaternion::new(qw, qi, qj, qk)),
        );
        let moved = isometry_of(t) * cam;
        let v = moved.translation.vector;
        m.camera_position = [v.x, v.y, v.z];
        let q = moved.rotation;
        m.camera_orientation = [q.i, q.j, q.k, q.w];
    }
}

/// The saved map's floor plan in its world frame (un-mirrored by its
/// handedness), and its keyframes.
fn world_plan(m: &SavedMap) -> (FloorPlan, Vec<(u64, Se2)>) {
    let mirrored = m.mirrored.unwrap_or(false);
    let p = |q: &Point2<f64>| {
        if mirrored {
            Point2::new(q.x, -q.y)
        } else {
            *q
        }
    };
    let plan = FloorPlan {
        walls: m
            .plan_walls
            .iter()
            .map(|(id, s)| PlanWall {
                id: *id,
                segment: Segment2::new(p(&s.a), p(&s.b)),
                support: 0,
            })
            .collect(),
        corners: m.corners.iter().map(p).collect(),
        region: m.region.iter().map(p).collect(),
    };
    let poses = m
        .keyframes
        .iter()
        .enumerate()
        .map(|(i, k)| (i as u64, unmirror_se2(k, mirrored)))
        .collect();
    (plan, poses)
}

/// Writes the map in `format` into `dir` (created); the files written.
pub fn export(
    m: &SavedMap,
    format: ExportFormat,
    dir: &Path,
) -> Result<Vec<PathBuf>, MapCommandError> {
    let fail = |message: String| MapCommandError::Export {
        dir: dir.to_path_buf(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(format!("creating the directory: {e}")))?;
    let (plan, poses) = world_plan(m);
    match format {
        ExportFormat::Nav2 => {
            let walls: Vec<Segment2> = plan.walls.iter().map(|w| w.segment).collect();
            let o = occupancy(&plan.region, &walls, NAV2_RESOLUTION, 0.5)
                .map_err(|e| fail(e.to_string()))?;
            let pgm = dir.join("map.pgm");
            let yaml = dir.join("map.yaml");
            std::fs::write(&pgm, o.to_pgm())
                .map_err(|e| fail(format!("writing {}: {e}", pgm.display())))?;
            std::fs::write(&yaml, o.nav2_yaml("map.pgm"))
                .map_err(|e| fail(format!("writing {}: {e}", yaml.display())))?;
            Ok(vec![pgm, yaml])
        }
        ExportFormat::Floorplan => {
            crate::offline::write_floorplan(dir, &plan).map_err(|e| fail(format!("{e:#}")))?;
            Ok(vec![dir.join("floorplan.json")])
        }
        ExportFormat::Svg => {
            crate::offline::write_floorplan_svg(dir, &plan, &poses)
                .map_err(|e| fail(format!("{e:#}")))?;
            Ok(vec![dir.join("floorplan.svg")])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall map holding `walls` (as restored from a map without fits).
    fn walls_of(walls: &[(u32, Segment2)]) -> WallMap {
        WallMap::restore(WallMapParams::default(), walls, &[])
    }

    fn room() -> Vec<(u32, Segment2)> {
        let v = [
            (0.0, 0.0),
            (7.0, 0.0),
            (7.0, 3.0),
            (3.0, 3.0),
            (3.0, 6.0),
            (0.0, 6.0),
        ];
        (0..v.len())
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                (
                    i as u32 + 1,
                    Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1)),
                )
            })
            .collect()
    }

    fn scan(walls: &[(u32, Segment2)], pose: &Se2) -> Vec<Point2<f64>> {
        (0..720)
            .filter_map(|i| {
                let a = (i as f64 * 0.5).to_radians();
                let dir = nalgebra::Vector2::new((pose.theta + a).cos(), (pose.theta + a).sin());
                let o = Point2::new(pose.x, pose.y);
                let t = walls
                    .iter()
                    .filter_map(|(_, s)| {
                        let e = s.b - s.a;
                        let den = dir.x * e.y - dir.y * e.x;
                        if den == 0.0 {
                            return None;
                        }
                        let q = s.a - o;
                        let t = (q.x * e.y - q.y * e.x) / den;
                        let u = (q.x * dir.y - q.y * dir.x) / den;
                        (t > 1e-9 && (0.0..=1.0).contains(&u)).then_some(t)
                    })
                    .fold(f64::INFINITY, f64::min);
                t.is_finite().then(|| Point2::new(t * a.cos(), t * a.sin()))
            })
            .collect()
    }

    /// A restart in a saved map: `Localizing` in a session frame, then
    /// `Localized` in the map's frame with its id; the saved map keeps its
    /// id and grows the keyframes localised in it; a clear makes the
    /// session's map the map.
    #[test]
    fn a_restored_map_is_localised_in_then_kept() {
        let mut saved = SavedMap::new(0x5eed);
        saved.walls = room();
        let mut k = MapKeeper::new(Some(saved.clone()));
        assert_eq!(k.frame().localization, LocalizationState::Localizing);
        assert_ne!(k.frame().map_id, 0x5eed);
        // The robot restarted at (1.5, 1.2, 0.3) of the map: its session
        // frame starts there.
        let start = Se2::new(1.5, 1.2, 0.3);
        let e = k.observe(Se2::identity(), &scan(&room(), &start), true);
        assert!(matches!(e, Some(MapEvent::Localized { .. })), "{e:?}");
        assert_eq!(
            k.frame(),
            MapFrame {
                map_id: 0x5eed,
                localization: LocalizationState::Localized
            }
        );
        let t = k.world_transform(false).expect("localised");
        assert!(
            (t.x - 1.5).abs() < 0.01 && (t.y - 1.2).abs() < 0.01,
            "{t:?}"
        );
        // Moving on: tracked.
        let step = Se2::new(0.3, 0.0, 0.1);
        let e = k.observe(step, &scan(&room(), &start.compose(&step)), true);
        assert_eq!(e, None);
        let m = k
            .persisted(&walls_of(&[]), None, None, None)
            .expect("the restored map");
        assert_eq!(m.map_id, 0x5eed);
        assert_eq!(m.keyframes.len(), 2);
        assert!(m.validate().is_ok());
        // Localising at a given pose.
        k.localise_at(Se2::new(1.4, 1.3, 0.25), false)
            .expect("a map");
        assert_eq!(k.frame().localization, LocalizationState::Localizing);
        let e = k.observe(step, &scan(&room(), &start.compose(&step)), true);
        assert!(
            matches!(
                e,
                Some(MapEvent::Localized {
                    from_guess: true,
                    ..
                })
            ),
            "{e:?}"
        );
        // Carried elsewhere: the map no longer explains the scans where
        // the odometry says the robot is; a unique answer moves the frame.
        let carried = Se2::new(5.6, 1.6, -1.2);
        let e = k.observe(step, &scan(&room(), &carried), true);
        match e {
            Some(MapEvent::Moved { pose }) => {
                assert!((pose.x - 5.6).hypot(pose.y - 1.6) < 0.02, "{pose:?}")
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(k.frame().localization, LocalizationState::Localized);
        let t = k.world_transform(false).expect("localised");
        let here = t.compose(&step);
        assert!((here.x - 5.6).hypot(here.y - 1.6) < 0.02, "{here:?}");
        // Clear: the session's map is the map.
        k.clear();
        assert_eq!(k.frame().localization, LocalizationState::Session);
        assert!(k.localise_at(Se2::identity(), false).is_err());
        let m = k
            .persisted(&walls_of(&room()), None, Some(false), None)
            .expect("session map");
        assert_eq!(m.map_id, k.frame().map_id);
        assert_eq!(m.keyframes.len(), 4);
    }

    /// A restart that sees more than the map had: a wall seen further
    /// along is extended, a new wall is added with a new id, the walls seen
    /// again where they were mapped are refitted and stay there.
    #[test]
    fn a_restored_map_grows_with_what_the_session_saw() {
        // The saved map knew wall 1 (y = 0) only up to x = 5; the room also
        // has a partition the map never saw.
        let mut saved = SavedMap::new(0x5eed);
        saved.walls = room();
        saved.walls[0].1 = Segment2::new(Point2::new(0.0, 0.0), Point2::new(5.0, 0.0));
        let before = saved.walls.clone();
        let partition = Segment2::new(Point2::new(1.5, 3.6), Point2::new(1.5, 5.0));
        let mut world = room();
        world.push((7, partition));
        let mut k = MapKeeper::new(Some(saved));
        // Localised at the first keyframe (session pose identity), then a
        // second keyframe 2.5 m on: each keyframe's walls go into the map
        // at its localised pose.
        let start = Se2::new(1.5, 1.2, 0.3);
        let e = k.observe(Se2::identity(), &scan(&world, &start), true);
        assert!(matches!(e, Some(MapEvent::Localized { .. })), "{e:?}");
        let next = Se2::new(4.0, 1.0, 0.0);
        let _ = k.observe(start.inverse().compose(&next), &scan(&world, &next), true);
        let m = k
            .persisted(&walls_of(&[]), None, None, None)
            .expect("the restored map");
        assert_eq!(m.map_id, 0x5eed);
        assert_eq!(m.walls.len(), before.len() + 1, "{:?}", m.walls);
        let w1 = m.walls.iter().find(|(id, _)| *id == 1).expect("wall 1").1;
        assert!((w1.a - Point2::new(0.0, 0.0)).norm() < 0.02, "{w1:?}");
        // Extended to the corner (line fits stop a few cm short of one).
        assert!(
            w1.b.x > 6.8 && w1.b.x < 7.05 && w1.b.y.abs() < 0.02,
            "extended: {w1:?}"
        );
        // The other walls, seen again where they were mapped, stay there
        // (refitted with the new observations, which agree).
        for (id, w) in &before[1..] {
            let now = m.walls.iter().find(|(i, _)| i == id).expect("kept").1;
            assert!(
                (now.a - w.a).norm() < 0.02 && (now.b - w.b).norm() < 0.02,
                "wall {id}: {w:?} -> {now:?}"
            );
        }
        let new = m
            .walls
            .iter()
            .find(|(id, _)| *id == 7)
            .expect("the partition, id 7")
            .1;
        assert!(
            partition.distance_to(new.a) < 0.03 && partition.distance_to(new.b) < 0.03,
            "{new:?}"
        );
        assert!(m.validate().is_ok());
        let walls = vec![(1, partition)];
        // Not localised (a fresh keeper): the restored map is kept as it was.
        let mut saved = SavedMap::new(0x5eed);
        saved.walls = room();
        let k = MapKeeper::new(Some(saved));
        let m = k
            .persisted(&walls_of(&walls), None, None, None)
            .expect("the restored map");
        assert_eq!(m.walls, room());
    }

    #[test]
    fn a_map_exports_for_nav2() {
        let mut m = SavedMap::new(9);
        m.walls = room();
        m.plan_walls = room();
        m.region = room().iter().map(|w| w.1.a).collect();
        let dir = std::env::temp_dir().join(format!("layoutd-map-export-{}", std::process::id()));
        let files = export(&m, ExportFormat::Nav2, &dir).expect("export");
        assert_eq!(files.len(), 2);
        let yaml = std::fs::read_to_string(dir.join("map.yaml")).expect("yaml");
        assert!(yaml.contains("image: map.pgm") && yaml.contains("resolution: 0.05"));
        for f in [ExportFormat::Floorplan, ExportFormat::Svg] {
            export(&m, f, &dir).expect("export");
        }
        assert!(dir.join("floorplan.json").exists() && dir.join("floorplan.svg").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
