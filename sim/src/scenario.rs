//! Scenario files: the world, the robot's path, the sensors, in TOML.
//!
//! Every length is in metres and every angle in degrees in the file (people
//! write degrees); the simulator converts to radians once. Unknown keys are
//! errors, and every error names the file, the line and the key.

use layoutd_fusion::camera::Intrinsics;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The built-in scenarios: (name, file name, TOML text).
const BUILTINS: &[(&str, &str, &str)] = &[
    ("room", "room.toml", include_str!("../scenarios/room.toml")),
    (
        "cluttered",
        "cluttered.toml",
        include_str!("../scenarios/cluttered.toml"),
    ),
    (
        "corridor",
        "corridor.toml",
        include_str!("../scenarios/corridor.toml"),
    ),
    (
        "lowtexture",
        "lowtexture.toml",
        include_str!("../scenarios/lowtexture.toml"),
    ),
    (
        "corridor_doors",
        "corridor_doors.toml",
        include_str!("../scenarios/corridor_doors.toml"),
    ),
    ("bump", "bump.toml", include_str!("../scenarios/bump.toml")),
    (
        "mirrored",
        "mirrored.toml",
        include_str!("../scenarios/mirrored.toml"),
    ),
];

/// Why a scenario could not be loaded.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// TOML syntax, a wrong type, a missing or unknown key.
    #[error("{file}:{line}:{column}: key `{key}`: {message}")]
    Parse {
        /// The file (or `builtin:NAME`).
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Dotted key path as far as it could be located.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// Well-formed TOML with a value the simulator cannot use.
    #[error("{file}:{line}: key `{key}`: {message}")]
    Invalid {
        /// The file (or `builtin:NAME`).
        file: String,
        /// 1-based line of the key (or of its table) in the file, 0 if absent.
        line: usize,
        /// Dotted key path, e.g. `world.walls[2].points`.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// No built-in scenario by that name.
    #[error("no built-in scenario `{name}` (available: {available})")]
    UnknownBuiltin {
        /// The name asked for.
        name: String,
        /// Comma-separated names.
        available: String,
    },
}

/// Surface appearance kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaterialKind {
    /// Square tiles with grout lines and per-tile brightness (floors).
    Tiles,
    /// Staggered bricks with mortar (walls).
    Bricks,
    /// Multi-scale grain noise (floors).
    Carpet,
    /// Nearly uniform paint: the low-texture case.
    Paint,
    /// Medium noise with blotches.
    Concrete,
}

/// A surface appearance.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// The pattern.
    pub kind: MaterialKind,
    /// Mean albedo, 0..1.
    #[serde(default = "d_brightness")]
    pub brightness: f64,
    /// Pattern contrast, 0..1.
    #[serde(default = "d_contrast")]
    pub contrast: f64,
    /// Pattern size, metres: tile edge, brick length, grain size.
    #[serde(default = "d_scale")]
    pub scale_m: f64,
    /// Low-frequency brightness variation (lighting, dirt), 0..1.
    #[serde(default = "d_variation")]
    pub variation: f64,
}

fn d_brightness() -> f64 {
    0.6
}
fn d_contrast() -> f64 {
    0.3
}
fn d_scale() -> f64 {
    0.4
}
fn d_variation() -> f64 {
    0.15
}

/// A doorway or side opening: a gap cut out of one segment of a polyline.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpeningSpec {
    /// Segment index within the polyline (0 = points[0] to points[1]).
    pub segment: usize,
    /// Start of the gap, metres from the segment's first point.
    pub from_m: f64,
    /// End of the gap, metres from the segment's first point.
    pub to_m: f64,
}

/// A chain of walls.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolylineSpec {
    /// Vertices, metres, world frame.
    pub points: Vec<[f64; 2]>,
    /// Whether the last point joins the first.
    #[serde(default)]
    pub closed: bool,
    /// Gaps cut into segments.
    #[serde(default)]
    pub openings: Vec<OpeningSpec>,
    /// Appearance (default: the world's `wall_material`).
    pub material: Option<MaterialSpec>,
    /// Height, metres (default: the world's `wall_height_m`).
    pub height_m: Option<f64>,
}

/// Furniture: a box the LiDAR sees (if it reaches the scan plane) and the
/// camera sees, that is not a wall of the floor plan.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Centre on the floor, metres.
    pub center: [f64; 2],
    /// Length, width, height, metres.
    pub size: [f64; 3],
    /// Rotation about z, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Appearance (default: concrete-like).
    pub material: Option<MaterialSpec>,
}

/// A glass pane: invisible to the camera, mostly missed by the LiDAR.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlassSpec {
    /// One end, metres.
    pub a: [f64; 2],
    /// Other end, metres.
    pub b: [f64; 2],
    /// Probability a LiDAR beam reflects off it (else it passes through).
    #[serde(default = "d_reflect")]
    pub reflect_prob: f64,
}

fn d_reflect() -> f64 {
    0.15
}

/// The static world.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// Default wall height, metres.
    #[serde(default = "d_wall_height")]
    pub wall_height_m: f64,
    /// Floor appearance.
    pub floor: MaterialSpec,
    /// Default wall appearance.
    pub wall_material: MaterialSpec,
    /// Ceiling albedo (the ceiling is plain and is not labelled).
    #[serde(default = "d_ceiling")]
    pub ceiling_brightness: f64,
    /// Walls.
    pub walls: Vec<PolylineSpec>,
    /// Furniture.
    #[serde(default)]
    pub clutter: Vec<BoxSpec>,
    /// Glass panes.
    #[serde(default)]
    pub glass: Vec<GlassSpec>,
    /// The floor region polygon (default: the first closed polyline).
    pub region: Option<Vec<[f64; 2]>>,
}

fn d_wall_height() -> f64 {
    2.5
}
fn d_ceiling() -> f64 {
    0.85
}

/// The robot's path.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// Waypoints joined by straight lines and circular arcs (metres).
    pub waypoints: Option<Vec<[f64; 2]>>,
    /// Or explicit keyframe poses `[x_m, y_m, theta_deg]`.
    pub poses: Option<Vec<[f64; 3]>>,
    /// Arc radius at waypoints, metres.
    #[serde(default = "d_turn_radius")]
    pub turn_radius_m: f64,
    /// Travel speed, m/s.
    #[serde(default = "d_speed")]
    pub speed_mps: f64,
    /// Turn rate limit, degrees/s.
    #[serde(default = "d_turn_rate")]
    pub turn_rate_dps: f64,
    /// Keyframe spacing along the path: uniform in `[min, max]` metres.
    #[serde(default = "d_spacing")]
    pub keyframe_spacing_m: [f64; 2],
    /// Stop at each keyframe, seconds (the scan and frame are taken at rest).
    #[serde(default = "d_dwell")]
    pub dwell_s: f64,
    /// Stop after this many keyframes.
    pub max_keyframes: Option<usize>,
}

fn d_turn_radius() -> f64 {
    0.5
}
fn d_speed() -> f64 {
    0.3
}
fn d_turn_rate() -> f64 {
    45.0
}
fn d_spacing() -> [f64; 2] {
    [0.10, 0.20]
}
fn d_dwell() -> f64 {
    0.4
}

/// The 2D LiDAR (defaults: an RPLIDAR A3).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSpec {
    /// Scan plane height above the floor, metres.
    pub height_m: f64,
    /// Samples per revolution.
    pub samples_per_rev: usize,
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Longest return, metres.
    pub max_range_m: f64,
    /// Shortest return, metres.
    pub min_range_m: f64,
    /// Range noise: constant part, metres (1 sigma).
    pub range_sigma_m: f64,
    /// Range noise: part proportional to range (1 sigma).
    pub range_sigma_rel: f64,
    /// Probability of a missing return.
    pub dropout_prob: f64,
    /// Beam footprint width, degrees: edges closer than this mix.
    pub beam_width_deg: f64,
    /// Probability that a beam straddling a depth edge returns a mixed range.
    pub mixed_pixel_prob: f64,
    /// Depth jump that counts as an edge, metres.
    pub mixed_threshold_m: f64,
    /// Noise of the reported angle, degrees (1 sigma).
    pub angle_sigma_deg: f64,
    /// Scale error of the angle encoder: a sample at device angle `a` (from
    /// the index mark) is reported at `a (1 + angle_scale_error)`. Scan
    /// matching then turns `1 + angle_scale_error` times as far as the robot
    /// does: the turn-gain bias whose drift loop closure must undo.
    pub angle_scale_error: f64,
    /// Mounted upside down: the reported angle sense is mirrored.
    pub mirrored: bool,
}

impl Default for LidarSpec {
    fn default() -> Self {
        Self {
            height_m: 0.3,
            samples_per_rev: 1600,
            rate_hz: 10.0,
            max_range_m: 25.0,
            min_range_m: 0.15,
            range_sigma_m: 0.003,
            range_sigma_rel: 0.004,
            dropout_prob: 0.01,
            beam_width_deg: 0.4,
            mixed_pixel_prob: 0.5,
            mixed_threshold_m: 0.05,
            angle_sigma_deg: 0.02,
            angle_scale_error: 0.0,
            mirrored: false,
        }
    }
}

/// Pinhole intrinsics in the file (pixels).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    /// Focal length x.
    pub fx: f64,
    /// Focal length y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Skew.
    #[serde(default)]
    pub skew: f64,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

/// The camera and its mount on the LiDAR.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    /// Intrinsics (default: the paper dataset's 1920x1080 camera).
    pub intrinsics: Option<IntrinsicsSpec>,
    /// Optical centre height above the floor, metres.
    pub height_m: f64,
    /// Optical centre (x forward, y left) in the LiDAR frame, metres.
    pub offset_m: [f64; 2],
    /// Pitch down from level, degrees.
    pub tilt_deg: f64,
    /// Heading relative to the LiDAR's x axis (counter-clockwise), degrees.
    pub yaw_deg: f64,
    /// Roll about the optical axis (clockwise in the image), degrees.
    pub roll_deg: f64,
    /// Read noise, digital numbers (1 sigma).
    pub noise_sigma: f64,
    /// Shot noise: variance per digital number of signal.
    pub shot_noise: f64,
    /// Exposure changes between frames: relative amplitude.
    pub exposure_variation: f64,
    /// Mean exposure (gain on albedo).
    pub exposure: f64,
    /// Corner darkening, 0..1.
    pub vignetting: f64,
    /// Anti-aliasing: n x n samples at surface edges.
    pub supersample: u32,
    /// `png` or `jpg`.
    pub image_format: ImageFormat,
    /// JPEG quality 1..=100.
    pub jpeg_quality: u8,
}

/// Image file format of the written dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// Lossless PNG (default).
    Png,
    /// JPEG as in the paper's dataset.
    Jpg,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            intrinsics: None,
            height_m: 0.9,
            offset_m: [0.08, 0.0],
            tilt_deg: 15.0,
            yaw_deg: 0.0,
            roll_deg: 0.0,
            noise_sigma: 1.5,
            shot_noise: 0.02,
            exposure_variation: 0.08,
            exposure: 1.0,
            vignetting: 0.15,
            supersample: 3,
            image_format: ImageFormat::Png,
            jpeg_quality: 95,
        }
    }
}

impl CameraSpec {
    /// Renders at `width` x `height`: the intrinsics in effect, scaled.
    pub fn scale_to(&mut self, width: u32, height: u32) {
        let k = self.intrinsics().scaled(width, height);
        self.intrinsics = Some(IntrinsicsSpec {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            skew: k.skew,
            width: k.width,
            height: k.height,
        });
    }

    /// The intrinsics in effect.
    pub fn intrinsics(&self) -> Intrinsics {
        match self.intrinsics {
            None => Intrinsics::paper_dataset(),
            Some(i) => Intrinsics {
                fx: i.fx,
                fy: i.fy,
                cx: i.cx,
                cy: i.cy,
                skew: i.skew,
                width: i.width,
                height: i.height,
            },
        }
    }
}

/// A knock that moves the camera on its mount (values are changes added to
/// the mount's current ones).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BumpSpec {
    /// Happens just before this keyframe (1-based, as the dataset numbers).
    pub at_keyframe: Option<usize>,
    /// Or at this time, seconds.
    pub at_time_s: Option<f64>,
    /// Change of tilt, degrees.
    #[serde(default)]
    pub tilt_deg: f64,
    /// Change of yaw, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Change of roll, degrees.
    #[serde(default)]
    pub roll_deg: f64,
    /// Change of the horizontal offset, metres.
    #[serde(default)]
    pub offset_m: [f64; 2],
    /// Change of height, metres.
    #[serde(default)]
    pub height_m: f64,
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// Short name.
    pub name: String,
    /// What it is for.
    #[serde(default)]
    pub description: String,
    /// Seed of every random choice (noise, spacing, textures).
    #[serde(default)]
    pub seed: u64,
    /// The world.
    pub world: WorldSpec,
    /// The path.
    pub trajectory: TrajectorySpec,
    /// The LiDAR.
    #[serde(default)]
    pub lidar: LidarSpec,
    /// The camera.
    #[serde(default)]
    pub camera: CameraSpec,
    /// Bumps, in time order.
    #[serde(default)]
    pub bumps: Vec<BumpSpec>,
}

/// A checked scenario with its source text.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The parsed, validated contents.
    pub spec: ScenarioSpec,
    /// Where it came from (`builtin:NAME` or a path), for messages.
    pub source_name: String,
    /// The TOML text (copied into written datasets).
    pub source_text: String,
}

impl Scenario {
    /// Names of the built-in scenarios.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTINS.iter().map(|b| b.0).collect()
    }

    /// A built-in scenario (`room`, `cluttered`, `corridor`,
    /// `corridor_doors`, `lowtexture`, `bump`, `mirrored`); their files are `sim/scenarios/NAME.toml`.
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        let (n, _, text) =
            BUILTINS
                .iter()
                .find(|b| b.0 == name)
                .ok_or_else(|| ScenarioError::UnknownBuiltin {
                    name: name.to_string(),
                    available: Self::builtin_names().join(", "),
                })?;
        Self::from_toml_str(&format!("builtin:{n}"), text)
    }

    /// Reads and checks a scenario file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&path.display().to_string(), &text)
    }

    /// `NAME` of a built-in, else a file path (what `layoutctl sim --scenario` takes).
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        if BUILTINS.iter().any(|b| b.0 == name_or_path) {
            Self::builtin(name_or_path)
        } else {
            Self::from_toml_file(Path::new(name_or_path))
        }
    }

    /// Parses and checks TOML text; `source_name` is used in messages.
    pub fn from_toml_str(source_name: &str, text: &str) -> Result<Self, ScenarioError> {
        let spec: ScenarioSpec = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((0, 0), |s| line_col(text, s.start));
            ScenarioError::Parse {
                file: source_name.to_string(),
                line,
                column,
                key: key_at(text, line),
                message: e.message().trim().to_string(),
            }
        })?;
        let problems = validate(&spec);
        if let Some((key, message)) = problems.into_iter().next() {
            return Err(ScenarioError::Invalid {
                file: source_name.to_string(),
                line: locate_key(text, &key),
                key,
                message,
            });
        }
        Ok(Self {
            spec,
            source_name: source_name.to_string(),
            source_text: text.to_string(),
        })
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Header table and key of the line (for parse errors, which carry a span).
fn key_at(text: &str, line: usize) -> String {
    let mut header = String::new();
    let mut key = String::new();
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            header = t.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
        if i + 1 == line {
            if let Some((k, _)) = t.split_once('=') {
                key = k.trim().to_string();
            }
            break;
        }
    }
    match (header.is_empty(), key.is_empty()) {
        (true, _) => key,
        (false, true) => header,
        (false, false) => format!("{header}.{key}"),
    }
}

/// Line of a dotted key path such as `world.walls[2].points` or
/// `lidar.rate_hz`: the deepest prefix that appears in the file (a key set in
/// an inline table is found at its table's line; a default that is not in the
/// file at all gives the line of its table, or 0).
fn locate_key(text: &str, key: &str) -> usize {
    // Split into (table path with array indices, leaf key).
    let parts: Vec<(String, Option<usize>)> = key
        .split('.')
        .map(|p| match p.split_once('[') {
            Some((n, rest)) => (n.to_string(), rest.trim_end_matches(']').parse().ok()),
            None => (p.to_string(), None),
        })
        .collect();
    let mut best = 0;
    // Try the longest table prefix first.
    for split in (0..=parts.len()).rev() {
        let (table, leaf) = parts.split_at(split);
        let header: Vec<&str> = table.iter().map(|p| p.0.as_str()).collect();
        let header = header.join(".");
        let index = table.last().and_then(|p| p.1).unwrap_or(0);
        let mut count = 0usize;
        let mut inside = header.is_empty();
        let mut table_line = 0;
        for (i, l) in text.lines().enumerate() {
            let t = l.trim();
            if t.starts_with('[') {
                let h = t.trim_matches(|c| c == '[' || c == ']').trim();
                inside = false;
                if h == header {
                    if t.starts_with("[[") {
                        inside = count == index;
                        count += 1;
                    } else {
                        inside = true;
                    }
                    if inside {
                        table_line = i + 1;
                    }
                }
                continue;
            }
            if inside {
                if let (Some((k, _)), Some(first)) = (t.split_once('='), leaf.first()) {
                    if k.trim() == first.0 {
                        return i + 1;
                    }
                }
            }
        }
        if table_line > 0 && best == 0 {
            best = table_line;
        }
        if best > 0 {
            return best;
        }
    }
    best
}

type Problem = (String, String);

fn check(out: &mut Vec<Problem>, ok: bool, key: impl Into<String>, msg: impl Into<String>) {
    if !ok {
        out.push((key.into(), msg.into()));
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn check_material(out: &mut Vec<Problem>, key: &str, m: &MaterialSpec) {
    check(
        out,
        (0.0..=1.0).contains(&m.brightness),
        format!("{key}.brightness"),
        format!("{} is outside 0..=1", m.brightness),
    );
    check(
        out,
        (0.0..=1.0).contains(&m.contrast),
        format!("{key}.contrast"),
        format!("{} is outside 0..=1", m.contrast),
    );
    check(
        out,
        (0.0..=1.0).contains(&m.variation),
        format!("{key}.variation"),
        format!("{} is outside 0..=1", m.variation),
    );
    check(
        out,
        m.scale_m > 0.005 && m.scale_m <= 4.0,
        format!("{key}.scale_m"),
        format!("{} m must be in (0.005, 4]", m.scale_m),
    );
}

/// Every semantic rule, as (key path, message) in file order.
fn validate(s: &ScenarioSpec) -> Vec<Problem> {
    let mut out = Vec::new();
    let o = &mut out;
    let w = &s.world;
    check(
        o,
        w.wall_height_m > 0.0 && w.wall_height_m <= 20.0,
        "world.wall_height_m",
        format!("{} m must be in (0, 20]", w.wall_height_m),
    );
    check_material(o, "world.floor", &w.floor);
    check_material(o, "world.wall_material", &w.wall_material);
    check(
        o,
        (0.0..=1.0).contains(&w.ceiling_brightness),
        "world.ceiling_brightness",
        "must be in 0..=1",
    );
    check(
        o,
        !w.walls.is_empty(),
        "world.walls",
        "at least one wall polyline is needed",
    );
    let mut segments = 0usize;
    for (i, p) in w.walls.iter().enumerate() {
        let k = format!("world.walls[{i}]");
        let n = p.points.len();
        let min = if p.closed { 3 } else { 2 };
        check(
            o,
            n >= min,
            format!("{k}.points"),
            format!(
                "{n} points; a {} polyline needs at least {min}",
                if p.closed { "closed" } else { "open" }
            ),
        );
        check(
            o,
            p.points.iter().all(|q| finite(q)),
            format!("{k}.points"),
            "coordinates must be finite",
        );
        let nseg = if p.closed { n } else { n.saturating_sub(1) };
        for j in 0..nseg {
            let (a, b) = (p.points[j], p.points[(j + 1) % n]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            check(
                o,
                len > 1e-3,
                format!("{k}.points"),
                format!("segment {j} ({a:?} to {b:?}) has zero length"),
            );
        }
        segments += nseg;
        if let Some(h) = p.height_m {
            check(
                o,
                h > 0.0 && h <= 20.0,
                format!("{k}.height_m"),
                format!("{h} m must be in (0, 20]"),
            );
        }
        if let Some(m) = &p.material {
            check_material(o, &format!("{k}.material"), m);
        }
        for (j, op) in p.openings.iter().enumerate() {
            let ok_seg = op.segment < nseg;
            check(
                o,
                ok_seg,
                format!("{k}.openings"),
                format!(
                    "opening {j}: segment {} does not exist (polyline has {nseg})",
                    op.segment
                ),
            );
            if ok_seg {
                let (a, b) = (p.points[op.segment], p.points[(op.segment + 1) % n]);
                let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                check(
                    o,
                    op.from_m >= 0.0 && op.to_m > op.from_m + 0.01 && op.to_m <= len,
                    format!("{k}.openings"),
                    format!("opening {j}: from_m {} to_m {} must satisfy 0 <= from < to <= {len:.3} (segment length)", op.from_m, op.to_m),
                );
            }
        }
    }
    check(
        o,
        segments <= 254,
        "world.walls",
        format!("{segments} wall segments; wall ids are 1..=254"),
    );
    for (i, b) in w.clutter.iter().enumerate() {
        let k = format!("world.clutter[{i}]");
        check(
            o,
            finite(&b.center) && b.yaw_deg.is_finite(),
            format!("{k}.center"),
            "must be finite",
        );
        check(
            o,
            b.size.iter().all(|&v| v > 0.01 && v < 50.0),
            format!("{k}.size"),
            "length, width, height must be in (0.01, 50) m",
        );
        if let Some(m) = &b.material {
            check_material(o, &format!("{k}.material"), m);
        }
    }
    for (i, g) in w.glass.iter().enumerate() {
        let k = format!("world.glass[{i}]");
        check(
            o,
            finite(&g.a) && finite(&g.b) && g.a != g.b,
            format!("{k}.a"),
            "endpoints must be finite and distinct",
        );
        check(
            o,
            (0.0..=1.0).contains(&g.reflect_prob),
            format!("{k}.reflect_prob"),
            "must be in 0..=1",
        );
    }
    if let Some(r) = &w.region {
        check(
            o,
            r.len() >= 3 && r.iter().all(|q| finite(q)),
            "world.region",
            "needs at least 3 finite points",
        );
    } else {
        check(
            o,
            w.walls.iter().any(|p| p.closed),
            "world.region",
            "no closed wall polyline: give the floor region explicitly",
        );
    }

    let t = &s.trajectory;
    match (&t.waypoints, &t.poses) {
        (Some(wp), None) => check(
            o,
            wp.len() >= 2 && wp.iter().all(|q| finite(q)),
            "trajectory.waypoints",
            "needs at least 2 finite points",
        ),
        (None, Some(p)) => check(
            o,
            p.len() >= 2 && p.iter().all(|q| finite(q)),
            "trajectory.poses",
            "needs at least 2 finite [x, y, theta_deg] rows",
        ),
        _ => check(
            o,
            false,
            "trajectory",
            "give exactly one of `waypoints` and `poses`",
        ),
    }
    check(
        o,
        t.speed_mps > 0.0 && t.speed_mps <= 5.0,
        "trajectory.speed_mps",
        format!("{} must be in (0, 5]", t.speed_mps),
    );
    check(
        o,
        t.turn_rate_dps > 0.0 && t.turn_rate_dps <= 720.0,
        "trajectory.turn_rate_dps",
        format!("{} must be in (0, 720]", t.turn_rate_dps),
    );
    check(
        o,
        t.turn_radius_m >= 0.0 && t.turn_radius_m <= 20.0,
        "trajectory.turn_radius_m",
        "must be in [0, 20]",
    );
    let [lo, hi] = t.keyframe_spacing_m;
    check(
        o,
        lo > 0.005 && hi >= lo && hi <= 10.0,
        "trajectory.keyframe_spacing_m",
        format!("[{lo}, {hi}] must satisfy 0.005 < min <= max <= 10"),
    );
    check(
        o,
        t.max_keyframes != Some(0),
        "trajectory.max_keyframes",
        "must be at least 1",
    );

    let l = &s.lidar;
    check(
        o,
        l.rate_hz >= 1.0 && l.rate_hz <= 50.0,
        "lidar.rate_hz",
        format!("{} must be in [1, 50]", l.rate_hz),
    );
    check(
        o,
        (8..=20000).contains(&l.samples_per_rev),
        "lidar.samples_per_rev",
        format!("{} must be in 8..=20000", l.samples_per_rev),
    );
    check(
        o,
        l.height_m > 0.0 && l.height_m < w.wall_height_m,
        "lidar.height_m",
        format!(
            "{} m must be above the floor and below the walls' top ({} m)",
            l.height_m, w.wall_height_m
        ),
    );
    check(
        o,
        l.min_range_m >= 0.0 && l.max_range_m > l.min_range_m,
        "lidar.max_range_m",
        "need 0 <= min_range_m < max_range_m",
    );
    check(
        o,
        l.range_sigma_m >= 0.0 && l.range_sigma_rel >= 0.0 && l.angle_sigma_deg >= 0.0,
        "lidar.range_sigma_m",
        "noise sigmas must be >= 0",
    );
    check(
        o,
        l.angle_scale_error.abs() <= 0.05,
        "lidar.angle_scale_error",
        "must be within +-0.05 (5 %)",
    );
    for (k, v) in [
        ("lidar.dropout_prob", l.dropout_prob),
        ("lidar.mixed_pixel_prob", l.mixed_pixel_prob),
    ] {
        check(
            o,
            (0.0..=1.0).contains(&v),
            k,
            format!("{v} is not a probability"),
        );
    }
    check(
        o,
        (0.0..=5.0).contains(&l.beam_width_deg),
        "lidar.beam_width_deg",
        "must be in [0, 5]",
    );
    check(
        o,
        t.dwell_s >= 1.0 / l.rate_hz + 0.1,
        "trajectory.dwell_s",
        format!(
            "{} s: the robot must rest one revolution ({} s) plus 0.1 s at each keyframe",
            t.dwell_s,
            1.0 / l.rate_hz
        ),
    );

    let c = &s.camera;
    if let Some(i) = &c.intrinsics {
        check(
            o,
            i.fx > 0.0 && i.fy > 0.0 && finite(&[i.cx, i.cy, i.skew]),
            "camera.intrinsics",
            "focal lengths must be positive and values finite",
        );
        check(
            o,
            (16..=8192).contains(&i.width) && (16..=8192).contains(&i.height),
            "camera.intrinsics",
            "width and height must be in 16..=8192",
        );
    }
    check(
        o,
        c.height_m > 0.0 && c.height_m < w.wall_height_m,
        "camera.height_m",
        format!(
            "{} m must be above the floor and below the walls' top",
            c.height_m
        ),
    );
    check(
        o,
        c.tilt_deg.abs() < 80.0
            && c.roll_deg.abs() < 45.0
            && c.yaw_deg.is_finite()
            && finite(&c.offset_m),
        "camera.tilt_deg",
        "tilt within +-80, roll within +-45 degrees, values finite",
    );
    check(
        o,
        c.noise_sigma >= 0.0 && c.shot_noise >= 0.0,
        "camera.noise_sigma",
        "noise must be >= 0",
    );
    check(
        o,
        (0.0..0.9).contains(&c.exposure_variation) && c.exposure > 0.0 && c.exposure < 4.0,
        "camera.exposure_variation",
        "exposure in (0, 4), variation in [0, 0.9)",
    );
    check(
        o,
        (0.0..=0.9).contains(&c.vignetting),
        "camera.vignetting",
        "must be in [0, 0.9]",
    );
    check(
        o,
        (1..=8).contains(&c.supersample),
        "camera.supersample",
        "must be in 1..=8",
    );
    check(
        o,
        (1..=100).contains(&c.jpeg_quality),
        "camera.jpeg_quality",
        "must be in 1..=100",
    );

    for (i, b) in s.bumps.iter().enumerate() {
        let k = format!("bumps[{i}]");
        check(
            o,
            b.at_keyframe.is_some() != b.at_time_s.is_some(),
            k.clone(),
            "give exactly one of `at_keyframe` and `at_time_s`",
        );
        check(
            o,
            b.at_keyframe.is_none_or(|n| n >= 2),
            format!("{k}.at_keyframe"),
            "must be >= 2 (a bump before the first keyframe is just another mount)",
        );
        check(
            o,
            b.at_time_s.is_none_or(|t| t > 0.0 && t.is_finite()),
            format!("{k}.at_time_s"),
            "must be > 0",
        );
        check(
            o,
            finite(&[
                b.tilt_deg,
                b.yaw_deg,
                b.roll_deg,
                b.height_m,
                b.offset_m[0],
                b.offset_m[1],
            ]),
            k,
            "values must be finite",
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_parses() {
        for n in Scenario::builtin_names() {
            Scenario::builtin(n).unwrap_or_else(|e| panic!("{n}: {e}"));
        }
    }

    #[test]
    fn locate_finds_nested_keys() {
        let text = "name = \"x\"\n[world]\nwall_height_m = 2\n[[world.walls]]\npoints = []\n[[world.walls]]\nclosed = true\npoints = [[0,0]]\n[lidar]\nrate_hz = 0\n";
        assert_eq!(locate_key(text, "world.walls[1].points"), 8);
        assert_eq!(locate_key(text, "world.walls[0].points"), 5);
        assert_eq!(locate_key(text, "lidar.rate_hz"), 10);
        assert_eq!(locate_key(text, "lidar.height_m"), 9);
        assert_eq!(locate_key(text, "world.wall_height_m"), 3);
    }
}
