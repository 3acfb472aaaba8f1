//! Tuning of the alignment (all SI: metres, radians, pixels where stated).

use serde::{Deserialize, Serialize};

/// Whether the LiDAR's handedness relative to the camera is searched or forced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum HandednessMode {
    /// Decided from the data (both are hypothesised, the epipolar support wins).
    #[default]
    Auto,
    /// The LiDAR frame has the world's handedness (mounted upright, CCW angles).
    Upright,
    /// The LiDAR frame is a mirror of the world (upside down, or CW angles).
    Mirrored,
}

impl HandednessMode {
    /// The handedness values (`mirrored` flags) to hypothesise.
    pub fn candidates(self) -> &'static [bool] {
        match self {
            HandednessMode::Auto => &[false, true],
            HandednessMode::Upright => &[false],
            HandednessMode::Mirrored => &[true],
        }
    }
}

/// The inlier test of hypothesis evaluation (eq. 6-7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum EpipolarTest {
    /// The paper's test `d^2 (p'^T F p)^2 < tau` with `F` from the hypothesis'
    /// motion scaled by `1/d`, i.e. the algebraic residual with the metric camera
    /// translation (units m^2). Its scale grows with the translation length and
    /// the image position, so one `tau` fits unevenly across keyframe pairs.
    Algebraic {
        /// Threshold on `d^2 (p'^T F p)^2`.
        tau: f64,
    },
    /// First-order geometric (Sampson) distance of the pair to its epipolar
    /// lines, in pixels: the same constraint, independent of the baseline.
    Sampson {
        /// Inlier threshold, pixels.
        max_px: f64,
    },
}

/// Parameters of the whole alignment (generation, evaluation, tracking).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AlignParams {
    /// RANSAC iterations per generation (the paper: 25).
    pub ransac_iterations: usize,
    /// Handedness search or force.
    pub handedness: HandednessMode,
    /// Pairs turning less than this (rad) are degenerate for the minimal solver
    /// (`(I - R)^-1` blows up): they still count for evaluation and refits.
    pub min_pair_rotation: f64,
    /// Two pairs whose centres of rotation `p_d` are closer than this (m) are
    /// an ill-conditioned minimal sample for eq. 2.
    pub min_center_separation: f64,
    /// Conditioning of a pair of pairs for the minimal solver: the distance of
    /// their centres of rotation over its standard deviation (from
    /// `lidar_translation_sigma / (2 sin(theta/2))` per pair) must reach this;
    /// the heading error of the minimal solution is about its inverse (rad).
    pub min_cue_snr: f64,
    /// Epipolar inlier test.
    pub epipolar: EpipolarTest,
    /// When a keyframe pair is assessed against a live hypothesis, the later
    /// camera may tilt by up to this much (rad) that the planar motion does
    /// not model: the robot rocking on the floor
    /// ([`super::epipolar::evaluate_with_tilt`]). 0 disables it. Kept well
    /// below a knock of the mount, which the vanishing point reports as a
    /// change beyond `VpParams::gate_deg` (1 deg).
    pub epipolar_max_tilt: f64,
    /// Gate on the floor-plane transfer error (pixels) for floor inliers.
    pub floor_gate_px: f64,
    /// Sampling weight of a track: `(v / height)^bottom_weight_power`
    /// (the floor is at the bottom of the image).
    pub bottom_weight_power: f64,
    /// Number of recent keyframe pairs kept for evaluation and generation.
    pub window: usize,
    /// At most this many earlier pairs are tried as the second pair of a sample.
    pub generation_lookback: usize,
    /// Bound on live hypotheses.
    pub max_hypotheses: usize,
    /// Per-keyframe decay of a hypothesis' support (0..1).
    pub support_decay: f64,
    /// Minimum epipolar inlier ratio for a pair to support a hypothesis.
    pub min_inlier_ratio: f64,
    /// Minimum floor inliers (count) for a pair to support a hypothesis.
    pub min_floor_inliers: usize,
    /// Minimum floor inliers (ratio of usable tracks) to support a hypothesis.
    pub min_floor_ratio: f64,
    /// Duplicates: heading difference below this (rad) ...
    pub merge_angle: f64,
    /// ... and camera centre difference below this (m) ...
    pub merge_distance: f64,
    /// ... and relative height difference below this are merged.
    pub merge_height_ratio: f64,
    /// A hypothesis not supported for this many keyframes is dropped.
    pub expire_after: usize,
    /// The best failing this many consecutive pairs has lost its support.
    pub lost_support_after: usize,
    /// No supported hypothesis for this many keyframes: state `Lost`.
    pub lost_after: usize,
    /// A candidate replaces the best only when its support exceeds the best's
    /// by this factor (hysteresis against flip-flopping).
    pub switch_margin: f64,
    /// Minimum support (decayed sum of inlier ratios) to report `Tracking`.
    pub min_tracking_support: f64,
    /// Pairs that must support a hypothesis before it is reported `Tracking`:
    /// the two it was generated from and at least one more, so that a
    /// hypothesis fitted across a bump (its two pairs from either side, when
    /// no established alignment marked the break) is not used unconfirmed.
    pub min_supported_pairs: u64,
    /// Standard deviation of the LiDAR translation per pair (m), for weighting.
    pub lidar_translation_sigma: f64,
    /// Plausible camera heights (m): solutions outside are rejected.
    pub min_height: f64,
    /// Plausible camera heights (m): solutions outside are rejected.
    pub max_height: f64,
    /// Plausible camera offset from the LiDAR centre (m).
    pub max_offset: f64,
    /// A new `R_g` whose vertical differs by more than this (rad) from the
    /// hypothesis' is not adopted (the camera moved: a bump).
    pub r_g_adopt_angle: f64,
    /// The hypothesis' `R_g` is the running mean of about this many recent
    /// `R_g` measurements.
    pub r_g_average_window: usize,
    /// A restored prior's persisted motion-cue evidence counts at most this
    /// many pairs' worth (scaled down when it holds more): fresh pairs after
    /// a restart can still move it.
    pub prior_evidence_pairs: usize,
    /// The usability gate ([`super::gate`]): a hypothesis is usable only
    /// when 3 sigma of its camera rotation error (geodesic, rad) is below
    /// this ...
    pub usable_rotation_3sigma: f64,
    /// ... 3 sigma of its horizontal camera position error (m) below this ...
    pub usable_position_3sigma: f64,
    /// ... and 3 sigma of its camera height error (m) below this ...
    pub usable_height_3sigma: f64,
    /// ... and the pairs that supported it turned about at least this many
    /// distinct centres of rotation (see `distinct_turn_separation`): one
    /// arc (all pairs about the same centre) leaves the camera's offset and
    /// its height unseparated (eq. 2 needs two distinct `p_d`), and the
    /// noise model does not see every bias that such a fit absorbs.
    pub min_distinct_turns: usize,
    /// Two supporting pairs' centres of rotation `p_d` (eq. 5, the robot's
    /// frame) closer than this (m) count as the same turn.
    pub distinct_turn_separation: f64,
    /// The a-posteriori variance factors of the motion-cue fit are taken
    /// at their one-sided upper confidence bound, this many standard
    /// deviations of the chi-square below its mean (2.326: 99 %;
    /// [`super::similarity::MotionCueNormal::covariance`]) ...
    pub variance_confidence_z: f64,
    /// ... and never below this (0.01: half a millimetre per pair with the
    /// default 5 mm `lidar_translation_sigma`; exact synthetic data would
    /// otherwise claim no uncertainty at all).
    pub variance_factor_floor: f64,
    /// The camera height's relative error per radian of error of the
    /// vertical, added to the height's variance (`(k d sigma_vertical)^2`):
    /// a tilted top-down view scales the floor motion by about the
    /// vertical's error times the cotangent of the floor tracks' depression
    /// below the horizon (1-2 for floor tracks 25-45 deg down), the same for
    /// every pair, so the fit's residuals never show it (measured on
    /// `sim/tests/scenarios/small_knock.toml`: 10.8 mm of height from a
    /// 0.4 deg vertical error at 0.9 m, k about 1.6).
    pub height_vertical_coupling: f64,
    /// The camera position's error (m) per metre of height and radian of
    /// error of the verticals the evidence was measured under, added to the
    /// position's variance (`(k d sigma_vertical)^2`): the same tilt of the
    /// top-down view that scales the floor motion moves the fitted camera
    /// along its optical axis by about twice the height's error (1-3 times
    /// on the sweep's draws 24, 30 and 87; 2.5 and 4 gave the same share
    /// inside the 3 sigma, docs/results.md §11).
    pub position_vertical_coupling: f64,
    /// A hypothesis that was usable stays usable while its 3 sigma is within
    /// this many times the `usable_*_3sigma` tolerances (1: no hysteresis).
    /// Far below the false-valid bounds (1 deg / 6 cm / 3 cm) at 1.25.
    pub usable_hysteresis: f64,
    /// With the handedness searched, the best must have this many times the
    /// support of every live, unfailed hypothesis of the other handedness,
    /// or the handedness is undecided (not usable).
    pub handedness_margin: f64,
    /// A hypothesis that failed a pair is usable again only after this many
    /// consecutive supporting pairs that fit it cleanly
    /// (`rransac::FitRecord`).
    pub recovery_clean_pairs: u32,
    /// A supporting pair fits cleanly when its floor motion's relative error
    /// and its floor-LiDAR turn difference are within this many times the
    /// hypothesis' running means of them ...
    pub clean_fit_factor: f64,
    /// ... or within these floors (relative, and rad): the running means of
    /// a good hypothesis on textured floors are 0.3-3 % and 0.01-0.04 deg.
    pub clean_floor_w_error: f64,
    /// See `clean_floor_w_error` (rad).
    pub clean_floor_turn_error: f64,
    /// This many consecutive supporting pairs that do not fit cleanly make a
    /// hypothesis suspect as a failure does.
    pub dirty_run_suspect: u32,
    /// Generation from all the pairs since the break (`align::joint`) forms
    /// a hypothesis only once their normal equations bound its 3-sigma
    /// position and height within this many times the usable tolerances:
    /// it waits for informative motion rather than guessing.
    pub joint_max_sigma_factor: f64,
    /// RNG seed (runs are deterministic).
    pub seed: u64,
}

impl Default for AlignParams {
    fn default() -> Self {
        Self {
            ransac_iterations: 25,
            handedness: HandednessMode::Auto,
            min_pair_rotation: 3f64.to_radians(),
            min_center_separation: 0.05,
            min_cue_snr: 12.0,
            epipolar: EpipolarTest::Sampson { max_px: 1.5 },
            epipolar_max_tilt: 1f64.to_radians(),
            floor_gate_px: 3.0,
            bottom_weight_power: 3.0,
            window: 10,
            generation_lookback: 4,
            max_hypotheses: 6,
            support_decay: 0.6,
            min_inlier_ratio: 0.35,
            min_floor_inliers: 12,
            min_floor_ratio: 0.1,
            merge_angle: 2f64.to_radians(),
            merge_distance: 0.05,
            merge_height_ratio: 0.05,
            expire_after: 4,
            lost_support_after: 2,
            lost_after: 8,
            switch_margin: 1.2,
            min_tracking_support: 1.0,
            min_supported_pairs: 3,
            lidar_translation_sigma: 0.005,
            min_height: 0.05,
            max_height: 5.0,
            max_offset: 3.0,
            r_g_adopt_angle: 1f64.to_radians(),
            r_g_average_window: 10,
            prior_evidence_pairs: 50,
            usable_rotation_3sigma: 0.8f64.to_radians(),
            usable_position_3sigma: 0.05,
            usable_height_3sigma: 0.025,
            min_distinct_turns: 2,
            distinct_turn_separation: 0.15,
            variance_confidence_z: 2.326,
            variance_factor_floor: 0.01,
            height_vertical_coupling: 2.0,
            position_vertical_coupling: 4.0,
            usable_hysteresis: 1.25,
            handedness_margin: 2.0,
            recovery_clean_pairs: 2,
            clean_fit_factor: 3.0,
            clean_floor_w_error: 0.03,
            clean_floor_turn_error: 0.1f64.to_radians(),
            dirty_run_suspect: 3,
            joint_max_sigma_factor: 4.0,
            seed: 0x001a_700d,
        }
    }
}
