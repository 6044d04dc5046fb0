"""Shared fixtures: a private zenoh router per test, and a client bus on it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from common.bus import Bus, BusConfig
from common.procs import Proc, free_port, port_is_listening, wait_for


@pytest.fixture
def router(tmp_path) -> Iterator[str]:
    """Endpoint of a router process of this test's own, on a free port."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = Proc.module("services.router", "--router", endpoint, log=tmp_path / "router.log")
    try:
        wait_for(lambda: port_is_listening(port) or not proc.alive(), timeout=10)
        assert proc.alive(), proc.output()
        yield endpoint
    finally:
        proc.stop()


@pytest.fixture
def bus(router) -> Iterator[Bus]:
    """A client session on the test's router, as the ``test`` service of robot ``sim``."""
    with Bus(BusConfig(router=router), "sim", "test") as b:
        yield b
