"""The project's exceptions: one small hierarchy, messages that name the bad value.

Four kinds, told apart by type (never by the text of a message):

* :class:`ConfigError`: a setting is out of range or inconsistent (a dataclass field, a
  function argument). ``field`` names the setting so the command line can name its flag.
* :class:`InputError`: data handed to the project is bad: an image, a latent vector, a
  dataset folder or artifact file (:class:`DatasetError`, :class:`ArtifactError`), or a
  message that breaks the wire contract (:class:`WireError`, with an error ``code``).
* :class:`RemoteError`: a service answered with an error reply (``code``, ``member``).
* :class:`TransportError`: the transport itself failed: no router reachable, or Zenoh
  gave up on a query (``code`` NO_AGGREGATOR or DEADLINE).

Every error a client can meet carries ``code``, one of :class:`Code`.
"""

from __future__ import annotations


class Code:
    """Error codes of error replies (``code`` field); clients switch on these strings."""

    BAD_MESSAGE = "BAD_MESSAGE"  # not msgpack, not a map, a field missing or of a wrong type
    BAD_VERSION = "BAD_VERSION"  # protocol version other than PROTOCOL_VERSION
    BAD_IMAGE = "BAD_IMAGE"  # wrong shape, dtype, size, or non-finite / out-of-range values
    TOO_LARGE = "TOO_LARGE"  # payload over its byte limit
    UNKNOWN_ENSEMBLE = "UNKNOWN_ENSEMBLE"  # no aggregator serves the ensemble named in the key
    NO_MEMBERS = "NO_MEMBERS"  # no live member of a matching dataset
    QUORUM = "QUORUM"  # fewer members answered than the request's min_members
    DEADLINE = "DEADLINE"  # the deadline passed before any member answered
    OVERLOADED = "OVERLOADED"  # the service's bounded queue is full; retry later
    INTERNAL = "INTERNAL"  # a bug or an unexpected failure inside the service
    NO_AGGREGATOR = "NO_AGGREGATOR"  # client side: nothing answered on the plan key


ALL_CODES = tuple(v for k, v in vars(Code).items() if k.isupper())


class EnslsrError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(EnslsrError, ValueError):
    """A configuration value is out of range or inconsistent; ``field`` names it."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class InputError(EnslsrError, ValueError):
    """Data handed to the project (an image, a latent vector, a file) is unusable."""


class DatasetError(InputError):
    """A dataset folder is missing, incomplete, corrupt or not what was asked for."""


class ArtifactError(InputError):
    """A model or S-LSR artifact is corrupt, of an unknown format, or built on other data."""


class WireError(InputError):
    """A message broke the wire contract; ``code`` is one of :class:`Code`."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


class RemoteError(EnslsrError):
    """An error reply from a service; ``member`` is set when a member sent it."""

    def __init__(self, code: str, message: str, member: str = "", query_id: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.member = member
        self.query_id = query_id  # the refused request's, where it named one

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"


class TransportError(EnslsrError):
    """The transport failed (no router, or Zenoh ended a query itself); ``code`` is
    NO_AGGREGATOR (nothing reachable) or DEADLINE (Zenoh's own timeout)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"


def check_int(name: str, value, low: int, high: int | None = None, why: str = "") -> int:
    """``value`` as an int when it is an integer (not a bool) in ``[low, high]`` (no upper
    bound when ``high`` is None); else a ConfigError naming ``name`` and the value, with
    ``why`` (e.g. " (the time grows with its square)") after the range."""
    import numbers

    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if ok and low <= value and (high is None or value <= high):
        return int(value)
    span = f">= {low}" if high is None else f"in [{low}, {high}]"
    raise ConfigError(f"{name} must be an integer {span}{why}, got {value!r}", name)
