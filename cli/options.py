"""Options shared by every command that joins the bus."""

from __future__ import annotations

import os
from typing import Annotated

import typer

from common.bus import BusConfig

__all__ = ["DEFAULT_ROUTER", "Robot", "Router", "bus_config"]

DEFAULT_ROUTER = os.environ.get("RTAMP_ROUTER", "tcp/127.0.0.1:7447")

Router = Annotated[
    str,
    typer.Option("--router", envvar="RTAMP_ROUTER", help="zenoh router endpoint of the stack."),
]
Robot = Annotated[str, typer.Option("--robot", envvar="RTAMP_ROBOT", help="robot name (key segment).")]


def bus_config(router: str) -> BusConfig:
    return BusConfig(router=router, connect_timeout_ms=3000)
