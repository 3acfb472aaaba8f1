"""layoutd's messages as Python objects: a copy of each sample, taken when it
is received (the shared-memory sample is released at once, so holding
messages never starves the subscriber), with numpy arrays for the bulk data.

``to_dict()`` of every message is the object ``layoutctl echo <topic> --json``
prints for it (``ctl/src/json.rs``), key for key and value for value: the same
names for the codes, map ids as 16 hex digits (JSON readers that hold numbers
as doubles would round a 64-bit integer), ``None`` (JSON null) for a float that
is not finite, frames and labels as their length and FNV-1a 64 checksum.

Array lengths come from the counts in the headers, never from iceoryx2's
``Slice.len()``: in the ``iceoryx2`` 0.10 wheel it returns the slice's length
in bytes, not elements (an upstream iceoryx2 bug), so a scan read through
``Slice[...]`` indexing would run 16 times past its samples. The element count
iceoryx2 records in each sample's header (``number_of_elements``) is right, and
the layoutd header's own count (``sample_count``, ``payload_len``,
``width x height``) is bounded by it.
"""

import ctypes
import math

import numpy as np

from . import schema

SAMPLE_DTYPE = np.dtype(schema.LidarSample)
"""numpy dtype of one :class:`layoutd.schema.LidarSample` (16 bytes)."""


def _f(x):
    """A float as JSON has it: not finite -> None (serde_json writes null)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _floats(arr):
    return [_f(v) for v in arr]


def _copy(struct_type, ptr):
    """A copy of the struct at address ``ptr``."""
    out = struct_type()
    ctypes.memmove(ctypes.addressof(out), ptr, ctypes.sizeof(struct_type))
    return out


def _array(ptr, count, dtype):
    """A writable numpy copy of ``count`` elements of ``dtype`` at ``ptr``."""
    out = np.empty(count, dtype=dtype)
    if count:
        ctypes.memmove(out.ctypes.data, ptr, count * dtype.itemsize)
    return out


def fnv1a64(data) -> int:
    """FNV-1a 64 of bytes, as layoutctl prints frame and label checksums.

    Pure Python: about 0.2 s for a 1920 x 1080 frame, so ``to_dict()`` of a
    frame is for inspection, not for every frame at 30 Hz.
    """
    h = 0xCBF29CE484222325
    prime = 0x100000001B3
    mask = 0xFFFFFFFFFFFFFFFF
    for b in bytes(data):
        h = ((h ^ b) * prime) & mask
    return h


def _state(code):
    return schema.ALIGNMENT_STATES.get(code, "invalid")


def _localization(code):
    return schema.LOCALIZATION_STATES.get(code, "invalid")


def _map_id(v):
    return f"{v:016x}"


def _fourcc(code):
    return "".join(chr(b) if 0x21 <= b <= 0x7E else "?" for b in code.to_bytes(4, "little"))


class Message:
    """One received message: ``raw`` is the ctypes struct (a copy); its
    fields read through as attributes (``pose.keyframe_id``)."""

    topic = ""

    def __init__(self, raw):
        self.raw = raw

    def __getattr__(self, name):
        # Only called for names not found on the object: the struct's fields.
        raw = self.__dict__.get("raw")
        if raw is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(raw, name)

    def to_dict(self) -> dict:  # pragma: no cover - every topic overrides it
        raise NotImplementedError

    def __repr__(self):
        kf = getattr(self.raw, "keyframe_id", None)
        seq = getattr(self.raw, "sequence", None)
        what = f"keyframe_id={kf}" if kf is not None else f"sequence={seq}"
        return f"<layoutd.{type(self).__name__} {what}>"


class Pose(Message):
    """``<root>/pose``: the aligned pose of a keyframe (map frame, metres, radians)."""

    topic = "pose"

    @property
    def alignment_state(self) -> str:
        """"searching", "tracking", "realigning", "lost" or "confirming"."""
        return _state(self.raw.alignment_state)

    @property
    def localization(self) -> str:
        """"session", "localizing", "localized" or "ambiguous"."""
        return _localization(self.raw.localization)

    @property
    def lidar_pose(self) -> np.ndarray:
        """(x, y, theta) of the LiDAR in the map frame."""
        return np.array(self.raw.lidar_pose[:], dtype=np.float64)

    @property
    def lidar_covariance(self) -> np.ndarray:
        """3 x 3 covariance of (x, y, theta), row-major in the message."""
        return np.array(self.raw.lidar_covariance[:], dtype=np.float64).reshape(3, 3)

    @property
    def camera_position(self) -> np.ndarray:
        return np.array(self.raw.camera_position[:], dtype=np.float64)

    @property
    def camera_orientation(self) -> np.ndarray:
        """Unit quaternion as in the message."""
        return np.array(self.raw.camera_orientation[:], dtype=np.float64)

    @property
    def camera_valid(self) -> bool:
        return self.raw.camera_valid != 0

    @property
    def unix_ns(self) -> int:
        """The stamp as CLOCK_REALTIME: ``stamp_ns + mono_to_unix_ns``."""
        return self.raw.stamp_ns + self.raw.mono_to_unix_ns

    def to_dict(self) -> dict:
        p = self.raw
        return {
            "topic": "pose",
            "schema_version": p.schema_version,
            "alignment_state": _state(p.alignment_state),
            "keyframe_id": p.keyframe_id,
            "stamp_ns": p.stamp_ns,
            "epoch": p.epoch,
            "lidar_pose": _floats(p.lidar_pose),
            "lidar_covariance": _floats(p.lidar_covariance),
            "camera_valid": p.camera_valid != 0,
            "camera_position": _floats(p.camera_position),
            "camera_orientation": _floats(p.camera_orientation),
            "mono_to_unix_ns": p.mono_to_unix_ns,
            "map_id": _map_id(p.map_id),
            "localization": _localization(p.localization),
        }


class Layout(Message):
    """``<root>/layout``: the floor plan in the map frame (valid entries only)."""

    topic = "layout"

    def _n(self, count, cap):
        return min(int(count), cap)

    @property
    def walls(self) -> np.ndarray:
        """(n, 2, 2): wall n from ``[n, 0]`` to ``[n, 1]``, metres."""
        n = self._n(self.raw.wall_count, schema.MAX_WALLS)
        return np.array([[w.a[:], w.b[:]] for w in self.raw.walls[:n]], dtype=np.float64).reshape(
            n, 2, 2
        )

    @property
    def wall_ids(self) -> np.ndarray:
        n = self._n(self.raw.wall_count, schema.MAX_WALLS)
        return np.array([w.id for w in self.raw.walls[:n]], dtype=np.uint32)

    @property
    def corners(self) -> np.ndarray:
        """(n, 2), metres."""
        n = self._n(self.raw.corner_count, schema.MAX_CORNERS)
        return np.array([c[:] for c in self.raw.corners[:n]], dtype=np.float64).reshape(n, 2)

    @property
    def region(self) -> np.ndarray:
        """(n, 2): the floor region's polygon, metres."""
        n = self._n(self.raw.region_count, schema.MAX_REGION_VERTICES)
        return np.array([c[:] for c in self.raw.region[:n]], dtype=np.float64).reshape(n, 2)

    @property
    def localization(self) -> str:
        return _localization(self.raw.localization)

    def to_dict(self) -> dict:
        lay = self.raw
        walls = lay.walls[: self._n(lay.wall_count, schema.MAX_WALLS)]
        corners = lay.corners[: self._n(lay.corner_count, schema.MAX_CORNERS)]
        region = lay.region[: self._n(lay.region_count, schema.MAX_REGION_VERTICES)]
        return {
            "topic": "layout",
            "schema_version": lay.schema_version,
            "keyframe_id": lay.keyframe_id,
            "stamp_ns": lay.stamp_ns,
            "epoch": lay.epoch,
            "map_id": _map_id(lay.map_id),
            "localization": _localization(lay.localization),
            "units": "m",
            "walls": [
                {"id": w.id, "support": w.support, "a": _floats(w.a), "b": _floats(w.b)}
                for w in walls
            ],
            "corners": [_floats(c) for c in corners],
            "region": [_floats(c) for c in region],
        }


class Alignment(Message):
    """``<root>/alignment`` (and the status in control replies)."""

    topic = "alignment"

    @property
    def state(self) -> str:
        return _state(self.raw.state)

    @property
    def reason(self) -> str:
        """Why a Confirming alignment is not yet usable ("none" otherwise)."""
        return schema.CONFIRM_REASONS.get(self.raw.reason, "invalid")

    @property
    def localization(self) -> str:
        return _localization(self.raw.localization)

    @property
    def r_g(self) -> np.ndarray:
        return np.array(self.raw.r_g[:], dtype=np.float64).reshape(3, 3)

    def to_dict(self) -> dict:
        a = self.raw
        return {
            "topic": "alignment",
            "schema_version": a.schema_version,
            "state": _state(a.state),
            "keyframe_id": a.keyframe_id,
            "stamp_ns": a.stamp_ns,
            "epoch": a.epoch,
            "keyframes_since_change": a.keyframes_since_change,
            "dropped_keyframes": a.dropped_keyframes,
            "has_hypothesis": a.has_hypothesis != 0,
            "d": _f(a.d),
            "phi": _f(a.phi),
            "o": _floats(a.o),
            "r_g": _floats(a.r_g),
            "support": _f(a.support),
            "confidence": _f(a.confidence),
            "live_hypotheses": a.live_hypotheses,
            "handedness": schema.HANDEDNESS.get(a.handedness, "unknown"),
            "stale_lidar": a.stale_sensors & schema.STALE_LIDAR != 0,
            "stale_camera": a.stale_sensors & schema.STALE_CAMERA != 0,
            "reason": schema.CONFIRM_REASONS.get(a.reason, "invalid"),
            "sigma3_rotation": _f(a.sigma3_rotation),
            "sigma3_position": _f(a.sigma3_position),
            "sigma3_height": _f(a.sigma3_height),
            "mono_to_unix_ns": a.mono_to_unix_ns,
            "map_id": _map_id(a.map_id),
            "localization": _localization(a.localization),
            "layouts_skipped": a.layouts_skipped,
            "labels_skipped": a.labels_skipped,
        }


class Scan(Message):
    """``<root>/scan``: one LiDAR revolution.

    ``raw`` is the :class:`layoutd.schema.ScanHeader`; ``samples`` a numpy
    structured array (fields ``angle_rad``, ``range_m``, ``offset_ns``,
    ``quality``, ``flags``) of every sample published.
    """

    topic = "scan"

    def __init__(self, raw, samples):
        super().__init__(raw)
        self.samples = samples

    @property
    def angles(self) -> np.ndarray:
        return self.samples["angle_rad"]

    @property
    def ranges(self) -> np.ndarray:
        return self.samples["range_m"]

    def to_dict(self) -> dict:
        h = self.raw
        s = self.samples
        return {
            "topic": "scan",
            "schema_version": h.schema_version,
            "device_id": h.device_id,
            "sequence": h.sequence,
            "stamp_start_ns": h.stamp_start_ns,
            "stamp_end_ns": h.stamp_end_ns,
            "sample_count": h.sample_count,
            "scan_mode": schema.SCAN_MODES.get(h.scan_mode, "unknown"),
            "lost_samples": h.lost_samples,
            "samples": [
                [_f(a), _f(r), int(q), int(fl), int(o)]
                for a, r, q, fl, o in zip(
                    s["angle_rad"].tolist(),
                    s["range_m"].tolist(),
                    s["quality"].tolist(),
                    s["flags"].tolist(),
                    s["offset_ns"].tolist(),
                )
            ],
        }


class Frame(Message):
    """``<root>/frame``: a camera frame; ``data`` holds its ``payload_len`` bytes."""

    topic = "frame"

    def __init__(self, raw, data):
        super().__init__(raw)
        self.data = data

    @property
    def fourcc(self) -> str:
        return _fourcc(self.raw.fourcc)

    @property
    def image(self) -> np.ndarray:
        """(height, width) uint8 for an 8-bit gray frame (``GREY``, what the
        drivers publish), rows ``stride`` bytes apart in ``data``."""
        h = self.raw
        if self.fourcc != "GREY":
            raise ValueError(f"frame {h.sequence}: fourcc {self.fourcc}, not GREY")
        if h.stride < h.width or self.data.size < h.stride * h.height:
            raise ValueError(
                f"frame {h.sequence}: {self.data.size} bytes do not hold "
                f"{h.height} rows of stride {h.stride} (width {h.width})"
            )
        rows = self.data[: h.stride * h.height].reshape(h.height, h.stride)
        return rows[:, : h.width]

    def to_dict(self) -> dict:
        h = self.raw
        return {
            "topic": "frame",
            "schema_version": h.schema_version,
            "device_id": h.device_id,
            "sequence": h.sequence,
            "stamp_ns": h.stamp_ns,
            "width": h.width,
            "height": h.height,
            "stride": h.stride,
            "fourcc": _fourcc(h.fourcc),
            "dropped_frames": h.dropped_frames,
            "payload_len": h.payload_len,
            "fnv1a64": f"{fnv1a64(self.data):016x}",
        }


class Labels(Message):
    """``<root>/labels``: a keyframe's ground/wall label image."""

    topic = "labels"

    def __init__(self, raw, data):
        super().__init__(raw)
        self.data = data

    @property
    def labels(self) -> np.ndarray:
        """(height, width) uint8 labels."""
        h = self.raw
        n = int(h.width) * int(h.height)
        if self.data.size < n:
            raise ValueError(
                f"labels of keyframe {h.keyframe_id}: {self.data.size} bytes, "
                f"{h.width} x {h.height} expected"
            )
        return self.data[:n].reshape(h.height, h.width)

    def to_dict(self) -> dict:
        h = self.raw
        return {
            "topic": "labels",
            "schema_version": h.schema_version,
            "keyframe_id": h.keyframe_id,
            "stamp_ns": h.stamp_ns,
            "epoch": h.epoch,
            "width": h.width,
            "height": h.height,
            "payload_len": int(self.data.size),
            "fnv1a64": f"{fnv1a64(self.data):016x}",
        }


class ControlReply:
    """The daemon's answer to ``status()`` or ``realign()``.

    ``to_dict()`` is the document ``layoutctl status --json`` prints.
    """

    def __init__(self, raw):
        self.raw = raw
        self.status = Alignment(raw.status)

    @property
    def result(self) -> int:
        return self.raw.result

    @property
    def ok(self) -> bool:
        return self.raw.result == schema.CONTROL_OK

    @property
    def message(self) -> str:
        return self.raw.text()

    def to_dict(self) -> dict:
        return {
            "result": self.result,
            "ok": self.ok,
            "message": self.message,
            "status": self.status.to_dict(),
        }

    def __repr__(self):
        return f"<layoutd.ControlReply ok={self.ok} {self.message!r}>"


# --------------------------------------------------------------- decoding

def _slice_count(sample) -> int:
    """Elements in a slice sample: iceoryx2's own count, never Slice.len()."""
    return int(sample.header.number_of_elements)


def decode(topic: str, sample):
    """A :class:`Message` copied out of an iceoryx2 sample of ``topic``."""
    if topic == "pose":
        return Pose(_copy(schema.AlignedPose, sample.payload_ptr))
    if topic == "layout":
        return Layout(_copy(schema.Layout, sample.payload_ptr))
    if topic == "alignment":
        return Alignment(_copy(schema.AlignmentStatus, sample.payload_ptr))
    elements = _slice_count(sample)
    if topic == "scan":
        h = _copy(schema.ScanHeader, sample.user_header_ptr)
        return Scan(h, _array(sample.payload_ptr, elements, SAMPLE_DTYPE))
    if topic == "frame":
        h = _copy(schema.FrameHeader, sample.user_header_ptr)
        n = min(int(h.payload_len), elements)
        return Frame(h, _array(sample.payload_ptr, n, np.dtype(np.uint8)))
    if topic == "labels":
        h = _copy(schema.LabelsHeader, sample.user_header_ptr)
        n = min(int(h.width) * int(h.height), elements)
        return Labels(h, _array(sample.payload_ptr, n, np.dtype(np.uint8)))
    raise ValueError(f"unknown topic {topic!r}; one of {', '.join(schema.TOPICS)}")
