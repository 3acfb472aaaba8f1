//! Sensor alignment without calibration (paper section II-C, II-D; docs/design.md §6).
//!
//! The camera's top-down view (eq. 1, `R_g`) is tied to the LiDAR frame by a 2D
//! similarity `(d, phi, o)` (eq. 2): `d` is the camera height above the floor,
//! `phi` the heading of the top-down axes in the LiDAR frame and `o` the camera
//! centre in the LiDAR XY plane. Hypotheses come from motion cues (eq. 3-5,
//! [`motion_cue`], [`similarity`]), are scored by the epipolar constraint
//! (eq. 6-7, [`epipolar`]) in a RANSAC with the paper's budget ([`ransac`]),
//! tracked over the keyframe stream by a recursive RANSAC ([`rransac::Aligner`])
//! and refined against ground-wall boundaries ([`refine`]).
//!
//! # Conventions (verified numerically in `fusion/tests/align_conventions.rs`)
//! - LiDAR motion `(R^l, t^l)` from keyframe `i` to `j` maps a static point's
//!   coordinates: `x_j = R^l x_i + t^l`. From poses in the map,
//!   `motion = pose_j^-1 * pose_i`.
//! - Top-down point `p_g = (X_g/Z_g, Y_g/Z_g)` with `X_g = R_g K^-1 p~`, `e_Z`
//!   pointing to the floor. Because `e_Z` points *down*, a proper (det +1) `R_g`
//!   as eq. 1 builds it shows the floor mirrored when seen from above; the
//!   code therefore works with the *above view* `q = D p_g`, `D = diag(1, -1)`
//!   when `det R_g > 0` and `D = I` when `det R_g < 0` ([`topdown::TopDown`]).
//!   Any `R_g` with `e_Z` towards the floor is accepted.
//! - Handedness: a hypothesis is `mirrored` when the LiDAR's frame is the mirror
//!   image of the physical world the camera sees (upside-down mount, or a driver
//!   with the opposite angle sense). The *world* frame of all outputs is the
//!   un-mirrored LiDAR frame: a LiDAR point `(x, y)` is `(x, -y)` in it when
//!   mirrored (and `(x, y)` otherwise), a LiDAR motion `(theta, t)` becomes
//!   `(-theta, (t_x, -t_y))`. In that world, with z up and the floor at z = 0,
//!   a floor point seen at `q` is `x_w = d R_phi q + o` (eq. 2) and the camera
//!   centre is `(o_x, o_y, d)`.
//! - Eq. 3 in the world frame: `q_j = R q_i + (1/d) R_phi^T (R o + t - o)`, hence
//!   for `R != I` `p_s = (I-R)^-1 (q_j - R q_i)`, `p_d = (I-R)^-1 t`, and
//!   `p_d = d R_phi p_s + o` (eq. 4-5): `p_d` is the instantaneous centre of
//!   rotation in the world frame and `p_s` the same point in the above view.
//! - Eq. 7 (derived for these frames): with the camera rotation in the world
//!   `R_wc = blockdiag(R_phi D, -1) R_g`, camera `i` to camera `j` (the "prime"
//!   camera is the later keyframe `j`) is `X_cj = R^c X_ci + t^c`,
//!   `R^c = R_wc^T R R_wc`, `t^c = R_wc^T ((R o + t - o), 0)`. For `det R_g < 0`
//!   this is the paper's eq. 7 exactly (times `d`).

pub mod cue_history;
pub mod epipolar;
pub mod extrinsic;
pub mod free_space;
pub mod gate;
pub mod joint;
pub mod motion_cue;
pub mod params;
pub mod ransac;
pub mod refine;
pub mod rransac;
pub mod similarity;
pub mod topdown;

pub use extrinsic::Hypothesis;
pub use gate::{ConfirmReason, Uncertainty3};
pub use params::{AlignParams, EpipolarTest, HandednessMode};
pub use rransac::{
    Aligner, AlignmentState, AlignmentStatus, EvidenceError, HypothesisEvidence, KeyframeInput,
};

/// A KLT track between two keyframes: pixel in the earlier keyframe, pixel in
/// the later keyframe (same feature).
pub type Track = (nalgebra::Point2<f64>, nalgebra::Point2<f64>);
