"""Noise-free sims shared by the twin's tests (building one loads meshes), reset before every test."""

from __future__ import annotations

import pytest

from services.twin.noise import Noise
from services.twin.sim import Sim


@pytest.fixture(scope="session")
def sims() -> dict[str, Sim]:
    """One Sim per scene for the whole session, built on first use."""
    return {}


def _fresh(sims: dict[str, Sim], scene: str) -> Sim:
    if scene not in sims:
        sims[scene] = Sim(scene, 0, noise=Noise.off())
    sim = sims[scene]
    sim.noise, sim.clear_bias_on_touch = Noise.off(), True
    sim.reset(seed=0)
    return sim


@pytest.fixture
def coaster_sim(sims) -> Sim:
    """The coaster scene, seed 0, at its start, without observation noise."""
    return _fresh(sims, "coaster")


@pytest.fixture
def plug_sim(sims) -> Sim:
    """The plug scene, seed 0, at its start, without observation noise."""
    return _fresh(sims, "plug")


@pytest.fixture
def pour_sim(sims) -> Sim:
    """The pour scene, seed 0, at its start, without observation noise."""
    return _fresh(sims, "pour")
