"""Where the services are: the service root and the iceoryx2 config, found in a
layoutd.toml exactly as ``layoutctl`` finds them (``ctl/src/lib.rs``).

The config file is the first of: the ``config`` argument, ``$LAYOUTD_CONFIG``
(when not empty), ``/etc/layoutd/layoutd.toml`` (when it exists); none: the
built-in defaults (root ``layoutd``, iceoryx2's own defaults). From it only
``[ipc] root`` and ``[ipc] iceoryx2_config`` are read; a relative
``iceoryx2_config`` is relative to the file's directory, as for every layoutd
process. The ``root`` and ``iceoryx2_config`` arguments override the file.

The iceoryx2 config matters: without it iceoryx2 looks for
``config/iceoryx2.toml`` in the working directory, else uses its defaults
(root path ``/tmp/iceoryx2/``), and finds none of the services of a layoutd
whose config moves them (``/run/layoutd/iceoryx2/`` on a robot).
"""

import os
import re
from dataclasses import dataclass
from typing import Optional

from .errors import ConfigError
from .schema import DEFAULT_ROOT

try:  # Python 3.11+
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.9, 3.10
    import tomli as _toml  # type: ignore[no-redef]

CONFIG_ENV = "LAYOUTD_CONFIG"
"""The environment variable naming the layoutd config (after the argument)."""

DEFAULT_CONFIG_PATH = "/etc/layoutd/layoutd.toml"
"""Where ``make install`` puts the config, and where layoutd looks first."""

# As the config crate validates `ipc.root`: "/"-separated segments of ASCII
# letters, digits, "_", "-", "."; at most 200 bytes.
_ROOT_SEGMENT = re.compile(r"^[A-Za-z0-9_.-]+$")
_ROOT_MAX = 200


@dataclass(frozen=True)
class Target:
    """Where to connect, and where that came from (for messages)."""

    root: str
    """The service root: services are ``<root>/<topic>``."""
    iceoryx2_config: Optional[str]
    """The iceoryx2 config file; None: iceoryx2's built-in defaults."""
    config_source: str
    """``config=FILE``, ``$LAYOUTD_CONFIG=FILE``, the installed file, or the defaults."""


def config_file(config=None):
    """The layoutd config file to read and the words naming where it came from."""
    if config is not None:
        path = os.fspath(config)
        return path, f"config={path}"
    env = os.environ.get(CONFIG_ENV, "")
    if env:
        return env, f"${CONFIG_ENV}={env}"
    if os.path.exists(DEFAULT_CONFIG_PATH):
        return DEFAULT_CONFIG_PATH, DEFAULT_CONFIG_PATH
    return None, (
        f"built-in defaults (no config argument, no ${CONFIG_ENV}, "
        f"no {DEFAULT_CONFIG_PATH})"
    )


def _check_root(root, where: str) -> str:
    if not isinstance(root, str):
        raise ConfigError(f"{where}: root must be a string, got {root!r}")
    if len(root.encode()) > _ROOT_MAX:
        raise ConfigError(f"{where}: root is {len(root.encode())} bytes, at most {_ROOT_MAX}")
    bad = [s for s in root.split("/") if not _ROOT_SEGMENT.match(s)]
    if bad:
        raise ConfigError(
            f"{where}: root {root!r}: segment {bad[0]!r} is not one or more ASCII "
            'letters, digits, "_", "-", "."'
        )
    return root


def resolve(config=None, root=None, iceoryx2_config=None) -> Target:
    """Resolves the arguments over the config file over the defaults."""
    path, source = config_file(config)
    file_root, file_iox = DEFAULT_ROOT, None
    if path is not None:
        try:
            with open(path, "rb") as f:
                doc = _toml.load(f)
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such file (from {source})") from None
        except PermissionError as e:
            raise ConfigError(f"{path}: cannot read it ({e.strerror}; from {source})") from None
        except _toml.TOMLDecodeError as e:
            raise ConfigError(f"{path}: not valid TOML: {e}") from None
        ipc = doc.get("ipc", {})
        if not isinstance(ipc, dict):
            raise ConfigError(f"{path}: [ipc] must be a table, got {type(ipc).__name__}")
        if "root" in ipc:
            file_root = _check_root(ipc["root"], f"{path}: key ipc.root")
        if "iceoryx2_config" in ipc:
            value = ipc["iceoryx2_config"]
            if not isinstance(value, str) or not value:
                raise ConfigError(
                    f"{path}: key ipc.iceoryx2_config must be a non-empty path string, got {value!r}"
                )
            if not os.path.isabs(value):
                value = os.path.join(os.path.dirname(os.path.abspath(path)), value)
            file_iox = value
    if root is not None:
        file_root = _check_root(root, "root argument")
    if iceoryx2_config is not None:
        file_iox = os.fspath(iceoryx2_config)
    return Target(root=file_root, iceoryx2_config=file_iox, config_source=source)
