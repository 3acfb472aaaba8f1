//! What the engine persists across restarts.

use crate::align::Hypothesis;
use crate::geometry::Segment2;
use serde::{Deserialize, Serialize};

/// The alignment and the map, enough to resume after a restart. The alignment
/// is restored as a prior that new keyframes must confirm, never trusted blind.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EngineState {
    /// The best alignment when saved.
    pub alignment: Option<Hypothesis>,
    /// Its epoch.
    pub epoch: u64,
    /// Walls of the map (id, segment in the LiDAR map frame).
    pub walls: Vec<(u32, Segment2)>,
    /// Keyframes processed.
    pub keyframes: u64,
}
