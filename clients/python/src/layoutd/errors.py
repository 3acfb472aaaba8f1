"""The exceptions of the layoutd client: each says what was wrong and what to do.

Every one derives from :class:`LayoutdError`; where a built-in exception has
the same meaning it is a base too (``TimeoutError``, ``PermissionError``,
``LookupError``), so ``except TimeoutError`` works as expected.
"""


class LayoutdError(Exception):
    """Base of every error raised by the layoutd client."""


class ConfigError(LayoutdError, ValueError):
    """A layoutd.toml or iceoryx2 config that cannot be used (file, line, key)."""


class NoSuchService(LayoutdError, LookupError):
    """No layoutd service under the root in the iceoryx2 root path used.

    ``services`` lists the services that are there (any root), which usually
    shows a root or config mix-up at a glance.
    """

    def __init__(self, message: str, services=()):
        super().__init__(message)
        self.services = list(services)


class NoMessageYet(LayoutdError, TimeoutError):
    """The service exists but nothing arrived within the timeout."""


class PermissionDenied(LayoutdError, PermissionError):
    """iceoryx2's files belong to another user (it grants access to the owner only)."""


class SchemaMismatch(LayoutdError):
    """The service was created by a layoutd built with another message schema."""

    def __init__(self, message: str, service: str, ours: int, theirs):
        super().__init__(message)
        self.service = service
        self.ours = ours
        self.theirs = theirs


class ControlError(LayoutdError):
    """The daemon did not answer a control request, or refused or failed it."""
