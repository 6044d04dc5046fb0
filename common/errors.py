"""One exception tree for the whole project.

Every error says what was wrong, where, and what would have been valid, so that
a user reading a log line can fix the input without opening the code.
"""

__all__ = [
    "BusError",
    "ConfigError",
    "DecodeError",
    "KeyError_",
    "RtampError",
    "UnknownTypeError",
]


class RtampError(Exception):
    """Root of every error raised on purpose by reactive-tamp."""


class ConfigError(RtampError):
    """A configuration file or value is invalid; the message names the field."""


class DecodeError(RtampError):
    """A payload could not be decoded into its message type."""


class UnknownTypeError(DecodeError):
    """A payload names a message type that is not in the registry."""


class KeyError_(RtampError):
    """A key expression segment is not allowed (empty, a wildcard, or a verbatim chunk)."""


class BusError(RtampError):
    """The zenoh session could not be opened, or was used after close."""
