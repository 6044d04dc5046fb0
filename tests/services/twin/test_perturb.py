"""RTAMP_TWIN_PERTURB: a reproducible nudge of the twin's start, about a micrometre, standing in for the
floating-point path of another CPU; unset, empty or 0 leaves the start exactly as it was."""

from __future__ import annotations

import logging

import mujoco
import numpy as np
import pytest

from common.errors import ConfigError
from services.twin.noise import Noise
from services.twin.sim import PERTURB_ENV, PERTURB_SIZE, Sim
from tests.services.twin.scripted import steps

SCENE = "coaster"
"""Two free objects and no granules: through its short settle a nudge stays about its own size."""
VALUES = {"unset": None, "empty": "", "zero": "0", "one": "1", "one again": "1", "two": "2"}


def built(monkeypatch: pytest.MonkeyPatch, value: str | None) -> Sim:
    """A fresh Sim of :data:`SCENE`, built with the variable set to ``value`` (None: unset)."""
    if value is None:
        monkeypatch.delenv(PERTURB_ENV, raising=False)
    else:
        monkeypatch.setenv(PERTURB_ENV, value)
    return Sim(SCENE, 0, noise=Noise.off())


@pytest.fixture(scope="module")
def starts() -> dict[str, Sim]:
    """One Sim per entry of :data:`VALUES`, at its start (whatever the variable is outside)."""
    with pytest.MonkeyPatch.context() as monkeypatch:
        return {label: built(monkeypatch, value) for label, value in VALUES.items()}


def arm_qpos(sim: Sim) -> np.ndarray:
    joints = [j for arm in sim.robot.arms.values() for j in arm.joints]
    return np.array([sim.model.joint(j).qposadr[0] for j in joints])


def free_positions(sim: Sim) -> np.ndarray:
    """Every free body's position (n, 3) as its joint has it."""
    free = np.flatnonzero(sim.model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    return sim.data.qpos[sim.model.jnt_qposadr[free][:, None] + np.arange(3)]


def test_unset_empty_and_zero_start_exactly_alike(starts):
    unset = starts["unset"].data.qpos
    assert np.array_equal(starts["empty"].data.qpos, unset)
    assert np.array_equal(starts["zero"].data.qpos, unset)
    assert starts["unset"].perturbation == starts["zero"].perturbation == 0


def test_a_perturbation_nudges_every_arm_joint_and_every_free_body_by_about_a_micrometre(starts):
    unset, nudged = starts["unset"], starts["one"]
    change = np.abs(nudged.data.qpos - unset.data.qpos)
    arm = change[arm_qpos(unset)]
    assert (arm > 0).all() and arm.max() <= 2 * PERTURB_SIZE, "the arm, touching nothing, holds its nudge"
    moved = np.linalg.norm(free_positions(nudged) - free_positions(unset), axis=1)
    assert len(moved) == 2 and (moved > 0).all(), "the bottle and the coaster"
    assert moved.max() < 1e-3, "a nudge, not another scene"


def test_the_same_number_gives_the_same_start_and_another_number_another(starts):
    assert np.array_equal(starts["one"].data.qpos, starts["one again"].data.qpos)
    assert not np.array_equal(starts["one"].data.qpos, starts["two"].data.qpos)


def test_a_perturbed_twin_says_so_in_its_log_and_every_reset_repeats_its_nudge(monkeypatch, caplog):
    with caplog.at_level(logging.INFO, logger="services.twin.sim"):
        sim = built(monkeypatch, "3")
    assert f"{PERTURB_ENV}=3" in caplog.text
    start = sim.data.qpos.copy()
    steps(sim, 0.2)
    sim.reset()
    assert np.array_equal(sim.data.qpos, start)


@pytest.mark.parametrize("value", ["-1", "1.5", "one", "0x2", "²"])
def test_a_bad_value_is_refused_naming_the_variable_and_what_is_valid(monkeypatch, value):
    reason = rf"{PERTURB_ENV}='.+' is not a non-negative integer: leave it unset, empty or 0"
    with pytest.raises(ConfigError, match=reason):
        built(monkeypatch, value)
