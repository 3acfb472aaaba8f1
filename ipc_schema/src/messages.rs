//! The `#[repr(C)]` zero-copy message types.
//!
//! Every type carries an explicit, versioned iceoryx2 type name
//! (`layoutd.v<N>.<Type>`): without it iceoryx2 uses the Rust module path and
//! the same struct built in two crates would not connect, and with the version
//! in it a peer built against another schema fails to connect instead of
//! misreading bytes. Fields are laid out without implicit padding (explicit
//! `_reserved` fields) so C, C++ and Python (ctypes) mirrors are easy to keep
//! byte-identical; `clients/` holds those mirrors and a test checks them.
//!
//! Units are SI: metres, radians, nanoseconds of CLOCK_MONOTONIC. The pose
//! and status messages carry `mono_to_unix_ns`, the offset the writer
//! measured from CLOCK_MONOTONIC to Unix time (CLOCK_REALTIME) when it
//! published: `unix_ns = stamp_ns + mono_to_unix_ns`.
//!
//! Schema 2 (from 1): the alignment state `Confirming`, the status' reason
//! code and the 3-sigma rotation / position / height of the usability gate,
//! `mono_to_unix_ns` in [`AlignedPose`] and [`AlignmentStatus`]; the map
//! frame (`map_id` and [`LocalizationState`]) in poses, layouts and status;
//! the status' counts of layouts and labels skipped to keep the pose path on
//! time.

use iceoryx2::prelude::ZeroCopySend;

/// Version of this schema. Bump it on any change of a type's layout or meaning,
/// together with the `vN` in every `type_name`.
pub const SCHEMA_VERSION: u32 = 2;

/// Maximum walls in one [`Layout`] message.
pub const MAX_WALLS: usize = 256;
/// Maximum corners in one [`Layout`] message.
pub const MAX_CORNERS: usize = 256;
/// Maximum vertices of the floor region polygon in one [`Layout`] message.
pub const MAX_REGION_VERTICES: usize = 1024;
/// Bytes of text in a [`ControlResponse`].
pub const CONTROL_MESSAGE_LEN: usize = 192;

/// Header of a LiDAR revolution; the payload is a slice of [`LidarSample`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.ScanHeader")]
pub struct ScanHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Configured device id (several LiDARs can share a root).
    pub device_id: u32,
    /// Revolution counter of the driver, +1 per published scan.
    pub sequence: u64,
    /// CLOCK_MONOTONIC ns of the first sample of the revolution.
    pub stamp_start_ns: u64,
    /// CLOCK_MONOTONIC ns of the last sample of the revolution.
    pub stamp_end_ns: u64,
    /// Number of valid entries in the payload slice.
    pub sample_count: u32,
    /// The scan mode (see [`ScanMode`]) as its `u32` code.
    pub scan_mode: u32,
    /// Samples lost inside this revolution (checksum failures, gaps).
    pub lost_samples: u32,
    /// Reserved, zero.
    pub _reserved: u32,
}

/// RPLIDAR scan modes as published (the device's own mode ids differ per model).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanMode {
    /// Unknown or replayed data.
    Unknown = 0,
    /// Standard nodes (0x81).
    Standard = 1,
    /// Legacy express capsules (0x82).
    Express = 2,
    /// Ultra capsules (0x84): Boost, Sensitivity, Stability on the A3.
    Boost = 3,
    /// Ultra capsules, Sensitivity mode.
    Sensitivity = 4,
    /// Ultra capsules, Stability mode.
    Stability = 5,
    /// Dense capsules (0x85).
    Dense = 6,
    /// Recorded data (replay) or simulation.
    Replay = 7,
}

impl ScanMode {
    /// Decodes a published code; unknown codes map to [`ScanMode::Unknown`].
    pub fn from_code(code: u32) -> Self {
        match code {
            1 => Self::Standard,
            2 => Self::Express,
            3 => Self::Boost,
            4 => Self::Sensitivity,
            5 => Self::Stability,
            6 => Self::Dense,
            7 => Self::Replay,
            _ => Self::Unknown,
        }
    }
}

/// Sample flag: first sample of a revolution (the device's start bit).
pub const SAMPLE_FLAG_SYNC: u8 = 1;
/// Sample flag: no return (range 0 from the device); the angle is still valid.
pub const SAMPLE_FLAG_NO_RETURN: u8 = 2;

/// One LiDAR sample. Angles are counter-clockwise seen from above (z up, REP 103)
/// in [0, 2 pi): the RPLIDAR reports clockwise angles and its driver converts.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.LidarSample")]
pub struct LidarSample {
    /// Angle, radians, CCW, [0, 2 pi).
    pub angle_rad: f32,
    /// Range, metres; 0 means no return.
    pub range_m: f32,
    /// Time of the sample relative to `stamp_start_ns`, ns.
    pub offset_ns: u32,
    /// Device quality (0-255; its meaning depends on the mode).
    pub quality: u8,
    /// `SAMPLE_FLAG_*` bits.
    pub flags: u8,
    /// Reserved, zero.
    pub _reserved: u16,
}

/// FourCC code of a pixel format, as V4L2 writes it (little-endian ASCII).
pub const fn fourcc(code: &[u8; 4]) -> u32 {
    (code[0] as u32) | ((code[1] as u32) << 8) | ((code[2] as u32) << 16) | ((code[3] as u32) << 24)
}

/// 8-bit gray, one byte per pixel.
pub const FOURCC_GREY: u32 = fourcc(b"GREY");
/// YUYV 4:2:2, two bytes per pixel.
pub const FOURCC_YUYV: u32 = fourcc(b"YUYV");
/// Packed RGB, three bytes per pixel.
pub const FOURCC_RGB3: u32 = fourcc(b"RGB3");

/// Header of a camera frame; the payload is a `[u8]` slice of
/// `stride * height` bytes (the service's slice length may be larger).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.FrameHeader")]
pub struct FrameHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Configured device id.
    pub device_id: u32,
    /// V4L2 sequence number (or the replay index).
    pub sequence: u64,
    /// CLOCK_MONOTONIC ns of the capture.
    pub stamp_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes per row in the payload.
    pub stride: u32,
    /// Pixel format of the payload (a `FOURCC_*`).
    pub fourcc: u32,
    /// Frames lost so far (V4L2 sequence gaps, device reopen), cumulative.
    pub dropped_frames: u64,
    /// Bytes of the payload that hold the image (`stride * height`).
    pub payload_len: u64,
}

/// Alignment state, as in [`AlignmentStatus::state`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlignmentState {
    /// No hypothesis yet: collecting keyframes.
    Searching = 0,
    /// The best hypothesis explains the data and its own uncertainty is
    /// within the tolerances: camera poses and labels are published.
    Tracking = 1,
    /// The best lost its support (a bump?): looking for a new one; poses
    /// continue from the LiDAR alone.
    Realigning = 2,
    /// Sensors stale or no usable data.
    Lost = 3,
    /// A hypothesis explains the data but its evidence does not yet put it
    /// within the tolerances (see [`AlignmentStatus::reason`]): not usable,
    /// poses carry `camera_valid = 0`.
    Confirming = 4,
}

impl AlignmentState {
    /// Decodes a published code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Searching),
            1 => Some(Self::Tracking),
            2 => Some(Self::Realigning),
            3 => Some(Self::Lost),
            4 => Some(Self::Confirming),
            _ => None,
        }
    }
}

/// Why the alignment is not usable yet, as in [`AlignmentStatus::reason`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfirmReason {
    /// Usable, or not confirming.
    None = 0,
    /// Too few keyframe pairs in the hypothesis' fit to judge it.
    TooFewPairs = 1,
    /// Its supporting motion turned about too few distinct centres.
    TooFewDistinctTurns = 2,
    /// A hypothesis of the other LiDAR handedness explains the data as well.
    HandednessUndecided = 3,
    /// 3 sigma of the camera rotation above the tolerance.
    RotationSigma = 4,
    /// 3 sigma of the horizontal camera position above the tolerance.
    PositionSigma = 5,
    /// 3 sigma of the camera height above the tolerance.
    HeightSigma = 6,
    /// It failed a keyframe pair, and the pairs since do not yet fit it as
    /// closely as before (a knock is suspected).
    FitChanged = 7,
}

impl ConfirmReason {
    /// Decodes a published code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::None),
            1 => Some(Self::TooFewPairs),
            2 => Some(Self::TooFewDistinctTurns),
            3 => Some(Self::HandednessUndecided),
            4 => Some(Self::RotationSigma),
            5 => Some(Self::PositionSigma),
            6 => Some(Self::HeightSigma),
            7 => Some(Self::FitChanged),
            _ => None,
        }
    }
}

/// In which frame poses and layouts are, as in `localization` of
/// [`AlignedPose`], [`Layout`] and [`AlignmentStatus`]. Together with
/// `map_id` it lets an application tell a change of frame from motion.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LocalizationState {
    /// Poses are in this session's own frame, which starts at the daemon's
    /// first keyframe; `map_id` names that session map and changes when the
    /// daemon restarts.
    Session = 0,
    /// A saved map is loaded and being searched; poses are still in the
    /// session frame.
    Localizing = 1,
    /// Poses are in the saved map's frame (`map_id` names it).
    Localized = 2,
    /// The saved map fits in more than one place (a symmetric room): poses
    /// stay in the session frame until the ambiguity resolves.
    Ambiguous = 3,
}

impl LocalizationState {
    /// Decodes a published code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Session),
            1 => Some(Self::Localizing),
            2 => Some(Self::Localized),
            3 => Some(Self::Ambiguous),
            _ => None,
        }
    }
}

/// Handedness of the LiDAR relative to the camera.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handedness {
    /// Not decided yet.
    Unknown = 0,
    /// Same handedness as the camera's world.
    Upright = 1,
    /// Mirrored (upside-down LiDAR or opposite angle sense): outputs are un-mirrored.
    Mirrored = 2,
}

/// Aligned pose at one keyframe.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.AlignedPose")]
pub struct AlignedPose {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// [`AlignmentState`] code at this keyframe.
    pub alignment_state: u32,
    /// Keyframe counter.
    pub keyframe_id: u64,
    /// CLOCK_MONOTONIC ns of the keyframe's scan.
    pub stamp_ns: u64,
    /// Alignment epoch: +1 each time a new alignment wins.
    pub epoch: u64,
    /// LiDAR pose in the map: x (m), y (m), theta (rad).
    pub lidar_pose: [f64; 3],
    /// Row-major 3x3 covariance of `lidar_pose` (m^2, m rad, rad^2).
    pub lidar_covariance: [f64; 9],
    /// Camera centre in the map (m); z is the height above the floor.
    pub camera_position: [f64; 3],
    /// Camera orientation in the map as a unit quaternion (x, y, z, w), mapping
    /// OpenCV camera axes to the map (z up).
    pub camera_orientation: [f64; 4],
    /// 1 when the camera pose is valid (the alignment is usable: state
    /// Tracking), else 0.
    pub camera_valid: u32,
    /// [`LocalizationState`] code: which frame `lidar_pose` is in.
    pub localization: u32,
    /// CLOCK_REALTIME - CLOCK_MONOTONIC (ns) measured when published:
    /// `stamp_ns + mono_to_unix_ns` is the Unix time of the keyframe.
    pub mono_to_unix_ns: i64,
    /// Id of the map whose frame the pose is in (see `localization`).
    pub map_id: u64,
}

/// One wall of the floor plan.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.Wall")]
pub struct Wall {
    /// Stable wall id, 1..=254 (the segmentation label of that wall).
    pub id: u32,
    /// Number of keyframes that observed the wall.
    pub support: u32,
    /// First endpoint in the map (m).
    pub a: [f64; 2],
    /// Second endpoint in the map (m).
    pub b: [f64; 2],
}

/// The floor plan at a keyframe, in the map frame (un-mirrored, z up).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.Layout")]
pub struct Layout {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Valid entries of `walls`.
    pub wall_count: u32,
    /// Keyframe counter.
    pub keyframe_id: u64,
    /// CLOCK_MONOTONIC ns of the keyframe.
    pub stamp_ns: u64,
    /// Alignment epoch the layout was built with.
    pub epoch: u64,
    /// Valid entries of `corners`.
    pub corner_count: u32,
    /// Valid entries of `region` (a closed polygon; last joins first).
    pub region_count: u32,
    /// Id of the map whose frame the layout is in.
    pub map_id: u64,
    /// [`LocalizationState`] code.
    pub localization: u32,
    /// Reserved, zero.
    pub _reserved: u32,
    /// Walls.
    pub walls: [Wall; MAX_WALLS],
    /// Corners where walls meet (m).
    pub corners: [[f64; 2]; MAX_CORNERS],
    /// Closed floor region polygon of the explored area (m).
    pub region: [[f64; 2]; MAX_REGION_VERTICES],
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            wall_count: 0,
            keyframe_id: 0,
            stamp_ns: 0,
            epoch: 0,
            corner_count: 0,
            region_count: 0,
            map_id: 0,
            localization: LocalizationState::Session as u32,
            _reserved: 0,
            walls: [Wall::default(); MAX_WALLS],
            corners: [[0.0; 2]; MAX_CORNERS],
            region: [[0.0; 2]; MAX_REGION_VERTICES],
        }
    }
}

/// The alignment status, published at every keyframe and on change.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.AlignmentStatus")]
pub struct AlignmentStatus {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// [`AlignmentState`] code.
    pub state: u32,
    /// Keyframe counter.
    pub keyframe_id: u64,
    /// CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// Alignment epoch.
    pub epoch: u64,
    /// Keyframes since the best hypothesis last changed.
    pub keyframes_since_change: u64,
    /// Keyframe candidates dropped because the engine fell behind (cumulative).
    pub dropped_keyframes: u64,
    /// Scale d of the best hypothesis: the camera height above the floor (m).
    pub d: f64,
    /// Rotation phi of the best hypothesis (rad).
    pub phi: f64,
    /// Camera centre o in the LiDAR XY plane (m).
    pub o: [f64; 2],
    /// Row-major R_g (camera to top-down frame), eq. 1.
    pub r_g: [f64; 9],
    /// Support of the best hypothesis: inlier ratio over its window, 0..1.
    pub support: f64,
    /// Confidence of the best hypothesis, 0..1.
    pub confidence: f64,
    /// Live hypotheses in the multi-hypothesis state.
    pub live_hypotheses: u32,
    /// [`Handedness`] code of the best hypothesis.
    pub handedness: u32,
    /// Bit 0: LiDAR stale; bit 1: camera stale.
    pub stale_sensors: u32,
    /// 1 when a best hypothesis exists (the fields above are valid).
    pub has_hypothesis: u32,
    /// 3 sigma of the best's camera rotation (rad) the usability gate
    /// judged; NaN when it has none yet.
    pub sigma3_rotation: f64,
    /// 3 sigma of the best's horizontal camera position (m); NaN when none.
    pub sigma3_position: f64,
    /// 3 sigma of the best's camera height (m); NaN when none.
    pub sigma3_height: f64,
    /// CLOCK_REALTIME - CLOCK_MONOTONIC (ns) measured when published.
    pub mono_to_unix_ns: i64,
    /// [`ConfirmReason`] code: why the state is `Confirming` (0 otherwise).
    pub reason: u32,
    /// [`LocalizationState`] code.
    pub localization: u32,
    /// Id of the map whose frame poses are in.
    pub map_id: u64,
    /// Keyframes whose layout update was skipped to keep the pose path on
    /// time (cumulative).
    pub layouts_skipped: u64,
    /// Keyframes whose labels were skipped to keep the pose path on time
    /// (cumulative).
    pub labels_skipped: u64,
}

/// Stale bit for the LiDAR in [`AlignmentStatus::stale_sensors`].
pub const STALE_LIDAR: u32 = 1;
/// Stale bit for the camera in [`AlignmentStatus::stale_sensors`].
pub const STALE_CAMERA: u32 = 2;

/// Header of a segmentation label image; the payload is `[u8]`, one label per
/// pixel, row-major: 0 = floor, 1..=254 = wall id, 255 = unknown.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.LabelsHeader")]
pub struct LabelsHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Reserved, zero.
    pub _reserved: u32,
    /// Keyframe counter.
    pub keyframe_id: u64,
    /// CLOCK_MONOTONIC ns of the keyframe's frame.
    pub stamp_ns: u64,
    /// Alignment epoch used for the rendering.
    pub epoch: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// Commands over the control request-response service.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlCommand {
    /// Reply with the status only.
    Status = 0,
    /// Drop the current alignment and search anew (hot re-alignment on request).
    Realign = 1,
    /// Persist the alignment and the map now.
    SaveState = 2,
}

impl ControlCommand {
    /// Decodes a request code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Status),
            1 => Some(Self::Realign),
            2 => Some(Self::SaveState),
            _ => None,
        }
    }
}

/// A control request.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.ControlRequest")]
pub struct ControlRequest {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// [`ControlCommand`] code.
    pub command: u32,
    /// Client-chosen id echoed in the response.
    pub request_id: u64,
}

/// Result code in a [`ControlResponse`]: done.
pub const CONTROL_OK: u32 = 0;
/// Result code: the command is unknown to this daemon.
pub const CONTROL_UNKNOWN_COMMAND: u32 = 1;
/// Result code: the command failed; see the message.
pub const CONTROL_FAILED: u32 = 2;

/// A control response: a result code, the current status and a text message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("layoutd.v2.ControlResponse")]
pub struct ControlResponse {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// `CONTROL_*` result code.
    pub result: u32,
    /// The request's id.
    pub request_id: u64,
    /// The daemon's status when it answered.
    pub status: AlignmentStatus,
    /// Valid bytes of `message`.
    pub message_len: u32,
    /// Reserved, zero.
    pub _reserved: u32,
    /// UTF-8 text (not NUL-terminated).
    pub message: [u8; CONTROL_MESSAGE_LEN],
}

impl ControlResponse {
    /// A response with a message, cut at a character boundary to fit.
    pub fn new(request_id: u64, result: u32, status: AlignmentStatus, message: &str) -> Self {
        let mut buf = [0u8; CONTROL_MESSAGE_LEN];
        let mut n = message.len().min(CONTROL_MESSAGE_LEN);
        while !message.is_char_boundary(n) {
            n -= 1;
        }
        buf[..n].copy_from_slice(&message.as_bytes()[..n]);
        Self {
            schema_version: SCHEMA_VERSION,
            result,
            request_id,
            status,
            message_len: n as u32,
            _reserved: 0,
            message: buf,
        }
    }

    /// The message text (lossy on invalid UTF-8 from a foreign peer).
    pub fn message(&self) -> String {
        let n = (self.message_len as usize).min(CONTROL_MESSAGE_LEN);
        String::from_utf8_lossy(&self.message[..n]).into_owned()
    }
}
