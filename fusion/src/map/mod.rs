//! A map that survives restarts: what is saved of it ([`SavedMap`]), how it
//! is relocalised in ([`reloc`]), and its rasterisation for navigation
//! stacks ([`raster`]).
//!
//! Frame: everything in a [`SavedMap`] is in the map frame of the run that
//! first built it, the LiDAR frame of its first keyframe *as measured* (not
//! un-mirrored; docs/design.md §4.2), because that is the frame new scans
//! are matched in. `mirrored` records the handedness the alignment had
//! decided when it was saved, so exports can give the un-mirrored world
//! frame the layouts are published in.

pub mod raster;
pub mod reloc;

use crate::engine::StateError;
use crate::geometry::{Se2, Segment2};
use crate::lidar::wall_map::WallFit;
use crate::pipeline::MAX_MAP_EXTENT_M;
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// At most this many keyframe poses are kept in a saved map; beyond it
/// [`SavedMap::prune_keyframes`] thins them (a long-lived map's file and
/// save time stay bounded).
pub const MAX_SAVED_KEYFRAMES: usize = 2000;
/// At most this many walls in a saved map (a building's worth; the wall
/// ids are labels up to 253, merged walls included).
pub const MAX_SAVED_WALLS: usize = 4096;
/// At most this many vertices of the floor region.
pub const MAX_SAVED_REGION: usize = 65_536;
/// Keyframes closer than this (metres) and this (radians) to the previous
/// kept one are the first pruned.
const PRUNE_DISTANCE: f64 = 0.3;
const PRUNE_ANGLE: f64 = 0.26;

/// The map as persisted (state file version 3, `state.map`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedMap {
    /// The map's id, 16 hex digits (never 0): the `map_id` of poses and
    /// layouts published while localised in it. A string, because JSON
    /// readers that hold numbers as doubles (jq, JavaScript) would round a
    /// 64-bit id.
    #[serde(with = "hex_id")]
    pub map_id: u64,
    /// The handedness the alignment had decided when saved (`None`:
    /// undecided; the world frame is then the map frame as measured).
    pub mirrored: Option<bool>,
    /// Every wall of the wall map (furniture faces included: all of it is
    /// structure a scan can be matched against): id and segment, map frame.
    pub walls: Vec<(u32, Segment2)>,
    /// The moments each of `walls` was fitted from, by id, so that a
    /// restored wall is refitted with new observations as if never saved
    /// (maps written before them have none: each wall then counts as one
    /// observation of its segment).
    #[serde(default)]
    pub wall_fits: Vec<WallFit>,
    /// The floor plan's walls (the outline's, docs/design.md §7.2): id and
    /// segment, map frame; what an export draws.
    pub plan_walls: Vec<(u32, Segment2)>,
    /// Corners of the floor plan, map frame.
    pub corners: Vec<Point2<f64>>,
    /// Outline of the floor region (a simple polygon), map frame.
    pub region: Vec<Point2<f64>>,
    /// Poses of the keyframes the map was built from (the LiDAR's, map
    /// frame), oldest first, at most [`MAX_SAVED_KEYFRAMES`].
    pub keyframes: Vec<Se2>,
    /// Keyframes that went into the map over its life (kept or pruned).
    pub keyframes_seen: u64,
}

mod hex_id {
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("{v:016x}"))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        let s = String::deserialize(d)?;
        if s.len() != 16 {
            return Err(D::Error::custom(format!(
                "map_id {s:?}: expected 16 hex digits"
            )));
        }
        u64::from_str_radix(&s, 16)
            .map_err(|e| D::Error::custom(format!("map_id {s:?}: not hex digits ({e})")))
    }
}

fn invalid(key: impl Into<String>, problem: impl Into<String>) -> StateError {
    StateError::Invalid {
        key: key.into(),
        problem: problem.into(),
    }
}

fn check_point(key: String, p: &Point2<f64>) -> Result<(), StateError> {
    if !(p.x.is_finite() && p.y.is_finite()) {
        return Err(invalid(key, "not finite numbers"));
    }
    let far = p.x.abs().max(p.y.abs());
    if far > MAX_MAP_EXTENT_M {
        return Err(invalid(
            key,
            format!(
                "{far:.3e} m from the map's origin, beyond the map's plausible extent of \
                 {MAX_MAP_EXTENT_M} m"
            ),
        ));
    }
    Ok(())
}

impl SavedMap {
    /// An empty map with an id.
    pub fn new(map_id: u64) -> Self {
        Self {
            map_id: map_id.max(1),
            mirrored: None,
            walls: Vec::new(),
            wall_fits: Vec::new(),
            plan_walls: Vec::new(),
            corners: Vec::new(),
            region: Vec::new(),
            keyframes: Vec::new(),
            keyframes_seen: 0,
        }
    }

    /// Checks every value a restart would use; the error names the key
    /// below `map.` (e.g. `map.keyframes[3].theta: not a finite number`).
    pub fn validate(&self) -> Result<(), StateError> {
        if self.map_id == 0 {
            return Err(invalid("map.map_id", "0 is not a map id"));
        }
        for (what, n, max) in [
            ("walls", self.walls.len(), MAX_SAVED_WALLS),
            ("wall_fits", self.wall_fits.len(), MAX_SAVED_WALLS),
            ("plan_walls", self.plan_walls.len(), MAX_SAVED_WALLS),
            ("region", self.region.len(), MAX_SAVED_REGION),
            ("corners", self.corners.len(), MAX_SAVED_REGION),
            ("keyframes", self.keyframes.len(), MAX_SAVED_KEYFRAMES),
        ] {
            if n > max {
                return Err(invalid(
                    format!("map.{what}"),
                    format!("{n} entries, more than the {max} a map keeps"),
                ));
            }
        }
        for (i, (id, s)) in self.walls.iter().enumerate() {
            check_point(format!("map.walls[{i}].a (wall {id})"), &s.a)?;
            check_point(format!("map.walls[{i}].b (wall {id})"), &s.b)?;
        }
        for (i, f) in self.wall_fits.iter().enumerate() {
            if !f.is_valid() {
                return Err(invalid(
                    format!("map.wall_fits[{i}] (wall {})", f.id),
                    "not finite numbers, a weight that is not positive or a normal that is \
                     not a unit vector",
                ));
            }
            check_point(
                format!("map.wall_fits[{i}].mean (wall {})", f.id),
                &Point2::new(f.mean[0], f.mean[1]),
            )?;
        }
        for (i, (id, s)) in self.plan_walls.iter().enumerate() {
            check_point(format!("map.plan_walls[{i}].a (wall {id})"), &s.a)?;
            check_point(format!("map.plan_walls[{i}].b (wall {id})"), &s.b)?;
        }
        for (i, p) in self.corners.iter().enumerate() {
            check_point(format!("map.corners[{i}]"), p)?;
        }
        for (i, p) in self.region.iter().enumerate() {
            check_point(format!("map.region[{i}]"), p)?;
        }
        for (i, k) in self.keyframes.iter().enumerate() {
            check_point(format!("map.keyframes[{i}]"), &Point2::new(k.x, k.y))?;
            if !k.theta.is_finite() || k.theta.abs() > std::f64::consts::PI + 1e-9 {
                return Err(invalid(
                    format!("map.keyframes[{i}].theta"),
                    format!("{} is not an angle in -pi..=pi", k.theta),
                ));
            }
        }
        if self.keyframes_seen < self.keyframes.len() as u64 {
            return Err(invalid(
                "map.keyframes_seen",
                format!(
                    "{} is fewer than the {} keyframes kept",
                    self.keyframes_seen,
                    self.keyframes.len()
                ),
            ));
        }
        Ok(())
    }

    /// Adds a keyframe pose (map frame), pruning when over the cap.
    pub fn push_keyframe(&mut self, pose: Se2) {
        self.keyframes.push(pose);
        self.keyframes_seen += 1;
        if self.keyframes.len() > MAX_SAVED_KEYFRAMES {
            self.prune_keyframes(MAX_SAVED_KEYFRAMES * 3 / 4);
        }
    }

    /// Thins the keyframes to at most `max`: first those within
    /// 0.3 m / 15 deg of the previous kept one (a robot parked or driving a
    /// loop again adds nothing new), then every other one, the newest
    /// always kept. Deterministic.
    pub fn prune_keyframes(&mut self, max: usize) {
        let max = max.max(2);
        if self.keyframes.len() <= max {
            return;
        }
        let mut kept: Vec<Se2> = Vec::with_capacity(self.keyframes.len());
        let last = self.keyframes.len() - 1;
        for (i, k) in self.keyframes.iter().enumerate() {
            let near = kept.last().is_some_and(|p: &Se2| {
                (p.x - k.x).hypot(p.y - k.y) < PRUNE_DISTANCE
                    && crate::geometry::wrap_angle(p.theta - k.theta).abs() < PRUNE_ANGLE
            });
            if !near || i == last {
                kept.push(*k);
            }
        }
        while kept.len() > max {
            let n = kept.len();
            kept = kept
                .iter()
                .enumerate()
                .filter(|(i, _)| i % 2 == 0 || *i == n - 1)
                .map(|(_, k)| *k)
                .collect();
        }
        self.keyframes = kept;
    }

    /// The walls' segments (what [`reloc::Relocaliser`] matches against).
    pub fn wall_segments(&self) -> Vec<Segment2> {
        self.walls.iter().map(|w| w.1).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyframes_stay_bounded_and_keep_the_newest() {
        let mut m = SavedMap::new(7);
        for i in 0..10_000 {
            let t = i as f64 * 0.01;
            m.push_keyframe(Se2::new(3.0 * t.cos(), 3.0 * t.sin(), t));
        }
        assert!(m.keyframes.len() <= MAX_SAVED_KEYFRAMES);
        assert_eq!(m.keyframes_seen, 10_000);
        let newest = 9_999.0 * 0.01;
        assert_eq!(
            *m.keyframes.last().expect("kept"),
            Se2::new(3.0 * f64::cos(newest), 3.0 * f64::sin(newest), newest)
        );
        assert!(m.validate().is_ok());
    }

    #[test]
    fn errors_name_the_key() {
        let mut m = SavedMap::new(7);
        m.keyframes.push(Se2 {
            x: 0.0,
            y: 0.0,
            theta: f64::NAN,
        });
        m.keyframes_seen = 1;
        let e = m.validate().expect_err("nan").to_string();
        assert!(e.starts_with("map.keyframes[0].theta"), "{e}");
        let mut m = SavedMap::new(7);
        m.region = vec![Point2::new(0.0, 0.0), Point2::new(1e9, 0.0)];
        let e = m.validate().expect_err("far").to_string();
        assert!(e.starts_with("map.region[1]"), "{e}");
        let mut m = SavedMap::new(7);
        let s = Segment2::new(Point2::new(0.0, 0.0), Point2::new(2.0, 0.0));
        m.walls = vec![(3, s)];
        m.wall_fits = vec![WallFit::of_segment(3, &s)];
        assert!(m.validate().is_ok());
        m.wall_fits[0].weight = -1.0;
        let e = m.validate().expect_err("weight").to_string();
        assert!(e.starts_with("map.wall_fits[0] (wall 3)"), "{e}");
        m.wall_fits[0] = WallFit::of_segment(3, &s);
        m.wall_fits[0].mean[1] = 1e9;
        let e = m.validate().expect_err("far").to_string();
        assert!(e.starts_with("map.wall_fits[0].mean (wall 3)"), "{e}");
        // A map saved before the fits reads (none).
        let mut json: serde_json::Value = serde_json::to_value(SavedMap::new(7)).expect("json");
        json.as_object_mut().expect("object").remove("wall_fits");
        let old: SavedMap = serde_json::from_value(json).expect("without fits");
        assert!(old.wall_fits.is_empty());
        let json = serde_json::to_string(&SavedMap::new(0xabc)).expect("json");
        assert!(json.contains("\"map_id\":\"0000000000000abc\""), "{json}");
        let bad = json.replace("0000000000000abc", "xyz");
        let e = serde_json::from_str::<SavedMap>(&bad).expect_err("bad id");
        assert!(e.to_string().contains("map_id \"xyz\""), "{e}");
    }
}
