"""The connection to a running layoutd over iceoryx2 (PyPI ``iceoryx2`` 0.10).

What the Rust transport (``ipc_schema/src/transport/``) fixes for every
process, this module follows: services ``<root>/<topic>`` carrying the
attribute ``layoutd.schema = 2`` (checked when they are opened), each paired
with an event service of the same name on which publishers announce every
sample, so a subscriber sleeps in a WaitSet instead of polling; the control
service ``<root>/control`` (request-response) with its own event service on
which clients announce requests and the daemon its responses.
"""

import ctypes
import os
import pwd
import time

import iceoryx2 as iox2

from . import config as _config
from . import schema
from .errors import (
    ConfigError,
    ControlError,
    NoMessageYet,
    NoSuchService,
    PermissionDenied,
    SchemaMismatch,
)
from .messages import ControlReply, decode

# Subscriber buffers, as the transport's settings (`settings.rs`): with safe
# overflow a subscriber that falls this far behind loses its oldest samples.
_BUFFER = {"scan": 4, "frame": 2, "pose": 16, "layout": 2, "alignment": 8, "labels": 1}

# Payload types per topic: (payload, user header or None).
_TYPES = {
    "scan": (iox2.Slice[schema.LidarSample], schema.ScanHeader),
    "frame": (iox2.Slice[ctypes.c_uint8], schema.FrameHeader),
    "labels": (iox2.Slice[ctypes.c_uint8], schema.LabelsHeader),
    "pose": (schema.AlignedPose, None),
    "layout": (schema.Layout, None),
    "alignment": (schema.AlignmentStatus, None),
}

# Who writes each topic (for "nothing arrived" messages).
_WRITERS = {
    "scan": "rplidar-driver or replay-driver",
    "frame": "camera-driver or replay-driver",
    "labels": "layoutd with daemon.publish.segmentation = true",
}

# How long a service list is left between looks while waiting for layoutd to
# create its services: iceoryx2 announces no service creation, so waiting for
# one is looking again until a deadline.
_LOOK_INTERVAL_S = 0.05

# The longest single WaitSet wait (a wait "forever" is a loop of these).
_LONG_WAIT_S = 3600.0

# iceoryx2's own SIGINT/SIGTERM handling stays off: once installed (at the
# first wait) it replaces Python's handler process-wide, so Ctrl-C outside a
# wait would be lost. With it off, a signal ends a wait early (EINTR) and
# Python raises KeyboardInterrupt as everywhere else.
_SIGNAL_MODE = iox2.SignalHandlingMode.Disabled


def _text(x) -> str:
    """iceoryx2's names are methods on some objects, properties on others."""
    if callable(x):
        x = x()
    for attr in ("to_string", "as_str"):
        f = getattr(x, attr, None)
        if callable(f):
            return f()
    return str(x)


def _duration(seconds: float):
    return iox2.Duration.from_secs_f64(max(0.0, float(seconds)))


def _user(uid: int) -> str:
    try:
        return f"{uid} ({pwd.getpwuid(uid).pw_name})"
    except KeyError:
        return str(uid)


def _verifier():
    return iox2.AttributeVerifier.new().require(
        iox2.AttributeKey.new(schema.SCHEMA_ATTRIBUTE_KEY),
        iox2.AttributeValue.new(str(schema.SCHEMA_VERSION)),
    )


def _interrupted(result):
    """A WaitSet ended by a termination request (only with iceoryx2's signal
    handling on, which this package leaves off): as Python would have it."""
    if result == iox2.WaitSetRunResult.Interrupt:
        raise KeyboardInterrupt
    if result == iox2.WaitSetRunResult.TerminationRequest:
        raise SystemExit(128 + 15)


class _Service:
    """One entry of the service list: name, pattern, schema attribute, pids."""

    def __init__(self, details):
        self.name = _text(details.name)
        self.pattern = _text(details.messaging_pattern)
        values = details.attributes().key_values(iox2.AttributeKey.new(schema.SCHEMA_ATTRIBUTE_KEY))
        self.schema = _text(values[0]) if values else None
        self.pids = []
        for state in details.nodes():
            view = getattr(state, "_0", None)
            info = getattr(view, "details", None) if view is not None else None
            if callable(info):
                info = info()
            if info is not None and isinstance(state, iox2.NodeState.Alive):
                self.pids.append(int(info.process_id))

    def as_dict(self):
        return {"name": self.name, "pattern": self.pattern, "schema": self.schema, "pids": self.pids}


class Connection:
    """An iceoryx2 node under a layoutd service root. Use :func:`connect`."""

    def __init__(self, target, iox_config, timeout):
        self.target = target
        self.root = target.root
        self.timeout = timeout
        self._config = iox_config
        self.iceoryx2_root_path = _text(iox_config.global_cfg.root_path)
        self._check_permissions()
        try:
            self._node = (
                iox2.NodeBuilder.new()
                .name(iox2.NodeName.new("layoutd-python"))
                .config(iox_config)
                .signal_handling_mode(_SIGNAL_MODE)
                .create(iox2.ServiceType.Ipc)
            )
        except Exception as e:
            self._check_permissions()
            raise NoSuchService(
                f"cannot create an iceoryx2 node ({type(e).__name__}: {e}) ({self.used()})"
            ) from None
        self._control = None
        self._next_request = os.getpid() << 32

    # ------------------------------------------------------------ describing

    def used(self) -> str:
        """"config: C; root: R; iceoryx2 root path: P": what this connection uses."""
        return (
            f"config: {self.target.config_source}; root: {self.root!r}; "
            f"iceoryx2 root path: {self.iceoryx2_root_path}"
        )

    def _check_permissions(self):
        """Raises PermissionDenied when another user's files are in the way:
        iceoryx2 makes its files and folders owner-only, so another user's
        daemon is invisible (or its node cannot be created next to it)."""
        root = self.iceoryx2_root_path
        me = os.geteuid()
        found = _blocked(root)
        if found is None and os.path.isdir(root):
            found = _unreadable(root, 3)
        if found is None:
            return
        path, owner = found
        raise PermissionDenied(
            f"permission denied: {path} belongs to uid {_user(owner)} and this is uid {_user(me)}; "
            "iceoryx2 grants access to the owner only: run this program as the user that runs "
            "layoutd (e.g. `sudo -u layoutd`, or User=layoutd in its systemd unit), or run your own "
            f"layoutd and drivers as yourself with an iceoryx2 root path of your own "
            f"(docs/clients.md, \"By hand\") ({self.used()})"
        )

    def services(self):
        """The live services under the root: dicts of name, pattern, schema, pids."""
        return [s.as_dict() for s in self._services() if s.name.startswith(self.root + "/")]

    def _services(self):
        try:
            return [_Service(d) for d in iox2.Service.list(self._config, iox2.ServiceType.Ipc)]
        except Exception as e:
            self._check_permissions()
            raise NoSuchService(f"cannot list the iceoryx2 services ({e}) ({self.used()})") from None

    def _missing(self, service: str, waited: float) -> NoSuchService:
        everything = self._services()
        here = sorted({s.name for s in everything if s.name.startswith(self.root + "/")})
        if here:
            return NoSuchService(
                f"no service {service} under root {self.root!r} at {self.iceoryx2_root_path} "
                f"after {waited:.1f} s; services under the root: {_list(here)} ({self.used()})",
                here,
            )
        there = sorted({s.name for s in everything})
        return NoSuchService(
            f"no layoutd under root {self.root!r} at {self.iceoryx2_root_path} after {waited:.1f} s; "
            f"services there: {_list(there)}; is layoutd running with the same layoutd.toml? "
            f"({self.used()})",
            there,
        )

    def _wait_for(self, service: str, pattern: str, timeout: float):
        """Waits until ``service`` exists with ``pattern``; checks its schema."""
        deadline = time.monotonic() + timeout
        t0 = time.monotonic()
        while True:
            for s in self._services():
                if s.name == service and s.pattern == pattern:
                    self._check_schema(s)
                    return s
            if time.monotonic() >= deadline:
                raise self._missing(service, time.monotonic() - t0)
            self._pause(min(_LOOK_INTERVAL_S, max(0.0, deadline - time.monotonic())))

    def _pause(self, seconds: float):
        try:
            self._node.wait(_duration(seconds))
        except iox2.NodeWaitFailure:
            raise KeyboardInterrupt from None

    def _check_schema(self, s):
        if s.schema == str(schema.SCHEMA_VERSION):
            return
        theirs = s.schema
        said = f"layoutd.schema = {theirs}" if theirs is not None else "no layoutd.schema attribute"
        raise SchemaMismatch(
            f"{s.name} ({s.pattern}) carries {said}, this client speaks schema "
            f"{schema.SCHEMA_VERSION}: install the client of the same layoutd version "
            f"(pip install ./clients/python from its checkout) ({self.used()})",
            s.name,
            schema.SCHEMA_VERSION,
            theirs,
        )

    def _wait_root(self, timeout: float):
        """Waits until layoutd's services exist under the root; checks them all."""
        deadline = time.monotonic() + timeout
        t0 = time.monotonic()
        while True:
            mine = [s for s in self._services() if s.name.startswith(self.root + "/")]
            if mine:
                # The topics and the control service carry the schema; the
                # replay's lockstep ack (`<root>/replay/ack`) is no layoutd
                # message and has no attribute.
                ours = {f"{self.root}/{t}" for t in (*schema.TOPICS, "control")}
                for s in mine:
                    if s.name in ours:
                        self._check_schema(s)
                return
            if time.monotonic() >= deadline:
                raise self._missing(f"{self.root}/...", time.monotonic() - t0)
            self._pause(min(_LOOK_INTERVAL_S, max(0.0, deadline - time.monotonic())))

    # ------------------------------------------------------------ subscribing

    def subscribe(self, topic: str, timeout=None) -> "Subscriber":
        """A subscriber of ``topic`` (scan, frame, pose, layout, alignment,
        labels), waiting up to ``timeout`` s (default: the connection's) for
        the service to appear."""
        if topic not in _TYPES:
            raise ValueError(f"unknown topic {topic!r}; one of {', '.join(schema.TOPICS)}")
        return Subscriber(self, topic, self.timeout if timeout is None else timeout)

    def poses(self, timeout=None):
        return self.subscribe("pose", timeout)

    def layouts(self, timeout=None):
        return self.subscribe("layout", timeout)

    def alignments(self, timeout=None):
        return self.subscribe("alignment", timeout)

    def scans(self, timeout=None):
        return self.subscribe("scan", timeout)

    def frames(self, timeout=None):
        return self.subscribe("frame", timeout)

    def labels(self, timeout=None):
        return self.subscribe("labels", timeout)

    # ------------------------------------------------------------ control

    def status(self, timeout: float = 2.0) -> ControlReply:
        """The daemon's alignment status (``layoutctl status``)."""
        return self._request(schema.CONTROL_STATUS, timeout)

    def realign(self, timeout: float = 2.0) -> ControlReply:
        """Drops the current alignment and searches anew (``layoutctl realign``)."""
        return self._request(schema.CONTROL_REALIGN, timeout)

    def _open_control(self, timeout):
        if self._control is not None:
            return self._control
        name = f"{self.root}/control"
        self._wait_for(name, "RequestResponse", timeout)
        sname = iox2.ServiceName.new(name)
        try:
            factory = (
                self._node.service_builder(sname)
                .request_response(schema.ControlRequest, schema.ControlResponse)
                .open_with_attributes(_verifier())
            )
            events = self._node.service_builder(sname).event().open_with_attributes(_verifier())
        except Exception as e:
            raise self._open_error(name, e) from None
        client = factory.client_builder().create()
        listener = events.listener_builder().create()
        notifier = events.notifier_builder().create()
        waitset = iox2.WaitSetBuilder.new().signal_handling_mode(_SIGNAL_MODE).create(iox2.ServiceType.Ipc)
        guard = waitset.attach_notification(listener)
        self._control = (client, listener, notifier, waitset, guard)
        return self._control

    def _request(self, command: int, timeout: float) -> ControlReply:
        t0 = time.monotonic()
        client, listener, notifier, waitset, _guard = self._open_control(timeout)
        self._next_request += 1
        rid = self._next_request
        request = schema.ControlRequest(schema_version=schema.SCHEMA_VERSION, command=command, request_id=rid)
        name = f"{self.root}/control"
        pending = client.send_copy(request)
        servers = pending.number_of_server_connections
        if callable(servers):
            servers = servers()
        if servers == 0:
            raise ControlError(f"{name}: no server is attached (layoutd is not running?) ({self.used()})")
        notifier.notify_with_custom_event_id(iox2.EventId.new(schema.EVENT_CONTROL_REQUEST))
        deadline = t0 + timeout
        while True:
            listener.try_wait()
            response = pending.receive()
            if response is not None:
                reply = schema.ControlResponse()
                ctypes.memmove(ctypes.addressof(reply), response.payload_ptr, ctypes.sizeof(reply))
                response.delete()
                if reply.request_id == rid:
                    out = ControlReply(reply)
                    if not out.ok:
                        raise ControlError(f"{name}: the daemon answered result {out.result}: {out.message}")
                    return out
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                raise ControlError(
                    f"{name}: no answer within {timeout:.1f} s (layoutd busy or stopped?) ({self.used()})"
                )
            _ids, result = waitset.wait_and_process_with_timeout(_duration(left))
            _interrupted(result)

    def _open_error(self, name, e):
        text = f"{type(e).__name__}: {e}"
        if "Incompatible" in text:
            for s in self._services():
                if s.name == name:
                    self._check_schema(s)
            return SchemaMismatch(
                f"{name}: {text}: the service's types differ from this client's schema "
                f"{schema.SCHEMA_VERSION} ({self.used()})",
                name,
                schema.SCHEMA_VERSION,
                None,
            )
        if "Permission" in text:
            self._check_permissions()
        return NoSuchService(f"cannot open {name}: {text} ({self.used()})")

    # ------------------------------------------------------------ lifetime

    def close(self):
        """Releases the node and every port (also when garbage-collected)."""
        self._control = None
        self._node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        return f"<layoutd.Connection {self.used()}>"


class Subscriber:
    """Messages of one topic, each a copy (see :mod:`layoutd.messages`).

    ``receive(timeout)`` waits in a WaitSet on the topic's event service (no
    polling); iterating waits forever; ``try_receive()`` never waits.
    ``listener`` is the iceoryx2 listener to attach to an application's own
    WaitSet when it waits on several things at once.
    """

    def __init__(self, conn: Connection, topic: str, timeout: float):
        self.topic = topic
        self.service = f"{conn.root}/{topic}"
        self._conn = conn
        conn._wait_for(self.service, "PublishSubscribe", timeout)
        payload, header = _TYPES[topic]
        sname = iox2.ServiceName.new(self.service)
        node = conn._node
        try:
            builder = node.service_builder(sname).publish_subscribe(payload)
            if header is not None:
                builder = builder.user_header(header)
            factory = builder.open_with_attributes(_verifier())
            events = node.service_builder(sname).event().open_with_attributes(_verifier())
        except Exception as e:
            raise conn._open_error(self.service, e) from None
        self._factory = factory
        self._sub = factory.subscriber_builder().buffer_size(_BUFFER[topic]).create()
        self.listener = events.listener_builder().create()
        self._waitset = iox2.WaitSetBuilder.new().signal_handling_mode(_SIGNAL_MODE).create(iox2.ServiceType.Ipc)
        self._guard = self._waitset.attach_notification(self.listener)

    def try_receive(self):
        """The next message, or None when none is waiting."""
        sample = self._sub.receive()
        if sample is None:
            return None
        try:
            return decode(self.topic, sample)
        finally:
            sample.delete()

    def receive(self, timeout=None):
        """The next message, waiting up to ``timeout`` s (None: forever).

        Raises :class:`NoMessageYet` (a ``TimeoutError``) saying whether a
        publisher is attached when nothing arrives in time.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            # Consume the announcements first: one arriving after this wakes
            # the wait below, so no sample is slept through.
            self.listener.try_wait()
            msg = self.try_receive()
            if msg is not None:
                return msg
            if deadline is None:
                left = _LONG_WAIT_S
            else:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise NoMessageYet(self._silence(timeout))
            _ids, result = self._waitset.wait_and_process_with_timeout(_duration(left))
            _interrupted(result)

    def __iter__(self):
        while True:
            yield self.receive()

    def iter(self, timeout=None):
        """Messages as they come; ``timeout`` bounds the wait for each one."""
        while True:
            yield self.receive(timeout)

    def publishers(self) -> int:
        """Publishers attached to the service now."""
        dyn = self._factory.dynamic_config
        dyn = dyn() if callable(dyn) else dyn
        n = dyn.number_of_publishers
        return int(n() if callable(n) else n)

    def _silence(self, timeout) -> str:
        n = self.publishers()
        if n == 0:
            writer = _WRITERS.get(self.topic, "layoutd")
            why = f"no publisher is attached (its writer, {writer}, is not running)"
        else:
            why = f"{n} publisher(s) attached, no messages yet"
        return f"no message on {self.service} within {timeout:.1f} s: {why} ({self._conn.used()})"

    def __repr__(self):
        return f"<layoutd.Subscriber {self.service}>"


def _list(names, shown=8) -> str:
    if not names:
        return "none"
    out = ", ".join(names[:shown])
    if len(names) > shown:
        out += f", ... ({len(names)} in all)"
    return out


def _blocked(root):
    """The folder on the way to the iceoryx2 root path that this user cannot
    enter (``/run/layoutd`` is 0700 on a robot), or the root path itself when
    it cannot use it, with its owner; None when the way is open or the path
    does not exist yet."""
    path = os.path.abspath(root)
    parts = [p for p in path.split("/") if p]
    cur = "/"
    st = os.stat(cur)
    for part in parts:
        nxt = os.path.join(cur, part)
        try:
            st = os.stat(nxt)
        except PermissionError:
            return cur, os.stat(cur).st_uid
        except OSError:
            return None
        cur = nxt
    if os.path.isdir(cur) and not os.access(cur, os.R_OK | os.W_OK | os.X_OK):
        return cur, st.st_uid
    return None


def _unreadable(directory, depth):
    """The first entry under ``directory`` (``depth`` levels) this user cannot
    use (a folder: read, write and enter; a file: read), with its owner."""
    try:
        entries = sorted(os.scandir(directory), key=lambda e: e.name)
    except PermissionError:
        return directory, os.stat(directory).st_uid
    except OSError:
        return None
    for e in entries:
        try:
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        is_dir = e.is_dir(follow_symlinks=False)
        mode = (os.R_OK | os.W_OK | os.X_OK) if is_dir else os.R_OK
        if not os.access(e.path, mode):
            return e.path, st.st_uid
        if is_dir and depth > 0:
            found = _unreadable(e.path, depth - 1)
            if found is not None:
                return found
    return None


def _load_iceoryx2_config(target):
    path = target.iceoryx2_config
    if path is None:
        # iceoryx2's built-in defaults, never a config/iceoryx2.toml that
        # happens to be in the working directory.
        return iox2.config.default()
    if not os.path.isfile(path):
        raise ConfigError(
            f"iceoryx2 config {path} (ipc.iceoryx2_config of {target.config_source}): no such file"
        )
    if not os.access(path, os.R_OK):
        raise ConfigError(
            f"iceoryx2 config {path} (ipc.iceoryx2_config of {target.config_source}): not readable by uid {_user(os.geteuid())}"
        )
    try:
        return iox2.config.from_file(iox2.FilePath.new(path))
    except Exception as e:
        raise ConfigError(
            f"iceoryx2 config {path} (ipc.iceoryx2_config of {target.config_source}): {type(e).__name__}: {e}"
        ) from None


def connect(config=None, root=None, timeout: float = 5.0, iceoryx2_config=None) -> Connection:
    """Connects to the layoutd of a layoutd.toml.

    ``config``: the layoutd.toml (default ``$LAYOUTD_CONFIG``, else
    ``/etc/layoutd/layoutd.toml`` when it exists, else the built-in defaults,
    as ``layoutctl``); ``root`` and ``iceoryx2_config`` override its
    ``[ipc]`` keys. Waits up to ``timeout`` s for layoutd's services to appear
    under the root and checks that every one carries this client's schema
    version.

    Raises :class:`ConfigError`, :class:`PermissionDenied`,
    :class:`NoSuchService` (naming the config, root and iceoryx2 root path
    used, and the services found) or :class:`SchemaMismatch`.
    """
    target = _config.resolve(config, root, iceoryx2_config)
    iox_config = _load_iceoryx2_config(target)
    conn = Connection(target, iox_config, timeout)
    conn._wait_root(timeout)
    return conn
