//! The ROS 2 messages the bridge publishes, as serde types whose field order
//! is the definitions' in `bridge/msg/` (CDR has no field names: the order is
//! the layout), and their encoding: XCDR1 little-endian (`CDR_LE`), the
//! 4-byte encapsulation header `00 01 00 00` and the body written by the
//! `cdr-encoding` crate, which aligns each primitive to its size counted from
//! the end of that header, as ROS 2's Fast-CDR does.
//!
//! Fixed-size arrays longer than serde's 32 (`float64[36]` covariances) are
//! [`Fixed`]: written as a tuple, without a length, as CDR wants arrays.

use serde::de::DeserializeOwned;
use serde::ser::SerializeTuple;
use serde::{Deserialize, Serialize, Serializer};

/// A ROS 2 message type: its `package/msg/Type` name.
pub trait RosMessage: Serialize {
    /// `sensor_msgs/msg/LaserScan`.
    const TYPE_NAME: &'static str;
}

/// Errors while encoding.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The CDR writer refused the value (a sequence too long for a u32 length).
    #[error("CDR encoding of {type_name}: {source}")]
    Cdr {
        /// What was encoded.
        type_name: &'static str,
        /// The writer's error.
        source: cdr_encoding::Error,
    },
}

/// The CDR_LE encapsulation header (RTPS 10.5: representation id 0x0001, options 0).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The CDR_BE encapsulation header (representation id 0x0000).
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Errors while decoding a serialized message (a service request).
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Fewer than the 4 bytes of the encapsulation header.
    #[error("{type_name}: {len} bytes, less than the 4-byte CDR encapsulation header")]
    Short {
        /// What was decoded.
        type_name: &'static str,
        /// Bytes given.
        len: usize,
    },
    /// An encapsulation other than plain CDR, little or big endian.
    #[error("{type_name}: encapsulation {header:02x?} at byte 0 is not CDR_LE (00 01) nor CDR_BE (00 00)")]
    Encapsulation {
        /// What was decoded.
        type_name: &'static str,
        /// The first two bytes.
        header: [u8; 2],
    },
    /// The body does not hold the type.
    #[error("{type_name}: CDR body from byte 4: {source}")]
    Cdr {
        /// What was decoded.
        type_name: &'static str,
        /// The reader's error.
        source: cdr_encoding::Error,
    },
}

/// A ROS 2 serialized message (encapsulation header + CDR body) as `M`.
/// Bytes after the message (CDR padding) are ignored, as Fast-CDR does.
pub fn decode<M: RosMessage + DeserializeOwned>(bytes: &[u8]) -> Result<M, DecodeError> {
    let type_name = M::TYPE_NAME;
    if bytes.len() < 4 {
        return Err(DecodeError::Short {
            type_name,
            len: bytes.len(),
        });
    }
    let body = &bytes[4..];
    let cdr = |source| DecodeError::Cdr { type_name, source };
    let value = match [bytes[0], bytes[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<M, byteorder::BigEndian>(body),
        header => return Err(DecodeError::Encapsulation { type_name, header }),
    };
    value.map(|(m, _)| m).map_err(cdr)
}

/// `msg` as a ROS 2 serialized message: encapsulation header + CDR body.
pub fn encode<M: RosMessage>(msg: &M) -> Result<Vec<u8>, EncodeError> {
    let body = cdr_encoding::to_vec::<M, byteorder::LittleEndian>(msg).map_err(|source| {
        EncodeError::Cdr {
            type_name: M::TYPE_NAME,
            source,
        }
    })?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A fixed-size array written as CDR writes arrays: the elements, no length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixed<T, const N: usize>(pub [T; N]);

impl<T: Default + Copy, const N: usize> Default for Fixed<T, N> {
    fn default() -> Self {
        Fixed([T::default(); N])
    }
}

impl<T: Serialize, const N: usize> Serialize for Fixed<T, N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

macro_rules! ros_type {
    ($t:ty, $name:literal) => {
        impl RosMessage for $t {
            const TYPE_NAME: &'static str = $name;
        }
    };
}

/// builtin_interfaces/msg/Time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Time {
    /// Seconds (of the Unix epoch for ROS time).
    pub sec: i32,
    /// Nanoseconds, [0, 1e9).
    pub nanosec: u32,
}

impl Time {
    /// From Unix nanoseconds (negative before 1970, floor-divided).
    pub fn from_unix_ns(ns: i128) -> Time {
        let sec = ns.div_euclid(1_000_000_000);
        let nanosec = ns.rem_euclid(1_000_000_000) as u32;
        Time {
            sec: sec.clamp(i32::MIN as i128, i32::MAX as i128) as i32,
            nanosec,
        }
    }

    /// Unix nanoseconds.
    pub fn unix_ns(&self) -> i128 {
        self.sec as i128 * 1_000_000_000 + self.nanosec as i128
    }
}
ros_type!(Time, "builtin_interfaces/msg/Time");

/// builtin_interfaces/msg/Duration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Duration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

/// std_msgs/msg/Header.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Header {
    /// ROS time of the data.
    pub stamp: Time,
    /// Frame the data is in.
    pub frame_id: String,
}
ros_type!(Header, "std_msgs/msg/Header");

/// std_msgs/msg/String.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}
ros_type!(StringMsg, "std_msgs/msg/String");

/// std_srvs/srv/Trigger's request: empty, so rosidl's one placeholder byte.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// Always 0.
    pub structure_needs_at_least_one_member: u8,
}
ros_type!(TriggerRequest, "std_srvs/srv/Trigger_Request");

/// std_srvs/srv/Trigger's response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the service did what it was asked.
    pub success: bool,
    /// What it did, or why not.
    pub message: String,
}
ros_type!(TriggerResponse, "std_srvs/srv/Trigger_Response");

/// The ROS 2 service type of the bridge's services (`~/status`, `~/realign`).
pub const TRIGGER_SERVICE: &str = "std_srvs/srv/Trigger";

/// std_msgs/msg/ColorRGBA.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ColorRGBA {
    /// Red, 0..1.
    pub r: f32,
    /// Green, 0..1.
    pub g: f32,
    /// Blue, 0..1.
    pub b: f32,
    /// Opacity, 0..1.
    pub a: f32,
}

/// geometry_msgs/msg/Point.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Point {
    /// m.
    pub x: f64,
    /// m.
    pub y: f64,
    /// m.
    pub z: f64,
}

/// geometry_msgs/msg/Vector3.
pub type Vector3 = Point;

/// geometry_msgs/msg/Quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::yaw(0.0)
    }
}

impl Quaternion {
    /// A rotation by `theta` (rad, counter-clockwise) about z.
    pub fn yaw(theta: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (theta / 2.0).sin(),
            w: (theta / 2.0).cos(),
        }
    }
}

/// geometry_msgs/msg/Pose.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Pose {
    /// m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// geometry_msgs/msg/PoseWithCovariance: row-major 6x6 over (x, y, z, rot x, rot y, rot z).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6x6 covariance.
    pub covariance: Fixed<f64, 36>,
}

/// geometry_msgs/msg/PoseWithCovarianceStamped.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose.
    pub pose: PoseWithCovariance,
}
ros_type!(
    PoseWithCovarianceStamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped"
);

/// geometry_msgs/msg/Twist.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// geometry_msgs/msg/TwistWithCovariance.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6x6 covariance.
    pub covariance: Fixed<f64, 36>,
}

/// nav_msgs/msg/Odometry.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Odometry {
    /// Stamp and the pose's frame.
    pub header: Header,
    /// The twist's frame.
    pub child_frame_id: String,
    /// Pose in `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// Twist in `child_frame_id`.
    pub twist: TwistWithCovariance,
}
ros_type!(Odometry, "nav_msgs/msg/Odometry");

/// geometry_msgs/msg/Transform.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Transform {
    /// m.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// geometry_msgs/msg/TransformStamped.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Child in parent.
    pub transform: Transform,
}

/// tf2_msgs/msg/TFMessage.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}
ros_type!(TFMessage, "tf2_msgs/msg/TFMessage");

/// sensor_msgs/msg/LaserScan.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LaserScan {
    /// Stamp of the first ray and the LiDAR frame.
    pub header: Header,
    /// rad.
    pub angle_min: f32,
    /// rad.
    pub angle_max: f32,
    /// rad between rays.
    pub angle_increment: f32,
    /// s between rays.
    pub time_increment: f32,
    /// s between scans.
    pub scan_time: f32,
    /// m.
    pub range_min: f32,
    /// m.
    pub range_max: f32,
    /// m; +inf where there was no return.
    pub ranges: Vec<f32>,
    /// Device quality per ray.
    pub intensities: Vec<f32>,
}
ros_type!(LaserScan, "sensor_msgs/msg/LaserScan");

/// sensor_msgs/msg/PointField.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PointField {
    /// Field name.
    pub name: String,
    /// Byte offset in a point.
    pub offset: u32,
    /// `FLOAT32` = 7, ...
    pub datatype: u8,
    /// Elements.
    pub count: u32,
}

/// sensor_msgs/msg/PointCloud2.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PointCloud2 {
    /// Stamp and frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Layout of a point.
    pub fields: Vec<PointField>,
    /// Byte order of `data`.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points.
    pub data: Vec<u8>,
    /// No invalid points.
    pub is_dense: bool,
}
ros_type!(PointCloud2, "sensor_msgs/msg/PointCloud2");

/// sensor_msgs/msg/CompressedImage.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CompressedImage {
    /// Capture stamp and camera frame.
    pub header: Header,
    /// `jpeg`.
    pub format: String,
    /// The encoded image.
    pub data: Vec<u8>,
}
ros_type!(CompressedImage, "sensor_msgs/msg/CompressedImage");

/// nav_msgs/msg/MapMetaData.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MapMetaData {
    /// When the map was made.
    pub map_load_time: Time,
    /// m per cell.
    pub resolution: f32,
    /// Cells.
    pub width: u32,
    /// Cells.
    pub height: u32,
    /// Cell (0, 0)'s corner in the map frame.
    pub origin: Pose,
}

/// nav_msgs/msg/OccupancyGrid.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct OccupancyGrid {
    /// Stamp and map frame.
    pub header: Header,
    /// Geometry.
    pub info: MapMetaData,
    /// Row-major, 0 free, 100 occupied, -1 unknown.
    pub data: Vec<i8>,
}
ros_type!(OccupancyGrid, "nav_msgs/msg/OccupancyGrid");

/// visualization_msgs/msg/UVCoordinate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UVCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// visualization_msgs/msg/MeshFile.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MeshFile {
    /// Name.
    pub filename: String,
    /// Contents.
    pub data: Vec<u8>,
}

/// visualization_msgs/msg/Marker.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace of the id.
    pub ns: String,
    /// Id within `ns`.
    pub id: i32,
    /// `LINE_LIST` = 5, `SPHERE_LIST` = 7, ...
    pub r#type: i32,
    /// `ADD` = 0, `DELETEALL` = 3.
    pub action: i32,
    /// Pose of the points' frame.
    pub pose: Pose,
    /// Line width / sphere size (m).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRGBA,
    /// 0: forever.
    pub lifetime: Duration,
    /// Re-transform every frame.
    pub frame_locked: bool,
    /// Points.
    pub points: Vec<Point>,
    /// Per-point colours.
    pub colors: Vec<ColorRGBA>,
    /// Texture URI.
    pub texture_resource: String,
    /// Texture.
    pub texture: CompressedImage,
    /// Texture coordinates.
    pub uv_coordinates: Vec<UVCoordinate>,
    /// Text.
    pub text: String,
    /// Mesh URI.
    pub mesh_resource: String,
    /// Mesh.
    pub mesh_file: MeshFile,
    /// Mesh materials.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// `LINE_LIST`.
    pub const LINE_LIST: i32 = 5;
    /// `SPHERE_LIST`.
    pub const SPHERE_LIST: i32 = 7;
    /// `ADD`.
    pub const ADD: i32 = 0;
    /// `DELETEALL`.
    pub const DELETEALL: i32 = 3;
}

/// visualization_msgs/msg/MarkerArray.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}
ros_type!(MarkerArray, "visualization_msgs/msg/MarkerArray");

/// diagnostic_msgs/msg/KeyValue.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// diagnostic_msgs/msg/DiagnosticStatus.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DiagnosticStatus {
    /// `OK` 0, `WARN` 1, `ERROR` 2, `STALE` 3.
    pub level: u8,
    /// What is reported on.
    pub name: String,
    /// Summary.
    pub message: String,
    /// Device.
    pub hardware_id: String,
    /// Values.
    pub values: Vec<KeyValue>,
}

/// diagnostic_msgs/msg/DiagnosticArray.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// Statuses.
    pub status: Vec<DiagnosticStatus>,
}
ros_type!(DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_bytes_are_cdr_le() {
        let h = Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "map".into(),
        };
        assert_eq!(
            encode(&h).unwrap(),
            [0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 4, 0, 0, 0, b'm', b'a', b'p', 0]
        );
    }

    #[test]
    fn doubles_align_to_eight_after_the_header() {
        // Header "map" ends at body offset 16; the f64 covariance starts at 16.
        let p = PoseWithCovarianceStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: "map".into(),
            },
            ..Default::default()
        };
        let bytes = encode(&p).unwrap();
        assert_eq!(bytes.len(), 4 + 16 + 7 * 8 + 36 * 8);
    }

    #[test]
    fn time_from_unix_ns() {
        assert_eq!(
            Time::from_unix_ns(1_700_000_000_123_456_789),
            Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            }
        );
        assert_eq!(
            Time::from_unix_ns(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
    }
}
