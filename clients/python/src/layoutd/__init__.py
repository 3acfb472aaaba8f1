"""layoutd from Python: poses, floor plans, alignment, scans, frames and labels
of a running layoutd over iceoryx2 shared memory, and its control service.

    import layoutd

    with layoutd.connect() as ld:            # the layoutd.toml layoutctl would read
        for pose in ld.poses():              # waits in a WaitSet, no polling
            print(pose.keyframe_id, pose.lidar_pose, pose.alignment_state)

See ``clients/python/README.md`` and ``docs/clients.md``.
"""

from . import schema
from .client import Connection, Subscriber, connect
from .config import CONFIG_ENV, DEFAULT_CONFIG_PATH, Target, resolve
from .errors import (
    ConfigError,
    ControlError,
    LayoutdError,
    NoMessageYet,
    NoSuchService,
    PermissionDenied,
    SchemaMismatch,
)
from .messages import (
    SAMPLE_DTYPE,
    Alignment,
    ControlReply,
    Frame,
    Labels,
    Layout,
    Message,
    Pose,
    Scan,
    fnv1a64,
)
from .schema import SCHEMA_VERSION, TOPICS

__version__ = "0.1.0"

__all__ = [
    "CONFIG_ENV",
    "DEFAULT_CONFIG_PATH",
    "SAMPLE_DTYPE",
    "SCHEMA_VERSION",
    "TOPICS",
    "Alignment",
    "ConfigError",
    "Connection",
    "ControlError",
    "ControlReply",
    "Frame",
    "Labels",
    "Layout",
    "LayoutdError",
    "Message",
    "NoMessageYet",
    "NoSuchService",
    "PermissionDenied",
    "Pose",
    "Scan",
    "SchemaMismatch",
    "Subscriber",
    "Target",
    "connect",
    "fnv1a64",
    "resolve",
    "schema",
]
