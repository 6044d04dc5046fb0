"""Shared fixtures: a private zenoh router per test, and a client bus on it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from common.bus import Bus, BusConfig
from common.procs import private_router


@pytest.fixture
def router(tmp_path) -> Iterator[str]:
    """Endpoint of a router process of this test's own, on a free port."""
    with private_router(tmp_path) as endpoint:
        yield endpoint


@pytest.fixture
def bus(router) -> Iterator[Bus]:
    """A client session on the test's router, as the ``test`` service of robot ``sim``."""
    with Bus(BusConfig(router=router), "sim", "test") as b:
        yield b
