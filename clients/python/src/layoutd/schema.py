"""layoutd IPC schema v2 as ctypes structures for the PyPI ``iceoryx2`` 0.10 module.

Each class mirrors the Rust type in ``ipc_schema/src/messages.rs`` byte for byte
(``tests/tests/client_layouts.rs`` checks every size, alignment and field
offset) and its ``type_name()`` returns the Rust ``#[type_name]``, which
iceoryx2 compares when a service is opened. Services are ``<root>/<topic>``
(default root ``layoutd``); slice payloads (scan samples, frame and label
bytes) use ``iceoryx2.Slice[...]`` of the element type. Units: metres,
radians, nanoseconds of CLOCK_MONOTONIC; poses and status carry
``mono_to_unix_ns`` (CLOCK_REALTIME - CLOCK_MONOTONIC at publish):
``unix_ns = stamp_ns + mono_to_unix_ns``.

This module imports nothing but ``ctypes`` (not even the rest of the
package), so that the layout test can load it with a bare ``python3``.
"""

import ctypes

SCHEMA_VERSION = 2
SCHEMA_ATTRIBUTE_KEY = "layoutd.schema"
DEFAULT_ROOT = "layoutd"
EVENT_SAMPLE = 0

MAX_WALLS = 256
MAX_CORNERS = 256
MAX_REGION_VERTICES = 1024
CONTROL_MESSAGE_LEN = 192

ALIGNMENT_STATES = {
    0: "searching",
    1: "tracking",
    2: "realigning",
    3: "lost",
    4: "confirming",
}

CONFIRM_REASONS = {
    0: "none",
    1: "too_few_pairs",
    2: "too_few_distinct_turns",
    3: "handedness_undecided",
    4: "rotation_sigma",
    5: "position_sigma",
    6: "height_sigma",
    7: "fit_changed",
}

LOCALIZATION_STATES = {
    0: "session",
    1: "localizing",
    2: "localized",
    3: "ambiguous",
}

HANDEDNESS = {
    1: "upright",
    2: "mirrored",
}

SCAN_MODES = {
    1: "standard",
    2: "express",
    3: "boost",
    4: "sensitivity",
    5: "stability",
    6: "dense",
    7: "replay",
}

# AlignmentStatus.stale_sensors bits.
STALE_LIDAR = 1
STALE_CAMERA = 2

# ControlRequest.command and ControlResponse.result.
CONTROL_STATUS = 0
CONTROL_REALIGN = 1
CONTROL_SAVE_STATE = 2
CONTROL_OK = 0
CONTROL_UNKNOWN_COMMAND = 1
CONTROL_FAILED = 2

# Event ids of the event service paired with each service (the transport's
# settings): a publisher announces every sample, iceoryx2 announces
# publishers appearing, leaving and found dead; control clients announce
# requests and the daemon its responses.
EVENT_PUBLISHER_CONNECTED = 1
EVENT_PUBLISHER_DISCONNECTED = 2
EVENT_PUBLISHER_DEAD = 3
EVENT_CONTROL_REQUEST = 4
EVENT_CONTROL_RESPONSE = 5

TOPICS = ("scan", "frame", "pose", "layout", "alignment", "labels")


def service_name(root: str, topic: str) -> str:
    """The service name of a topic: ``<root>/<topic>``."""
    return f"{root}/{topic}"


class _Named(ctypes.Structure):
    _type_name = ""

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 type name, identical to the Rust type's."""
        return cls._type_name


class ScanHeader(_Named):
    """Header of ``<root>/scan``; payload: ``Slice[LidarSample]``."""

    _type_name = "layoutd.v2.ScanHeader"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("device_id", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("stamp_start_ns", ctypes.c_uint64),
        ("stamp_end_ns", ctypes.c_uint64),
        ("sample_count", ctypes.c_uint32),
        ("scan_mode", ctypes.c_uint32),
        ("lost_samples", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]


class LidarSample(_Named):
    """One return; angle counter-clockwise seen from above, [0, 2 pi)."""

    _type_name = "layoutd.v2.LidarSample"
    _fields_ = [
        ("angle_rad", ctypes.c_float),
        ("range_m", ctypes.c_float),
        ("offset_ns", ctypes.c_uint32),
        ("quality", ctypes.c_uint8),
        ("flags", ctypes.c_uint8),
        ("_reserved", ctypes.c_uint16),
    ]


class FrameHeader(_Named):
    """Header of ``<root>/frame``; payload: ``Slice[ctypes.c_uint8]``."""

    _type_name = "layoutd.v2.FrameHeader"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("device_id", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("stride", ctypes.c_uint32),
        ("fourcc", ctypes.c_uint32),
        ("dropped_frames", ctypes.c_uint64),
        ("payload_len", ctypes.c_uint64),
    ]


class AlignedPose(_Named):
    """Payload of ``<root>/pose``."""

    _type_name = "layoutd.v2.AlignedPose"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("alignment_state", ctypes.c_uint32),
        ("keyframe_id", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("epoch", ctypes.c_uint64),
        ("lidar_pose", ctypes.c_double * 3),
        ("lidar_covariance", ctypes.c_double * 9),
        ("camera_position", ctypes.c_double * 3),
        ("camera_orientation", ctypes.c_double * 4),
        ("camera_valid", ctypes.c_uint32),
        ("localization", ctypes.c_uint32),
        ("mono_to_unix_ns", ctypes.c_int64),
        ("map_id", ctypes.c_uint64),
    ]


class Wall(_Named):
    """One wall of a :class:`Layout`."""

    _type_name = "layoutd.v2.Wall"
    _fields_ = [
        ("id", ctypes.c_uint32),
        ("support", ctypes.c_uint32),
        ("a", ctypes.c_double * 2),
        ("b", ctypes.c_double * 2),
    ]


class Layout(_Named):
    """Payload of ``<root>/layout``: the floor plan in the map frame."""

    _type_name = "layoutd.v2.Layout"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("wall_count", ctypes.c_uint32),
        ("keyframe_id", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("epoch", ctypes.c_uint64),
        ("corner_count", ctypes.c_uint32),
        ("region_count", ctypes.c_uint32),
        ("map_id", ctypes.c_uint64),
        ("localization", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("walls", Wall * MAX_WALLS),
        ("corners", (ctypes.c_double * 2) * MAX_CORNERS),
        ("region", (ctypes.c_double * 2) * MAX_REGION_VERTICES),
    ]


class AlignmentStatus(_Named):
    """Payload of ``<root>/alignment``."""

    _type_name = "layoutd.v2.AlignmentStatus"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("keyframe_id", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("epoch", ctypes.c_uint64),
        ("keyframes_since_change", ctypes.c_uint64),
        ("dropped_keyframes", ctypes.c_uint64),
        ("d", ctypes.c_double),
        ("phi", ctypes.c_double),
        ("o", ctypes.c_double * 2),
        ("r_g", ctypes.c_double * 9),
        ("support", ctypes.c_double),
        ("confidence", ctypes.c_double),
        ("live_hypotheses", ctypes.c_uint32),
        ("handedness", ctypes.c_uint32),
        ("stale_sensors", ctypes.c_uint32),
        ("has_hypothesis", ctypes.c_uint32),
        ("sigma3_rotation", ctypes.c_double),
        ("sigma3_position", ctypes.c_double),
        ("sigma3_height", ctypes.c_double),
        ("mono_to_unix_ns", ctypes.c_int64),
        ("reason", ctypes.c_uint32),
        ("localization", ctypes.c_uint32),
        ("map_id", ctypes.c_uint64),
        ("layouts_skipped", ctypes.c_uint64),
        ("labels_skipped", ctypes.c_uint64),
    ]


class LabelsHeader(_Named):
    """Header of ``<root>/labels``; payload: ``Slice[ctypes.c_uint8]``."""

    _type_name = "layoutd.v2.LabelsHeader"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("keyframe_id", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("epoch", ctypes.c_uint64),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
    ]


class ControlRequest(_Named):
    """Request of ``<root>/control``: command 0 status, 1 realign, 2 save state."""

    _type_name = "layoutd.v2.ControlRequest"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("command", ctypes.c_uint32),
        ("request_id", ctypes.c_uint64),
    ]


class ControlResponse(_Named):
    """Response of ``<root>/control``: result 0 ok, 1 unknown, 2 failed."""

    _type_name = "layoutd.v2.ControlResponse"
    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("result", ctypes.c_uint32),
        ("request_id", ctypes.c_uint64),
        ("status", AlignmentStatus),
        ("message_len", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("message", ctypes.c_uint8 * CONTROL_MESSAGE_LEN),
    ]

    def text(self) -> str:
        """The message as text."""
        n = min(self.message_len, CONTROL_MESSAGE_LEN)
        return bytes(self.message[:n]).decode("utf-8", "replace")


ALL_TYPES = [
    ScanHeader,
    LidarSample,
    FrameHeader,
    AlignedPose,
    Wall,
    Layout,
    AlignmentStatus,
    LabelsHeader,
    ControlRequest,
    ControlResponse,
]
