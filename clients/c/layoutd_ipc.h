/*
 * layoutd IPC schema v2 for C and C++ iceoryx2 clients.
 *
 * Mirrors ipc_schema/src/messages.rs byte for byte (a test in the tests
 * crate compiles this header and compares every size, alignment and field
 * offset with the Rust types). Services are "<root>/<topic>" with the
 * default root "layoutd"; each topic also has an event service of the same
 * name (event id 0 = new sample) to wait on instead of polling.
 *
 * To connect, set the iceoryx2 type details exactly as below: the type name
 * (LAYOUTD_*_TYPE_NAME), sizeof and alignof of the struct; slice payloads
 * use the slice (dynamic) type variant with the element type. Services carry
 * the attribute "layoutd.schema" = LAYOUTD_SCHEMA_VERSION_STR.
 *
 * Units: metres, radians, nanoseconds of CLOCK_MONOTONIC. Poses and status
 * carry mono_to_unix_ns (CLOCK_REALTIME - CLOCK_MONOTONIC measured at
 * publish): unix_ns = stamp_ns + mono_to_unix_ns.
 */
#ifndef LAYOUTD_IPC_H
#define LAYOUTD_IPC_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define LAYOUTD_SCHEMA_VERSION 2u
#define LAYOUTD_SCHEMA_VERSION_STR "2"
#define LAYOUTD_SCHEMA_ATTRIBUTE_KEY "layoutd.schema"
#define LAYOUTD_DEFAULT_ROOT "layoutd"
#define LAYOUTD_EVENT_SAMPLE 0u

#define LAYOUTD_MAX_WALLS 256
#define LAYOUTD_MAX_CORNERS 256
#define LAYOUTD_MAX_REGION_VERTICES 1024
#define LAYOUTD_CONTROL_MESSAGE_LEN 192

#define LAYOUTD_SCAN_HEADER_TYPE_NAME "layoutd.v2.ScanHeader"
#define LAYOUTD_LIDAR_SAMPLE_TYPE_NAME "layoutd.v2.LidarSample"
#define LAYOUTD_FRAME_HEADER_TYPE_NAME "layoutd.v2.FrameHeader"
#define LAYOUTD_ALIGNED_POSE_TYPE_NAME "layoutd.v2.AlignedPose"
#define LAYOUTD_WALL_TYPE_NAME "layoutd.v2.Wall"
#define LAYOUTD_LAYOUT_TYPE_NAME "layoutd.v2.Layout"
#define LAYOUTD_ALIGNMENT_STATUS_TYPE_NAME "layoutd.v2.AlignmentStatus"
#define LAYOUTD_LABELS_HEADER_TYPE_NAME "layoutd.v2.LabelsHeader"
#define LAYOUTD_CONTROL_REQUEST_TYPE_NAME "layoutd.v2.ControlRequest"
#define LAYOUTD_CONTROL_RESPONSE_TYPE_NAME "layoutd.v2.ControlResponse"
/* Element type name of byte slices (frames, labels), as Rust names u8. */
#define LAYOUTD_U8_TYPE_NAME "u8"
/* User header type name of services without one (pose, layout, alignment). */
#define LAYOUTD_NO_HEADER_TYPE_NAME "()"

/* Scan modes (layoutd_ScanHeader.scan_mode). */
enum layoutd_ScanMode {
    LAYOUTD_SCAN_MODE_UNKNOWN = 0,
    LAYOUTD_SCAN_MODE_STANDARD = 1,
    LAYOUTD_SCAN_MODE_EXPRESS = 2,
    LAYOUTD_SCAN_MODE_BOOST = 3,
    LAYOUTD_SCAN_MODE_SENSITIVITY = 4,
    LAYOUTD_SCAN_MODE_STABILITY = 5,
    LAYOUTD_SCAN_MODE_DENSE = 6,
    LAYOUTD_SCAN_MODE_REPLAY = 7
};

/* Alignment states (AlignedPose.alignment_state, AlignmentStatus.state). */
enum layoutd_AlignmentState {
    LAYOUTD_ALIGNMENT_SEARCHING = 0,
    LAYOUTD_ALIGNMENT_TRACKING = 1,
    LAYOUTD_ALIGNMENT_REALIGNING = 2,
    LAYOUTD_ALIGNMENT_LOST = 3,
    /* A hypothesis explains the data but is not yet within tolerance. */
    LAYOUTD_ALIGNMENT_CONFIRMING = 4
};

/* Why the state is Confirming (AlignmentStatus.reason). */
enum layoutd_ConfirmReason {
    LAYOUTD_CONFIRM_NONE = 0,
    LAYOUTD_CONFIRM_TOO_FEW_PAIRS = 1,
    LAYOUTD_CONFIRM_TOO_FEW_DISTINCT_TURNS = 2,
    LAYOUTD_CONFIRM_HANDEDNESS_UNDECIDED = 3,
    LAYOUTD_CONFIRM_ROTATION_SIGMA = 4,
    LAYOUTD_CONFIRM_POSITION_SIGMA = 5,
    LAYOUTD_CONFIRM_HEIGHT_SIGMA = 6
};

/* Which frame poses and layouts are in (the localization fields). */
enum layoutd_LocalizationState {
    /* This session's own frame; map_id changes when the daemon restarts. */
    LAYOUTD_LOCALIZATION_SESSION = 0,
    LAYOUTD_LOCALIZATION_LOCALIZING = 1,
    LAYOUTD_LOCALIZATION_LOCALIZED = 2,
    LAYOUTD_LOCALIZATION_AMBIGUOUS = 3
};

#define LAYOUTD_SAMPLE_FLAG_SYNC 1u
#define LAYOUTD_SAMPLE_FLAG_NO_RETURN 2u
#define LAYOUTD_STALE_LIDAR 1u
#define LAYOUTD_STALE_CAMERA 2u

/* Service "<root>/scan": header + slice of layoutd_LidarSample. */
typedef struct layoutd_ScanHeader {
    uint32_t schema_version;
    uint32_t device_id;
    uint64_t sequence;
    uint64_t stamp_start_ns;
    uint64_t stamp_end_ns;
    uint32_t sample_count;
    uint32_t scan_mode;
    uint32_t lost_samples;
    uint32_t _reserved;
} layoutd_ScanHeader;

/* Angles counter-clockwise seen from above, [0, 2 pi). */
typedef struct layoutd_LidarSample {
    float angle_rad;
    float range_m;
    uint32_t offset_ns;
    uint8_t quality;
    uint8_t flags;
    uint16_t _reserved;
} layoutd_LidarSample;

/* Service "<root>/frame": header + slice of uint8_t (stride * height bytes). */
typedef struct layoutd_FrameHeader {
    uint32_t schema_version;
    uint32_t device_id;
    uint64_t sequence;
    uint64_t stamp_ns;
    uint32_t width;
    uint32_t height;
    uint32_t stride;
    uint32_t fourcc;
    uint64_t dropped_frames;
    uint64_t payload_len;
} layoutd_FrameHeader;

/* Service "<root>/pose". */
typedef struct layoutd_AlignedPose {
    uint32_t schema_version;
    uint32_t alignment_state;
    uint64_t keyframe_id;
    uint64_t stamp_ns;
    uint64_t epoch;
    double lidar_pose[3];
    double lidar_covariance[9];
    double camera_position[3];
    double camera_orientation[4];
    uint32_t camera_valid;
    uint32_t localization;
    int64_t mono_to_unix_ns;
    uint64_t map_id;
} layoutd_AlignedPose;

typedef struct layoutd_Wall {
    uint32_t id;
    uint32_t support;
    double a[2];
    double b[2];
} layoutd_Wall;

/* Service "<root>/layout". */
typedef struct layoutd_Layout {
    uint32_t schema_version;
    uint32_t wall_count;
    uint64_t keyframe_id;
    uint64_t stamp_ns;
    uint64_t epoch;
    uint32_t corner_count;
    uint32_t region_count;
    uint64_t map_id;
    uint32_t localization;
    uint32_t _reserved;
    layoutd_Wall walls[LAYOUTD_MAX_WALLS];
    double corners[LAYOUTD_MAX_CORNERS][2];
    double region[LAYOUTD_MAX_REGION_VERTICES][2];
} layoutd_Layout;

/* Service "<root>/alignment". */
typedef struct layoutd_AlignmentStatus {
    uint32_t schema_version;
    uint32_t state;
    uint64_t keyframe_id;
    uint64_t stamp_ns;
    uint64_t epoch;
    uint64_t keyframes_since_change;
    uint64_t dropped_keyframes;
    double d;
    double phi;
    double o[2];
    double r_g[9];
    double support;
    double confidence;
    uint32_t live_hypotheses;
    uint32_t handedness;
    uint32_t stale_sensors;
    uint32_t has_hypothesis;
    /* 3 sigma the usability gate judged (rad, m, m); NaN when none yet. */
    double sigma3_rotation;
    double sigma3_position;
    double sigma3_height;
    int64_t mono_to_unix_ns;
    uint32_t reason;
    uint32_t localization;
    uint64_t map_id;
    /* Keyframes whose layout / labels were skipped to keep poses on time. */
    uint64_t layouts_skipped;
    uint64_t labels_skipped;
} layoutd_AlignmentStatus;

/* Service "<root>/labels": header + slice of uint8_t (width * height). */
typedef struct layoutd_LabelsHeader {
    uint32_t schema_version;
    uint32_t _reserved;
    uint64_t keyframe_id;
    uint64_t stamp_ns;
    uint64_t epoch;
    uint32_t width;
    uint32_t height;
} layoutd_LabelsHeader;

/* Request-response service "<root>/control". */
typedef struct layoutd_ControlRequest {
    uint32_t schema_version;
    uint32_t command; /* 0 status, 1 realign, 2 save state */
    uint64_t request_id;
} layoutd_ControlRequest;

typedef struct layoutd_ControlResponse {
    uint32_t schema_version;
    uint32_t result; /* 0 ok, 1 unknown command, 2 failed */
    uint64_t request_id;
    layoutd_AlignmentStatus status;
    uint32_t message_len;
    uint32_t _reserved;
    uint8_t message[LAYOUTD_CONTROL_MESSAGE_LEN];
} layoutd_ControlResponse;

#ifdef __cplusplus
}
#endif

#endif /* LAYOUTD_IPC_H */
