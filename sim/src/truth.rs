//! `truth.json`: the ground truth the paper's data lacks, machine-readable.
//!
//! Schema (version 1; all lengths metres, angles radians, times ns):
//! ```text
//! format "layoutd-sim-truth", version 1, scenario, seed, conventions {..text..}
//! world_from_map {x, y, theta}          map = physical LiDAR frame at keyframe 1
//! lidar {height_m, mirrored, samples_per_rev, rate_hz, sample_period_ns,
//!        max_range_m, device_from_lidar: [[3x3]]}   (identity, or half a turn about x)
//! camera {intrinsics {fx, fy, cx, cy, skew, width, height}, image_format,
//!         labels_size [w, h]}
//! walls [{id, a [x, y], b [x, y]}]      map frame, one entry per line of floorPlan.txt
//! corners [[x, y]], region [[x, y]]     map frame
//! furniture [{corners [[x, y] x4], height_m}], glass [{a, b, reflect_prob}]  map frame
//! epochs [{from_ns, mount {height_m, offset_m, tilt, yaw, roll}, extrinsic}]
//! keyframes [{number, image, scan, labels, arrive_ns, depart_ns, scan_start_ns,
//!             scan_end_ns, sample_period_ns, frame_ns, exposure_gain,
//!             pose_world, pose_map, pose_file (the row of pose.txt, SI), epoch, extrinsic}]
//! extrinsic = {t_lidar_cam {rotation [[3x3]] row-major, translation [x, y, z],
//!              quaternion_wxyz}, t_device_cam {same}, camera_height_d,
//!              paper {d, phi, o, sy, r_g}, paper_device {..}}
//! ```
//! Sample `i` of `lidar/N.txt` (file line order) was taken at
//! `scan_start_ns + round(i * sample_period_ns)`.

use crate::rig::{Mount, PaperAlignment};
use crate::simulator::Extrinsic;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::Se2;
use nalgebra::Isometry3;
use serde::Serialize;

/// A rigid 3D transform for JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Pose3 {
    /// Row-major rotation.
    pub rotation: [[f64; 3]; 3],
    /// Translation.
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion (w, x, y, z).
    pub quaternion_wxyz: [f64; 4],
}

impl From<&Isometry3<f64>> for Pose3 {
    fn from(t: &Isometry3<f64>) -> Self {
        let r = t.rotation.to_rotation_matrix();
        let m = r.matrix();
        let q = t.rotation.quaternion();
        let v = t.translation.vector;
        Self {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation: [v.x, v.y, v.z],
            quaternion_wxyz: [q.w, q.i, q.j, q.k],
        }
    }
}

/// The extrinsic for JSON.
#[derive(Debug, Clone, Serialize)]
pub struct ExtrinsicTruth {
    /// Camera (OpenCV) to physical LiDAR frame.
    pub t_lidar_cam: Pose3,
    /// Camera to the scans' device frame.
    pub t_device_cam: Pose3,
    /// Camera height above the floor.
    pub camera_height_d: f64,
    /// Paper parameters, physical LiDAR frame.
    pub paper: PaperAlignment,
    /// Paper parameters, device frame.
    pub paper_device: PaperAlignment,
}

impl From<&Extrinsic> for ExtrinsicTruth {
    fn from(e: &Extrinsic) -> Self {
        Self {
            t_lidar_cam: (&e.t_lidar_cam).into(),
            t_device_cam: (&e.t_device_cam).into(),
            camera_height_d: e.camera_height,
            paper: e.paper,
            paper_device: e.paper_device,
        }
    }
}

/// A wall line of floorPlan.txt.
#[derive(Debug, Clone, Serialize)]
pub struct WallTruth {
    /// Wall id (the label value in segmentGT).
    pub id: u8,
    /// First endpoint, map frame.
    pub a: [f64; 2],
    /// Second endpoint, map frame.
    pub b: [f64; 2],
}

/// Furniture in the map frame.
#[derive(Debug, Clone, Serialize)]
pub struct FurnitureTruth {
    /// Footprint corners.
    pub corners: Vec<[f64; 2]>,
    /// Height.
    pub height_m: f64,
}

/// Glass in the map frame.
#[derive(Debug, Clone, Serialize)]
pub struct GlassTruth {
    /// One end.
    pub a: [f64; 2],
    /// Other end.
    pub b: [f64; 2],
    /// LiDAR reflection probability.
    pub reflect_prob: f64,
}

/// LiDAR facts.
#[derive(Debug, Clone, Serialize)]
pub struct LidarTruth {
    /// Scan plane height above the floor.
    pub height_m: f64,
    /// Mounted upside down (scans mirrored).
    pub mirrored: bool,
    /// Samples per revolution.
    pub samples_per_rev: usize,
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Time between samples.
    pub sample_period_ns: f64,
    /// Maximum range.
    pub max_range_m: f64,
    /// Rotation from the physical LiDAR frame to the device frame.
    pub device_from_lidar: [[f64; 3]; 3],
}

/// Camera facts.
#[derive(Debug, Clone, Serialize)]
pub struct CameraTruth {
    /// Intrinsics of the images.
    pub intrinsics: Intrinsics,
    /// `png` or `jpg`.
    pub image_format: String,
    /// Size of segmentGT images (the full image size).
    pub labels_size: [u32; 2],
}

/// One mount epoch.
#[derive(Debug, Clone, Serialize)]
pub struct EpochTruth {
    /// Start time.
    pub from_ns: u64,
    /// The mount.
    pub mount: Mount,
    /// The extrinsic.
    pub extrinsic: ExtrinsicTruth,
}

/// One keyframe.
#[derive(Debug, Clone, Serialize)]
pub struct KeyframeTruth {
    /// 1-based number N of images/undistN, lidar/N.txt, segmentGT/gtN.png.
    pub number: usize,
    /// Relative image path.
    pub image: String,
    /// Relative scan path.
    pub scan: String,
    /// Relative label path.
    pub labels: String,
    /// Arrival at rest.
    pub arrive_ns: u64,
    /// Departure.
    pub depart_ns: u64,
    /// First sample of the scan.
    pub scan_start_ns: u64,
    /// One revolution later.
    pub scan_end_ns: u64,
    /// Time between samples.
    pub sample_period_ns: f64,
    /// Image exposure time.
    pub frame_ns: u64,
    /// Exposure gain of the image.
    pub exposure_gain: f32,
    /// Physical LiDAR pose, world frame.
    pub pose_world: Se2,
    /// Physical LiDAR pose, map frame.
    pub pose_map: Se2,
    /// The pose.txt row in SI units (the device frame's view: mirrored when
    /// the LiDAR is).
    pub pose_file: Se2,
    /// Mount epoch index.
    pub epoch: usize,
    /// The extrinsic at this keyframe.
    pub extrinsic: ExtrinsicTruth,
}

/// The whole file.
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    /// "layoutd-sim-truth".
    pub format: &'static str,
    /// Schema version.
    pub version: u32,
    /// Scenario name.
    pub scenario: String,
    /// Scenario seed.
    pub seed: u64,
    /// Human-readable statement of the frames.
    pub conventions: Vec<&'static str>,
    /// Map frame in the world.
    pub world_from_map: Se2,
    /// LiDAR.
    pub lidar: LidarTruth,
    /// Camera.
    pub camera: CameraTruth,
    /// Walls (map frame).
    pub walls: Vec<WallTruth>,
    /// Corners (map frame).
    pub corners: Vec<[f64; 2]>,
    /// Floor region polygon (map frame).
    pub region: Vec<[f64; 2]>,
    /// Furniture (map frame).
    pub furniture: Vec<FurnitureTruth>,
    /// Glass (map frame).
    pub glass: Vec<GlassTruth>,
    /// Mount epochs.
    pub epochs: Vec<EpochTruth>,
    /// Keyframes.
    pub keyframes: Vec<KeyframeTruth>,
}

/// The conventions text written into every truth file.
pub const CONVENTIONS: &[&str] = &[
    "units: metres, radians, nanoseconds; pose.txt and floorPlan.txt are in cm as the paper's dataset",
    "world: the scenario file's frame, z up, floor at z = 0",
    "physical LiDAR frame: x forward, y left, z up, origin at the LiDAR centre, height lidar.height_m above the floor",
    "device frame: the frame the scans are reported in; equals the physical frame unless lidar.mirrored, then it is the physical frame turned half a turn about x (y and z negated)",
    "lidar/N.txt: angle a counter-clockwise in the device frame, point (r cos a, r sin a); range 0 = no return",
    "map frame: the physical LiDAR frame at keyframe 1; walls, corners, region, furniture and floorPlan.txt are in it (never mirrored)",
    "pose.txt: the device frame's pose relative to keyframe 1 (x_cm y_cm theta_rad); equals pose_map unless mirrored, then (x, -y, -theta)",
    "camera frame: OpenCV (x right, y down, z forward); t_lidar_cam maps camera coordinates to the physical LiDAR frame",
    "segmentGT/gtN.png: 8-bit gray labels at the full image size, one ray per pixel centre: 0 floor, wall id 1..=254 (walls[].id), 255 unknown (ceiling, furniture, nothing)",
    "paper: x_l = d R(phi) diag(1, sy) p_g + o for floor points, p_g = (X_g/Z_g, Y_g/Z_g), (X_g, Y_g, Z_g) = R_g x_c; R_g rows e_X (camera x made horizontal), e_Y = e_Z x e_X, e_Z (down)",
];
