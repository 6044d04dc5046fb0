"""Why the twin refused something: a command it will not follow, a fault it cannot inject.

Both leave the world exactly as it was (the robot keeps holding), and their
messages name what was wrong and what would have been valid, because they go
back to the sender verbatim as the reason of a refusal.
"""

from common.errors import RtampError

__all__ = ["CommandError", "HeldError", "InjectionError"]


class CommandError(RtampError):
    """A joint trajectory or gripper command was refused; nothing changed."""


class HeldError(RtampError):
    """A command was not followed because the robot follows none now (e-stop pressed, or released and
    not re-armed); the robot holds where the e-stop stopped it."""


class InjectionError(RtampError):
    """A fault injection was refused (unknown object, bad value); nothing changed."""
