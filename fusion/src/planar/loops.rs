//! Loop closure (docs/design.md §8.4): when the robot is back where it has
//! been, its scan is matched against the walls the older keyframes saw
//! there, the match becomes an edge of the pose graph over every keyframe
//! ([`super::global`]), and the corrected trajectory gives a correction that
//! every later pose carries (`pose = correction * fused`), while the engine
//! rebuilds the map from the corrected keyframe poses.
//!
//! A wrong closure is worse than none. A match must pass, in order:
//! 1. **Consistency with the odometry.** It is searched only within a window
//!    around the pose the odometry predicts, growing with the path driven
//!    since the old keyframe (`base_radius + radius_per_metre * path`, the
//!    same for the heading): a room that merely looks the same elsewhere
//!    (a copy of this one down the corridor) lies outside it.
//! 2. **Score and uniqueness.** The correlative search of [`crate::map::reloc`]
//!    over the old keyframes' walls must find a pose where most points lie on
//!    those walls, and no distinct pose in the window (0.4 m or 10 deg away)
//!    may score nearly as well: a corridor, where every position along the
//!    axis looks alike, never closes along it.
//! 3. **Consistency with the other closures.** After the graph is optimised
//!    with the new edge, the edge's own error must be small (chi-square):
//!    one that contradicts the closures already made is taken out again.
//!
//! Pure and deterministic, like the rest of the engine.

use super::global::{GlobalGraph, GlobalReport, LoopEdge};
use super::MotionEstimate;
use crate::geometry::{Se2, Segment2};
use crate::lidar::lines::LineSegment;
use crate::lidar::motion_between;
use crate::lidar::wall_map::{WallMap, WallMapParams};
use crate::map::reloc::{RelocOutcome, RelocParams, Relocaliser};
use nalgebra::{Matrix3, Point2, Vector3};

/// Tuning of the loop closure.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopParams {
    /// Close loops at all.
    pub enabled: bool,
    /// An old keyframe must be at least this many keyframes older (the
    /// sliding window already joins the recent ones).
    pub min_separation: u64,
    /// Keyframes between attempts.
    pub attempt_every: u64,
    /// Search window radius at the old keyframe (m) ...
    pub base_radius: f64,
    /// ... growing by this per metre driven since (the odometry's drift).
    pub radius_per_metre: f64,
    /// ... up to this (m).
    pub max_radius: f64,
    /// Search window half angle at the old keyframe (rad) ...
    pub base_angle: f64,
    /// ... growing by this per metre driven since (rad/m) ...
    pub angle_per_metre: f64,
    /// ... up to this (rad).
    pub max_angle: f64,
    /// Old keyframes within this of the anchor (m) lend their walls.
    pub submap_radius: f64,
    /// At most this many of them (the nearest).
    pub submap_keyframes: usize,
    /// Share of the scan's points that must lie on the old walls.
    pub min_inliers: f64,
    /// A closure's standard deviation: translation (m) and heading (rad).
    pub loop_sigma: (f64, f64),
    /// The odometry edges' noise: translation `a + b |t|` (m) and heading
    /// `c + d |theta|` (rad). Looser than the ICP's own information, which
    /// knows nothing of biases (a turn gain, a scale) that loops reveal.
    pub odometry_sigma: (f64, f64, f64, f64),
    /// Largest chi-square (3 dof) of a closure after the optimisation.
    pub max_loop_chi2: f64,
    /// The map is rebuilt when a keyframe moved more than this (m) since
    /// it went into the map.
    pub rebuild_distance: f64,
    /// Nodes the graph holds before it is pruned to the keyframes whose
    /// scan is kept, the first and the newest `keep_recent`; when even that
    /// leaves this many, the closer stops and says so.
    pub max_keyframes: usize,
    /// The newest keyframes a pruning keeps (more than `min_separation`:
    /// the next closures' newer ends lie among them).
    pub keep_recent: usize,
    /// Points kept per keyframe (evenly), for the map rebuild.
    pub max_points: usize,
    /// A keyframe's scan (lines and points) is kept only when no kept one
    /// lies within this (m) ...
    pub store_distance: f64,
    /// ... and this heading difference (rad): driving the same loop again
    /// adds nodes to the graph (about 200 bytes each) but no scans, so the
    /// memory grows with the space covered, not with the time driven.
    pub store_angle: f64,
    /// Keyframes a rebuild re-inserts per keyframe processed: a rebuild is
    /// spread over the next keyframes so no keyframe waits long for it.
    pub rebuild_keyframes_per_step: usize,
    /// The correlative matcher's tuning.
    pub reloc: RelocParams,
    /// How the old keyframes' lines merge into the submap's walls.
    pub wall_map: WallMapParams,
}

impl Default for LoopParams {
    fn default() -> Self {
        Self {
            enabled: true,
            min_separation: 30,
            attempt_every: 3,
            base_radius: 0.3,
            radius_per_metre: 0.05,
            max_radius: 2.0,
            base_angle: 3f64.to_radians(),
            angle_per_metre: 0.5f64.to_radians(),
            max_angle: 20f64.to_radians(),
            submap_radius: 5.0,
            submap_keyframes: 40,
            min_inliers: 0.75,
            loop_sigma: (0.02, 0.3f64.to_radians()),
            odometry_sigma: (0.01, 0.02, 0.002, 0.02),
            max_loop_chi2: 16.27,
            rebuild_distance: 0.03,
            max_keyframes: 5000,
            keep_recent: 200,
            max_points: 720,
            store_distance: 0.15,
            store_angle: 20f64.to_radians(),
            rebuild_keyframes_per_step: 250,
            reloc: RelocParams::default(),
            wall_map: WallMapParams::default(),
        }
    }
}

/// Why an attempt did not close.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopRejection {
    /// The old keyframes gave no walls to match.
    NoWalls,
    /// Nothing in the window explained the scan well enough.
    NotFound {
        /// Best mean likelihood found.
        best_score: f64,
    },
    /// A distinct pose in the window fits about as well.
    Ambiguous,
    /// The optimised graph disagrees with the closure.
    Inconsistent {
        /// Its chi-square after the optimisation.
        chi2: f64,
    },
}

/// What a keyframe did to the loop closure.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopOutcome {
    /// Off, or beyond `max_keyframes`.
    Off,
    /// No attempt at this keyframe.
    NotDue,
    /// No old keyframe within the search window.
    NoCandidate,
    /// An attempt that did not close.
    Rejected {
        /// The old keyframe.
        anchor: u64,
        /// Why.
        why: LoopRejection,
    },
    /// A closure: the graph was optimised.
    Closed {
        /// The old keyframe.
        anchor: u64,
        /// How far the newest keyframe moved (m, rad).
        moved: (f64, f64),
        /// The map must be rebuilt from [`LoopCloser::keyframe`].
        rebuild: bool,
        /// The optimisation.
        report: GlobalReport,
    },
}

/// Counts over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopStats {
    /// Attempts made.
    pub attempts: u64,
    /// Closures kept.
    pub closed: u64,
    /// Rejected: nothing matched.
    pub not_found: u64,
    /// Rejected: ambiguous.
    pub ambiguous: u64,
    /// Rejected: inconsistent after the optimisation.
    pub inconsistent: u64,
    /// Map rebuilds asked for.
    pub rebuilds: u64,
}

/// A kept keyframe scan: its lines and points, LiDAR frame.
pub type KeptScan<'a> = (&'a [LineSegment], &'a [Point2<f64>]);

/// What the closer keeps of a keyframe.
#[derive(Debug, Clone)]
struct Stored {
    /// Whether its scan is kept (see [`LoopParams::store_distance`]).
    scan: bool,
    lines: Vec<LineSegment>,
    points: Vec<Point2<f64>>,
    /// Path length from the first keyframe (m).
    path: f64,
    /// The pose it went into the map at.
    built: Se2,
}

/// The pose graph over every keyframe and the loop search.
#[derive(Debug, Clone)]
pub struct LoopCloser {
    params: LoopParams,
    graph: GlobalGraph,
    store: Vec<Stored>,
    /// `corrected = correction * fused` for the newest keyframe.
    correction: Se2,
    last_fused: Option<Se2>,
    last_attempt: Option<u64>,
    stats: LoopStats,
    full_logged: bool,
    prunes: u64,
}

impl LoopCloser {
    /// An empty closer.
    pub fn new(params: LoopParams) -> Self {
        Self {
            params,
            graph: GlobalGraph::new(),
            store: Vec::new(),
            correction: Se2::identity(),
            last_fused: None,
            last_attempt: None,
            stats: LoopStats::default(),
            full_logged: false,
            prunes: 0,
        }
    }

    /// The tuning.
    pub fn params(&self) -> &LoopParams {
        &self.params
    }

    /// The correction of the fused poses (identity until a closure).
    pub fn correction(&self) -> Se2 {
        self.correction
    }

    /// Counts so far.
    pub fn stats(&self) -> LoopStats {
        self.stats
    }

    /// The pose graph (poses in the map frame).
    pub fn graph(&self) -> &GlobalGraph {
        &self.graph
    }

    /// Keyframes in the graph.
    pub fn len(&self) -> usize {
        self.store.len()
    }

    /// Whether the graph is empty.
    pub fn is_empty(&self) -> bool {
        self.store.is_empty()
    }

    /// Keyframes whose scan is kept.
    pub fn scans_kept(&self) -> usize {
        self.store.iter().filter(|s| s.scan).count()
    }

    /// Keyframe `i` (oldest first): id, corrected pose, and its lines and
    /// points (LiDAR frame) when its scan is kept.
    pub fn keyframe(&self, i: usize) -> (u64, Se2, Option<KeptScan<'_>>) {
        let s = &self.store[i];
        (
            self.graph.id(i),
            self.graph.pose(i),
            s.scan.then_some((s.lines.as_slice(), s.points.as_slice())),
        )
    }

    /// Records that keyframe `i` went into the map at `pose`.
    pub fn set_built(&mut self, i: usize, pose: Se2) {
        if let Some(s) = self.store.get_mut(i) {
            s.built = pose;
        }
    }

    /// Whether a keyframe moved more than `rebuild_distance` since it went
    /// into the map.
    pub fn needs_rebuild(&self) -> bool {
        self.store.iter().enumerate().any(|(i, s)| {
            s.scan
                && (self.graph.pose(i).translation() - s.built.translation()).norm()
                    > self.params.rebuild_distance
        })
    }

    fn odometry_information(&self, m: &Se2) -> Matrix3<f64> {
        let (a, b, c, d) = self.params.odometry_sigma;
        let st = a + b * m.translation().norm();
        let sr = c + d * m.theta.abs();
        Matrix3::from_diagonal(&Vector3::new(
            1.0 / (st * st),
            1.0 / (st * st),
            1.0 / (sr * sr),
        ))
    }

    /// Adds a keyframe: `fused` its pose before any loop correction,
    /// `prev_fused` the previous keyframe's as refined since (the sliding
    /// window moves it), `lines` and `points` in its LiDAR frame. May
    /// close a loop, which changes [`Self::correction`].
    pub fn add(
        &mut self,
        id: u64,
        fused: &Se2,
        prev_fused: Option<&Se2>,
        lines: &[LineSegment],
        points: &[Point2<f64>],
    ) -> LoopOutcome {
        if !self.params.enabled {
            return LoopOutcome::Off;
        }
        if !self.graph.is_empty() && id <= self.graph.id(self.graph.len() - 1) {
            return LoopOutcome::NotDue;
        }
        if self.graph.len() >= self.params.max_keyframes {
            self.prune();
        }
        if self.graph.len() >= self.params.max_keyframes {
            if !self.full_logged {
                tracing::warn!(
                    keyframes = self.graph.len(),
                    "loop closure stops: max_keyframes reached with every node a place \
                     or recent"
                );
                self.full_logged = true;
            }
            return LoopOutcome::Off;
        }
        let prev = prev_fused.copied().or(self.last_fused);
        let (odometry, step) = match prev {
            Some(p) => {
                let m = motion_between(&p, fused);
                (
                    MotionEstimate {
                        motion: m,
                        information: self.odometry_information(&m),
                    },
                    m.translation().norm(),
                )
            }
            None => (
                MotionEstimate {
                    motion: Se2::identity(),
                    information: Matrix3::identity(),
                },
                0.0,
            ),
        };
        // The new node is where it was published: the correction in force
        // applied to its fused pose.
        let pose = self.correction.compose(fused);
        let path = self.store.last().map_or(0.0, |s| s.path) + step;
        let novel = !self.store.iter().enumerate().any(|(i, s)| {
            let p = self.graph.pose(i);
            s.scan
                && (p.translation() - pose.translation()).norm() < self.params.store_distance
                && crate::geometry::wrap_angle(p.theta - pose.theta).abs() < self.params.store_angle
        });
        self.graph.push(id, pose, odometry);
        self.store.push(Stored {
            scan: novel,
            lines: if novel { lines.to_vec() } else { Vec::new() },
            points: if novel {
                decimate(points, self.params.max_points)
            } else {
                Vec::new()
            },
            path,
            built: pose,
        });
        self.last_fused = Some(*fused);

        if self
            .last_attempt
            .is_some_and(|a| id < a + self.params.attempt_every)
        {
            return LoopOutcome::NotDue;
        }
        let outcome = self.attempt(id, points);
        if !matches!(outcome, LoopOutcome::NoCandidate) {
            self.last_attempt = Some(id);
        }
        if let LoopOutcome::Closed { .. } = outcome {
            let k = self.graph.len() - 1;
            self.correction = self.graph.pose(k).compose(&fused.inverse());
        }
        outcome
    }

    /// Keeps the graph bounded: every node that is not a kept scan, not the
    /// first and not among the newest [`LoopParams::keep_recent`] goes (its
    /// odometry composed into its neighbours', [`GlobalGraph::prune`]). The
    /// scans of new places are what a closure and a rebuild need, and they
    /// grow with the space covered, not the time driven; a rebuild then
    /// draws the path between the kept nodes.
    fn prune(&mut self) {
        let n = self.graph.len();
        let recent = n.saturating_sub(self.params.keep_recent);
        let before = n;
        let kept = self
            .graph
            .prune(|i| i >= recent || self.store.get(i).is_some_and(|s| s.scan));
        let mut old = std::mem::take(&mut self.store)
            .into_iter()
            .map(Some)
            .collect::<Vec<_>>();
        self.store = kept.iter().filter_map(|&i| old[i].take()).collect();
        self.prunes += 1;
        tracing::info!(
            before,
            after = self.graph.len(),
            loops = self.graph.loops().len(),
            "loop closure: pose graph pruned to its places and recent keyframes"
        );
    }

    /// How many times the graph was pruned (its indices then change: a map
    /// rebuild in progress starts again).
    pub fn prunes(&self) -> u64 {
        self.prunes
    }

    fn attempt(&mut self, id: u64, points: &[Point2<f64>]) -> LoopOutcome {
        let k = self.graph.len() - 1;
        let here = self.graph.pose(k);
        let path_here = self.store[k].path;
        let window = |path: f64, p: &LoopParams| {
            (
                (p.base_radius + p.radius_per_metre * path).min(p.max_radius),
                (p.base_angle + p.angle_per_metre * path).min(p.max_angle),
            )
        };
        // The anchor: the nearest old keyframe inside its own window.
        let old = (0..=k)
            .take_while(|&i| self.graph.id(i) + self.params.min_separation <= id)
            .count();
        let anchor = (0..old)
            .filter_map(|i| {
                let d = (self.graph.pose(i).translation() - here.translation()).norm();
                let (r, _) = window(path_here - self.store[i].path, &self.params);
                (d <= r).then_some((i, d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((a, _)) = anchor else {
            return LoopOutcome::NoCandidate;
        };
        self.stats.attempts += 1;
        let anchor_id = self.graph.id(a);
        let anchor_pose = self.graph.pose(a);
        let (radius, angle) = window(path_here - self.store[a].path, &self.params);

        // The old keyframes' walls around the anchor.
        let mut near: Vec<(usize, f64)> = (0..old)
            .map(|i| {
                (
                    i,
                    (self.graph.pose(i).translation() - anchor_pose.translation()).norm(),
                )
            })
            .filter(|(i, d)| self.store[*i].scan && *d <= self.params.submap_radius)
            .collect();
        near.sort_by(|x, y| x.1.total_cmp(&y.1));
        near.truncate(self.params.submap_keyframes.max(1));
        near.sort_by_key(|(i, _)| *i);
        let mut walls = WallMap::new(self.params.wall_map.clone());
        for (i, _) in &near {
            walls.insert(&self.graph.pose(*i), &self.store[*i].lines, *i);
        }
        let segments: Vec<Segment2> = walls.walls().iter().map(|w| w.segment).collect();
        if segments.is_empty() {
            return self.reject(anchor_id, LoopRejection::NoWalls);
        }
        let reloc = Relocaliser::new(&segments, self.params.reloc.clone());
        let matched = match reloc.localise_near(points, &here, radius, angle) {
            RelocOutcome::Localized(m) if m.inliers >= self.params.min_inliers => m.pose,
            RelocOutcome::Localized(m) => {
                return self.reject(
                    anchor_id,
                    LoopRejection::NotFound {
                        best_score: m.score,
                    },
                )
            }
            RelocOutcome::Ambiguous { .. } => {
                return self.reject(anchor_id, LoopRejection::Ambiguous)
            }
            RelocOutcome::NotFound { best_score } => {
                return self.reject(anchor_id, LoopRejection::NotFound { best_score })
            }
        };

        // The closure as an edge anchor -> newest.
        let (st, sr) = self.params.loop_sigma;
        let edge = LoopEdge {
            from: a,
            to: k,
            measurement: MotionEstimate {
                motion: motion_between(&anchor_pose, &matched),
                information: Matrix3::from_diagonal(&Vector3::new(
                    1.0 / (st * st),
                    1.0 / (st * st),
                    1.0 / (sr * sr),
                )),
            },
        };
        let before: Vec<Se2> = self.graph.poses().to_vec();
        self.graph.add_loop(edge);
        let report = self.graph.optimize(10, 1e-4);
        let chi2 = self.graph.loop_chi2(&edge);
        if chi2.is_nan() || chi2 > self.params.max_loop_chi2 {
            self.graph.pop_loop();
            self.graph.set_poses(before);
            return self.reject(anchor_id, LoopRejection::Inconsistent { chi2 });
        }
        self.stats.closed += 1;
        let now = self.graph.pose(k);
        let moved = (
            (now.translation() - here.translation()).norm(),
            crate::geometry::wrap_angle(now.theta - here.theta).abs(),
        );
        let rebuild = self.needs_rebuild();
        if rebuild {
            self.stats.rebuilds += 1;
        }
        tracing::debug!(
            keyframe = id,
            anchor = anchor_id,
            moved_m = moved.0,
            moved_rad = moved.1,
            rebuild,
            cg = report.cg_iterations,
            "loop closed"
        );
        LoopOutcome::Closed {
            anchor: anchor_id,
            moved,
            rebuild,
            report,
        }
    }

    fn reject(&mut self, anchor: u64, why: LoopRejection) -> LoopOutcome {
        match why {
            LoopRejection::NoWalls | LoopRejection::NotFound { .. } => self.stats.not_found += 1,
            LoopRejection::Ambiguous => self.stats.ambiguous += 1,
            LoopRejection::Inconsistent { .. } => self.stats.inconsistent += 1,
        }
        LoopOutcome::Rejected { anchor, why }
    }
}

/// At most `max` of `points`, evenly spaced in scan order.
fn decimate(points: &[Point2<f64>], max: usize) -> Vec<Point2<f64>> {
    let max = max.max(3);
    if points.len() <= max {
        return points.to_vec();
    }
    let step = points.len() as f64 / max as f64;
    (0..max)
        .map(|i| points[((i as f64 * step) as usize).min(points.len() - 1)])
        .collect()
}
