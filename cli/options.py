"""Options shared by every command that joins the bus, and how such a command joins it."""

from __future__ import annotations

import errno
import os
import socket
from pathlib import Path
from typing import Annotated

import typer

from cli import access
from common.bus import Bus, BusConfig
from common.errors import BusError

__all__ = [
    "DEFAULT_ROUTER",
    "Robot",
    "Router",
    "bus_config",
    "join",
    "listening",
    "require_router",
    "writable_dir",
    "writable_file",
]

DEFAULT_ROUTER = os.environ.get("RTAMP_ROUTER", "tcp/127.0.0.1:7447")

Router = Annotated[
    str,
    typer.Option("--router", envvar="RTAMP_ROUTER", help="zenoh router endpoint of the stack."),
]
Robot = Annotated[str, typer.Option("--robot", envvar="RTAMP_ROBOT", help="robot name (key segment).")]


def writable_file(path: Path, option: str) -> Path:
    """``path``, refused now (naming ``option``) when the file could not be written there: before the
    work that would make it, not after."""
    folder = _existing_ancestor(path.parent)
    if path.is_dir() or not folder.is_dir() or not os.access(folder, os.W_OK):
        why = "is a directory" if path.is_dir() else f"cannot be written ({folder} is no writable directory)"
        raise typer.BadParameter(f"{path} {why}: choose another path", param_hint=option)
    return path


def writable_dir(path: Path | None) -> Path | None:
    """A typer callback for a directory option a command writes into: refused at once when it could not
    be made there (a file on the way, no write permission), as a usage error naming the option."""
    if path is None:
        return None
    folder = _existing_ancestor(path)
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise typer.BadParameter(f"{path} cannot be a directory here ({folder} is no writable directory): "
                                 "choose another path")  # fmt: skip
    return path


def _existing_ancestor(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def bus_config(router: str, credential: str = "") -> BusConfig:
    return BusConfig(router=router, connect_timeout_ms=3000, credential=credential)


def listening(endpoint: str) -> bool | None:
    """Whether something accepts connections on a ``tcp/host:port`` endpoint; None when that cannot be
    told at once (another protocol, no answer within 0.2 s)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto != "tcp" or not port.isdigit():
        return None
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.settimeout(0.2)
        try:
            code = probe.connect_ex((host.strip("[]"), int(port)))
        except OSError:  # a host name that does not resolve: zenoh says it better
            return None
    return True if code == 0 else False if code == errno.ECONNREFUSED else None


_GET_ONE = (
    "start a stack with `rtamp up`, or name a running stack's router with --router or RTAMP_ROUTER "
    "(`rtamp status` shows it)"
)


_CREDENTIALS = (
    "a stack's router admits only the credentials `rtamp up` wrote into its run directory "
    "(<run dir>/stack/credentials); run the command where that run directory is, or set RTAMP_RUN_DIR to it"
)


def require_router(router: str) -> None:
    """Refuse at once a router endpoint nothing listens on, saying how to get one."""
    if listening(router) is False:
        raise BusError(f"nothing listens at {router}: {_GET_ONE}")


def join(router: str, robot: str, identity: str, *, run_dir: Path | None = None) -> Bus:
    """A client session on ``router`` as ``identity`` (:mod:`cli.access`: ``operator``, ``observer``,
    ``replay``), with that identity's credential for the stack of that router started in ``run_dir``
    (default ``$RTAMP_RUN_DIR``, else ``runs``). When none can be opened (at once, when nothing listens
    there), the error says how to get a router to talk to, or where its credentials are."""
    require_router(router)
    credential = access.credential_for(router, identity, run_dir)
    try:
        return Bus(bus_config(router, credential), robot, identity)
    except BusError as err:
        hint = _GET_ONE if credential or listening(router) is False else _CREDENTIALS
        raise BusError(f"{err}: {hint}") from None
