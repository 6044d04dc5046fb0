"""Shared fixtures: a private zenoh router per test, and a client bus on it; torch's process-wide float
setting put back after each test."""

from __future__ import annotations

import platform
import re
import sys
from collections.abc import Iterator
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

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


PHYSICS_AND_PLANNING = ("mujoco", "pin", "coal", "ompl", "unified-planning", "up-fast-downward")
BUS_AND_LEARNING = ("eclipse-zenoh", "msgspec", "mcap", "foxglove-sdk", "torch", "numpy")


def _versions(dists: tuple[str, ...]) -> str:
    """Installed versions from the distributions' metadata: nothing is imported (torch alone takes
    seconds)."""
    found = []
    for dist in dists:
        try:
            found.append(f"{dist} {version(dist)}")
        except PackageNotFoundError:
            found.append(f"{dist} absent")
    return ", ".join(found)


def _cpu_model() -> str:
    """The CPU's model name, which x86 Linux gives in /proc/cpuinfo (ARM's has none)."""
    try:
        found = re.search(r"^model name\s*:\s*(.+)$", Path("/proc/cpuinfo").read_text(), re.MULTILINE)
    except OSError:
        found = None
    return found.group(1).strip() if found else "model unknown"


@pytest.hookimpl(wrapper=True)
def pytest_sessionstart(session: pytest.Session) -> Iterator[None]:
    """Print what the run ran with, after pytest's own header: a chaotic physics outcome can change with
    any of these libraries and with the CPU. Not a ``pytest_report_header``: the ``-q`` in the project's
    addopts hides pytest's header, and that hook with it."""
    yield
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(
            f"ran with python {platform.python_version()} on {platform.machine()} {_cpu_model()}; "
            f"physics and planning: {_versions(PHYSICS_AND_PLANNING)}"
        )
        reporter.write_line(f"bus and learning: {_versions(BUS_AND_LEARNING)}")
