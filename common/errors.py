"""One exception tree for the whole project.

Every error says what was wrong, where, and what would have been valid, so that
a user reading a log line can fix the input without opening the code.
"""

__all__ = [
    "BusError",
    "ConfigError",
    "DecodeError",
    "InputError",
    "KeyError_",
    "RtampError",
    "UnknownTypeError",
]


class RtampError(Exception):
    """Root of every error raised on purpose by reactive-tamp."""


class InputError(RtampError):
    """What a user handed in (a file, a name, a value) is not what was asked for: a usage error, which
    the command line exits with status 2 for, where other errors happen at run time (status 1)."""


class ConfigError(InputError):
    """A configuration file or value is invalid; the message names the field."""


class DecodeError(RtampError):
    """A payload could not be decoded into its message type."""


class RejectedError(DecodeError):
    """A payload that decodes, but not as what its key carries: ``reason`` is the kind, for counting."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class UnknownTypeError(DecodeError):
    """A payload names a message type that is not in the registry."""


class KeyError_(RtampError):
    """A key expression segment is not allowed (empty, a wildcard, or a verbatim chunk)."""


class BusError(RtampError):
    """The zenoh session could not be opened, or was used after close."""
