//! What the engine persists across restarts.

use crate::align::{EvidenceError, Hypothesis, HypothesisEvidence};
use crate::geometry::Segment2;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The alignment and the map, enough to resume after a restart. The alignment
/// is restored as a prior that new keyframes must confirm, never trusted blind.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EngineState {
    /// The best alignment when saved.
    pub alignment: Option<Hypothesis>,
    /// The motion-cue evidence the alignment was fitted on (see
    /// [`HypothesisEvidence`]), so the restored hypothesis' refits add new
    /// pairs to it rather than start over. Optional: states saved before it
    /// existed (state file version 1) have none, and are restored as a bare
    /// prior.
    #[serde(default)]
    pub alignment_evidence: Option<HypothesisEvidence>,
    /// Its epoch.
    pub epoch: u64,
    /// Walls of the map (id, segment in the LiDAR map frame).
    pub walls: Vec<(u32, Segment2)>,
    /// Keyframes processed.
    pub keyframes: u64,
}

/// Why a persisted state cannot be trusted: the key and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StateError {
    /// A value is out of its domain.
    #[error("{key}: {problem}")]
    Invalid {
        /// The key (path in the state object), e.g. `alignment.d`.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// The alignment's evidence is malformed or does not describe it.
    #[error("alignment_evidence: {0}")]
    Evidence(EvidenceError),
    /// Evidence without the alignment it belongs to.
    #[error("alignment_evidence: present but alignment is null (evidence without its hypothesis)")]
    EvidenceWithoutAlignment,
}

fn invalid(key: impl Into<String>, problem: impl Into<String>) -> StateError {
    StateError::Invalid {
        key: key.into(),
        problem: problem.into(),
    }
}

impl EngineState {
    /// Checks every value a restart would use: a finite, positive camera
    /// height, finite heading and offset, an orthonormal `R_g`, well-formed
    /// evidence that comes with its alignment, finite walls.
    pub fn validate(&self) -> Result<(), StateError> {
        if let Some(h) = &self.alignment {
            if !h.d.is_finite() || h.d <= 0.0 {
                return Err(invalid(
                    "alignment.d",
                    format!("the camera height must be finite and positive, got {}", h.d),
                ));
            }
            if !h.phi.is_finite() {
                return Err(invalid("alignment.phi", "not a finite number"));
            }
            if h.o.iter().any(|v| !v.is_finite()) {
                return Err(invalid("alignment.o", "not finite numbers"));
            }
            if h.r_g.iter().any(|v| !v.is_finite()) {
                return Err(invalid("alignment.r_g", "not finite numbers"));
            }
            let dev = (h.r_g.transpose() * h.r_g - nalgebra::Matrix3::identity()).amax();
            if dev > 1e-6 {
                return Err(invalid(
                    "alignment.r_g",
                    format!("not a rotation (|R^T R - I| = {dev:.3e})"),
                ));
            }
        }
        match (&self.alignment, &self.alignment_evidence) {
            // Only its form: whether it still describes the alignment is
            // judged at restore ([`crate::align::Aligner::with_prior_evidence`]
            // drops it with a warning), so a refined alignment never costs
            // the whole state.
            (Some(_), Some(e)) => e.validate().map_err(StateError::Evidence)?,
            (None, Some(_)) => return Err(StateError::EvidenceWithoutAlignment),
            _ => {}
        }
        for (i, (id, s)) in self.walls.iter().enumerate() {
            if [s.a.x, s.a.y, s.b.x, s.b.y].iter().any(|v| !v.is_finite()) {
                return Err(invalid(
                    format!("walls[{i}]"),
                    format!("wall {id} has a non-finite endpoint"),
                ));
            }
        }
        Ok(())
    }
}
