"""Shared fixtures: a private zenoh router per test, and a client bus on it; torch's process-wide float
setting put back after each test."""

from __future__ import annotations

import sys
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


@pytest.fixture(autouse=True)
def denormals_kept() -> Iterator[None]:
    """Undo a test's denormal flushing: training (``configure_cpu``) turns it on for the whole process, as
    a command that trains and then judges wants, and a float that would be subnormal then reads as 0, so
    every later test that round-trips floats (hypothesis draws subnormals) would fail. Off is torch's
    default; torch has no getter to restore from."""
    yield
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_flush_denormal(False)
